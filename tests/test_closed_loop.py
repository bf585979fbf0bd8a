"""Closed-loop evaluation in Drake: the PolicySystem diagram, trajectory export, bad input."""

import numpy as np
import pyarrow.parquet as pq
import pytest

import diagrams
from diagrams.closed_loop import ClosedLoop
from diagrams.observations import OBSERVED
from diagrams.policy_system import PolicySystem
from tests.helpers import trained_run as train_tiny
from training.evaluate import evaluate, main
from training.runs.folder import RunFolder

GAINS = np.array([[1.5, 0.0, -0.8, 0.3, 2.0, -1.0], [0.0, 1.5, 0.5, -0.6, 1.0, 2.0]])


def linear_policy(observation):
    """A fixed policy of the planar observation (joint state and target)."""
    x = np.concatenate([observation["joint_state"].ravel(), observation["target"]])
    return np.tanh(GAINS @ x)


@pytest.mark.parametrize("seed", [4, 9])
def test_closed_loop_in_drake_reproduces_the_gym_env(seed):
    env = diagrams.ReachEnv("planar", camera=True)
    observation, _ = env.reset(seed=seed)
    rewards, actions, positions = [], [], []
    plant, robot = env.reach_diagram.plant, env.reach_diagram.robot
    while True:
        action = linear_policy(observation)
        actions.append(np.clip(action, -1, 1))
        positions.append(plant.GetPositions(env.plant_context, robot).copy())
        observation, reward, terminated, truncated, _ = env.step(action)
        rewards.append(reward)
        if terminated or truncated:
            break
    episode = ClosedLoop(env.config, linear_policy, camera=True).run(env.target)
    np.testing.assert_allclose(episode.reward, rewards, atol=1e-9)
    np.testing.assert_allclose(episode.action, actions, atol=1e-9)
    np.testing.assert_allclose(episode.q, positions, atol=1e-9)
    assert episode.success == terminated


@pytest.mark.parametrize("images", [False, True])
def test_the_policy_system_takes_the_ports_the_observation_spec_declares(images):
    built = diagrams.build_reach_diagram(diagrams.task_config("iiwa"), camera=images)
    spec = built.observation_spec(images=images)
    system = PolicySystem(lambda observation: np.zeros(6), spec)
    names = [system.get_input_port(i).get_name() for i in range(system.num_input_ports())]
    assert sorted(names) == sorted(spec.ports) == sorted(spec.observation_space().spaces)
    for name in OBSERVED:
        assert system.GetInputPort(name).size() == built.diagram.GetOutputPort(name).size()


def test_non_finite_policy_output_is_an_error():
    config = diagrams.task_config("planar")
    loop = ClosedLoop(config, lambda _: np.array([np.nan, 0.0]), camera=False)
    with pytest.raises(RuntimeError, match="non-finite action"):
        loop.run(np.array([0.5, 0.5]))


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    run = train_tiny(tmp_path_factory.mktemp("runs"), model="cnn-gn")
    return run.path


@pytest.mark.slow
def test_evaluate_exports_the_documented_schema(trained_run, tmp_path):
    export, video = tmp_path / "traj.parquet", tmp_path / "view.mp4"
    summary = evaluate(trained_run, episodes=2, export=export, video=video, video_episodes=1)
    table = pq.read_table(export)
    assert table.column_names == [
        "episode", "step", "time", "q", "qdot", "end_effector", "target", "action",
        "reward", "distance", "predicted_target",
    ]  # fmt: skip
    rows = table.to_pydict()
    assert set(rows["episode"]) == {0, 1}
    assert len(rows["q"][0]) == 2 and len(rows["end_effector"][0]) == 3
    assert len(rows["predicted_target"][0]) == 2
    reward, episode = np.array(rows["reward"]), np.array(rows["episode"])
    returns = [reward[episode == i].sum() for i in (0, 1)]
    assert np.mean(returns) == pytest.approx(summary["mean_return"])
    assert rows["step"][:3] == [0, 1, 2] and rows["time"][1] == pytest.approx(0.02)
    distance = np.linalg.norm(
        np.array(rows["end_effector"][1]) - np.array(rows["target"][1])
    )  # the distance after step 0 is the one at the start of step 1
    assert rows["distance"][0] == pytest.approx(distance)
    # The encoder's error on these held-out frames, and by target, from the exported rows.
    scale = RunFolder(trained_run).config.task.target_scale
    error = np.linalg.norm(
        np.array(rows["predicted_target"]) * scale - np.array(rows["target"])[:, :2], axis=1
    )
    per_episode = [error[episode == i].mean() for i in (0, 1)]
    assert summary["encoder_error_m"] == pytest.approx(np.mean(per_episode))
    by_target = summary["per_target"]
    assert [row["episodes"] for row in by_target] == [2]  # no ring of one episode
    radius = [np.linalg.norm(np.array(rows["target"])[episode == i][0, :2]) for i in (0, 1)]
    assert (by_target[0]["radius_from"], by_target[0]["radius_to"]) == pytest.approx(
        (min(radius), max(radius))
    )
    assert by_target[0]["encoder_error_m"] == pytest.approx(np.mean(per_episode))
    assert by_target[0]["mean_return"] == pytest.approx(np.mean(returns))
    assert video.stat().st_size > 1000
    import imageio.v3 as iio

    frames = iio.imread(video)
    assert frames.shape[1:] == (400, 800, 3)  # colour and grey views side by side, 4x


@pytest.mark.slow
def test_sampled_actions_are_the_policys_gaussian_seeded_by_seed(trained_run, tmp_path, capsys):
    """--sample-actions: the same targets, actions drawn around the mean, repeatable by seed."""
    from training.learning.checkpoints import load_policy

    paths = {name: tmp_path / f"{name}.parquet" for name in ("mean", "a", "b", "other")}
    mean = evaluate(trained_run, 2, export=paths["mean"], progress=False)
    for name, seed in (("a", 0), ("b", 0)):
        summary = evaluate(
            trained_run, 2, seed=seed, export=paths[name], progress=False, sample_actions=True
        )
        assert summary["actions"] == "sampled"
    command = [str(trained_run), "--episodes", "2", "--seed", "1", "--sample-actions"]
    assert main([*command, "--export", str(paths["other"])]) == 0
    assert ", sampled actions: return" in capsys.readouterr().out
    assert mean["actions"] == "mean"
    rows = {name: pq.read_table(path).to_pandas() for name, path in paths.items()}
    first = {name: table[table.step == 0] for name, table in rows.items()}
    assert list(first["a"].target.map(tuple)) == list(first["mean"].target.map(tuple))
    np.testing.assert_array_equal(np.stack(rows["a"].action), np.stack(rows["b"].action))
    assert not np.array_equal(np.stack(first["a"].action), np.stack(first["other"].action))
    # Step 0 starts from the same state and image: its sampled action is the mean one plus
    # Gaussian noise of the policy's std (clipped to the action space's [-1, 1]).
    config = RunFolder(trained_run).config
    env = diagrams.ReachEnv(config=config.task, camera=True)
    spaces = env.observation_space, env.action_space, env.kinematic_graph
    std = load_policy(trained_run / "best_model.zip", config, *spaces)[0].log_std.exp()
    noise = np.stack(first["a"].action) - np.stack(first["mean"].action)
    assert np.all(noise != 0) and np.all(np.abs(noise) < 5 * std.detach().numpy())


@pytest.mark.slow
def test_bare_export_and_video_go_into_the_run_folder(trained_run, capsys):
    assert main([str(trained_run), "--episodes", "1", "--export", "--video"]) == 0
    out = capsys.readouterr().out
    assert (trained_run / "trajectories.parquet").exists() and (
        trained_run / "episodes.mp4"
    ).exists()
    assert f"model: {trained_run / 'best_model.zip'} (step " in out


def _replay(env, policy, target):
    """One episode of ``policy`` in the Gymnasium env with the target at ``target``."""
    observation, info = env.reset(options={"target": target})
    rewards, distances, positions = [], [], []
    plant, robot = env.reach_diagram.plant, env.reach_diagram.robot
    while True:
        positions.append(plant.GetPositions(env.plant_context, robot).copy())
        observation, reward, terminated, truncated, info = env.step(policy(observation))
        rewards.append(reward)
        distances.append(info["distance"])
        if terminated or truncated:
            return np.array(rewards), np.array(distances), np.array(positions), terminated


@pytest.mark.slow
def test_exported_episodes_each_match_an_independent_replay(trained_run, tmp_path, capsys):
    """Regression: every episode once carried the last episode's target, reward and distance."""
    from training.learning.checkpoints import TrainedPolicy, load_policy
    from training.runs.folder import RunFolder

    export = tmp_path / "traj.parquet"
    assert main([str(trained_run), "--episodes", "3", "--export", str(export)]) == 0
    printed = capsys.readouterr().out
    rows = pq.read_table(export).to_pandas()
    config = RunFolder(trained_run).config
    env = diagrams.ReachEnv(config=config.task, camera=True)
    spaces = env.observation_space, env.action_space, env.kinematic_graph
    policy = TrainedPolicy(load_policy(trained_run / "best_model.zip", config, *spaces)[0])
    targets, returns = [], []
    for episode, group in rows.groupby("episode"):
        target = np.stack(group["target"])
        assert np.all(target == target[0])  # one target per episode
        targets.append(tuple(target[0][:2]))
        reward, distance, q, success = _replay(env, policy, target[0][:2])
        np.testing.assert_allclose(group["reward"], reward, atol=1e-9)
        np.testing.assert_allclose(group["distance"], distance, atol=1e-9)
        np.testing.assert_allclose(np.stack(group["q"]), q, atol=1e-9)
        before_success = slice(None, -1) if success else slice(None)
        np.testing.assert_allclose(
            group["reward"].to_numpy()[before_success],
            -group["distance"].to_numpy()[before_success],
        )
        returns.append(group["reward"].sum())
    assert len(set(targets)) == 3  # the episodes' targets differ
    assert f"return {np.mean(returns):.1f} " in printed


@pytest.mark.slow
def test_the_action_and_the_target_estimate_share_one_pass_of_the_encoder(trained_run):
    """Regression: the estimate ran the encoder a second time on the action's frame. Both
    stay what SB3's predict and the encoder's own predict give."""
    import torch as th

    from training.learning.checkpoints import TrainedPolicy, load_policy

    config = RunFolder(trained_run).config
    env = diagrams.ReachEnv(config=config.task, camera=True)
    spaces = env.observation_space, env.action_space, env.kinematic_graph
    policy = load_policy(trained_run / "best_model.zip", config, *spaces)[0]
    closed = TrainedPolicy(policy)
    passes = []
    policy.encoder.conv1.register_forward_hook(lambda *_: passes.append(1))
    observation, _ = env.reset(seed=3)
    for step in range(4):
        before = len(passes)
        if step % 2:  # either order: the estimate first, or the action
            target, action = closed.predict_target(observation), closed(observation)
        else:
            action, target = closed(observation), closed.predict_target(observation)
        closed(observation)  # the same frame again: its features are kept
        assert len(passes) - before == 1
        np.testing.assert_array_equal(action, policy.predict(observation, deterministic=True)[0])
        with th.no_grad():
            alone = policy.encoder.predict(th.as_tensor(observation["image"][None]))[0].numpy()
        np.testing.assert_array_equal(target, alone)
        observation, *_ = env.step(np.ones_like(action))  # a new frame: the arm moves
    env.close()


@pytest.mark.slow
def test_evaluate_bad_input_is_a_clear_error(tmp_path, capsys, trained_run):
    assert main([str(tmp_path / "missing")]) == 2
    assert "missing does not exist" in capsys.readouterr().err
    assert main([str(tmp_path)]) == 2
    assert "is not a run folder" in capsys.readouterr().err
    assert main([str(trained_run), "--model", "final", "--episodes", "1"]) == 0
    (trained_run / "final_model.zip").unlink()
    assert main([str(trained_run), "--model", "final"]) == 2
    assert "has no final model" in capsys.readouterr().err
    step = RunFolder(trained_run).checkpoints()[-1][0]  # the oldest checkpoint, by its step
    assert main([str(trained_run), "--model", str(step), "--episodes", "1"]) == 0
    assert f"step_{step:09d}.zip (step {step:,})" in capsys.readouterr().out
    assert main([str(trained_run), "--model", "7"]) == 2
    assert f"no checkpoint at step 7 (checkpoints: {step:,}" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([str(trained_run), "--model", "newest"])
    assert "expected best, final, latest or a step" in capsys.readouterr().err


@pytest.fixture(scope="module")
def state_run(tmp_path_factory):
    return train_tiny(tmp_path_factory.mktemp("state"), model="gn").path


@pytest.mark.slow
def test_a_state_policy_driven_by_an_encoders_estimate(state_run, trained_run, tmp_path, capsys):
    """--target-from: the GN acts on the image run's predicted target, not the true one."""
    truth, encoded = tmp_path / "truth.parquet", tmp_path / "encoded.parquet"
    plain = evaluate(state_run, episodes=2, export=truth, progress=False)
    summary = evaluate(state_run, 2, export=encoded, progress=False, target_from=trained_run)
    assert "encoder_error_m" not in plain and summary["encoder_error_m"] > 0
    rows, seen = pq.read_table(truth).to_pydict(), pq.read_table(encoded).to_pydict()
    assert rows["target"] == seen["target"]  # the same targets
    assert rows["action"][0] != seen["action"][0]  # acted on another target from the start
    assert all(len(p) == 2 for p in seen["predicted_target"])
    assert main([str(trained_run), "--target-from", str(state_run), "--episodes", "1"]) == 2
    assert "drives a state model" in capsys.readouterr().err
    assert main([str(state_run), "--target-from", str(state_run), "--episodes", "1"]) == 2
    assert "drives a state model" in capsys.readouterr().err


@pytest.mark.slow
def test_the_scripted_reach_aimed_by_an_encoder(trained_run, state_run, tmp_path, capsys):
    import pandas as pd

    from training.encoder_reach import main as reach_main

    path = tmp_path / "reach.csv"
    assert reach_main([str(trained_run), "--episodes", "2", "--csv", str(path)]) == 0
    records = pd.read_csv(path)
    assert list(records["aim"]) == ["true", "encoder"] * 2
    truth = records[records["aim"] == "true"]
    assert truth["success"].all()  # the reach told the true target reaches it
    assert (records["encoder_error_m"] > 0).all()
    out = capsys.readouterr().out
    assert "aimed at the true target: success 100%" in out and "| ring_m" in out
    assert reach_main([str(state_run), "--episodes", "1"]) == 2
    assert "has no encoder" in capsys.readouterr().err


def test_rings_of_target_distance_hold_two_episodes_or_more():
    """With few episodes the rings are fewer, not of one episode each ("0.78-0.78 m")."""
    from diagrams.closed_loop import Episode
    from training.evaluate import per_target

    def episode(radius: float, success: bool) -> Episode:
        one = np.zeros((1, 1))
        target = np.array([[radius, 0.0, 0.0]])
        return Episode(one[0], one, one, target, target, one, np.ones(1), one[0], None, success)

    radii = [0.9, 0.3, 0.5, 0.7, 0.4]
    rows = per_target([episode(r, r < 0.6) for r in radii], target_scale=1.0)
    assert [row["episodes"] for row in rows] == [3, 2]
    assert (rows[0]["radius_from"], rows[0]["radius_to"], rows[1]["radius_from"]) == (0.3, 0.5, 0.7)
    assert [row["success_rate"] for row in rows] == [1.0, 0.0]
    assert len(per_target([episode(r, True) for r in radii * 2], 1.0)) == 4


@pytest.mark.slow
def test_an_any_arm_policy_acts_on_an_arm_it_never_saw(tmp_path, capsys, tiny_run):
    """Zero-shot transfer: trained on the 3-link arm, evaluated on the 4-link one; a policy
    sized by its arm, or an arm whose joints carry other features, is refused in one line."""
    run = train_tiny(tmp_path, "any-arm", env="planar3", model="gn-any-arm")
    capsys.readouterr()
    assert main([str(run.path), "--episodes", "2", "--env", "planar4"]) == 0
    lines = capsys.readouterr().out.splitlines()  # the model, the result, the rings
    assert lines[1].startswith("planar4, 2 episodes: return"), lines
    assert main([str(run.path), "--episodes", "1", "--env", "iiwa"]) == 2
    assert "on iiwa: its joints' features differ" in capsys.readouterr().err
    assert main([str(tiny_run().path), "--episodes", "1", "--env", "planar4"]) == 2
    assert "'mlp' cannot act on another arm" in capsys.readouterr().err


@pytest.mark.slow
def test_a_video_is_written_frame_by_frame_and_episodes_keep_no_frames(trained_run, tmp_path):
    """Regression: every frame of the video (800x400 RGB) and every episode's camera frames
    stayed in memory until the end: 2.0 GB at peak for 5 planar episodes."""
    import tracemalloc

    import imageio.v2 as imageio

    video, export = tmp_path / "v.mp4", tmp_path / "t.parquet"
    tracemalloc.start()
    summary = evaluate(trained_run, 3, video=video, video_episodes=2, export=export, progress=False)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    steps = pq.read_table(export).to_pandas().groupby("episode").size().tolist()
    assert summary["episodes"] == 3 and len(steps) == 3
    with imageio.get_reader(video, format="FFMPEG") as reader:
        assert reader.count_frames() == steps[0] + steps[1] + 2  # views at t_0 .. t_K
    assert peak < 250 * 2**20, f"{peak / 2**20:.0f} MiB"  # before: one 960 KB frame a step
