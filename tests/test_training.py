"""Training end to end on the real envs: learning, resume after a kill, bad input, atomicity."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from training.checkpoints import atomic_path, latest_checkpoint
from training.config import train_config
from training.envs import make_vec_env
from training.train import main, prepare_run, train

ROOT = Path(__file__).resolve().parents[1]
SMALL = [
    "--set", "n_steps=64", "--set", "batch_size=64", "--set", "eval_episodes=4",
    "--set", "eval_every=512", "--set", "checkpoint_every=256", "--n-envs", "4",
]  # fmt: skip


def _rows(path: Path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def _train_process(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "training.train", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def test_mlp_learns_on_planar_full_state(tmp_path):
    config = train_config(
        env="planar", model="mlp", steps=40_960, n_envs=8, eval_every=40_960, workers=0
    )
    run_dir = prepare_run(config, tmp_path, None)
    summary = train(config, run_dir)
    rows = _rows(run_dir / "eval.csv")
    random_return, trained_return = float(rows[0]["mean_return"]), summary["eval_return"]
    # At step 0 the policy is near random (a ~0 mean, std 1): about -350 over 300 steps.
    assert random_return < -300
    assert trained_return > random_return + 100, rows
    assert (run_dir / "final_model.zip").exists() and (run_dir / "best_model.zip").exists()


@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGKILL])
def test_resume_after_a_kill_continues_steps_and_curves(tmp_path, how):
    args = ["--env", "planar", "--model", "mlp", "--steps", "4096", "--out", str(tmp_path)]
    process = _train_process(*args, *SMALL)
    run_dir = tmp_path / "planar-mlp-seed0"
    deadline = time.monotonic() + 120
    while latest_checkpoint(run_dir) is None or _step(latest_checkpoint(run_dir)) < 768:
        assert time.monotonic() < deadline and process.poll() is None, process.stdout.read()
        time.sleep(0.2)
    process.send_signal(how)
    output, _ = process.communicate(timeout=60)
    interrupted_at = _step(latest_checkpoint(run_dir))
    if how == signal.SIGINT:
        assert process.returncode == 128 + signal.SIGINT, output
        assert f"checkpoint at step {interrupted_at}" in output
    assert 768 <= interrupted_at < 4096
    assert main(["--resume", str(run_dir)]) == 0
    steps = [int(r["step"]) for r in _rows(run_dir / "eval.csv")]
    assert steps == sorted(set(steps)), steps  # no step evaluated twice, none out of order
    assert steps[0] == 0 and steps[-1] >= 4096
    assert [s for s in range(0, 4096, 512) if s not in steps] == []  # no evaluation lost
    assert _step(latest_checkpoint(run_dir)) >= 4096
    assert len(list((run_dir / "monitor").glob("*.monitor.csv"))) == 2
    assert len(list((run_dir / "tb").glob("events.*"))) == 2  # one TensorBoard run, continued
    # The learning rate continues its schedule, alpha_0 min(1, 5/4 - t/T) with T = 4096, where
    # t is the end of the rollout (4 envs x 64 steps) before the step at which it was logged.
    logged = _scalars(run_dir / "tb", "train/learning_rate")
    assert [step for step, _ in logged] == sorted({step for step, _ in logged})
    assert logged[-1][0] >= 4096 and any(step > interrupted_at for step, _ in logged)
    for step, lr in logged:
        t = (step - 1) // 256 * 256
        assert lr == pytest.approx(2.5e-4 * min(1.0, 1.25 - t / 4096), rel=1e-5), step


def _scalars(folder: Path, tag: str) -> list[tuple[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    values = []
    for events in sorted(folder.glob("events.*")):
        accumulator = EventAccumulator(str(events))
        accumulator.Reload()
        values += [(e.step, e.value) for e in accumulator.Scalars(tag)]
    return sorted(values)


def _step(checkpoint: Path) -> int:
    return int(checkpoint.stem.split("_")[1])


def test_same_seed_same_result_with_workers_as_in_process(tmp_path):
    results = []
    for workers in (0, 2):
        config = train_config(
            env="planar", model="mlp", steps=256, n_envs=4, n_steps=64, batch_size=64,
            eval_every=10_000, checkpoint_every=10_000, workers=workers, seed=3,
        )  # fmt: skip
        run_dir = prepare_run(config, tmp_path, f"w{workers}")
        train(config, run_dir)
        from stable_baselines3 import PPO

        model = PPO.load(run_dir / "final_model.zip")
        results.append(
            np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])
        )
    np.testing.assert_array_equal(results[0], results[1])


def test_vec_env_workers_match_the_single_process_path():
    config = train_config(env="iiwa", model="cnn-gn")
    single, multi = make_vec_env(config, 5, workers=0), make_vec_env(config, 5, workers=2)
    try:
        for venv in (single, multi):
            venv.seed(11)
        observations = [single.reset(), multi.reset()]
        for key in observations[0]:
            np.testing.assert_array_equal(observations[0][key], observations[1][key])
        rng = np.random.default_rng(0)
        for _ in range(30):
            actions = rng.uniform(-1, 1, (5, 6))
            a, b = single.step(actions), multi.step(actions)
            for key in a[0]:
                np.testing.assert_array_equal(a[0][key], b[0][key])
            np.testing.assert_array_equal(a[1], b[1])
        np.testing.assert_array_equal(single.get_attr("target", [3]), multi.get_attr("target", [3]))
    finally:
        single.close()
        multi.close()


# Bad input and atomic writes.


def test_unknown_names_are_clear_errors(capsys):
    assert main(["--model", "resnet"]) == 2
    assert "unknown model 'resnet'; valid: cnn-gn" in capsys.readouterr().err
    assert main(["--set", "bogus=1"]) == 2
    assert "unknown setting 'bogus'" in capsys.readouterr().err


def test_missing_and_corrupt_run_folders_are_clear_errors(tmp_path, capsys):
    assert main(["--resume", str(tmp_path / "nowhere")]) == 2
    assert "is not a run folder" in capsys.readouterr().err
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "config.json").write_text("{not json")
    assert main(["--resume", str(tmp_path / "broken")]) == 2
    assert "cannot read the run configuration" in capsys.readouterr().err


def test_an_existing_run_folder_is_not_overwritten(tmp_path, capsys):
    config = train_config(env="planar", model="mlp")
    prepare_run(config, tmp_path, None)
    assert main(["--env", "planar", "--model", "mlp", "--out", str(tmp_path)]) == 2
    assert "--resume" in capsys.readouterr().err


def test_checkpoint_of_another_model_or_env_is_a_clear_error(tmp_path, capsys):
    small = dict(steps=128, n_envs=2, n_steps=64, batch_size=64, eval_every=10_000,
                 checkpoint_every=64, workers=0)  # fmt: skip
    gn = train_config(env="planar", model="gn", **small)
    train(gn, prepare_run(gn, tmp_path, "gn"))
    mlp_dir = prepare_run(gn.replace(model="mlp"), tmp_path, "mlp")
    shutil.copytree(tmp_path / "gn" / "checkpoints", mlp_dir / "checkpoints")
    assert main(["--resume", str(mlp_dir)]) == 2
    assert "is a 'gn' model, the run 'mlp'" in capsys.readouterr().err
    iiwa_dir = prepare_run(gn.replace(env="iiwa"), tmp_path, "iiwa")
    shutil.copytree(tmp_path / "gn" / "checkpoints", iiwa_dir / "checkpoints")
    assert main(["--resume", str(iiwa_dir)]) == 2
    assert "does not fit this run" in capsys.readouterr().err
    (iiwa_dir / "checkpoints" / "step_000000128.zip").write_bytes(b"garbage")
    assert main(["--resume", str(iiwa_dir)]) == 2
    assert "corrupt checkpoint" in capsys.readouterr().err


def test_atomic_path_keeps_the_old_file_when_a_write_fails(tmp_path):
    target = tmp_path / "model.zip"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed mid-write")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["model.zip"]
    with atomic_path(target) as tmp:
        tmp.write_text("new")
    assert target.read_text() == "new"


def test_config_json_round_trip(tmp_path):
    config = train_config("authors-code", env="iiwa", model="gn", node_actions="dedicated")
    assert (config.batch_size, config.n_epochs, config.lr_offset) == (64, 10, 0.2)
    path = tmp_path / "config.json"
    path.write_text(config.to_json())
    assert type(config).from_json(path) == config
    assert json.loads(path.read_text())["node_actions"] == "dedicated"
    assert os.path.basename(config.name) == "iiwa-gn-dedicated-node-actions-authors-code-seed0"
