"""Train a policy with PPO and the separately trained encoder (paper III-D).

    python -m training.train --env planar --model cnn-gn --steps 1000000 --seed 0 --out runs/
    python -m training.train --env my_arm.task.toml --model gn          # any task file
    python -m training.train --env planar,planar3 --model gn-any-arm   # one policy, two arms
    python -m training.train --resume runs/planar-cnn-gn-seed0 [--steps 2000000]

The run folder (docs/run_folders.md) holds config.json, TensorBoard logs (tb/), the per-episode
monitor CSVs (monitor/), eval.csv, checkpoints/, best_model.zip and final_model.zip.
This module is the command line only; the loop is ``training.learning.loop``.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from diagrams.config import TASKS
from models.variants import NODE_ACTIONS, VARIANTS
from training.learning.console import say
from training.runs.folder import RunFolder, RunLocked, Status, init_source
from training.settings.config import (
    TRAIN_PRESETS,
    TrainConfig,
    parse_settings,
    setting_names,
    train_config,
)

PROG = "python -m training.train"
# How to continue a run, as the user started it (``make train`` sets this to itself).
RESUME_HINT = os.environ.get("GRAPHREACH_RESUME_HINT", f"{PROG} --resume {{run}}")
SETTINGS = ("env", "model", "preset", "seed", "n_envs", "workers", "node_actions", "init_from")


def _default(name: str) -> str:
    value = getattr(TrainConfig, name)
    return f"(default: {value:,})" if isinstance(value, int) else f"(default: {value})"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--env",
        help=f"a task ({', '.join(TASKS)}) or a task file {_default('env')}; several, "
        "comma-separated, train one *-any-arm policy on every arm",
    )
    p.add_argument("--model", choices=tuple(VARIANTS), help=f"the model {_default('model')}")
    p.add_argument("--no-input-models", action="store_true", help="ablation (graph models)")
    p.add_argument(
        "--node-actions",
        choices=NODE_ACTIONS,
        help="the action head: pooled (the paper's; default), or one per node, shared or "
        "dedicated (an ablation of graph models)",
    )
    p.add_argument("--steps", type=int, help=f"env steps {_default('steps')}")
    p.add_argument("--seed", type=int, help=_default("seed"))
    p.add_argument("--preset", choices=TRAIN_PRESETS, help=_default("preset"))
    p.add_argument("--n-envs", type=int, help=f"parallel envs {_default('n_envs')}")
    p.add_argument("--workers", type=int, help="env processes (0: in-process; default: cores)")
    p.add_argument(
        "--out", type=Path, default=Path("runs"), help="where run folders go (default: runs)"
    )
    p.add_argument("--name", help="run folder name (default: from the settings)")
    p.add_argument(
        "--init-from", metavar="RUN_DIR",
        help="start from that run's best model (fine-tuning; on another arm: *-any-arm models)",
    )  # fmt: skip
    p.add_argument(
        "--randomise", action="store_true",
        help="domain randomisation of the training scene (the task's [randomise] table)",
    )  # fmt: skip
    p.add_argument(
        "--resume", type=Path, metavar="RUN_DIR", help="continue a run (--steps: to a new total)"
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any other setting, e.g. --set batch_size=64 --set encoder.lr=1e-4; keys: "
        + ", ".join(setting_names()),
    )
    return p


def config_from_args(args: argparse.Namespace):
    overrides = {key: getattr(args, key) for key in SETTINGS if getattr(args, key) is not None}
    if "init_from" in overrides:  # as the folder it names, from wherever a resume runs
        overrides["init_from"] = str(Path(overrides["init_from"]).resolve())
    if args.steps is not None:
        overrides["steps"] = args.steps
    if args.no_input_models:
        overrides["input_models"] = False
    if args.randomise:
        overrides["randomise"] = True
    settings = parse_settings(args.set)
    clash = set(settings) & set(overrides)
    if clash:
        raise ValueError(f"--set {sorted(clash)[0]} repeats an option given already")
    overrides.update(settings)
    return train_config(**overrides)


def resumed_run(args: argparse.Namespace):
    """The run folder to continue; only ``--steps`` may change, to train on to a new total."""
    defaults = parser()
    given = [
        f"--{name.replace('_', '-')}"
        for name, value in vars(args).items()
        if name not in ("resume", "steps") and value != defaults.get_default(name)
    ]
    if given:
        raise ValueError(
            f"--resume continues the run with its own settings; drop {given[0]} "
            "(only --steps may change)"
        )
    return RunFolder(args.resume)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        if args.resume is not None:
            run = resumed_run(args)
        else:
            config = config_from_args(args)  # checked before torch loads: errors come at once
            if config.init_from is not None:
                init_source(config)
            run = RunFolder.create(config, args.out, args.name)
        from training.learning.loop import train  # torch and SB3

        summary = train(
            run, resume=args.resume is not None, steps=args.steps if args.resume else None
        )
    except KeyboardInterrupt:
        say("interrupted during start-up; the run folder is as it was", sys.stderr)
        return 128 + signal.SIGINT
    except (ValueError, FileNotFoundError, FileExistsError, RunLocked, OSError) as error:
        say(f"error: {error}", sys.stderr)
        return 2
    hint = RESUME_HINT.format(run=summary["run"])
    if summary["status"] == Status.INTERRUPTED:
        name = signal.Signals(summary["signal"]).name
        say(
            f"{name}: checkpoint at step {summary['steps']:,} in {summary['run']} (the unfinished "
            f"rollout was dropped: it trained nothing); continue: {hint}"
        )
        return 128 + summary["signal"]
    if summary["status"] == Status.ABANDONED:
        say(
            f"abandoned: {summary['run']} at step {summary['steps']:,}: "
            f"{summary['abandoned']['reason']}. Start another seed (--seed "
            f"{run.config.seed + 1}), or keep training such runs with "
            "--set encoder.abandon_loss=none",
            sys.stderr,
        )
        return 1
    line = f"{summary['status']}: {summary['run']} at step {summary['steps']:,}"
    if summary.get("eval_return") is not None:
        line += (
            f", eval return {summary['eval_return']:.1f}, success {summary['success_rate']:.0%}"
            f", best {summary['best_return']:.1f}, {summary['steps_per_s']:.0f} steps/s"
        )
    say(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
