"""Training end to end on the real envs: learning, resume after kills and signals, bad input."""

import dataclasses
import json
import multiprocessing
import os
import re
import shutil
import signal
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

import diagrams
from diagrams.config import task_config
from tests.helpers import cli_run_dir, rows, tiny_args, tiny_config, train_process, trained_run
from training.files import atomic_path
from training.learning.algorithm import DecayingLearningRate
from training.learning.checkpoints import latest_checkpoint, model_step, read_rng, restore_rng
from training.learning.envs import make_vec_env
from training.learning.loop import train
from training.learning.vec_env import MultiEnvVecEnv
from training.results.runs import abandoned_runs
from training.results.tables import abandoned_markdown
from training.runs.folder import SUBFOLDERS, RunFolder
from training.settings.config import SCHEMA, TrainConfig, train_config
from training.train import main


@pytest.mark.slow
def test_mlp_learns_on_planar_full_state(tmp_path):
    config = train_config(
        env="planar", model="mlp", steps=40_960, n_envs=8, eval_every=40_960, workers=0
    )
    run = RunFolder.create(config, tmp_path)
    summary = train(run)
    evaluations = rows(run.eval_log)
    random_return, trained_return = float(evaluations[0]["mean_return"]), summary["eval_return"]
    # At step 0 the policy is near random (a ~0 mean, std 1): about -350 over 300 steps.
    assert random_return < -300
    assert trained_return > random_return + 100, evaluations
    assert run.final_model.exists() and run.best_model.exists()


def _wait_for_checkpoint(process, run_dir: Path, step: int, timeout: float = 180) -> None:
    deadline = time.monotonic() + timeout
    while True:
        found = (run_dir / "checkpoints").glob("step_*.zip")
        if any(int(p.stem.split("_")[1]) >= step for p in found):
            return
        assert time.monotonic() < deadline and process.poll() is None, process.stdout.read()
        time.sleep(0.2)


def _steps(run: RunFolder) -> list[int]:
    return sorted(step for step, _ in run.checkpoints())


@pytest.mark.slow
@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGKILL])
def test_resume_after_a_kill_continues_steps_and_curves(tmp_path, how):
    args = ["--env", "planar", "--model", "mlp", "--out", str(tmp_path)]
    args += tiny_args(steps=4096, eval_every=512, checkpoint_every=256)
    process = train_process(*args)
    run_dir = cli_run_dir(tmp_path, *args)
    _wait_for_checkpoint(process, run_dir, 768)
    process.send_signal(how)
    output, _ = process.communicate(timeout=60)
    run = RunFolder(run_dir)
    interrupted_at = _steps(run)[-1]
    if how == signal.SIGINT:
        assert process.returncode == 128 + signal.SIGINT, output
        assert f"checkpoint at step {interrupted_at:,}" in output
        assert "--resume" in output  # how to continue
    assert 768 <= interrupted_at < 4096
    assert main(["--resume", str(run_dir)]) == 0
    steps = [int(r["step"]) for r in rows(run.eval_log)]
    assert steps == sorted(set(steps)), steps  # no step evaluated twice, none out of order
    assert steps[0] == 0 and steps[-1] >= 4096
    assert [s for s in range(0, 4096, 512) if s not in steps] == []  # no evaluation lost
    assert _steps(run)[-1] >= 4096
    # The monitor keeps only episodes that ended before a checkpoint that was resumed from.
    monitors = sorted((run_dir / "monitor").glob("*.monitor.csv"))
    assert len(monitors) == 2
    lengths = sum(pd.read_csv(m, skiprows=1)["l"].sum() for m in monitors)
    assert lengths <= _steps(run)[-1]
    assert len(list(run.tensorboard.glob("events.*"))) == 2  # one TensorBoard run, continued
    # The learning rate continues its schedule, alpha_0 min(1, 5/4 - t/T) with T = 4096, where
    # t is the end of the rollout (4 envs x 64 steps) before the step at which it was logged.
    logged = _scalars(run.tensorboard, "train/learning_rate")
    assert [step for step, _ in logged] == sorted({step for step, _ in logged})
    assert logged[-1][0] >= 4096 and any(step > interrupted_at for step, _ in logged)
    for step, lr in logged:
        t = (step - 1) // 256 * 256
        assert lr == pytest.approx(2.5e-4 * min(1.0, 1.25 - t / 4096), rel=1e-5), step


class _StopAt(BaseCallback):
    """At step ``step`` (inside a rollout): sends this process SIGINT, or stops training."""

    def __init__(self, step: int, how: str) -> None:
        super().__init__()
        self.step, self.how = step, how

    def _on_step(self) -> bool:
        if self.num_timesteps != self.step:
            return True
        if self.how == "signal":
            os.kill(os.getpid(), signal.SIGINT)
        return self.how == "signal"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("how", "at", "status"),
    [("signal", 1208, "interrupted"), ("callback", 1208, "stopped"), ("callback", 1280, "stopped")],
)
def test_a_cut_rollouts_checkpoint_is_that_of_its_start(tmp_path, how, at, status):
    """Regression: a cut rollout's checkpoint had the weights and step of the rollout's start
    but the RNG states and monitor count of the signal's moment, so a resume skipped the cut
    part's targets and kept its episodes; a callback's stop went unnoticed ("finished"), also
    on the last step of the last rollout (1,280), whose update then never ran."""
    reference = trained_run(tmp_path / "reference", steps=1280, checkpoint_every=256)
    run = RunFolder.create(tiny_config(steps=1280), tmp_path / "cut")
    # Rollouts of 4 envs x 64 steps; the 300-step episodes end at step 1,200, in the rollout
    # that starts at 1,024: the cut comes 8 (or 80) steps after them.
    summary = train(run, callbacks=[_StopAt(at, how)])
    assert summary["status"] == status and summary["steps"] == 1024
    assert not run.finished
    cut = read_rng(run, run.checkpoint_path(1024))
    assert cut == read_rng(reference, reference.checkpoint_path(1024))
    ended = pd.read_csv(run.path / "monitor" / "0.monitor.csv", skiprows=1)
    assert cut["monitor"]["episodes"] < len(ended)  # the cut part's episodes: not kept


@pytest.mark.slow
def test_sigterm_to_the_process_group_checkpoints(tmp_path):
    """Slurm, systemd and timeout signal the whole group, env workers included."""
    args = ["--env", "planar", "--model", "mlp", "--out", str(tmp_path)]
    args += tiny_args(steps=100_000, checkpoint_every=256, workers=2)
    process = train_process(*args, start_new_session=True)
    run_dir = cli_run_dir(tmp_path, *args)
    _wait_for_checkpoint(process, run_dir, 512)
    time.sleep(1.0)
    os.killpg(process.pid, signal.SIGTERM)
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 128 + signal.SIGTERM, output
    assert "BrokenPipeError" not in output and "Traceback" not in output, output
    last = _steps(RunFolder(run_dir))[-1]
    assert f"SIGTERM: checkpoint at step {last:,}" in output


@pytest.mark.slow
def test_a_signal_during_an_evaluation_stops_it_within_seconds(tmp_path):
    """Slurm's --signal sends SIGUSR1, then SIGKILL 30 s later: an untrained iiwa cnn-gn's
    evaluation to the time limit takes longer than that."""
    args = ["--env", "iiwa", "--model", "cnn-gn", "--out", str(tmp_path)]
    args += tiny_args(steps=100_000, workers=2, eval_episodes=8)
    process = train_process(*args)
    for line in process.stdout:
        if line.startswith("evaluating 8 episodes at step 0"):
            break
    time.sleep(1.0)
    sent = time.monotonic()
    process.send_signal(signal.SIGUSR1)
    output, _ = process.communicate(timeout=120)
    assert time.monotonic() - sent < 20, output
    assert process.returncode == 128 + signal.SIGUSR1, output
    assert "evaluation at step 0 stopped by the signal: not recorded" in output, output
    run = RunFolder(cli_run_dir(tmp_path, *args))
    assert run.eval_rows() == [] and run.checkpoint_path(0).exists()


@pytest.mark.slow
def test_ctrl_c_with_a_dead_pipe_still_checkpoints(tmp_path):
    """``make train | tee log`` then Ctrl-C kills tee too: printing must not cost the checkpoint."""
    args = ["--env", "planar", "--model", "mlp", "--out", str(tmp_path)]
    args += tiny_args(steps=100_000, checkpoint_every=256)
    process = train_process(*args)
    run_dir = cli_run_dir(tmp_path, *args)
    _wait_for_checkpoint(process, run_dir, 512)
    process.stdout.close()  # the reader of the pipe is gone
    time.sleep(1.0)
    sent = time.time()
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=60) == 128 + signal.SIGINT
    newest = RunFolder(run_dir).checkpoint_path(_steps(RunFolder(run_dir))[-1])
    assert newest.stat().st_mtime >= sent  # the checkpoint of the signal (its rollout's start)


@pytest.mark.slow
def test_ctrl_c_during_start_up_is_one_line(tmp_path):
    args = ["--env", "iiwa", "--model", "cnn-gn", "--out", str(tmp_path)]
    process = train_process(*args, *tiny_args(workers=2))
    first = process.stdout.readline()  # "run ...": torch and SB3 imported, env workers next
    assert first.startswith("run "), first
    process.send_signal(signal.SIGINT)  # while the env workers start (renderers and all)
    # Their close may wait CLOSE_TIMEOUT (30 s) for workers still building envs on a loaded
    # machine before it kills them.
    output, _ = process.communicate(timeout=120)
    output = first + output
    assert process.returncode == 128 + signal.SIGINT, output
    assert "Traceback" not in output and "interrupted during start-up" in output, output


def _scalars(folder: Path, tag: str) -> list[tuple[int, float]]:
    """``tag``'s points as TensorBoard shows the run: its event files read as one stream."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(folder))
    accumulator.Reload()
    return sorted((e.step, e.value) for e in accumulator.Scalars(tag))


@pytest.mark.slow
def test_same_seed_same_result_with_workers_as_in_process(tmp_path):
    from stable_baselines3 import PPO

    results = []
    for workers in (0, 2):
        run = trained_run(tmp_path, f"w{workers}", workers=workers, seed=3, eval_every=10_000)
        model = PPO.load(run.final_model)
        results.append(
            np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])
        )
    np.testing.assert_array_equal(results[0], results[1])


@pytest.mark.slow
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
            actions = rng.uniform(-1, 1, (5, 6)).astype(np.float32)
            a, b = single.step(actions), multi.step(actions)
            for key in a[0]:
                np.testing.assert_array_equal(a[0][key], b[0][key])
            np.testing.assert_array_equal(a[1], b[1])
        np.testing.assert_array_equal(single.get_attr("target", [3]), multi.get_attr("target", [3]))
    finally:
        single.close()
        multi.close()


@pytest.mark.slow
def test_resume_continues_each_envs_target_sequence(tiny_run):
    """Regression: building the model seeded the envs, so the first reset after a resume drew
    the targets of step 0 again instead of continuing from the restored RNG states."""
    from diagrams.task import sample_target
    from training.learning.checkpoints import load_model

    run = tiny_run()
    checkpoint = latest_checkpoint(run)
    expected = []
    for state in read_rng(run, checkpoint)["envs"]:
        generator = np.random.Generator(np.random.PCG64())
        generator.bit_generator.state = state
        expected.append(sample_target(run.config.task, generator))
    env = make_vec_env(run.config, run.config.n_envs)
    try:
        load_model(checkpoint, run.config, env)
        restore_rng(run, checkpoint, env)
        env.reset()
        np.testing.assert_allclose(env.get_attr("target"), expected)
    finally:
        env.close()


class _FailsOnThirdStep(gym.Wrapper):
    """Fault injection: the env raises on its third step (as a diverging solver might)."""

    def __init__(self, env):
        super().__init__(env)
        self.steps = 0

    def step(self, action):
        self.steps += 1
        if self.steps == 3:
            raise ValueError("boom: the env failed")
        return super().step(action)


def _failing_env():
    return _FailsOnThirdStep(diagrams.ReachEnv("planar", camera=False))


def _env():
    return diagrams.ReachEnv("planar", camera=False)


def _no_env():
    raise ValueError("no env today")


@pytest.mark.slow
def test_an_env_error_in_a_worker_is_raised_and_every_worker_closes():
    venv = MultiEnvVecEnv([_failing_env, _env, _env, _env], workers=2)
    processes = list(venv._processes)
    try:
        venv.reset()
        actions = np.zeros((4, 2), dtype=np.float32)
        venv.step(actions)
        venv.step(actions)
        with pytest.raises(RuntimeError, match="an env in worker 0 raised") as error:
            venv.step(actions)
        assert "ValueError: boom: the env failed" in str(error.value)
        # Worker 1's reply was read too, so nothing is out of step; the venv is out of service.
        with pytest.raises(RuntimeError, match="an env in worker 0 raised"):
            venv.get_attr("steps", [3])
    finally:
        started = time.monotonic()
        venv.close()
    assert time.monotonic() - started < 10 and not any(p.is_alive() for p in processes)


@pytest.mark.slow
def test_a_dead_worker_is_an_error_and_close_still_ends_the_others():
    venv = MultiEnvVecEnv([_env, _env, _env, _env], workers=2)
    processes = list(venv._processes)
    try:
        venv.reset()
        os.kill(processes[0].pid, signal.SIGKILL)
        processes[0].join()
        with pytest.raises(RuntimeError, match="env worker 0 died"):
            venv.step(np.zeros((4, 2), dtype=np.float32))
    finally:
        venv.close()
    assert not any(p.is_alive() for p in processes)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("after", "steps", "at"),
    [(256, 768, 256), (257, 768, 512), (300, 512, 512)],  # the last: the budget's last update
)
def test_an_encoder_that_has_not_learned_abandons_the_run(tmp_path, capsys, after, steps, at):
    """The authors' restart rule, judged after the update that passes ``abandon_steps``
    (rollouts of 256 steps); a limit of 0 fails any encoder."""
    rule = {"abandon_steps": after, "abandon_loss": 0.0}
    config = tiny_config(model="cnn-gn", steps=steps, checkpoint_every=10_000, encoder=rule)
    run = RunFolder.create(config, tmp_path)
    summary = train(run)
    assert (summary["status"], summary["steps"]) == ("abandoned", at)
    record = run.abandoned
    assert record == summary["abandoned"] and record["step"] == at
    assert record["encoder_loss"] > 0 and "restarted such runs with a new seed" in record["reason"]
    assert not run.finished and model_step(latest_checkpoint(run, config.n_envs)) == at
    with pytest.raises(ValueError, match="was abandoned: the encoder's loss is still"):
        train(run, resume=True)
    assert main(["--resume", str(run.path)]) == 2
    assert "remove" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize(
    ("before_ppo", "steps", "limit"),
    [(False, 768, None), (True, 768, None), (True, 768, 0.5), (False, 256, None)],
)  # 256: the last update; 0.5 after the default 50k steps: the rule on, not yet judging
def test_an_encoder_whose_weights_are_no_longer_finite_abandons_the_run(
    tmp_path, before_ppo, steps, limit
):
    """An absurd encoder lr (Adam steps of about lr) makes its weights NaN within the first
    fit. The run is abandoned before the policy runs on NaN features (no evaluation after the
    update), whatever the rule's step or limit, and no checkpoint keeps those weights (one is due at
    step 256, nor at the budget's end)."""
    encoder = {"lr": 1e15, "fit_before_ppo": before_ppo, "abandon_loss": limit}
    config = tiny_config(model="cnn-gn", steps=steps, checkpoint_every=256, encoder=encoder)
    run = RunFolder.create(config, tmp_path)
    summary = train(run)
    assert (summary["status"], summary["abandoned"]["step"]) == ("abandoned", 256)
    assert "weights are no longer finite after its update at step 256" in run.abandoned["reason"]
    assert run.abandoned["abandon_loss"] is None  # no loss limit was the cause
    assert latest_checkpoint(run, config.n_envs) is None and not run.finished
    assert [row["step"] for row in run.eval_rows()] == [0, 256]  # 256: the last step before
    assert "| none: weights not finite |" in abandoned_markdown(abandoned_runs(tmp_path))


@pytest.mark.slow
def test_a_run_is_judged_once_and_only_an_encoder_is_judged(tmp_path):
    rule = {"abandon_steps": 200, "abandon_loss": 0.0}
    # Below the limit, or without an encoder, a run trains on past the rule's step to its end.
    kept = trained_run(
        tmp_path, model="cnn-gn", name="kept", steps=512, encoder={**rule, "abandon_loss": 1e9}
    )
    state = trained_run(tmp_path, model="mlp", name="state", steps=512, encoder=rule)
    assert kept.finished and state.finished and not (kept.abandoned or state.abandoned)
    # A resume does not judge again the update its checkpoint came after (at 256: past 200).
    judged = trained_run(tmp_path, model="cnn-gn", name="judged", steps=256, encoder=rule)
    assert judged.abandoned is not None
    (judged.path / "abandoned.json").unlink()  # as the error says: train it on regardless
    assert train(judged, resume=True, steps=512)["status"] == "finished"


def test_an_abandon_loss_that_is_no_limit_is_refused():
    for value in (float("nan"), -1.0, float("inf")):
        with pytest.raises(ValueError, match=r"encoder\.abandon_loss must be a number >= 0"):
            train_config(encoder={"abandon_loss": value})
    data = json.loads(train_config().to_json())
    del data["schema"]  # a file of before the schema, when the old names were written
    with pytest.raises(ValueError, match="warn_loss is abandon_loss's old name"):
        TrainConfig.from_dict({**data, "encoder": {"warn_loss": 1, "abandon_loss": 1}})


def test_an_unreadable_abandoned_json_is_a_clear_error(tiny_run):
    run = tiny_run()
    (run.path / "abandoned.json").write_text('{"step": 3, "encoder_loss": true}')
    with pytest.raises(ValueError, match="encoder_loss is missing or not of type float or int"):
        train(run, resume=True)


@pytest.mark.slow
def test_an_env_that_cannot_be_made_leaves_no_worker_behind():
    before = set(multiprocessing.active_children())
    with pytest.raises(RuntimeError, match="env worker 1 died"):
        MultiEnvVecEnv([_env, _no_env], workers=2)
    assert not [p for p in multiprocessing.active_children() if p not in before]


@pytest.mark.slow
def test_steps_that_are_not_whole_rollouts(tmp_path, capsys):
    """Regression: 1,100 steps ran to 2,048 with a negative learning rate on the last update."""
    run = trained_run(tmp_path, steps=1100)  # rollouts of 256
    assert "1,100 steps asked: 1,280 will run" in capsys.readouterr().out
    assert _steps(run)[-1] == 1280
    lrs = [lr for _, lr in _scalars(run.tensorboard, "train/learning_rate")]
    assert min(lrs) >= 2.5e-4 * 0.25 - 1e-12
    # The last update's progress is 1 - 1280/1100 < 0: the schedule stays at its floor.
    assert DecayingLearningRate(2.5e-4, 0.25)(1 - 1280 / 1100) == pytest.approx(2.5e-4 * 0.25)


@pytest.mark.slow
def test_resume_with_more_steps_trains_on_and_other_flags_are_refused(capsys, tiny_run):
    run = tiny_run()
    assert main(["--resume", str(run.path), "--steps", "512"]) == 0
    assert _steps(RunFolder(run.path))[-1] == 512 and RunFolder(run.path).config.steps == 512
    assert main(["--resume", str(run.path), "--set", "n_envs=8"]) == 2
    assert "only --steps may change" in capsys.readouterr().err
    assert main(["--resume", str(run.path), "--seed", "3"]) == 2


def test_every_flag_is_a_setting_or_says_where_the_run_goes_and_resume_refuses_each():
    from training.train import SETTINGS, parser, resumed_run

    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    assert set(SETTINGS) <= fields
    flags = {a.dest: a.option_strings[0] for a in parser()._actions if a.dest != "help"}
    assert (
        set(flags) - fields == {"no_input_models", "steps", "out", "name", "resume", "set"} - fields
    )
    values = {"no_input_models": [], "randomise": [], "set": ["gamma=0.9"], "model": ["gn"],
              "preset": ["paper"],
              "node_actions": ["shared"], "env": ["iiwa"]}  # fmt: skip
    for dest, flag in flags.items():
        if dest in ("resume", "steps"):
            continue
        args = parser().parse_args(["--resume", "some/run", flag, *values.get(dest, ["7"])])
        with pytest.raises(ValueError, match=f"drop {flag} "):
            resumed_run(args)


# Run folders that come from someone else.

PICKLE_PAYLOAD = b"cos\nsystem\n(S'touch {marker}'\ntR."


@pytest.mark.parametrize("kind", ["fifo", "device", "huge"])
def test_a_hostile_record_is_refused_not_read(tmp_path, kind):
    """A FIFO would hang a reader, /dev/zero or an 8 GiB sparse file exhaust its memory."""
    run = RunFolder.create(tiny_config(), tmp_path)
    run.eval_log.unlink(missing_ok=True)
    if kind == "fifo":
        os.mkfifo(run.eval_log)
    elif kind == "device":
        run.eval_log.symlink_to("/dev/zero")
    else:
        with open(run.eval_log, "wb") as f:
            f.truncate(8 * 2**30)
    with pytest.raises(ValueError, match=r"eval\.csv (is not a plain file|has 8,589,934,592 B)"):
        run.eval_rows()
    config = run.path / "config.json"
    config.rename(run.path / "real.json")
    config.symlink_to(run.path / "real.json")
    with pytest.raises(ValueError, match=r"config\.json is not a plain file"):
        RunFolder(run.path)


def test_a_model_zip_that_unpacks_too_large_is_refused(tmp_path, monkeypatch):
    import training.learning.checkpoints

    run = trained_run(tmp_path, steps=128, n_envs=2, checkpoint_every=64)
    assert model_step(run.final_model) == 128
    monkeypatch.setattr(
        training.learning.checkpoints, "MAX_MEMBER_BYTES", 500_000
    )  # under its members
    with pytest.raises(ValueError, match=r"corrupt model file .*: member \S+ unpacks to"):
        model_step(run.final_model)


@pytest.mark.slow
def test_a_pickle_in_a_run_folder_executes_nothing(tmp_path, capsys):
    run = trained_run(tmp_path, checkpoint_every=128, steps=512)
    marker = tmp_path / "pwned"
    payload = PICKLE_PAYLOAD.replace(b"{marker}", str(marker).encode())
    newest = run.checkpoints()[0][1]
    RunFolder.rng_path(newest).write_bytes(payload)
    run.set_config(run.config.replace(steps=768))
    assert main(["--resume", str(run.path)]) == 0  # falls back to the older intact checkpoint
    assert f"skipping checkpoint {newest.name}" in capsys.readouterr().err
    assert not marker.exists()
    # A model zip whose data holds a cloudpickled entry: loading ignores it.
    import zipfile

    from training.evaluate import main as evaluate_main

    best = run.best_model
    with zipfile.ZipFile(best) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    data["observation_space"] = {":type:": "x", ":serialized:": payload.hex()}
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(best, "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    assert evaluate_main([str(run.path), "--episodes", "1"]) == 0
    assert not marker.exists()
    # Its weights file a pickle: refused by torch's weights-only loader, with a clear error.
    entries["policy.pth"] = payload
    with zipfile.ZipFile(best, "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    assert evaluate_main([str(run.path), "--episodes", "1"]) == 2
    assert "best_model.zip" in capsys.readouterr().err
    assert not marker.exists()


@pytest.mark.slow
def test_a_best_model_of_discarded_steps_is_removed_on_resume(tmp_path, capsys):
    """Regression: best_model.zip saved after the checkpoint that a resume continues from
    stayed, with no row of eval.csv for its weights, until a later evaluation beat the rest;
    and the return to beat was the best row's, not best_model.zip's own."""
    run = trained_run(tmp_path, steps=1024, checkpoint_every=256)
    last = run.checkpoint_path(1024)
    shutil.copy(last, run.best_model)  # a best from the steps the resume discards
    last.unlink()
    RunFolder.rng_path(last).unlink()
    rows = run.eval_rows()
    rows[1]["mean_return"] = 1e6  # a kept row better than any later one, its weights gone
    run.write_eval_rows(rows)
    summary = train(run, resume=True)  # from the checkpoint at 768 on to 1,024
    assert "best_model.zip (from step 1,024) removed" in capsys.readouterr().out
    assert model_step(run.best_model) == 1024  # the best since the resume
    assert summary["best_return"] == run.eval_rows()[-1]["mean_return"]
    rows = run.eval_rows()
    rows[-1]["mean_return"] = -1e6  # best_model.zip's own row: any later evaluation beats it
    run.write_eval_rows(rows)
    summary = train(run, resume=True, steps=1536)
    later = {r["step"]: r["mean_return"] for r in run.eval_rows() if r["step"] > 1024}
    best = max(later, key=later.get)
    assert model_step(run.best_model) == best and summary["best_return"] == later[best]


@pytest.mark.slow
def test_a_final_model_of_discarded_steps_is_removed_on_resume(tmp_path, capsys):
    run = trained_run(tmp_path, steps=512, checkpoint_every=256)
    newest = run.checkpoint_path(512)
    newest.unlink()  # e.g. corrupt: the resume goes back to 256
    RunFolder.rng_path(newest).unlink()
    summary = train(run, resume=True, callbacks=[_StopAt(300, "callback")])
    assert summary["status"] == "stopped" and summary["steps"] == 256
    assert "final_model.zip (from step 512) removed" in capsys.readouterr().out
    assert not run.finished  # it was not: its final model came from the discarded steps


def test_an_evaluation_says_what_it_is_doing(tmp_path, capsys):
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecMonitor

    from training.learning.algorithm import build_model
    from training.learning.callbacks import Evaluation
    from training.learning.envs import make_vec_env

    run = RunFolder.create(tiny_config(eval_episodes=3), tmp_path)
    env = VecMonitor(make_vec_env(run.config, 3))
    try:
        model = build_model(run.config, env)
        model.set_logger(configure(str(run.tensorboard), []))
        evaluation = Evaluation(env, 512, 0, run, report_every_s=0.0)
        evaluation.init_callback(model)
        evaluation.evaluate()
    finally:
        env.close()
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "evaluating 3 episodes at step 0"
    assert "evaluation: 0 of 3 episodes done" in lines[1]  # untrained: to the time limit
    assert lines[-1].startswith("  evaluation: 3 of 3 episodes done") and evaluation.duration > 0


def test_a_run_stopped_during_its_final_evaluation_is_not_finished_without_it(tmp_path):
    """A second Ctrl-C during the final evaluation quits after the last checkpoint (at the
    full budget) and before the final row and model: the resume evaluates, then finishes."""
    run = trained_run(tmp_path, steps=512, checkpoint_every=256, eval_every=1024)
    rows = run.eval_rows()
    assert [row["step"] for row in rows] == [0, 512]  # the last one after training
    run.write_eval_rows(rows[:-1])
    run.final_model.unlink()  # as the quit left it: the checkpoint at 512, nothing after
    assert train(run, resume=True)["status"] == "finished"
    assert run.eval_rows() == rows and run.finished  # the same evaluation, again
    assert model_step(run.final_model) == 512


@pytest.mark.slow
def test_a_resume_without_a_checkpoint_starts_over_cleanly(tiny_run):
    run = tiny_run()
    shutil.rmtree(run.checkpoint_dir)  # e.g. a kill before the first checkpoint
    train(run, resume=True)
    assert [p.name for p in (run.path / "monitor").iterdir()] == ["1.monitor.csv"]
    assert [row["step"] for row in run.eval_rows()] == [0, 256]


@pytest.mark.slow
def test_a_budget_below_the_newest_checkpoint_is_refused(tmp_path, capsys):
    run = trained_run(tmp_path, steps=512, checkpoint_every=256)
    assert main(["--resume", str(run.path), "--steps", "256"]) == 2
    assert "--steps 256 is below the run's checkpoint at step 512" in capsys.readouterr().err
    assert RunFolder(run.path).config.steps == 512 and run.finished


@pytest.mark.slow
@pytest.mark.parametrize("name", SUBFOLDERS)
def test_a_symlinked_subfolder_is_refused_and_nothing_written_through_it(tmp_path, name, capsys):
    run = trained_run(tmp_path / "runs")
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(run.path / name, elsewhere)
    (elsewhere / ".kept.tmp").write_text("someone else's file")
    shutil.rmtree(run.path / name)
    (run.path / name).symlink_to(elsewhere)
    before = sorted(p.name for p in elsewhere.iterdir())
    assert main(["--resume", str(run.path), "--steps", "512"]) == 2
    assert f"{run.path / name} is a symbolic link" in capsys.readouterr().err
    assert sorted(p.name for p in elsewhere.iterdir()) == before


@pytest.mark.slow
def test_a_second_process_on_a_locked_run_folder_refuses(capsys, tiny_run):
    run = tiny_run()
    with run.lock():
        assert main(["--resume", str(run.path), "--steps", "512"]) == 2
    assert "in use by another process" in capsys.readouterr().err
    assert (run.path / ".lock").exists()  # a lock file left behind by a dead process
    assert main(["--resume", str(run.path), "--steps", "512"]) == 0  # does not block


@pytest.mark.slow
def test_corrupt_latest_checkpoint_falls_back_and_says_so(tmp_path, capsys):
    run = trained_run(tmp_path, checkpoint_every=128, steps=512)
    newest_step, newest = run.checkpoints()[0]
    newest.write_bytes(newest.read_bytes()[:100])  # cut off
    found = latest_checkpoint(run)
    assert found == run.checkpoint_path(run.checkpoints()[1][0]) and newest_step > 0
    assert f"skipping checkpoint {newest.name}: corrupt model file" in capsys.readouterr().err
    RunFolder.rng_path(found).unlink()  # a missing RNG file is not passed over silently
    latest_checkpoint(run)
    assert "missing or corrupt RNG states" in capsys.readouterr().err
    train(run, resume=True, steps=640)  # a new budget: the skips are named once, not twice
    assert capsys.readouterr().err.count(f"skipping checkpoint {newest.name}") == 1


@pytest.mark.slow
@pytest.mark.parametrize("key", ["numpy", "torch", "torch-float", "cuda"])
def test_out_of_range_rng_states_are_skipped_and_a_clear_error(tmp_path, key, capsys):
    run = trained_run(tmp_path, checkpoint_every=128, steps=512)
    _, checkpoint = run.checkpoints()[0]
    states = json.loads(RunFolder.rng_path(checkpoint).read_text())
    if key == "numpy":
        states["numpy"][1][0] = 2**70
    elif key == "torch":
        states["torch"][0] = 999
    elif key == "cuda":
        states["cuda"] = [[300, 1, 2]]  # a GPU generator's bytes, one out of range
    else:
        states["torch"][0] = 3.7  # torch would truncate it to 3
    RunFolder.rng_path(checkpoint).write_text(json.dumps(states))
    assert latest_checkpoint(run) == run.checkpoints()[1][1]  # the one before it
    assert f"skipping checkpoint {checkpoint.name}: missing or corrupt" in capsys.readouterr().err
    venv = make_vec_env(run.config, run.config.n_envs)
    try:
        with pytest.raises(ValueError, match="corrupt RNG states"):
            restore_rng(run, checkpoint, venv)
    finally:
        venv.close()


@pytest.mark.skipif(not th.cuda.is_available(), reason="needs a GPU")
def test_an_image_model_trains_and_resumes_on_the_gpu(tmp_path):
    """Regression: with device=cuda the encoder was fitted on the rollout's CPU tensors."""
    run = trained_run(tmp_path, model="cnn-gn", steps=512, checkpoint_every=256, device="cuda")
    assert read_rng(run, run.checkpoint_path(512))["cuda"]  # the GPU's generator is saved
    assert main(["--resume", str(run.path), "--steps", "768"]) == 0


@pytest.mark.slow
def test_eval_log_with_a_cut_off_or_empty_file(capsys, tiny_run):
    run = tiny_run()
    text = run.eval_log.read_text()
    run.eval_log.write_text(text + "3072,-35")  # a row cut off mid-write
    with pytest.raises(ValueError, match=r"eval\.csv, line \d+"):
        run.eval_rows()
    run.eval_log.write_text("")
    assert run.eval_rows() == []
    assert main(["--resume", str(run.path), "--steps", "512"]) == 0
    # Evaluated again at the checkpoint's step (256), then at the new end.
    assert [r["step"] for r in RunFolder(run.path).eval_rows()] == [256, 512]
    assert rows(run.eval_log)[0].keys() >= {"step", "mean_return"}  # with its header


def test_temporary_files_of_a_killed_write_are_cleaned_and_a_live_ones_kept(tiny_run):
    """Regression: taking the lock also deleted the live temporary file of another process
    writing into the folder (an ``evaluate --export`` while ``--resume`` started)."""
    run = tiny_run()
    dead = _dead_pid()
    left = run.checkpoint_dir / f".step_000000256.{dead}.x1y2z3.tmp.zip"  # its writer is gone
    old = run.checkpoint_dir / ".step_000000256.123.tmp.zip"  # names no writer
    with atomic_path(run.path / "trajectories.parquet") as live:  # this process: alive
        for path in (left, old):
            path.write_bytes(b"half")
        with run.lock():
            assert not left.exists() and not old.exists()
            assert live.exists()


def _dead_pid() -> int:
    """The PID of a process that has ended."""
    child = multiprocessing.get_context("spawn").Process(target=int)
    child.start()
    child.join()
    return child.pid


# Bad input and atomic writes.


def test_unknown_names_are_clear_errors(capsys):
    with pytest.raises(SystemExit):
        main(["--model", "resnet"])
    assert "invalid choice: 'resnet'" in capsys.readouterr().err
    assert main(["--set", "bogus=1"]) == 2
    assert "unknown setting 'bogus'" in capsys.readouterr().err
    assert main(["--env", "cartpole"]) == 2
    valid = ", ".join(diagrams.TASKS)
    assert f"unknown task 'cartpole'; valid tasks: {valid}, or a task" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("item", "message"),
    [("batch_size=abc", "ppo.batch_size takes an integer, not 'abc'"), ("batch_size", "KEY=VALUE"),
     ("steps=1.5", "steps takes an integer"), ("learning_rate=fast", "takes a number")],
)  # fmt: skip
def test_bad_settings_name_the_key(capsys, item, message):
    assert main(["--set", item]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--model", "mlp", "--node-actions", "dedicated"], "the ablations apply to the graph models"),
     (["--model", "gn", "--set", "encoder.lr=-1"], "encoder.lr must be in (0, inf), got -1.0"),
     (["--set", "learning_rate=1e30"], "ppo.learning_rate must be in (0, 1], got 1e+30"),
     (["--set", "gamma=2"], "ppo.gamma must be in (0, 1], got 2.0"),
     (["--set", "gae_lambda=nan"], "ppo.gae_lambda must be in [0, 1], got nan"),
     (["--set", "clip_range=-1"], "ppo.clip_range must be in (0, inf)"),
     (["--set", "ent_coef=inf"], "ppo.ent_coef must be in [0, inf), got inf"),
     (["--set", "device=evil"], "device must be cpu, cuda, cuda:N or mps, got 'evil'"),
     (["--set", "update_threads=-1"], "update_threads must be 1 or more, got -1"),
     (["--set", "eval_seed=-1"], "eval_seed must be 0 or more, got -1")],
)  # fmt: skip
def test_impossible_settings_are_refused_before_anything_is_written(
    tmp_path, capsys, args, message
):
    assert main([*args, "--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_an_image_model_on_a_camera_of_another_size_is_refused_at_once(tmp_path, capsys):
    """Regression: a traceback from the encoder's first layer, after the folder was made."""
    task = tmp_path / "small.task.toml"
    task.write_text('inherits = "planar"\n[camera]\nwidth_px = 64\nheight_px = 64\n')
    assert main(["--env", str(task), "--model", "cnn-gn", "--out", str(tmp_path / "r")]) == 2
    assert (
        "'cnn-gn' sees 100x100 images; task small's camera gives 64x64" in capsys.readouterr().err
    )
    assert not (tmp_path / "r").exists()


def test_a_batch_that_does_not_divide_the_rollout_is_one_line(tmp_path, capsys):
    import warnings

    args = ["--model", "mlp", "--out", str(tmp_path)]
    args += tiny_args(steps=192, n_envs=3, ppo={"batch_size": 50}, eval_every=192, eval_episodes=1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(args) == 0
    note = "minibatches of 50 do not divide the rollout of 192: each epoch ends with one of 42"
    assert note in capsys.readouterr().out
    assert not [w for w in caught if "mini-batch size" in str(w.message)]


def test_settings_parse_to_their_types():
    from training.settings.config import parse_settings

    assert parse_settings(["steps=1e6", "batch_size=64", "encoder.lr=1e-4", "workers=none"]) == {
        "steps": 1_000_000, "ppo": {"batch_size": 64}, "encoder": {"lr": 1e-4}, "workers": None,
    }  # fmt: skip


def test_settings_convert_by_their_annotations_not_their_defaults():
    from training.settings.config import parse_settings, setting_names

    # input_models and update_threads default to None: their annotations still type them.
    items = ["input_models=false", "update_threads=2", "encoder.abandon_loss=none"]
    assert parse_settings(items) == {
        "input_models": False, "update_threads": 2, "encoder": {"abandon_loss": None},
    }  # fmt: skip
    with pytest.raises(ValueError, match="input_models takes true or false, not '2'"):
        parse_settings(["input_models=2"])

    def parses(item: str) -> bool:
        try:
            return bool(parse_settings([item]))
        except ValueError:
            return False

    # Every setting the help lists can be given.
    assert all(parses(f"{key}=1") or parses(f"{key}=true") for key in setting_names())


def test_config_json_is_validated(tmp_path):
    run = RunFolder.create(tiny_config(), tmp_path)
    data = json.loads((run.path / "config.json").read_text())
    for key, value, message in [
        ("steps", "4096", "TrainConfig.steps must be int"),
        ("ppo", {"learning_rate": "fast"}, "PPOConfig.learning_rate must be float"),
        ("bogus", 1, "unknown keys"),
    ]:
        (run.path / "config.json").write_text(json.dumps({**data, key: value}))
        with pytest.raises(ValueError, match=message):
            RunFolder(run.path)
    assert data["schema"] == SCHEMA
    for schema in (SCHEMA + 1, "1", True):
        (run.path / "config.json").write_text(json.dumps({**data, "schema": schema}))
        with pytest.raises(ValueError, match=f"schema {schema!r}: this graphreach reads"):
            RunFolder(run.path)
    bad_task = {**data, "task": {**data["task"], "velocity_gain": -1.0}}
    (run.path / "config.json").write_text(json.dumps(bad_task))
    with pytest.raises(ValueError, match="velocity_gain must be positive"):
        RunFolder(run.path)
    # A bad value, or an old name beside its new one, names the file and the setting.
    where = re.escape(str(run.path / "config.json"))
    for encoder, message in [
        ({"abandon_loss": -1.0}, r"\.encoder: encoder\.abandon_loss must be a number >= 0"),
        ({"warn_loss": 1.0, "abandon_loss": 1.0}, ": encoder: warn_loss is abandon_loss's old"),
    ]:
        old = {key: value for key, value in data.items() if key != "schema"}  # names of then
        (run.path / "config.json").write_text(json.dumps({**old, "encoder": encoder}))
        with pytest.raises(ValueError, match=where + message):
            RunFolder(run.path)


def test_missing_and_corrupt_run_folders_are_clear_errors(tmp_path, capsys):
    assert main(["--resume", str(tmp_path / "nowhere")]) == 2
    assert "nowhere does not exist" in capsys.readouterr().err
    assert main(["--resume", str(tmp_path)]) == 2
    assert "is not a run folder" in capsys.readouterr().err
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "config.json").write_text("{not json")
    assert main(["--resume", str(tmp_path / "broken")]) == 2
    assert "cannot read the run configuration" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["../../x", "/tmp/x", "a/b/c", "..", "new\nline"])
def test_a_run_folder_stays_under_out(tmp_path, capsys, name):
    out = tmp_path / "deep" / "out"
    assert main(["--model", "gn", "--name", name, "--out", str(out)]) == 2
    assert "is not one plain folder name" in capsys.readouterr().err
    task = tmp_path / "evil.task.toml"
    task.write_text(f'inherits = "planar"\nname = {json.dumps(name)}\n')
    assert main(["--env", str(task), "--model", "gn", "--out", str(out)]) == 2
    assert f"task name {name!r} must be one plain name" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["evil.task.toml"]


def test_an_existing_run_folder_is_not_overwritten(tmp_path, capsys):
    RunFolder.create(train_config(env="planar", model="mlp"), tmp_path)
    assert main(["--env", "planar", "--model", "mlp", "--out", str(tmp_path)]) == 2
    assert "--resume" in capsys.readouterr().err


@pytest.mark.slow
def test_a_checkpoint_of_another_model_or_arm_is_skipped_for_an_older_one(tmp_path, capsys):
    """A checkpoint that reads but does not fit the run (another model's, or another arm's
    shapes) is named and skipped: resume goes on from the newest one that fits, or over."""
    gn = trained_run(tmp_path, "gn", model="gn", steps=128, n_envs=2, checkpoint_every=64)
    mlp = RunFolder.create(gn.config.replace(model="mlp"), tmp_path, "mlp")
    shutil.copytree(gn.checkpoint_dir, mlp.checkpoint_dir)
    assert main(["--resume", str(mlp.path)]) == 0
    assert "is a 'gn' model, the run 'mlp'" in capsys.readouterr().err
    assert RunFolder(mlp.path).finished and model_step(mlp.final_model) == 128
    iiwa = trained_run(tmp_path, "iiwa", model="gn", env="iiwa", steps=256, n_envs=2,
                       checkpoint_every=64)  # fmt: skip
    newest = iiwa.checkpoint_dir / "step_000000256.zip"  # newer than the planar run's 128
    shutil.copy(newest, gn.checkpoint_dir)
    shutil.copy(iiwa.rng_path(newest), gn.checkpoint_dir)
    assert main(["--resume", str(gn.path), "--steps", "384"]) == 0
    out, err = capsys.readouterr()
    assert "skipping checkpoint step_000000256.zip" in err and "does not fit this run" in err
    assert "resuming from step 128 " in out
    assert model_step(gn.final_model) == 384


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


def test_atomic_path_gives_the_umasks_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        with atomic_path(tmp_path / "eval.csv") as tmp:
            tmp.write_text("step\n")
    finally:
        os.umask(old)
    assert (tmp_path / "eval.csv").stat().st_mode & 0o777 == 0o644  # readable by a colleague


def test_config_json_round_trip_keeps_the_task_whole(tmp_path):
    config = train_config("authors-code", env="iiwa", model="gn", node_actions="dedicated")
    assert (config.ppo.batch_size, config.ppo.n_epochs, config.ppo.lr_offset) == (64, 10, 0.2)
    assert config.task.max_steps == 501 and config.task.camera.blur  # the authors' env preset
    path = tmp_path / "config.json"
    path.write_text(config.to_json())
    assert TrainConfig.from_json(path) == config
    assert json.loads(path.read_text())["task"]["robot_sdf"] == "iiwa14.sdf"
    assert config.name == "iiwa-gn-dedicated-node-actions-authors-code-seed0"
    table1 = train_config("table1", env="planar", model="gn")
    assert (table1.ppo.batch_size, table1.task.max_steps) == (64, 300)  # authors' PPO, paper env


def test_a_config_json_of_before_the_sub_configs_still_reads():
    old = TrainConfig.from_json(Path("docs/results/planar-cnn-gn-seed0/config.json"))
    assert (old.ppo.batch_size, old.encoder.lr, old.task.name) == (160, 2.5e-4, "planar")
    assert old.task == train_config("paper", env="planar").task
    # The iiwa controlled at 50 Hz then; its task file now says 100 Hz.
    iiwa = Path("docs/results/table1/runs-iiwa-50hz/iiwa-mlp-table1-seed0/config.json")
    old = TrainConfig.from_json(iiwa)
    then = task_config("iiwa", "50hz")  # and the 2D image normalisation
    then = then.replace(camera=dataclasses.replace(then.camera, pixel_mean=0.885, pixel_std=0.14))
    assert old.task == then != train_config("table1", env="iiwa").task
    # The restart rule's settings were a warning's: encoder.warn_* (and flat encoder_warn_*).
    assert (old.encoder.abandon_steps, old.encoder.abandon_loss) == (50_000, 0.5)
    nested = Path("docs/results/table1/runs/iiwa-gn-table1-seed0/config.json")
    assert "warn_loss" in nested.read_text()
    # Trials from before ``fit_before_ppo`` read as Algorithm 1's order, which the image
    # trials among them ran (the encoder fitted after PPO's epochs).
    encoder = TrainConfig.from_json(nested).encoder
    assert not encoder.fit_before_ppo
    assert encoder == dataclasses.replace(train_config("table1").encoder, fit_before_ppo=False)


@pytest.mark.slow
def test_a_resume_through_a_relative_path_keeps_its_own_monitor_csv(tmp_path, monkeypatch):
    """Regression: SB3's monitor writer holds the absolute path of its CSV, so a run folder
    named relatively (``--out ../runs``) took the resumed session's own CSV for a later,
    rolled-back one and deleted it while writing it: its episodes were lost."""
    run = trained_run(tmp_path, steps=512, checkpoint_every=256)
    monkeypatch.chdir(tmp_path)
    relative = RunFolder(run.path.relative_to(tmp_path))
    train(relative, resume=True, steps=2048)  # 512 steps an env: each ends an episode (300)
    monitors = sorted((run.path / "monitor").glob("*.monitor.csv"))
    assert [m.name for m in monitors] == ["0.monitor.csv", "1.monitor.csv"]
    assert len(pd.read_csv(monitors[1], skiprows=1)) >= 4


class _PoisonGradients(BaseCallback):
    """A numerical fault inside the update after ``step``: one policy weight's gradient NaN."""

    def __init__(self, step: int) -> None:
        super().__init__()
        self.step = step

    def _on_rollout_end(self) -> None:
        if self.num_timesteps == self.step:
            self.model.policy.ppo_parameters()[0].register_hook(lambda grad: grad * np.nan)

    def _on_step(self) -> bool:
        return True


@pytest.mark.slow
def test_an_update_that_leaves_the_policy_not_finite_stops_and_saves_none_of_it(tmp_path):
    """Regression: a PPO update whose weights came out NaN (``learning_rate=1e30``, before it
    was refused) was checkpointed, and every resume then crashed in torch's Normal."""
    from training.learning.loop import PolicyDiverged

    run = RunFolder.create(tiny_config(steps=1024, checkpoint_every=256), tmp_path)
    with pytest.raises(PolicyDiverged, match="after its update at step 512"):
        train(run, callbacks=[_PoisonGradients(512)])
    assert _steps(run) == [256]  # the update at 512 came out NaN: no checkpoint holds it
    assert not run.final_model.exists()
    assert main(["--resume", str(run.path)]) == 0  # from 256, without the fault: it trains on
    assert RunFolder(run.path).finished


class _WeightsAtStart(BaseCallback):
    """The policy's state at the start of training."""

    def _on_training_start(self) -> None:
        self.state = {k: v.clone() for k, v in self.model.policy.state_dict().items()}

    def _on_step(self) -> bool:
        return True


@pytest.mark.slow
def test_fine_tuning_on_another_arm_starts_from_the_trained_runs_best_model(tmp_path, capsys):
    from training.learning.checkpoints import load_policy

    source = trained_run(tmp_path / "source", env="planar3", model="gn-any-arm")
    config = tiny_config(env="planar4", model="gn-any-arm", init_from=str(source.path))
    run = RunFolder.create(config, tmp_path / "runs")
    assert run.path.name.startswith("planar4-gn-any-arm-from-planar3-gn-any-arm-")
    start = _WeightsAtStart()
    assert train(run, callbacks=[start])["status"] == "finished"
    assert f"policy from {source.best_model}" in capsys.readouterr().out
    env = diagrams.ReachEnv("planar4", camera=False)
    spaces = env.observation_space, env.action_space, env.kinematic_graph
    trained, _ = load_policy(source.best_model, config, *spaces, other_arm=True)
    expected = trained.state_dict()
    assert start.state.keys() == expected.keys()
    assert all(th.equal(start.state[k], expected[k]) for k in expected)
    # A model sized by its arm cannot start from another arm's run; refused before any folder.
    gn = trained_run(tmp_path / "gn", env="planar3", model="gn")
    args = ["--env", "planar4", "--model", "gn", "--init-from", str(gn.path)]
    assert main([*args, "--out", str(tmp_path / "refused"), *tiny_args()]) == 2
    assert "sized by its arm's joint count" in capsys.readouterr().err
    assert not (tmp_path / "refused").exists()


def test_an_init_source_must_match_the_model_its_options_and_the_arm(tiny_run):
    from training.runs.folder import init_source

    source = str(tiny_run().path)  # a planar mlp run
    assert init_source(tiny_config(init_from=source)).path == Path(source)
    assert init_source(tiny_config(init_from=source, preset="authors-code"))  # the same arm
    with pytest.raises(ValueError, match="has model 'mlp', this run 'gn'"):
        init_source(tiny_config(model="gn", init_from=source))
    with pytest.raises(ValueError, match=r"another arm \(planar\): model 'mlp' is sized by"):
        init_source(tiny_config(env="planar3", init_from=source))


def test_a_folder_left_by_a_creation_killed_before_its_config_is_made_anew(tmp_path):
    """Regression: a folder holding only a temp file (a kill while config.json was written)
    was "a run folder that exists" to train, and not one to --resume: stuck for both."""
    config = tiny_config()
    left = tmp_path / config.name
    left.mkdir()
    (left / ".config.abc123.tmp.json").write_text('{"half": ')
    run = RunFolder.create(config, tmp_path)
    assert run.config == config and sorted(p.name for p in left.iterdir()) == [
        ".lock", "config.json"]  # fmt: skip
    with pytest.raises(FileExistsError, match="exists: continue it with --resume"):
        RunFolder.create(config, tmp_path)


@pytest.mark.slow
def test_a_checkpoint_of_another_step_or_model_is_skipped_for_the_one_before(tmp_path, capsys):
    """Regression: a checkpoint that reads but is not this run's (another model) stopped the
    resume instead of falling back, and one whose step was not its name's (-1,024) resumed
    "from step -1,024" and wiped eval.csv."""
    run = trained_run(tmp_path, steps=768, checkpoint_every=256)
    shutil.copy(run.checkpoint_path(256), run.checkpoint_path(768))  # holds step 256
    assert latest_checkpoint(run) == run.checkpoint_path(512)
    assert "skipping checkpoint step_000000768.zip: it holds step 256" in capsys.readouterr().err
    gn = trained_run(tmp_path / "gn", model="gn", steps=256, checkpoint_every=256)
    shutil.copy(gn.checkpoint_path(256), run.checkpoint_path(512))
    assert latest_checkpoint(run) == run.checkpoint_path(256)
    assert "is a 'gn' model, the run 'mlp'" in capsys.readouterr().err


@pytest.mark.slow
def test_env_workers_of_a_killed_run_exit_quietly(tmp_path):
    """Regression: after a SIGKILL of the main process its env workers printed a
    ConnectionResetError traceback each."""
    args = ["--env", "planar", "--model", "mlp", "--out", str(tmp_path)]
    args += tiny_args(steps=100_000, checkpoint_every=256, workers=2)
    process = train_process(*args)
    _wait_for_checkpoint(process, cli_run_dir(tmp_path, *args), 256)
    process.kill()  # the main process only: its workers see their pipes close
    output, _ = process.communicate(timeout=60)  # until every worker has let go of stdout
    assert "Traceback" not in output and "Error" not in output, output


@pytest.mark.slow
def test_tensorboard_drops_the_points_of_the_steps_a_resume_discarded(tmp_path):
    """Regression: a kill after TensorBoard had flushed points past the last checkpoint left
    them in the curves beside the resumed run's own for the same steps."""
    run = trained_run(tmp_path, steps=1024, checkpoint_every=256)
    for step in (768, 1024):  # as if killed after its events reached the disk at 1,024
        run.checkpoint_path(step).unlink()
        RunFolder.rng_path(run.checkpoint_path(step)).unlink()
    run.final_model.unlink()
    train(run, resume=True)  # from 512 on to 1,024 again
    logged = [step for step, _ in _scalars(run.tensorboard, "train/learning_rate")]
    assert logged == sorted(set(logged)) and max(logged) >= 1024, logged


def test_measured_update_threads_give_way_to_other_processes(tmp_path):
    """update_threads=none: the cores other processes leave idle, before each update; with
    every core busy, one thread (the fair setting), and the choice is logged."""
    import subprocess
    import sys

    from training.learning.algorithm import idle_cores

    busy = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"])
        for _ in range(os.cpu_count() or 1)
    ]
    try:
        time.sleep(0.5)
        assert idle_cores() == 1
        run = trained_run(tmp_path, update_threads=None, steps=512)  # (logged a rollout later)
    finally:
        for process in busy:
            process.kill()
            process.wait()
    assert {value for _, value in _scalars(run.tensorboard, "train/update_threads")} == {1.0}
