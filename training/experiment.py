"""The experiment grid as Ray tasks: models x seeds (x ablations), one run folder per trial.

    python -m training.experiment --env planar --models cnn-gn,cnn-mlp,cnn-mlp-img,gn,mlp \
        --seeds 5 --steps 1000000 --out runs/planar-table1 [--address ADDRESS] [--cpus-per-trial 2]
    python -m training.experiment --grid table1-planar --out runs/planar-table1

A local Ray is started by default; ``--address`` joins an existing cluster (every node needs
graphreach installed). Rerunning skips finished trials and resumes interrupted ones with the
rerun's budget and execution settings (workers, threads, device, checkpoints); a failed trial is
reported and the others go on. An image trial whose encoder has not learned by 50k steps is
abandoned, as the authors' were, and the cell's next seed runs in its place
(``encoder.abandon_steps``, ``encoder.abandon_loss``; docs/table1.md).
Then: ``python -m training.report OUT --out ...``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from models.variants import VARIANTS
from training.runs.folder import RunFolder, Status, init_source, trial_state
from training.settings.config import (
    SUB_CONFIGS,
    TRAIN_PRESETS,
    TrainConfig,
    parse_settings,
    train_config,
)
from training.settings.trial import execution

ALL_MODELS = ("cnn-gn", "cnn-mlp", "cnn-mlp-img", "gn", "mlp")  # Table 1's columns
IMAGE_MODELS = tuple(m for m in ALL_MODELS if VARIANTS[m].uses_images)
STATE_MODELS = tuple(m for m in ALL_MODELS if not VARIANTS[m].uses_images)
TABLE1_TASKS = ("planar", "iiwa")  # the paper's two tasks


def _cells(
    models: tuple[str, ...],
    tasks: tuple[str, ...] = TABLE1_TASKS,
    preset: str = "table1",
    **options,
) -> list[dict]:
    return [
        {"env": env, "model": model, "preset": preset, **options}
        for model in models
        for env in tasks
    ]


# name: the trials' settings (env, model, preset, ablation options); seeds and steps come from
# the command line. Every Table 1 cell uses the ``table1`` preset (docs/table1.md).
GRIDS: dict[str, list[dict]] = {
    "table1-planar": _cells(ALL_MODELS, ("planar",)),
    "table1-iiwa": _cells(ALL_MODELS, ("iiwa",)),
    "table1-state": _cells(STATE_MODELS),
    "table1-images": _cells(IMAGE_MODELS),
    "cnn-gn-pilots": _cells(("cnn-gn",), ("iiwa", "planar")),
    "table1-cnn-mlp-img": _cells(("cnn-mlp-img",)),
    "ppo-presets": _cells(("gn",), preset="paper"),
    "ablation-input-models": [
        *_cells(("cnn-gn",), ("planar",)),
        *_cells(("cnn-gn",), ("planar",), input_models=False),
    ],
    "ablation-node-identity": [
        *_cells(("gn", "gn-id"), ("planar", "planar3")),
    ],
    # Not the paper's: Algorithm 1's order of the two fits against the authors' code's.
    "ablation-encoder-order": [
        *_cells(("cnn-gn",)),
        *_cells(("cnn-gn",), encoder={"fit_before_ppo": False}),
    ],
    "ablation-node-actions": [
        *_cells(("gn",)),
        *_cells(("gn",), node_actions="shared"),
        *_cells(("gn",), node_actions="dedicated"),
    ],
    # Not the paper's: one graph policy across arms (docs/results/transfer/): trained on two
    # planar arms at once, on one of them, and an MLP (which cannot transfer); from scratch on
    # the 4-link arm (the fine-tuned runs add --set init_from=RUN); the 3D arms both ways.
    "transfer-planar": [
        *_cells(("gn-any-arm",), ("planar,planar3", "planar3")),
        *_cells(("mlp",), ("planar3",)),
    ],
    "transfer-planar4": _cells(("gn-any-arm",), ("planar4",)),
    "transfer-3d": _cells(("gn-any-arm",), ("iiwa", "panda")),
    # The same with each joint's Jacobian column as features (its probe's rule picked it).
    "transfer-3d-jacobian": _cells(("gn-any-arm",), ("iiwa-jacobian", "panda-jacobian")),
    # Not the paper's: domain randomisation of the training scene (docs/results/robustness/).
    "randomisation": [
        *_cells(("cnn-gn",), ("planar",)),
        *_cells(("cnn-gn",), ("planar",), randomise=True),
    ],
}


# Settings the grid itself sets: through its own flags, never --set.
GRID_AXES = ("env", "model", "preset", "seed", "steps")


def trials(
    variants: list[dict], seeds: int | Sequence[int], steps: int, **settings
) -> list[TrainConfig]:
    """Seed by seed (every variant's first seed first), so a grid cut short covers every cell.
    ``seeds``: a count (seeds 0 .. N-1) or the seeds themselves."""
    seeds = range(seeds) if isinstance(seeds, int) else seeds
    if not seeds or min(seeds) < 0:
        raise ValueError(f"--seeds must name at least one seed, none negative; got {seeds}")
    axes = sorted(set(settings) & set(GRID_AXES))
    if axes:
        raise ValueError(f"--set {axes[0]}: the grid sets it (use --grid/--models/--seeds/--steps)")
    configs = []
    for seed in seeds:
        for variant in variants:
            options = {**variant, **settings}
            for group in SUB_CONFIGS.keys() & variant.keys() & settings.keys():
                options[group] = {**variant[group], **settings[group]}  # --set adds to the grid's
            preset = options.pop("preset", "table1")
            configs.append(train_config(preset, seed=seed, steps=steps, **options))
    twice = [name for name, n in Counter(c.name for c in configs).items() if n > 1]
    if twice:
        raise ValueError(f"the grid names one trial twice, {twice[0]}: check --models and --set")
    return configs


def other_settings(run: TrainConfig, config: TrainConfig) -> bool:
    """Whether a run folder's trial is another experiment than ``config``'s: another
    ``TrainConfig.key`` (the settings of role ``trial``, and the seed)."""
    return run.key != config.key


def run_trial(config_json: str, run_dir: str) -> dict:
    """One trial, in a Ray worker: a fresh run, or the continuation of an interrupted one."""
    from training.learning.loop import train

    config = TrainConfig.from_dict(json.loads(config_json))
    folder = Path(run_dir)
    if trial_state(folder) == Status.NEW:
        return train(RunFolder.create(config, folder.parent, folder.name))
    run = RunFolder(folder)
    if other_settings(run.config, config):
        raise ValueError(f"{folder} was run with other settings; remove it or use another --out")
    settings = execution(config)  # a rerun's budget (trained on to it), workers, threads...
    return train(run, resume=True, steps=settings.pop("steps"), execution=settings)


def run_grid(
    configs: list[TrainConfig], out: Path, cpus_per_trial: int, address: str | None
) -> dict[str, dict]:
    """Run every trial not finished yet; return each trial's summary or error.

    An abandoned trial (the authors' restart rule) is replaced by its cell's next seed, as
    the authors restarted such runs; a cell that abandons more seeds than it asked for gives
    up (its encoder does not learn): ``"CELL (cell)"``, status "failed", ``cell`` True. An
    abandoned trial stays abandoned whatever the rule of a rerun.
    """
    import ray

    results: dict[str, dict] = {}
    pending: dict = {}
    seeds: dict[str, list[int]] = {}  # each cell's seeds asked for
    for config in configs:
        seeds.setdefault(config.cell, []).append(config.seed)
    next_seed = {cell: max(cell_seeds) + 1 for cell, cell_seeds in seeds.items()}
    abandoned = dict.fromkeys(seeds, 0)  # seeds abandoned so far, per cell
    given_up: set[str] = set()

    def report(name: str, result: dict) -> None:
        results[name] = result
        trials = len(configs) + sum(abandoned.values())  # a replacement seed is one more
        print(f"[{len(results)} of {trials}] {name}: {_describe(result)}", flush=True)

    def replace(config: TrainConfig) -> None:
        cell = config.cell
        if cell in given_up:
            return
        abandoned[cell] += 1
        if abandoned[cell] > len(seeds[cell]):
            given_up.add(cell)
            error = (
                f"{abandoned[cell]} seeds abandoned by the restart rule, more than the "
                f"{len(seeds[cell])} asked for: the encoder does not learn here"
            )
            report(f"{cell} (cell)", {"status": Status.FAILED, "error": error, "cell": True})
            return
        seed = next_seed[cell]
        next_seed[cell] += 1  # before submitting: an abandoned seed there is replaced at once
        submit(config.replace(seed=seed))

    def submit(config: TrainConfig) -> None:
        run_dir = out / config.name
        try:
            state = trial_state(run_dir, config.steps)
            run = RunFolder(run_dir) if state in (Status.FINISHED, Status.ABANDONED) else None
            record = run.abandoned if state == Status.ABANDONED else None
        except (ValueError, FileNotFoundError) as error:  # an unreadable run folder
            report(config.name, {"status": Status.FAILED, "error": str(error)})
            return
        if run is None:
            pending[remote.remote(config.to_json(), str(run_dir))] = config
        elif other_settings(run.config, config):
            error = f"{run_dir} was run with other settings; remove it or use another --out"
            report(config.name, {"status": Status.FAILED, "error": error})
        elif state == Status.FINISHED:
            report(config.name, {"status": "skipped (finished)"})
        else:
            report(
                config.name,
                {"status": Status.ABANDONED, "steps": record["step"], "abandoned": record},
            )
            replace(config)

    if not sys.stdout.isatty():  # Ray's driver colours its workers' lines unless told not to
        os.environ.setdefault("RAY_COLOR_PREFIX", "0")
    if address:
        ray.init(address=address)
    else:
        # "local": a new Ray of its own; with no address, ray.init joins a cluster that
        # `ray start` left on this machine (and refuses num_cpus).
        ray.init(
            address="local",
            num_cpus=os.cpu_count(),
            include_dashboard=False,
            configure_logging=False,
        )
    try:
        remote = ray.remote(num_cpus=cpus_per_trial)(run_trial)
        for config in configs:
            submit(config)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            config = pending.pop(done[0])
            try:
                result = ray.get(done[0])
            except Exception as error:  # a failed trial must not stop the others
                result = {"status": Status.FAILED, "error": f"{type(error).__name__}: {error}"}
                traceback.print_exception(error, file=sys.stderr)
            report(config.name, result)
            if result.get("status") == Status.ABANDONED:
                replace(config)
    finally:
        ray.shutdown()
    return results


def _describe(result: dict) -> str:
    if result.get("status") == Status.FAILED:
        return f"FAILED {result['error']}"
    if result.get("status") == Status.ABANDONED:
        reason = result["abandoned"]["reason"]
        return f"abandoned at step {result['steps']:,}: {reason}"
    if result.get("eval_return") is None:
        return result["status"]
    return (
        f"{result['status']} at step {result['steps']}, eval return "
        f"{result['eval_return']:.1f}, {result['steps_per_s']:.0f} steps/s"
    )


def _seeds(text: str) -> range:
    """``5``: seeds 0 .. 4; ``1-4``: seeds 1 .. 4."""
    first, dash, last = text.partition("-")
    try:
        seeds = range(int(first), int(last) + 1) if dash else range(int(first))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected N or FIRST-LAST") from None
    if not seeds:
        raise argparse.ArgumentTypeError(f"{text!r} names no seed")
    return seeds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--grid", choices=sorted(GRIDS), help="a named grid of the paper")
    parser.add_argument("--env", help="a registered task or a task file, with --models")
    parser.add_argument("--models", help="comma-separated, e.g. cnn-gn,gn")
    parser.add_argument("--preset", choices=TRAIN_PRESETS, default="table1", help="with --models")
    parser.add_argument(
        "--seeds", type=_seeds, default=range(5), help="N (seeds 0 .. N-1) or FIRST-LAST"
    )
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
            variants = GRIDS[args.grid]
        else:
            if not (args.env and args.models):
                raise ValueError("give --grid, or --env and --models")
            variants = [
                {"env": args.env, "model": m.strip(), "preset": args.preset}
                for m in args.models.split(",")
            ]
        settings = parse_settings(args.set)
        settings = {
            "workers": args.cpus_per_trial,
            **settings,
        }
        if settings.get("init_from") is not None:  # as the folder it names, from any worker
            settings["init_from"] = str(Path(settings["init_from"]).resolve())
        configs = trials(variants, args.seeds, args.steps, **settings)
        for config in configs:  # before Ray starts or a folder is made, as training.train does
            if config.init_from is not None:
                init_source(config)
    except (ValueError, FileNotFoundError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    results = run_grid(configs, args.out, args.cpus_per_trial, args.address)
    failed = [
        n for n, r in results.items() if r.get("status") == Status.FAILED and not r.get("cell")
    ]
    given_up = [n for n, r in results.items() if r.get("cell")]
    dropped = [n for n, r in results.items() if r.get("status") == Status.ABANDONED]
    trials_run = len(results) - len(given_up) - len(dropped)
    print(f"{trials_run - len(failed)} of {trials_run} trials done; results in {args.out}")
    if dropped:
        print(f"abandoned by the restart rule (the next seeds ran instead): {', '.join(dropped)}")
    if given_up:
        cells = ", ".join(n.removesuffix(" (cell)") for n in given_up)
        print(f"given up: {cells} (more abandoned seeds than asked for)", file=sys.stderr)
    if failed:
        print(f"failed: {', '.join(failed)} (rerun to retry them)", file=sys.stderr)
    return 1 if failed or given_up else 0


if __name__ == "__main__":
    sys.exit(main())
