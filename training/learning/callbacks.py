"""Training callbacks: evaluation, checkpoints, the restart rule, signals, and progress."""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Sequence

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecEnv
from tqdm import tqdm

from diagrams.padded_arm import ARM
from training.learning.checkpoints import model_step, rng_states, save_checkpoint, save_model
from training.learning.console import say
from training.runs.folder import EVAL_FIELDS, RunFolder
from training.settings.config import EncoderConfig


class Evaluation(BaseCallback):
    """At the start and every ``every`` steps: one deterministic episode on each eval env.

    The eval envs are re-seeded with ``seed`` each time, so every evaluation sees the same
    targets. Logs eval/* to TensorBoard, rewrites eval.csv (atomically), keeps best_model.zip.
    On several arms (``arms``, their names, env i being arm i mod arms) each arm's mean and spread
    of return and its success rate are in the row too (``<arm>/mean_return``, ``<arm>/std_return``,
    ``<arm>/success_rate``).
    """

    def __init__(
        self,
        env: VecEnv,
        every: int,
        seed: int,
        run: RunFolder,
        report_every_s: float = 30.0,
        stop: StopOnSignal | None = None,
        arms: Sequence[str] = (),
    ) -> None:
        super().__init__()
        self.env, self.every, self.seed, self.run = env, every, seed, run
        self.arms = list(arms)
        self.stop = stop  # a signal there ends an evaluation at its next step, unrecorded
        self.report_every_s = report_every_s  # a line on the episodes done, so often
        self.rows: list[dict] = []
        self.best = -np.inf
        self.duration = 0.0  # seconds the last evaluation took

    @property
    def last(self) -> dict | None:
        return self.rows[-1] if self.rows else None

    @property
    def done_at(self) -> int:
        return self.rows[-1]["step"] if self.rows else -1

    def _on_training_start(self) -> None:
        self._read_log()
        if self.num_timesteps > self.done_at and self.num_timesteps % self.every == 0:
            self.evaluate()

    def catch_up(self, model) -> None:
        """Outside ``learn``: evaluate ``model`` at its step unless eval.csv has that row
        (a run stopped during its final evaluation is not finished without it)."""
        self.init_callback(model)
        self.num_timesteps = model.num_timesteps  # (SB3 sets it at each step of learn)
        self._read_log()
        if self.num_timesteps > self.done_at:
            self.evaluate()

    def _read_log(self) -> None:
        """The rows so far (a resume has dropped those past its checkpoint), and the best."""
        self.rows = self.run.eval_rows()
        self.best = self._best_model_return()

    def _best_model_return(self) -> float:
        """The evaluated return of best_model.zip's weights; -inf without one."""
        if not self.run.best_model.exists():
            return -np.inf
        step = model_step(self.run.best_model)
        return next((r["mean_return"] for r in self.rows if r["step"] == step), -np.inf)

    def _on_step(self) -> bool:
        if self.num_timesteps // self.every > self.done_at // self.every:
            return self.evaluate() is not None
        return True

    def evaluate(self) -> dict | None:
        """One evaluation, recorded; None if a signal stopped it (nothing recorded)."""
        successes: list[bool] = []
        by_arm: dict[str, list[tuple[float, bool]]] = {arm: [] for arm in self.arms}
        episodes = self.env.num_envs
        start = last_report = time.monotonic()
        say(f"evaluating {episodes} episodes at step {self.num_timesteps:,}")

        def record_success(local: dict, _globals: dict) -> None:
            nonlocal last_report
            if self.stop is not None and self.stop.received is not None:
                raise _Stopped
            if local["done"]:
                info = local["info"]
                successes.append(bool(info.get("is_success", False)))
                if self.arms:
                    arm = self.arms[local["i"] % len(self.arms)]
                    by_arm[arm].append((info["episode"]["r"], successes[-1]))
            now = time.monotonic()
            if now - last_report >= self.report_every_s:
                last_report = now
                done = f"{len(successes)} of {episodes} episodes done"
                say(f"  evaluation: {done}, {now - start:.0f} s")

        self.env.seed(self.seed)
        try:
            returns, lengths = evaluate_policy(
                self.model,
                self.env,
                n_eval_episodes=self.env.num_envs,
                deterministic=True,
                return_episode_rewards=True,
                callback=record_success,
            )
        except _Stopped:
            say(f"evaluation at step {self.num_timesteps:,} stopped by the signal: not recorded")
            self.stop.cut = True  # training stops here, as at a step
            return None
        row = {
            "step": self.num_timesteps,
            "mean_return": float(np.mean(returns)),
            "std_return": float(np.std(returns)),
            "mean_length": float(np.mean(lengths)),
            "success_rate": float(np.mean(successes)) if successes else 0.0,
        }
        for arm, outcomes in by_arm.items():
            row[f"{arm}/mean_return"] = float(np.mean([r for r, _ in outcomes]))
            row[f"{arm}/std_return"] = float(np.std([r for r, _ in outcomes]))
            row[f"{arm}/success_rate"] = float(np.mean([s for _, s in outcomes]))
        self.duration = time.monotonic() - start
        self.rows.append(row)
        self.run.write_eval_rows(self.rows)
        for key in ("mean_return", "mean_length", "success_rate", *list(row)[len(EVAL_FIELDS) :]):
            self.logger.record(f"eval/{key}", row[key])
        self.logger.dump(self.num_timesteps)
        if row["mean_return"] > self.best:
            self.best = row["mean_return"]
            save_model(self.model, self.run.best_model)
        return row


class ArmEpisodes(BaseCallback):
    """On several arms: each arm's mean training return and success rate over the episodes
    that ended in a rollout, logged as ``rollout/<arm>/ep_rew_mean`` and ``.../success_rate``
    (SB3's own ``rollout/ep_rew_mean`` mixes the arms)."""

    def __init__(self, arms: Sequence[str]) -> None:
        super().__init__()
        self.arms = list(arms)
        self.episodes: dict[str, list[tuple[float, bool]]] = {arm: [] for arm in self.arms}

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "episode" in info:
                arm = self.arms[int(info[ARM])]
                self.episodes[arm].append((info["episode"]["r"], bool(info.get("is_success"))))
        return True

    def _on_rollout_end(self) -> None:
        for arm, outcomes in self.episodes.items():
            if outcomes:
                self.logger.record(f"rollout/{arm}/ep_rew_mean", np.mean([r for r, _ in outcomes]))
                self.logger.record(f"rollout/{arm}/success_rate", np.mean([s for _, s in outcomes]))
            outcomes.clear()


class _Stopped(Exception):
    """A signal came during an evaluation."""


class Checkpoints(BaseCallback):
    """A checkpoint at the first rollout boundary past every ``every`` steps.

    A rollout starts right after the previous update (PPO's and the encoder's), so the
    checkpoint holds a complete state: resuming from it repeats no update and skips none.
    """

    def __init__(self, every: int, run: RunFolder) -> None:
        super().__init__()
        self.every, self.run = every, run
        self._last = 0

    def _on_training_start(self) -> None:
        self._last = self.num_timesteps

    def _on_rollout_start(self) -> None:
        if self.num_timesteps // self.every > self._last // self.every:
            save_checkpoint(self.model, self.model.get_env(), self.run)
            self._last = self.num_timesteps

    def _on_step(self) -> bool:
        return True


class AbandonFrozenEncoder(BaseCallback):
    """The authors' restart rule: an encoder loss still above ``abandon_loss`` (or NaN) after
    the update that passes ``abandon_steps`` abandons the run; training stops at the next step.

    The loss judged is the update's own (``EncoderPPO.encoder_loss``: its fit's last epoch, on
    the rollout's frames), as the authors' was. Each update of this session is judged once: at
    the next rollout's start, before that step's checkpoint (abandoned.json is written first, so
    a kill between the two never loses the verdict), or at the end of training for the budget's
    last update. A resume does not judge the update its checkpoint came after again.

    An update that leaves the encoder's weights not finite abandons the run whatever its step
    or the rule's settings (judged at the end of training: EncoderPPO collects no more
    rollouts); its record's ``abandon_loss`` is None, as no loss limit was its cause.
    """

    def __init__(self, config: EncoderConfig, rollout: int, run: RunFolder) -> None:
        super().__init__()
        self.config, self.rollout, self.run = config, rollout, run
        self.record: dict | None = None
        self._judged: int | None = None  # the step of the update last judged

    def _on_training_start(self) -> None:
        self._judged = self.model.encoder_loss_step

    def _on_rollout_start(self) -> None:
        self._judge()

    def _on_training_end(self) -> None:
        self._judge()

    def _judge(self) -> None:
        step = self.model.encoder_loss_step
        if self.record is not None or step is None or step == self._judged:
            return
        self._judged = step
        loss, limit = self.model.encoder_loss, self.config.abandon_loss
        if self.model.encoder_diverged:
            limit = None
            reason = (
                f"the encoder's weights are no longer finite after its update at step {step:,} "
                f"(loss {loss:.3g}; encoder.lr {self.config.lr:g}): its features are NaN"
            )
        else:
            passes = step - self.rollout < self.config.abandon_steps <= step
            if limit is None or not passes or loss <= limit:
                return
            reason = (
                f"the encoder's loss is still {loss:.3f} (above {limit}) after {step:,} "
                "steps: the authors restarted such runs with a new seed"
            )
        self.record = {
            "step": step,
            "encoder_loss": loss if math.isfinite(loss) else None,
            "abandon_steps": self.config.abandon_steps,
            "abandon_loss": limit,
            "reason": reason,
        }
        self.run.mark_abandoned(self.record)
        say(f"abandoned: {self.record['reason']}")

    def _on_step(self) -> bool:
        return self.record is None


# Ctrl-C, and what schedulers send before they kill: SIGTERM (Slurm, systemd, timeout), SIGHUP
# (a closed terminal), SIGUSR1 (Slurm's --signal).
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGUSR1)


class StopOnSignal(BaseCallback):
    """A signal of ``SIGNALS`` stops training at the next step (or evaluation step), so that
    the caller can checkpoint.

    The first signal says so at once; a second one ends the process at once (the last
    checkpoint is kept). ``rollout_start`` is the step count at the start of the current
    rollout: the model's weights are those of that moment, as updates come only at a rollout's
    end. ``rollout_start_rng`` holds the RNG states and monitor count of that moment too, so
    that a checkpoint of a cut rollout is the one a checkpoint at its start would have been
    (the cut part's targets are drawn again, its episodes are not kept).
    """

    def __init__(self) -> None:
        super().__init__()
        self.received: int | None = None
        self.cut = False  # whether the signal stopped training inside a rollout
        self.rollout_start = 0
        self.rollout_start_rng: dict | None = None
        self.rollout_complete = True  # False from a rollout's start until it has all its steps
        self._previous: dict = {}

    def _on_rollout_start(self) -> None:
        self.rollout_start = self.num_timesteps
        self.rollout_start_rng = rng_states(self.model.get_env())
        self.rollout_complete = False

    def _on_rollout_end(self) -> None:  # SB3 calls it only for a rollout that was not stopped
        self.rollout_complete = True

    def _handle(self, signum, _frame) -> None:
        name = signal.Signals(signum).name
        if self.received is not None:
            say(f"{name} again: quitting now; kept: the checkpoints up to now", sys.stderr)
            raise SystemExit(128 + signum)
        self.received = signum
        say(
            f"\n{name}: stopping after this update (or step), checkpoint next; "
            f"{name} again to quit at once",
            sys.stderr,
        )

    def _on_training_start(self) -> None:
        self.rollout_start = self.num_timesteps
        for signum in SIGNALS:
            self._previous[signum] = signal.signal(signum, self._handle)

    def _on_step(self) -> bool:
        self.cut = self.received is not None
        return not self.cut

    def restore_handlers(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous = {}


class Progress(BaseCallback):
    """Absolute steps of the run, the rate and the last evaluation: a bar on a terminal,
    plain lines every ``every_s`` seconds otherwise."""

    def __init__(self, total: int, evaluation: Evaluation, every_s: float = 30.0) -> None:
        super().__init__()
        self.total, self.evaluation, self.every_s = total, evaluation, every_s
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self._start_time, self._start_steps = time.monotonic(), self.num_timesteps
        self._last_print = self._start_time
        if sys.stderr.isatty():
            self.bar = tqdm(
                total=self.total, initial=self.num_timesteps, unit="step", smoothing=0.1
            )

    def _summary(self) -> str:
        last = self.evaluation.last
        if not last:
            return ""
        return f"eval return {last['mean_return']:.1f}, success {last['success_rate']:.0%}"

    def _on_step(self) -> bool:
        if self.bar is not None:
            try:
                self.bar.update(self.num_timesteps - self.bar.n)
                self.bar.set_postfix_str(self._summary(), refresh=False)
            except (BrokenPipeError, OSError, ValueError):
                self.bar = None
            return True
        now = time.monotonic()
        if now - self._last_print >= self.every_s:
            self._last_print = now
            rate = (self.num_timesteps - self._start_steps) / max(now - self._start_time, 1e-9)
            # The rate holds the evaluations so far; the final one comes after the last step.
            eta = (self.total - self.num_timesteps) / max(rate, 1e-9) + self.evaluation.duration
            summary = self._summary()
            say(
                f"step {self.num_timesteps:,}/{self.total:,}, {rate:.0f} steps/s, "
                f"ETA {eta / 60:.1f} min" + (f", {summary}" if summary else "")
            )
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            try:
                self.bar.close()
            except (BrokenPipeError, OSError, ValueError):
                pass
