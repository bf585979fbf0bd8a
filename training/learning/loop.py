"""The training loop: PPO with the separately trained encoder (paper III-D).

``train(run)`` starts or continues the run in a RunFolder. What a resume restores
(docs/run_folders.md): the weights, both optimisers, the step and update counters, the RNG
states of Python, NumPy, torch (and the GPUs') and every env, the evaluation log up to the
checkpoint and the monitor episodes that had ended by then; a best or final model saved after
it is removed. Not restored: episodes in flight at the checkpoint (every env starts a new episode)
and the unfinished rollout of an interrupted session.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger, TensorBoardOutputFormat, configure
from stable_baselines3.common.vec_env import VecMonitor
from torch.utils.tensorboard import SummaryWriter

from diagrams.padded_arm import ARM
from training.files import read_record, write_text_atomic
from training.learning.algorithm import build_model, torch_threads
from training.learning.callbacks import (
    AbandonFrozenEncoder,
    ArmEpisodes,
    Checkpoints,
    Evaluation,
    Progress,
    StopOnSignal,
)
from training.learning.checkpoints import (
    init_policy,
    intact_checkpoints,
    load_model,
    model_step,
    read_rng,
    restore_rng,
    save_checkpoint,
    save_model,
    skip,
)
from training.learning.console import say
from training.learning.envs import make_vec_env
from training.runs.folder import ABANDONED, RunFolder, Status


def planned_steps(steps: int, rollout: int) -> int:
    """The steps a budget runs: PPO collects whole rollouts, so ``steps`` rounded up."""
    return math.ceil(steps / rollout) * rollout


def train(
    run: RunFolder,
    resume: bool = False,
    steps: int | None = None,
    callbacks: Sequence[BaseCallback] = (),
    execution: Mapping[str, Any] | None = None,
) -> dict:
    """Run (or continue) training in ``run``, holding its lock; return the summary.

    ``steps``: a new budget for a resumed run (train on to it), set under the lock; not below
    the run's newest checkpoint.
    ``execution``: other execution settings (workers, threads, device, checkpoints;
    ``trial.execution``) in place of the run's own, set under the lock: a rerun's, on resume.
    ``callbacks``: more SB3 callbacks, called after ours (signals, the restart rule,
    evaluation, checkpoints, progress). One that stops training leaves a checkpoint of its
    rollout's start, as a signal does, and the status "stopped".
    An image model whose encoder fails the authors' restart rule (``encoder.abandon_*``), or
    whose encoder's weights are no longer finite, is abandoned: abandoned.json says why, the
    status is "abandoned", and it is not resumed.
    """
    with run.lock():
        abandoned = run.abandoned
        if abandoned is not None:
            raise ValueError(
                f"{run.path} was abandoned: {abandoned['reason']}; train another seed (a grid "
                f"does), or remove {run.path / ABANDONED} to train it on"
            )
        # Looked for once: a skipped (corrupt) checkpoint is named once.
        checkpoints = intact_checkpoints(run, run.config.n_envs) if resume else iter(())
        checkpoint = next(checkpoints, None)
        if steps is not None and steps != run.config.steps:
            newest = model_step(checkpoint) if checkpoint is not None else 0
            if planned_steps(steps, run.config.rollout) < newest:
                raise ValueError(
                    f"--steps {steps:,} is below the run's checkpoint at step {newest:,}: "
                    "a budget can grow, or shrink to no less than that"
                )
            say(f"budget: {run.config.steps:,} -> {steps:,} steps")
            run.set_config(run.config.replace(steps=steps))
            run.final_model.unlink(missing_ok=True)  # not finished at the new budget
        changed = {k: v for k, v in (execution or {}).items() if getattr(run.config, k) != v}
        if changed:
            say(", ".join(f"{k}: {getattr(run.config, k)} -> {v}" for k, v in changed.items()))
            run.set_config(run.config.replace(**changed))
        try:
            return _train(run, resume, checkpoint, checkpoints, callbacks)
        except BaseException:
            if not resume and run.holds_only_its_start():  # a rerun may create it anew
                run.remove_start()
            raise


class ResumedTensorBoard(TensorBoardOutputFormat):
    """SB3's TensorBoard output for a resumed run: its writer tells TensorBoard to drop the
    earlier sessions' points from ``purge_step`` on, those of the steps the resume discarded."""

    def __init__(self, folder: str, purge_step: int) -> None:  # SB3's own takes no purge_step
        self.writer = SummaryWriter(log_dir=folder, purge_step=purge_step)
        self._is_closed = False


class PolicyDiverged(ValueError):
    """A PPO update left the policy's weights not finite: its settings are at fault."""


def _train(
    run: RunFolder,
    resume: bool,
    checkpoint: Path | None,
    older: Iterator[Path],
    extra: Sequence[BaseCallback],
) -> dict:
    config = run.config
    say(
        f"run {run.path}: {config.arms} {config.model}, preset {config.preset}, "
        f"seed {config.seed}, {config.n_envs} envs"
    )
    monitor = run.monitor_file()  # kept as named: SB3's writer holds the real path instead
    arms = [task.name for task in config.tasks] if config.more_tasks else []
    keywords = ("is_success", ARM) if arms else ("is_success",)
    env = VecMonitor(
        make_vec_env(config, config.n_envs, training=True),
        filename=str(monitor),
        info_keywords=keywords,
    )
    eval_env = None
    stop = StopOnSignal()
    try:  # eval_episodes on each arm
        eval_env = VecMonitor(make_vec_env(config, config.eval_episodes * len(config.tasks)))
        model = None
        while checkpoint is not None and model is None:
            try:
                model = load_model(checkpoint, config, env)
                restore_rng(run, checkpoint, env)
            except ValueError as error:  # it reads, but does not fit (another arm's shapes)
                skip(checkpoint, error)
                model, checkpoint = None, next(older, None)
        if model is None:
            model = build_model(config, env)
            if config.init_from is not None:
                path, step = init_policy(model, config)
                say(f"policy from {path} (step {step:,})")
        if resume:  # from the checkpoint, or from step 0 if there is none
            _roll_back(run, checkpoint, model.num_timesteps, monitor)
        total = planned_steps(config.steps, config.rollout)
        if checkpoint is not None:
            say(f"resuming from step {model.num_timesteps:,} of {total:,} ({checkpoint.name})")
        if total != config.steps:
            rollouts = f"whole rollouts of {config.rollout:,}"
            say(f"{config.steps:,} steps asked: {total:,} will run ({rollouts})")
        folder = str(run.tensorboard)
        if resume and model.num_timesteps > 0:
            model.set_logger(Logger(folder, [ResumedTensorBoard(folder, model.num_timesteps)]))
        else:
            model.set_logger(configure(folder, ["tensorboard"]))
        evaluation = Evaluation(
            eval_env, config.eval_every, config.eval_seed, run, stop=stop, arms=arms
        )
        if model.num_timesteps >= total:  # trained: finished once evaluated and saved
            if not run.finished:
                with torch_threads(1):  # as every evaluation (EncoderPPO.learn)
                    evaluation.catch_up(model)
                save_model(model, run.final_model)
            return {"run": str(run.path), "steps": model.num_timesteps, "status": Status.FINISHED}
        abandon = AbandonFrozenEncoder(config.encoder, config.rollout, run)
        callbacks = [stop, abandon, evaluation, Checkpoints(config.checkpoint_every, run)]
        callbacks += [Progress(total, evaluation), *([ArmEpisodes(arms)] if arms else []), *extra]
        start, start_steps = time.monotonic(), model.num_timesteps
        try:
            model.learn(
                total_timesteps=config.steps - model.num_timesteps,
                callback=callbacks,
                reset_num_timesteps=False,
            )
        except SystemExit:  # a second signal: quit now, with the checkpoints written so far
            raise
        except BaseException:
            if stop.cut:  # a signal stopped a rollout: its start's weights are whole
                model.num_timesteps = stop.rollout_start
                save_checkpoint(model, env, run, stop.rollout_start_rng)
            raise  # (an error inside an update leaves weights that no checkpoint should hold)
        cut = stop.cut or not stop.rollout_complete  # by a signal or by another callback
        if cut:  # the weights (and RNG states) are those of the cut rollout's start
            model.num_timesteps = stop.rollout_start
        if model.policy_diverged_at is not None:  # NaN weights are never checkpointed
            raise PolicyDiverged(
                "the policy's weights are no longer finite after its update at step "
                f"{model.policy_diverged_at:,}: nothing of it was saved (the checkpoints hold "
                "finite weights). A resume repeats that update; start a new run with a smaller "
                "ppo.learning_rate or ppo.max_grad_norm"
            )
        if not model.encoder_diverged:
            save_checkpoint(model, env, run, stop.rollout_start_rng if cut else None)
        elapsed = time.monotonic() - start
        status = Status.INTERRUPTED if stop.cut else Status.STOPPED if cut else Status.FINISHED
        if abandon.record is not None:  # (also if a signal came too: the verdict is written)
            status = Status.ABANDONED
        if status == Status.FINISHED:
            if model.num_timesteps > evaluation.done_at and evaluation.evaluate() is None:
                status = Status.INTERRUPTED  # finished once evaluated: the resume does it
            else:
                save_model(model, run.final_model)
        last = evaluation.last or {}
        return {
            "run": str(run.path),
            "status": status,
            "steps": model.num_timesteps,
            "steps_per_s": (model.num_timesteps - start_steps) / max(elapsed, 1e-9),
            "eval_return": last.get("mean_return"),
            "success_rate": last.get("success_rate"),
            "best_return": evaluation.best,
            "encoder_loss": model.encoder_loss,
            "encoder_loss_before_fit": model.encoder_loss_before_fit,
            "signal": stop.received if stop.cut else None,
            "abandoned": abandon.record,
        }
    finally:
        stop.restore_handlers()  # after the last saves: a signal during them is still ours
        env.close()
        if eval_env is not None:
            eval_env.close()


def _roll_back(run: RunFolder, checkpoint: Path | None, step: int, keep: Path) -> None:
    """Drop what came after ``step``, that of the checkpoint resumed from (or 0 without one):
    the evaluation rows, the monitor episodes (``keep``: this session's own CSV), and a best or
    final model saved later (eval.csv no longer has the best's row) or unreadable."""
    rows = run.eval_rows()
    kept_rows = [row for row in rows if row["step"] <= step]
    if len(kept_rows) < len(rows):
        run.write_eval_rows(kept_rows)
    if checkpoint is None:
        for path in run.monitor_files():
            if path != keep:
                path.unlink()
    else:
        _drop_rolled_back_episodes(run, checkpoint, keep)
    for path in (run.best_model, run.final_model):
        if not path.exists():
            continue
        try:
            saved = model_step(path)
        except ValueError:
            saved = None
        if saved is None or saved > step:
            path.unlink()
            what = "unreadable" if saved is None else f"from step {saved:,}"
            say(f"{path.name} ({what}) removed: the resumed run is at step {step:,}")


def _drop_rolled_back_episodes(run: RunFolder, checkpoint: Path, keep: Path) -> None:
    """Cut the monitor CSVs back to the episodes that had ended at the checkpoint (``keep``:
    this session's own file)."""
    kept = read_rng(run, checkpoint).get("monitor")  # checked: "N.monitor.csv", episodes >= 0
    if not kept:
        return
    session = int(kept["file"].split(".")[0])
    for path in run.monitor_files():
        number = path.name.split(".")[0]
        if path == keep:  # this session's (its name may be the kept one's, if that is gone)
            continue
        if path.name == kept["file"]:
            lines = read_record(path).splitlines(keepends=True)  # JSON line, header, rows
            write_text_atomic(path, "".join(lines[: 2 + kept["episodes"]]))
        elif number.isdigit() and int(number) > session:
            path.unlink()  # a later session, wholly rolled back
