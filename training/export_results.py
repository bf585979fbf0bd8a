"""Copy the records of finished trials into a results folder for git: never checkpoints.

    python -m training.export_results GRID_DIR docs/results/table1/runs [--all] [--models]

For every run folder under GRID_DIR (finished and abandoned ones; ``--all`` also unfinished
ones, marked by their last step): config.json, eval.csv, abandoned.json (if the restart rule
abandoned it), the monitor CSVs and ``scalars.csv``, the TensorBoard
scalars (encoder loss, entropy, value loss, learning rate, evaluation...) as one long table
(tag, step, value). ``--models`` adds best_model.zip and final_model.zip without the
optimisers' states (about 5 MB each for an image model): ``training.evaluate`` reads them from
the exported folder (``--model best|final``), e.g. for a demo video. Every file is written
atomically, and never through a symbolic link in the destination (a git work tree, where a
pulled commit can carry one).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import pandas as pd

from training.files import atomic_path, check_plain_file, write_text_atomic
from training.runs.folder import ABANDONED, CONFIG, RunFolder

SCALARS = "scalars.csv"  # the TensorBoard scalars as one table
MAX_EVENTS_BYTES = 2**28  # a run's TensorBoard file: about 100 kB at 400k steps


def scalars(run: RunFolder) -> pd.DataFrame:
    """Every TensorBoard scalar of the run, in step order."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    frames = []
    for events in sorted(run.tensorboard.glob("events.*")):
        check_plain_file(events, MAX_EVENTS_BYTES)  # not a FIFO, a device or GiBs
        accumulator = EventAccumulator(str(events), size_guidance={"scalars": 0})
        accumulator.Reload()
        for tag in accumulator.Tags()["scalars"]:
            values = accumulator.Scalars(tag)
            frames.append(
                pd.DataFrame(
                    {
                        "tag": tag,
                        "step": [v.step for v in values],
                        "value": [v.value for v in values],
                    }
                )
            )
    if not frames:
        return pd.DataFrame(columns=["tag", "step", "value"])
    return (
        pd.concat(frames).drop_duplicates(["tag", "step"], keep="last").sort_values(["tag", "step"])
    )


def export(run: RunFolder, out: Path, models: bool = False) -> None:
    """Copy the run's records (and its best and final models without optimiser states) to
    ``out``; a symbolic link among them or on the way to ``out``'s files (either could point
    anywhere) is a ValueError, before anything is written."""
    names = [CONFIG, *(n for n in (run.eval_log.name, ABANDONED) if (run.path / n).exists())]
    names += [str(p.relative_to(run.path)) for p in run.monitor_files()]
    # A run copied back from the results has its scalars.csv and no TensorBoard events.
    copied_back = not any(run.tensorboard.glob("events.*")) and (run.path / SCALARS).exists()
    if copied_back:
        names.append(SCALARS)
    zips = [p.name for p in (run.best_model, run.final_model) if models and p.exists()]
    for name in names + zips:
        if (run.path / name).is_symlink() or not (run.path / name).is_file():
            raise ValueError(f"{run.path / name} is not a plain file: not exported")
    _check_destination(out, [*names, *zips, SCALARS])
    for name in names:
        with atomic_path(out / name) as tmp:
            shutil.copyfile(run.path / name, tmp)
    if not copied_back:
        write_text_atomic(out / SCALARS, scalars(run).to_csv(index=False))
    if zips:
        from training.learning.checkpoints import save_policy_only

        for name in zips:
            save_policy_only(run.path / name, out / name)


def _check_destination(out: Path, names: list[str]) -> None:
    """Raise a ValueError if ``out``, a file ``out / name`` or a folder on the way is a link."""
    for name in names:
        path = out
        for part in ("", *Path(name).parts):
            path = path / part
            if path.is_symlink():
                raise ValueError(f"{path} is a symbolic link: refusing to write through it")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m training.export_results", description=__doc__.splitlines()[0]
    )
    parser.add_argument("grid_dir", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--all", action="store_true", help="unfinished runs too")
    parser.add_argument(
        "--models",
        action="store_true",
        help="best_model.zip and final_model.zip too, without optimiser states",
    )
    args = parser.parse_args(argv)
    if not args.grid_dir.is_dir():
        print(f"error: {args.grid_dir} does not exist", file=sys.stderr)
        return 2
    exported = 0
    for config in sorted(args.grid_dir.rglob(CONFIG)):
        try:
            run = RunFolder(config.parent)
            abandoned = run.abandoned is not None
        except (ValueError, FileNotFoundError) as error:
            print(f"skipped {config.parent}: {error}", file=sys.stderr)
            continue
        if not (run.finished or abandoned or args.all):
            continue
        try:
            export(run, args.out / config.parent.relative_to(args.grid_dir), args.models)
        except ValueError as error:
            print(f"skipped {config.parent}: {error}", file=sys.stderr)
            continue
        exported += 1
    print(f"exported {exported} runs to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
