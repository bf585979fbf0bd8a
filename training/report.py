"""The paper's Table 1, learning curves and sample efficiency, from our own run folders.

    python -m training.report RUN_DIR [--out DIR] [--window 100000] [--threshold 200] [--iqm]
        [--images-on iiwa=iiwa-authors-scene]

RUN_DIR holds run folders (any depth) with config.json and eval.csv. Runs are grouped by task
and model (ablations and presets other than ``table1`` in the label) and aggregated over seeds.

Final performance, as the paper's Table 1: each run's mean evaluation return over the
evaluations in the last ``window`` steps of its budget, ``[steps - window, steps]`` (for 1M
steps: 900k, 925k, 950k, 975k, 1M; the evaluation at the end of the last rollout, 1,003,520,
lies past the budget and is left out); the table's value is the mean over seeds. Beside it: the
paper's "+-" (the caption: the standard deviation within each run over that window, averaged
across runs), the standard deviation over seeds (ddof = 1), and the 95 % t-interval of the mean
over seeds. A cell is reproduced when the paper's mean lies inside that interval, over at least
3 seeds (``against_paper``; docs/table1.md). A run that has not reached its budget is reported
over its own last window and marked. The paper's iiwa image cells are our runs on
``iiwa-authors-scene`` (stage 2's scene rule, docs/table1.md); ``--images-on iiwa=iiwa`` takes
those on the tiled scene instead.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from training.files import write_text_atomic
from training.results import paper
from training.results.curves import plot_curves
from training.results.findings import findings
from training.results.runs import abandoned_runs, find_runs
from training.results.tables import (
    abandoned_markdown,
    interquartile_means,
    markdown,
    paper_comparison,
    table,
)


def report(
    root: Path,
    out: Path,
    window: int,
    threshold: float | None,
    iqm: bool,
    scenes: dict[str, str] = paper.IMAGE_SCENES,
) -> pd.DataFrame:
    runs = find_runs(root)
    for task, ours in scenes.items():
        if ours != task and not any(r.env == ours for r in runs):
            print(f"no runs of {ours}: the paper's {task} image cells are pending", file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    summary = table(runs, window, threshold)
    abandoned = abandoned_runs(root)
    write_text_atomic(out / "table1.csv", summary.to_csv(index=False))
    write_text_atomic(out / "abandoned.csv", abandoned.to_csv(index=False))
    write_text_atomic(
        out / "table1.md",
        markdown(summary, window)
        + "\nBeside the paper:\n\n"
        + paper_comparison(summary, scenes)
        + abandoned_markdown(abandoned),
    )
    verdicts = findings(runs, window, scenes)
    write_text_atomic(out / "findings.csv", verdicts.to_csv(index=False))
    write_text_atomic(out / "findings.md", verdicts.to_markdown(index=False) + "\n")
    plot_curves(runs, out, scenes)
    if iqm:
        write_text_atomic(out / "iqm.csv", interquartile_means(runs, window).to_csv(index=False))
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m training.report",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("run_dir", type=Path)
    # "%(default).0s" prints nothing: it keeps the formatter from adding "(default: None)".
    parser.add_argument("--out", type=Path, help="where to write (default: RUN_DIR)%(default).0s")
    parser.add_argument(
        "--window", type=int, default=100_000, help="final-performance window, in env steps"
    )
    parser.add_argument(
        "--threshold",
        type=float,
        help="return for sample efficiency (default: the task's)%(default).0s",
    )
    parser.add_argument("--iqm", action="store_true", help="rliable IQM with bootstrap CIs")
    parser.add_argument(
        "--images-on",
        action="append",
        default=[],
        metavar="TASK=OURS",
        help="our task whose runs stand for a paper task's image cells (default: "
        + ", ".join(f"{k}={v}" for k, v in paper.IMAGE_SCENES.items())
        + ")%(default).0s",
    )
    args = parser.parse_args(argv)
    scenes = dict(paper.IMAGE_SCENES)
    for pair in args.images_on:
        task, _, ours = pair.partition("=")
        if task not in {t for t, _ in paper.TABLE1} or not ours:
            parser.error(f"--images-on {pair}: give PAPER_TASK=OUR_TASK, PAPER_TASK planar or iiwa")
        scenes[task] = ours
    args.out = args.out or args.run_dir
    if not args.run_dir.is_dir():
        print(f"error: {args.run_dir} does not exist", file=sys.stderr)
        return 2
    try:
        summary = report(args.run_dir, args.out, args.window, args.threshold, args.iqm, scenes)
    except (FileNotFoundError, ValueError, RuntimeError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(markdown(summary, args.window))
    print(
        f"wrote {args.out}/table1.md, table1.csv, abandoned.csv, findings.md, findings.csv, "
        "curves_*.png/svg"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
