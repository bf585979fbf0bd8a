"""Copy the records of finished trials into a results folder for git: never checkpoints.

    python -m training.export_results GRID_DIR docs/results/table1/runs [--all]

For every run folder under GRID_DIR (finished and abandoned ones; ``--all`` also unfinished
ones, marked by their last step): config.json, eval.csv, abandoned.json (if the restart rule
abandoned it), the monitor CSVs and ``scalars.csv``, the TensorBoard
scalars (encoder loss, entropy, value loss, learning rate, evaluation...) as one long table
(tag, step, value).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import pandas as pd

from training.run import ABANDONED, CONFIG, RunFolder, write_text_atomic


def scalars(run: RunFolder) -> pd.DataFrame:
    """Every TensorBoard scalar of the run, in step order."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    frames = []
    for events in sorted(run.tensorboard.glob("events.*")):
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


def export(run: RunFolder, out: Path) -> None:
    """Copy the run's records to ``out``; a symbolic link among them (which could point
    anywhere) is a ValueError, before anything is written."""
    names = [CONFIG, *(n for n in (run.eval_log.name, ABANDONED) if (run.path / n).exists())]
    names += [f"monitor/{p.name}" for p in sorted((run.path / "monitor").glob("*.monitor.csv"))]
    for name in names:
        if (run.path / name).is_symlink() or not (run.path / name).is_file():
            raise ValueError(f"{run.path / name} is not a plain file: not exported")
    for name in names:
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(run.path / name, out / name)
    write_text_atomic(out / "scalars.csv", scalars(run).to_csv(index=False))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m training.export_results", description=__doc__.splitlines()[0]
    )
    parser.add_argument("grid_dir", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--all", action="store_true", help="unfinished runs too")
    args = parser.parse_args(argv)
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
            export(run, args.out / config.parent.relative_to(args.grid_dir))
        except ValueError as error:
            print(f"skipped {config.parent}: {error}", file=sys.stderr)
            continue
        exported += 1
    print(f"exported {exported} runs to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
