"""The experiment grid as Ray tasks: models x seeds (x ablations), one run folder per trial.

    python -m training.experiment --env planar --models cnn-gn,cnn-mlp,cnn-mlp-img,gn,mlp \
        --seeds 5 --steps 1000000 --out runs/planar-table1 [--address ADDRESS] [--cpus-per-trial 2]
    python -m training.experiment --grid table1-planar --out runs/planar-table1

A local Ray is started by default; ``--address`` joins an existing cluster (every node needs
graphreach installed). Rerunning skips finished trials and resumes interrupted ones; a failed
trial is reported and the others go on. Then: ``python -m training.report OUT --out ...``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
from pathlib import Path

from training.checkpoints import CONFIG
from training.config import TrainConfig, parse_settings, train_config

ALL_MODELS = ("cnn-gn", "cnn-mlp", "cnn-mlp-img", "gn", "mlp")
# name: (env, [(model, {ablation options}), ...]); seeds and steps come from the command line.
GRIDS: dict[str, tuple[str, list[tuple[str, dict]]]] = {
    "table1-planar": ("planar", [(m, {}) for m in ALL_MODELS]),
    "table1-iiwa": ("iiwa", [(m, {}) for m in ALL_MODELS]),
    "ablation-input-models": ("planar", [("cnn-gn", {}), ("cnn-gn", {"input_models": False})]),
    "ablation-node-actions": (
        "iiwa",
        [("gn", {}), ("gn", {"node_actions": "shared"}), ("gn", {"node_actions": "dedicated"})],
    ),
}


def trials(
    env: str, variants: list[tuple[str, dict]], seeds: int, steps: int, workers: int, **settings
) -> list[TrainConfig]:
    return [
        train_config(
            env=env, model=model, seed=seed, steps=steps, workers=workers, **options, **settings
        )
        for model, options in variants
        for seed in range(seeds)
    ]


def trial_state(run_dir: Path) -> str:
    """``new``, ``interrupted`` (resumable) or ``finished``."""
    if (run_dir / "final_model.zip").exists():
        return "finished"
    return "interrupted" if (run_dir / CONFIG).exists() else "new"


def run_trial(config_json: str, run_dir: str) -> dict:
    """One trial, in a Ray worker: a fresh run, or the continuation of an interrupted one."""
    from training.train import prepare_run, read_run, train

    config = TrainConfig(**json.loads(config_json))
    folder = Path(run_dir)
    if trial_state(folder) == "new":
        prepare_run(config, folder.parent, folder.name)
        return train(config, folder)
    if read_run(folder) != config:
        raise ValueError(f"{folder} was run with other settings; remove it or use another --out")
    return train(config, folder, resume=True)


def run_grid(
    configs: list[TrainConfig], out: Path, cpus_per_trial: int, address: str | None
) -> dict[str, dict]:
    """Run every trial not finished yet; return each trial's summary or error."""
    import ray

    results: dict[str, dict] = {}
    pending = {}
    if address:
        ray.init(address=address)
    else:
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False, configure_logging=False)
    try:
        remote = ray.remote(num_cpus=cpus_per_trial)(run_trial)
        for config in configs:
            run_dir = out / config.name
            if trial_state(run_dir) == "finished":
                results[config.name] = {"status": "skipped (finished)"}
                print(f"{config.name}: skipped (finished)", flush=True)
                continue
            pending[remote.remote(config.to_json(), str(run_dir))] = config.name
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            name = pending.pop(done[0])
            try:
                results[name] = ray.get(done[0])
            except Exception as error:  # a failed trial must not stop the others
                results[name] = {"status": "failed", "error": f"{type(error).__name__}: {error}"}
                traceback.print_exception(error, file=sys.stderr)
            print(f"{name}: {_describe(results[name])}", flush=True)
    finally:
        ray.shutdown()
    return results


def _describe(result: dict) -> str:
    if result.get("status") == "failed":
        return f"FAILED {result['error']}"
    if result.get("eval_return") is None:
        return result["status"]
    return (
        f"{result['status']} at step {result['steps']}, eval return "
        f"{result['eval_return']:.1f}, {result['steps_per_s']:.0f} steps/s"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--grid", choices=sorted(GRIDS), help="a named grid of the paper")
    parser.add_argument("--env", choices=("planar", "iiwa"))
    parser.add_argument("--models", help="comma-separated, e.g. cnn-gn,gn")
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1")
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--address", help="an existing Ray cluster (default: a local Ray)")
    parser.add_argument("--cpus-per-trial", type=int, default=2)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    try:
        if args.grid:
            if args.env or args.models:
                raise ValueError("--grid names its own env and models; drop --env/--models")
            env, variants = GRIDS[args.grid]
        else:
            if not (args.env and args.models):
                raise ValueError("give --grid, or --env and --models")
            env, variants = args.env, [(m.strip(), {}) for m in args.models.split(",")]
        settings = parse_settings(args.set)
        configs = trials(
            env, variants, args.seeds, args.steps, workers=args.cpus_per_trial, **settings
        )
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    results = run_grid(configs, args.out, args.cpus_per_trial, args.address)
    failed = [name for name, r in results.items() if r.get("status") == "failed"]
    print(f"{len(results) - len(failed)} of {len(results)} trials done; results in {args.out}")
    if failed:
        print(f"failed: {', '.join(failed)} (rerun to retry them)", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
