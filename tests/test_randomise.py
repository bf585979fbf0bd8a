"""Domain randomisation: real randomised Drake scenes, rendered; a tiny randomised training."""

import json

import gymnasium as gym
import numpy as np
import pytest

import diagrams
from diagrams.config import RandomiseConfig, task_config
from diagrams.randomise import STREAMS, draw, draw_appearance, luma, texture_luma
from tests.helpers import cli_run_dir, trained_run


@pytest.mark.parametrize("task", ["planar", "iiwa"])
def test_gymnasium_and_sb3_checkers_pass_on_a_randomised_env(task):
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(diagrams.env_id(task), camera=True, randomise=True)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped)
    env.close()


def _frames(env, seed, episodes=4, steps=3):
    """The first frames of ``episodes`` episodes from ``seed``, with targets and looks."""
    rng = np.random.default_rng(0)
    frames, targets = [], []
    env.reset(seed=seed)
    for _ in range(episodes):
        observation, _ = env.reset()
        frames.append(observation["image"])
        targets.append(env.target)
        for _ in range(steps):
            action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            frames.append(env.step(action)[0]["image"])
    return np.array(frames), np.array(targets)


@pytest.fixture(scope="module")
def randomised():
    envs = {
        task: diagrams.ReachEnv(task, camera=True, randomise=True) for task in ("planar", "iiwa")
    }
    yield envs
    for env in envs.values():
        env.close()


@pytest.mark.parametrize("task", ["planar", "iiwa"])
def test_same_seed_same_frames_and_the_targets_of_the_plain_scene(randomised, task):
    env = randomised[task]
    frames, targets = _frames(env, seed=5)
    again, targets_again = _frames(env, seed=5)
    np.testing.assert_array_equal(frames, again)
    np.testing.assert_array_equal(targets, targets_again)
    other, _ = _frames(env, seed=6)
    assert not np.array_equal(frames, other)
    plain = diagrams.ReachEnv(task, camera=True)
    plain_frames, plain_targets = _frames(plain, seed=5)
    plain.close()
    np.testing.assert_array_equal(targets, plain_targets)  # randomisation draws no target
    assert not np.array_equal(frames, plain_frames)


def test_each_episode_looks_different_and_reconfigures_on_schedule(randomised):
    env = randomised["iiwa"]
    env.reset(seed=0)
    looks, frames = [], []
    for _ in range(11):
        frames.append(env.reset()[0]["image"].astype(float))
        looks.append(env.look)
    every = env.config.randomise.reconfigure_every
    expected = [(i + 1) % every == 0 for i in range(11)]  # reset(seed=0) was episode 0
    assert [look.appearance is not None for look in looks] == expected
    assert len({float(f.mean()) for f in frames}) == len(frames)  # a new look every episode
    shifts = {tuple(look.camera_shift) for look in looks}
    assert len(shifts) == len(looks)


@pytest.mark.parametrize("task", ["planar", "iiwa"])
def test_the_blocks_add_no_degrees_of_freedom_and_lie_where_drawn(randomised, task):
    env = randomised[task]
    plant = env.reach_diagram.plant
    plain = diagrams.ReachEnv(task, camera=True)
    assert plant.num_positions() == plain.reach_diagram.plant.num_positions()
    plain.close()
    blocks = plant.GetModelInstanceByName("distractors")
    env.reset(seed=3)
    placed = []
    for _ in range(6):
        env.reset()
        context = env.plant_context
        for i in range(3):
            pose = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(f"block{i}", blocks))
            if i < len(env.look.distractors):
                x, y, yaw = env.look.distractors[i]
                np.testing.assert_allclose(pose.translation()[:2], [x, y], atol=1e-12)
                np.testing.assert_allclose(
                    pose.rotation().ToRollPitchYaw().yaw_angle() % np.pi, np.radians(yaw) % np.pi
                )
                placed.append(i)
            else:  # out of every camera's view
                assert pose.translation()[0] >= 100.0
    assert placed  # some episode put a block in view


def _streams(seed: int) -> dict:
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {n: np.random.default_rng(c) for n, c in zip(STREAMS, children, strict=True)}


@pytest.mark.parametrize("task", ["planar", "iiwa"])
def test_draws_keep_to_their_ranges_and_the_target_visible(task):
    config = task_config(task).randomise
    streams = _streams(1)
    target_rgb = np.array([0.9, 0.2, 0.2])
    for _ in range(300):
        appearance = draw_appearance(config, streams, 7, target_rgb)
        look = draw(config, streams, appearance, 1.0)
        intensity, tilt, azimuth = appearance.light
        assert config.light_intensity[0] <= intensity <= config.light_intensity[1]
        assert config.light_tilt[0] <= tilt <= config.light_tilt[1] and 0 <= azimuth <= 360
        assert appearance.floor in config.floors
        assert config.floor_grey[0] <= appearance.floor_grey <= config.floor_grey[1]
        assert appearance.link_tints.shape == (7, 3)
        for name, values in (("link_tint", appearance.link_tints),
                             ("target_tint", appearance.target_tint),
                             ("target_size", appearance.target_size),
                             ("camera_shift", look.camera_shift),
                             ("camera_tilt", look.camera_tilt),
                             ("noise", look.noise)):  # fmt: skip
            low, high = getattr(config, name)
            assert np.all((low <= np.asarray(values)) & (np.asarray(values) <= high)), name
        low, high = config.distractors
        assert low <= len(look.distractors) <= high
        assert np.all(np.abs(look.distractors[:, :2]) <= 0.85)
        target = luma(np.clip(target_rgb + appearance.target_tint, 0, 1))
        floor = appearance.floor_grey * texture_luma(appearance.floor)
        assert abs(floor - target) >= 0.15


@pytest.mark.parametrize(
    ("key", "value"),
    [("link_tint", [0.2, -0.2]), ("noise", [0.0, 100.0]), ("target_size", [0.0, 1.0]),
     ("distractors", [0, 4]), ("camera_tilt", [-30.0, 0.0]), ("light_tilt", [-1.0, 10.0])],
)  # fmt: skip
def test_a_bad_range_in_a_task_file_is_refused_with_its_key(tmp_path, key, value):
    path = tmp_path / "arm.task.toml"
    path.write_text(f'inherits = "planar"\n\n[randomise]\n{key} = {json.dumps(value)}\n')
    with pytest.raises(ValueError, match=rf"randomise\.{key} must be \[low, high\]"):
        task_config(path)


def test_other_bad_randomise_settings_are_refused_with_their_key(tmp_path):
    with pytest.raises(ValueError, match=r"randomise\.blur is a chance in \[0, 1\]"):
        RandomiseConfig(blur=1.5)
    with pytest.raises(ValueError, match=r"randomise\.floors: 'wood\.png' is neither"):
        RandomiseConfig(floors=("wood.png",))
    with pytest.raises(ValueError, match=r"randomise\.reconfigure_every must be 0 or more"):
        RandomiseConfig(reconfigure_every=-1)
    path = tmp_path / "arm.task.toml"
    path.write_text('inherits = "planar"\n\n[randomise]\nlight = 3\n')
    with pytest.raises(ValueError, match=r"randomise: unknown keys \['light'\]"):
        task_config(path)


def test_randomising_needs_the_table_and_the_camera():
    no_table = task_config("planar").replace(randomise=None)
    with pytest.raises(ValueError, match="has no \\[randomise\\] table"):
        diagrams.ReachEnv(config=no_table, camera=True, randomise=True)
    with pytest.raises(ValueError, match="needs camera=True"):
        diagrams.ReachEnv("planar", camera=False, randomise=True)


@pytest.mark.slow
def test_a_randomised_run_checkpoints_its_looks_and_resumes_them(tmp_path):
    """A randomised cnn-gn trains; its checkpoint holds each env's randomisation streams, and a
    resume restores them (the next episode's look continues, not restarts)."""
    from training.learning.checkpoints import latest_checkpoint, load_model, read_rng, restore_rng
    from training.learning.envs import make_vec_env

    run = trained_run(tmp_path, model="cnn-gn", randomise=True, steps=256, checkpoint_every=256)
    assert "randomised" in run.path.name
    checkpoint = latest_checkpoint(run)
    looks = read_rng(run, checkpoint)["looks"]
    assert len(looks) == run.config.n_envs and all(look["episode"] > 0 for look in looks)
    env = make_vec_env(run.config, run.config.n_envs, training=True)
    try:
        load_model(checkpoint, run.config, env)
        restore_rng(run, checkpoint, env)
        assert env.get_attr("look_state") == looks
    finally:
        env.close()
    plain = trained_run(tmp_path, model="mlp", steps=256, checkpoint_every=256)
    assert "looks" not in read_rng(plain, latest_checkpoint(plain))


def test_the_command_line_names_a_randomised_trial_and_refuses_one_that_cannot_be(tmp_path, capsys):
    from training.train import main

    assert cli_run_dir(tmp_path, "--model", "cnn-gn", "--randomise").name == (
        "planar-cnn-gn-randomised-table1-seed0"
    )
    assert cli_run_dir(tmp_path, "--model", "cnn-gn").name == "planar-cnn-gn-table1-seed0"
    assert main(["--model", "gn", "--randomise", "--out", str(tmp_path)]) == 2
    assert "randomise changes what the camera sees; model 'gn' sees no images" in (
        capsys.readouterr().err
    )
    assert list(tmp_path.iterdir()) == []
