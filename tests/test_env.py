"""The Gymnasium adapter: reward, termination, truncation, seeding, checkers, bad input."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import diagrams
from tests.conftest import planar_forward_kinematics


def _reset_far(env, seed=0, tries=20):
    """Reset until the target is not already reached at the start (within ``tries`` seeds)."""
    for attempt in range(tries):
        obs, info = env.reset(seed=seed + 1000 * attempt)
        if info["distance"] > env.config.success_distance:
            return obs, info
    raise AssertionError(f"every target of {tries} seeds lay within reach at the start")


def test_envs_are_registered():
    for env_id in diagrams.ENV_IDS.values():
        env = gym.make(env_id, camera=False)
        assert isinstance(env.unwrapped, diagrams.ReachEnv)
        env.close()


@pytest.mark.parametrize("task", ["planar", "iiwa"])
@pytest.mark.parametrize("camera", [False, True])
def test_gymnasium_and_sb3_checkers_pass(task, camera):
    env = diagrams.ReachEnv(task, camera=camera, render_mode="rgb_array" if camera else None)
    gym_check_env(env, skip_render_check=not camera)
    sb3_check_env(env)


def test_observation_space(iiwa_env):
    space = iiwa_env.observation_space
    assert space["image"] == gym.spaces.Box(0, 255, (1, 100, 100), np.uint8)
    assert space["joint_state"].shape == (6, 5)
    assert space["target"].shape == (2,)
    assert iiwa_env.action_space.shape == (6,)


def test_reward_is_minus_distance_from_forward_kinematics(planar_env):
    _reset_far(planar_env, seed=4)
    rng = np.random.default_rng(0)
    plant = planar_env.reach_diagram.plant
    for _ in range(40):
        _, reward, terminated, _, info = planar_env.step(rng.uniform(-0.3, 0.3, 2))
        q = plant.GetPositions(planar_env.plant_context, planar_env.reach_diagram.robot)
        distance = np.linalg.norm(planar_forward_kinematics(q) - planar_env.target)
        assert info["distance"] == pytest.approx(distance, abs=1e-9)
        if terminated:
            break
        assert reward == pytest.approx(-distance, abs=1e-9)


def test_joint_state_observation_is_normalised(planar_env):
    _reset_far(planar_env, seed=5)
    for _ in range(20):
        obs, *_ = planar_env.step(np.array([1.0, -0.5]))
    q = planar_env.reach_diagram.plant.GetPositions(
        planar_env.plant_context, planar_env.reach_diagram.robot
    )
    v = planar_env.reach_diagram.plant.GetVelocities(
        planar_env.plant_context, planar_env.reach_diagram.robot
    )
    wrapped = np.mod(q + np.pi, 2 * np.pi) - np.pi
    np.testing.assert_allclose(obs["joint_state"][:, 0], wrapped / np.pi, atol=1e-6)
    np.testing.assert_allclose(obs["joint_state"][:, 1], v / np.pi, atol=1e-6)
    np.testing.assert_allclose(obs["target"], planar_env.target / 1.0, atol=1e-6)


def test_iiwa_end_effector_at_q_zero(iiwa_env):
    _, info = iiwa_env.reset(seed=0)
    np.testing.assert_allclose(info["end_effector"], [0.0, 0.0, 1.306], atol=1e-9)


def _ik_planar(target):
    """Joint angles that put the planar arm's end effector on ``target`` (elbow one way)."""
    r = np.clip(np.linalg.norm(target), 1e-6, 1.0)
    elbow = np.arccos(np.clip((r**2 - 0.5) / 0.5, -1.0, 1.0))
    base = np.arctan2(target[0], -target[1]) - elbow / 2
    return np.array([base, elbow])


def test_reaching_the_target_terminates_with_the_bonus(planar_env):
    _reset_far(planar_env, seed=8)
    goal = _ik_planar(planar_env.target)
    plant = planar_env.reach_diagram.plant
    for step in range(1, 301):
        q = plant.GetPositions(planar_env.plant_context, planar_env.reach_diagram.robot)
        error = np.mod(goal - q + np.pi, 2 * np.pi) - np.pi
        _, reward, terminated, truncated, info = planar_env.step(np.clip(3 * error, -1, 1))
        if terminated:
            break
        assert reward < 0
    assert terminated and not truncated
    assert reward == 300.0
    assert info["is_success"] and info["distance"] < 0.2
    assert step < 100


def test_time_limit_truncates(planar_env):
    _reset_far(planar_env, seed=1)
    for step in range(1, 301):
        _, _, terminated, truncated, _ = planar_env.step(np.zeros(2))
        assert not terminated
        assert truncated == (step == 300)


def test_authors_preset_time_limit_and_angles():
    env = diagrams.ReachEnv("planar", preset="authors-code", camera=False)
    obs, _ = _reset_far(env, seed=2)
    np.testing.assert_allclose(obs["joint_state"][:, 0], -1.0)  # (0 mod 2pi - pi) / pi
    for step in range(1, 252):
        *_, terminated, truncated, _ = env.step(np.zeros(2))
    assert truncated and not terminated and step == 251


@pytest.mark.parametrize("task", ["planar", "iiwa"])
def test_same_seed_same_targets_and_observations(task):
    envs = [diagrams.ReachEnv(task, camera=True) for _ in range(2)]
    actions = np.random.default_rng(1).uniform(-1, 1, (30, envs[0].action_space.shape[0]))
    runs = []
    for env in envs:
        trace = [env.reset(seed=42)[0]]
        trace += [env.step(a)[0] for a in actions]
        trace.append(env.reset()[0])  # the next episode's target comes from the same RNG
        runs.append(trace)
    for a, b in zip(*runs, strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(runs[0][0]["target"], runs[0][-1]["target"])


def test_target_distribution_within_the_reachable_disc():
    env = diagrams.ReachEnv("planar", camera=False)
    targets = np.array([env.reset(seed=s)[1]["target_position"][:2] for s in range(400)])
    radii = np.linalg.norm(targets, axis=1)
    assert radii.max() <= 1.0
    # Uniform by area: P(r < 0.5) = 0.25 (signed-radius sampling would give 0.5).
    assert abs(np.mean(radii < 0.5) - 0.25) < 0.07


def test_iiwa_targets_on_the_floor_annulus():
    env = diagrams.ReachEnv("iiwa", camera=False)
    targets = np.array([env.reset(seed=s)[1]["target_position"] for s in range(100)])
    radii = np.linalg.norm(targets[:, :2], axis=1)
    assert radii.min() >= 0.25 and radii.max() <= 0.9
    np.testing.assert_allclose(targets[:, 2], 0.05)  # the cube's centre, resting on z = 0


# Bad input.


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_raise(planar_env, bad):
    planar_env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or infinite"):
        planar_env.step(np.array([0.0, bad]))


def test_wrong_action_shape_raises(planar_env):
    planar_env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        planar_env.step(np.zeros(3))


def test_out_of_range_actions_are_clipped():
    envs = [diagrams.ReachEnv("planar", camera=False) for _ in range(2)]
    for env in envs:
        env.reset(seed=3)
    for _ in range(5):
        clipped = envs[0].step(np.array([1.0, -1.0]))[0]
        wild = envs[1].step(np.array([7.0, -40.0]))[0]
    np.testing.assert_array_equal(clipped["joint_state"], wild["joint_state"])


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(ValueError, match="valid presets: paper, authors-code"):
        diagrams.ReachEnv("planar", preset="nope")
    with pytest.raises(ValueError, match=f"valid tasks: {', '.join(diagrams.TASKS)}, or a task"):
        diagrams.ReachEnv("cartpole")


def test_missing_sdf_names_the_file():
    config = diagrams.task_config("planar", robot_sdf="/nonexistent/arm.sdf")
    with pytest.raises(FileNotFoundError, match=r"/nonexistent/arm\.sdf"):
        diagrams.ReachEnv(config=config)


def test_malformed_sdf_names_the_file(tmp_path):
    broken = tmp_path / "broken_arm.sdf"
    broken.write_text("<sdf version='1.9'><model name='x'><link name='a'>")
    config = diagrams.task_config("planar", robot_sdf=str(broken))
    with pytest.raises(ValueError, match=r"broken_arm\.sdf"):
        diagrams.ReachEnv(config=config, camera=False)


def test_drake_failure_in_a_step_truncates_with_sim_error():
    env = diagrams.ReachEnv("iiwa", camera=False)
    env.reset(seed=0)
    state = env.plant_context.get_mutable_discrete_state_vector()
    state.SetFromVector(np.full(state.size(), np.nan))  # a diverged simulation
    _, reward, terminated, truncated, info = env.step(np.zeros(6))
    assert truncated and not terminated and reward == 0.0
    assert "not finite" in info["sim_error"]
    obs, _ = env.reset(seed=1)  # the env recovers at the next reset
    assert np.all(np.isfinite(obs["joint_state"]))


def _diverging_config():
    """Issue 10: a 1 s control period with a huge gain makes the state infinite within steps."""
    return diagrams.task_config(
        "planar", velocity_gain=1e9, control_period=1.0, plant_time_step=1.0
    )


def test_non_finite_observation_truncates_at_that_step():
    env = diagrams.ReachEnv(config=_diverging_config(), camera=False)
    obs, _ = env.reset(seed=0)
    for step in range(1, 50):
        next_obs, reward, terminated, truncated, info = env.step(np.array([1.0, -1.0]))
        assert np.isfinite(reward) and np.abs(next_obs["joint_state"]).max() <= 1e3
        if truncated:
            break
        obs = next_obs
    assert truncated and not terminated and "diverged" in info["sim_error"], step
    assert step < 8  # before Drake's own check, at the first runaway observation
    for key in obs:  # the last finite observation, not the diverged one
        np.testing.assert_array_equal(next_obs[key], obs[key])


def test_ppo_trains_through_a_diverging_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from models import PolicyOptions, ReachPolicy
    from training.learning.algorithm import EncoderPPO

    venv = DummyVecEnv([lambda: diagrams.ReachEnv(config=_diverging_config(), camera=False)] * 2)
    graph = venv.envs[0].unwrapped.kinematic_graph
    model = EncoderPPO(
        ReachPolicy, venv, n_steps=32, batch_size=32, n_epochs=1, seed=0,
        policy_kwargs=PolicyOptions("mlp", graph).kwargs(),
    )  # fmt: skip
    model.learn(total_timesteps=128)
    assert model.num_timesteps == 128


@pytest.mark.parametrize(
    "action",
    [np.array([0, 1]), np.array([True, False]), np.array([0.1, 0.2], dtype=object),
     np.array([0.1 + 1j, 0.0])],
)  # fmt: skip
def test_non_float_actions_raise(planar_env, action):
    planar_env.reset(seed=0)
    with pytest.raises(ValueError, match="dtype"):
        planar_env.step(action)


def test_step_after_the_episode_ended_or_after_close_raises():
    env = diagrams.ReachEnv(
        "planar", camera=False, config=diagrams.task_config("planar", max_steps=2)
    )
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    assert env.step(np.zeros(2, np.float32))[3]  # truncated at the limit
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))  # a reset starts a new episode
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros(2, np.float32))


@pytest.mark.parametrize("target", [(np.nan, 0.0), (1e308, 0.0), (0.1,), "far", None])
def test_a_given_target_that_is_not_two_finite_numbers_in_reach_is_refused(target):
    """Regression: a NaN target stopped the process (Drake's assertion: SystemExit) and a
    1e308 one gave an infinite observation."""
    env = diagrams.ReachEnv("planar", camera=False)
    with pytest.raises(ValueError, match=r"options\['target'\] must be"):
        env.reset(options={"target": target})
    env.reset(options={"target": (0.5, -0.2)})  # a good one still works
    env.close()


def test_a_scene_change_in_the_context_survives_reset():
    """An episode's start resets time and state only: SceneGraph's geometry (its parameters) is
    left as it is, so a scene set in the context stays, and the renderer is not cloned."""
    from pydrake.geometry import Role

    env = diagrams.ReachEnv("planar", camera=True)
    target = (0.5, 0.3)
    with_target = env.reset(seed=0, options={"target": target})[0]["image"]
    reach = env.reach_diagram
    scene_graph = reach.diagram.GetSubsystemByName("scene_graph")
    context = scene_graph.GetMyMutableContextFromRoot(env._context)
    for body in map(reach.plant.get_body, reach.plant.GetBodyIndices(reach.target)):
        for geometry in reach.plant.GetVisualGeometriesForBody(body):
            scene_graph.RemoveRole(context, reach.plant.get_source_id(), geometry, Role.kPerception)
    without_target = env.reset(options={"target": target})[0]["image"]
    assert (with_target != without_target).sum() > 20
    env.close()
