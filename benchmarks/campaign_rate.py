"""A campaign's aggregate training rate, from its run folders' monitor logs: what lanes really give.

    python benchmarks/campaign_rate.py OUT_DIR [--since MINUTES] [--until MINUTES]

For every run folder under OUT_DIR, the env steps of the training episodes that ended in a
wall-clock window (SB3's monitor CSVs: each episode's length and end time), over the window's
length: evaluations, checkpoints and encoder fits are inside the window, so they count as time,
as they do for a campaign. The window is the last ``--since`` minutes (default 30) up to
``--until`` minutes ago (default 0). Prints a Markdown table, one row per run and the sum.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import pandas as pd


def episodes(run: Path) -> pd.DataFrame:
    """Every training episode of a run folder: its length ``l`` and its wall-clock end ``end``."""
    frames = []
    for path in sorted((run / "monitor").glob("*.monitor.csv")):
        with open(path) as f:
            start = json.loads(f.readline().removeprefix("#"))["t_start"]
            frame = pd.read_csv(f)
        frames.append(pd.DataFrame({"l": frame["l"], "end": start + frame["t"]}))
    return pd.concat(frames) if frames else pd.DataFrame(columns=["l", "end"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the campaign's output folder")
    parser.add_argument("--since", type=float, default=30.0, help="window start, minutes ago")
    parser.add_argument("--until", type=float, default=0.0, help="window end, minutes ago")
    args = parser.parse_args(argv)
    if not args.since > args.until >= 0:
        parser.error("--since must be more minutes ago than --until")
    now = time.time()
    low, high = now - 60 * args.since, now - 60 * args.until
    print("| run | steps in the window | steps/s |\n|---|---|---|")
    total = 0
    for config in sorted(args.out.rglob("config.json")):
        run = config.parent
        table = episodes(run)
        steps = int(table.loc[(table["end"] > low) & (table["end"] <= high), "l"].sum())
        if steps:
            print(f"| {run.name} | {steps:,} | {steps / (high - low):.1f} |")
            total += steps
    print(f"| all, over {high - low:.0f} s | {total:,} | {total / (high - low):.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
