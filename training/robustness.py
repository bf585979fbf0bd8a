"""How far visual shifts drop a trained image policy: each shift of ``diagrams.shifts``, in
closed loop on the same targets.

    python -m training.robustness RUN_DIR [--episodes 50] [--shifts none,darker,...]
        [--model best] [--seed 0] [--against OTHER_RUN_OR_CSV]

Writes into RUN_DIR ``robustness.csv`` and ``robustness.md`` (per shift: success, mean return,
the encoder's error) and ``robustness.png`` (the policy's first view under each shift). A shift
that changes nothing of the run's scene (``sun`` where the scene has its sun already) is left
out and named. It works on any image model, trained with randomisation or without.

With ``--against``, robustness.md also compares each shift's success with another model's
(its run folder's robustness.csv, or such a file), made on the same episodes and seed: the
difference with its 95 % interval (Newcombe's, ``training.results.stats``), and a verdict:
*helps* where the interval lies above 0, *hurts* below, *no clear difference* otherwise.

robustness.csv is rewritten after each shift; a rerun keeps the rows of that file that were
made with the same model (file and step), episodes and seed, and runs only the other shifts
(an evaluation is deterministic: it would repeat them exactly).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from diagrams.shifts import SHIFTS, Shift, changes_the_scene, shift
from training.evaluate import evaluate
from training.files import atomic_path, earlier_rows, made_with, read_table, write_text_atomic
from training.learning.checkpoints import model_path, model_step
from training.results.stats import difference_interval
from training.runs.folder import RunFolder

PROG = "python -m training.robustness"


def first_views(task, shifts: list[Shift], seed: int) -> list[np.ndarray]:
    """The policy's grey view of the first episode's start under each shift."""
    import diagrams
    from diagrams.task import sample_target

    target = sample_target(task, np.random.default_rng(seed))  # evaluate's first target
    views = []
    for change in shifts:
        env = diagrams.ReachEnv(config=change.scene(task), camera=True)
        observation, _ = env.reset(seed=seed, options={"target": tuple(target)})
        views.append(change.image(observation["image"][0], np.random.default_rng(seed)))
        env.close()
    return views


def picture(views: list[np.ndarray], names: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    columns = min(len(views), 6)
    rows = -(-len(views) // columns)
    figure, axes = plt.subplots(rows, columns, figsize=(2.0 * columns, 2.2 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, view, name in zip(axes.flat, views, names, strict=False):
        ax.imshow(view, cmap="gray", vmin=0, vmax=255)
        ax.set_title(name, fontsize=9)
    figure.tight_layout()
    with atomic_path(path) as tmp:
        figure.savefig(tmp, dpi=120, format="png")
    plt.close(figure)


def markdown(table: pd.DataFrame, run: Path, episodes: int, skipped: list[str]) -> str:
    lines = [
        f"Visual shifts, {run.name}: {episodes} episodes each, the same targets "
        "(`python -m training.robustness`; the shifts: `diagrams/shifts.py`).",
        "",
        "| shift | what changes | success | mean return | encoder error (m) |",
        "|---|---|---|---|---|",
    ]
    for row in table.itertuples():
        lines.append(
            f"| {row.shift} | {row.description} | {row.success_rate:.0%} | "
            f"{row.mean_return:.1f} | {row.encoder_error_m:.3f} |"
        )
    if skipped:
        lines += ["", "Left out, as they change nothing of this scene: " + ", ".join(skipped) + "."]
    return "\n".join(lines) + "\n"


def read_baseline(other: Path) -> tuple[Path, pd.DataFrame]:
    """The robustness table of ``other`` (a run folder or the CSV), by shift."""
    path = other / "robustness.csv" if other.is_dir() else other
    if not path.is_file():
        raise FileNotFoundError(f"--against: no robustness table at {path}")
    table = read_table(path)
    missing = {"shift", "success_rate", "episodes", "seed"} - set(table.columns)
    if missing:
        raise ValueError(f"--against {path}: not a robustness table (no {', '.join(missing)})")
    if not table["shift"].is_unique:
        raise ValueError(f"--against {path}: a shift has more than one row")
    numbers = table[["success_rate", "episodes", "seed"]].apply(pd.to_numeric, errors="coerce")
    if numbers.isna().any().any() or not numbers["success_rate"].between(0, 1).all():
        raise ValueError(
            f"--against {path}: success_rate, episodes and seed must be numbers "
            "(a success rate from 0 to 1)"
        )
    return path, table.assign(**numbers).set_index("shift")


def against(table: pd.DataFrame, path: Path, baseline: pd.DataFrame) -> pd.DataFrame:
    """Each shift of ``table`` that ``baseline`` (read from ``path``) has too, with both
    success rates, their difference's 95 % interval and the verdict."""
    rows = []
    for row in table.to_dict("records"):
        if row["shift"] not in baseline.index:
            continue
        base = baseline.loc[row["shift"]]
        for key in ("episodes", "seed"):
            if int(base[key]) != int(row[key]):
                raise ValueError(
                    f"--against {path}: shift {row['shift']!r} was run with {key} "
                    f"{int(base[key])}, this one with {int(row[key])}: not the same targets"
                )
        n = int(row["episodes"])
        counts = (round(row["success_rate"] * n), n), (round(base["success_rate"] * n), n)
        low, high = difference_interval(*counts)
        verdict = "helps" if low > 0 else "hurts" if high < 0 else "no clear difference"
        rows.append(
            {
                "shift": row["shift"],
                "success_rate": row["success_rate"],
                "other_success_rate": float(base["success_rate"]),
                "low": low,
                "high": high,
                "verdict": verdict,
            }
        )
    if not rows:
        raise ValueError(f"--against {path}: it has none of these shifts")
    return pd.DataFrame(rows)


def comparison_markdown(table: pd.DataFrame, other: Path) -> str:
    lines = [
        f"Against {other} (the same episodes and seed): the difference of the success rates, "
        "this model's less the other's, with its 95 % interval (Newcombe's hybrid score).",
        "",
        "| shift | success | other's | difference [95 % interval] | verdict |",
        "|---|---|---|---|---|",
    ]
    for row in table.itertuples():
        difference = row.success_rate - row.other_success_rate
        lines.append(
            f"| {row.shift} | {row.success_rate:.0%} | {row.other_success_rate:.0%} | "
            f"{difference:+.0%} [{row.low:+.0%}, {row.high:+.0%}] | {row.verdict} |"
        )
    means = table[["success_rate", "other_success_rate"]].mean()
    lines += [
        "",
        f"Mean success over these {len(table)} shifts: {means.iloc[0]:.0%} against "
        f"{means.iloc[1]:.0%}.",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--episodes", type=int, default=50, help="episodes under each shift")
    parser.add_argument(
        "--shifts",
        default=",".join(SHIFTS),
        help="comma-separated names (default: all)%(default).0s",
    )
    parser.add_argument("--model", default="best", help="best, final, latest or a step")
    parser.add_argument("--seed", type=int, default=0, help="seeds the episodes' targets")
    parser.add_argument(
        "--against", type=Path, metavar="OTHER",
        help="compare with another model's robustness.csv (its run folder or the file; "
        "default: none)%(default).0s",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    try:
        shifts = [shift(name.strip()) for name in args.shifts.split(",")]
        baseline = read_baseline(args.against) if args.against is not None else None
        run = RunFolder(args.run_dir)
        task = run.config.task
        kept = [s for s in shifts if s.name == "none" or changes_the_scene(s, task)]
        skipped = [s.name for s in shifts if s not in kept]
        path = model_path(run, args.model)
        same = {"episodes": args.episodes, "seed": args.seed, "model": str(path)}
        same["step"] = model_step(path)
        done = earlier_rows(run.path / "robustness.csv", ("shift",), tuple(same))
        rows = []
        for change in kept:
            row = done.get((change.name,))
            if row is not None and made_with(row, same):
                print(
                    f"shift {change.name!r}: kept from robustness.csv (same model, episodes, seed)"
                )
                rows.append(row)
                continue
            print(f"shift {change.name!r}: {change.description}", flush=True)
            summary = evaluate(
                run.path, args.episodes, args.model, args.seed, progress=False, shift=change
            )
            rows.append(
                {
                    "shift": change.name,
                    "description": change.description,
                    "success_rate": summary["success_rate"],
                    "mean_return": summary["mean_return"],
                    "std_return": summary["std_return"],
                    "encoder_error_m": summary.get("encoder_error_m", float("nan")),
                    **same,
                }
            )
            write_text_atomic(run.path / "robustness.csv", pd.DataFrame(rows).to_csv(index=False))
        table = pd.DataFrame(rows)
        compared = against(table, *baseline) if baseline is not None else None
        picture(
            first_views(task, kept, args.seed), [s.name for s in kept], run.path / "robustness.png"
        )
    except (ValueError, FileNotFoundError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    write_text_atomic(run.path / "robustness.csv", table.to_csv(index=False))
    text = markdown(table, run.path, args.episodes, skipped)
    if compared is not None:
        text += "\n" + comparison_markdown(compared, baseline[0])
    write_text_atomic(run.path / "robustness.md", text)
    print(text)
    print(f"wrote {run.path}/robustness.csv, robustness.md, robustness.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
