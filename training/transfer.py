"""Transfer across arms: each run's model on each arm, and the verdict rules of
docs/results/transfer/README.md applied to the results.

    python -m training.transfer RUN [RUN ...] --arms planar,planar3,planar4 --out TABLE.csv
        [--episodes 100] [--model best] [--seed 0]

Writes TABLE.csv (a row per run and arm: the success rate with its 95 % Wilson interval, the
return and the episode length; a model sized by the joint count runs on its own arm only),
TABLE.md (the verdicts) and, for each arm the runs trained on, their training evaluations there
against steps per cell (TABLE_curves_ARM_return and _success, .png and .svg). TABLE.csv is
rewritten after each evaluation; a rerun keeps its rows made with the same model file, step,
episodes and seed.

The rules, per cell (the runs of one model trained on the same arms, from scratch or from the
same source), over its seeds, with 95 % t-intervals (ddof = 1), at least three seeds a verdict:
- transfer to an arm the cell never trained on (nor, fine-tuned, its source): *transfers* if
  the mean zero-shot success is at least half the mean success on the cell's own arms and the
  interval's lower bound is above 10 %; *partial* if the lower bound is above 10 %; *fails*
  otherwise;
- a cell trained on several arms against one trained on one of them, on an arm neither saw:
  the difference of the means with a 95 % Welch interval: *N arms help* above 0, *hurt*
  below, *no difference shown* otherwise;
- fine-tuned against from scratch on an arm: each run's steps to the task's report threshold
  (its eval.csv; a run that never reaches it counts as its budget): *fine-tuning saves steps* if
  every fine-tuned seed reaches it before the fastest seed from scratch.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from training.files import earlier_rows, made_with, write_text_atomic
from training.results.curves import plot_arm_curves
from training.results.runs import Run, read_run
from training.results.stats import (
    ALPHA,
    MIN_SEEDS,
    seeds_text,
    steps_to_threshold,
    t_interval,
    wilson_interval,
)
from training.runs.folder import RunFolder

PROG = "python -m training.transfer"
MOVES = 0.10  # the success of an arm that hardly moves: an untrained policy scores less
SAME = ("model_file", "model_step", "episodes", "eval_seed")  # what a kept row must match


def cell_of(run: RunFolder) -> tuple[str, str, str]:
    """(trained on, model, start): the runs of one cell differ by their seed only."""
    config = run.config
    start = "scratch"
    source = _source(run)
    if source is not None:
        try:
            start = f"fine-tuned from {RunFolder(source).config.arms}"
        except (OSError, ValueError):  # the source folder is gone: its name says what it was
            start = f"fine-tuned from {source.name}"
    return config.arms, config.model, start


def seen_arms(run: RunFolder) -> set[str]:
    """The arms a run's policy was trained on: its own and, fine-tuned, its source's."""
    arms = set(run.config.arms.split("+"))
    source = _source(run)
    if source is not None:
        try:
            arms |= seen_arms(RunFolder(source))
        except (OSError, ValueError):  # the source folder is gone: only the run's own are known
            pass
    return arms


def _source(run: RunFolder) -> Path | None:
    """The folder a fine-tuned run started from (None from scratch): where its config names
    it, or beside the run (a grid copied elsewhere keeps its source beside it, as it was)."""
    if run.config.init_from is None:
        return None
    source = Path(run.config.init_from)
    return source if source.exists() else run.path.parent / source.name


def evaluations(runs: list[Path], arms: list[str], episodes: int, which: str, seed: int, out: Path):
    """Evaluate every run on every arm it can act on; rows, written to ``out`` as they come."""
    from diagrams.config import task_config
    from models import variant
    from training.evaluate import evaluate
    from training.learning.checkpoints import model_path, model_step

    names = {arm: task_config(arm).name for arm in arms}  # a task file's path: its task's name
    if len(set(names.values())) < len(arms):
        raise ValueError(f"--arms names a task twice: {', '.join(names.values())}")
    kept = earlier_rows(out, ("run", "arm"), SAME)
    rows = []
    for path in runs:
        run = RunFolder(path)
        config = run.config
        seen = seen_arms(run)
        file = model_path(run, which)
        own = {"model_file": str(file), "model_step": model_step(file), "episodes": episodes,
               "eval_seed": seed}  # fmt: skip
        cell = dict(zip(("trained_on", "model", "start"), cell_of(run), strict=True))
        any_arm = variant(config.model).any_arm
        for arm in arms:
            zero_shot = names[arm] not in seen
            if zero_shot and not any_arm:
                continue  # sized by the joint count: its own arm only
            row = kept.get((run.path.name, names[arm]))
            if row is not None and made_with(row, own):
                print(f"{run.path.name} on {names[arm]}: kept from {out.name}")
                rows.append({**row, "zero_shot": zero_shot})  # of the run, not the evaluation
                continue
            print(f"{run.path.name} on {names[arm]}", flush=True)
            summary = evaluate(run.path, episodes, which, seed, progress=False, env=arm)
            successes = round(summary["success_rate"] * episodes)
            low, high = wilson_interval(successes, episodes)
            rows.append(
                {
                    "run": run.path.name,
                    **cell,
                    "seed": config.seed,
                    "arm": names[arm],
                    "zero_shot": zero_shot,
                    **own,
                    "success_rate": summary["success_rate"],
                    "wilson_low": low,
                    "wilson_high": high,
                    "mean_return": summary["mean_return"],
                    "std_return": summary["std_return"],
                    "mean_length": summary["mean_length"],
                }
            )
            write_text_atomic(out, pd.DataFrame(rows).to_csv(index=False))
    table = pd.DataFrame(rows)
    if len(table):  # kept rows too, as this run sees them (and without the rows of runs left out)
        write_text_atomic(out, table.to_csv(index=False))
    return table


def transfer_verdicts(table: pd.DataFrame) -> pd.DataFrame:
    """The transfer rule for each cell on each arm it never trained on."""
    rows = []
    for (trained_on, model, start), cell in table.groupby(["trained_on", "model", "start"]):
        own = cell[~cell["zero_shot"]].groupby("seed")["success_rate"].mean()
        for arm, shots in cell[cell["zero_shot"]].groupby("arm"):
            shot = shots.set_index("seed")["success_rate"]
            seeds = shot.index.intersection(own.index)
            zero, trained = shot[seeds].to_numpy(), own[seeds].to_numpy()
            low, high = t_interval(zero)
            if len(seeds) < MIN_SEEDS:
                verdict = f"inconclusive ({seeds_text(len(seeds))})"
            elif low > MOVES:
                verdict = "transfers" if zero.mean() >= trained.mean() / 2 else "partial"
            else:
                verdict = "fails"
            rows.append(
                {
                    "trained_on": trained_on,
                    "model": model,
                    "start": start,
                    "arm": arm,
                    "seeds": len(seeds),
                    "own_arms": trained.mean() if len(seeds) else np.nan,
                    "zero_shot": zero.mean() if len(seeds) else np.nan,
                    "low": low,
                    "high": high,
                    "verdict": verdict,
                }
            )
    return pd.DataFrame(rows)


def more_arms_verdicts(table: pd.DataFrame) -> pd.DataFrame:
    """Each cell trained on several arms against each cell of the same model and start trained
    on one of them, on every arm neither trained on."""
    shots = table[table["zero_shot"]]
    cells = shots.groupby(["trained_on", "model", "start"])
    rows = []
    for (many, model, start), wide in cells:
        for (one, other_model, other_start), narrow in cells:
            if (other_model, other_start) != (model, start) or "+" in one:
                continue
            if one == many or one not in many.split("+"):
                continue
            for arm in sorted(set(wide["arm"]) & set(narrow["arm"])):
                a = wide.loc[wide["arm"] == arm, "success_rate"].to_numpy()
                b = narrow.loc[narrow["arm"] == arm, "success_rate"].to_numpy()
                low = high = np.nan
                if min(len(a), len(b)) < MIN_SEEDS:
                    verdict = f"inconclusive ({seeds_text(min(len(a), len(b)))})"
                else:
                    test = stats.ttest_ind(a, b, equal_var=False)
                    low, high = test.confidence_interval(1 - ALPHA)
                    arms = f"{many.count('+') + 1} arms"
                    verdict = (
                        f"{arms} help" if low > 0 else f"{arms} hurt" if high < 0 else
                        "no difference shown"
                    )  # fmt: skip
                rows.append(
                    {
                        "model": model,
                        "start": start,
                        "arm": arm,
                        "many": many,
                        "one": one,
                        "difference": a.mean() - b.mean(),
                        "low": float(low),
                        "high": float(high),
                        "verdict": verdict,
                    }
                )
    return pd.DataFrame(rows)


def steps_to_reach(runs: list[Path]) -> pd.DataFrame:
    """Each one-arm run's cell, seed, budget and steps to its task's report threshold (the
    first evaluation at or above it in its eval.csv; NaN if none is)."""
    reach = []
    for path in runs:
        run = RunFolder(path)
        config = run.config
        if config.more_tasks or config.task.report_threshold is None:
            continue  # several arms, or a task without a threshold
        curve = pd.DataFrame(run.eval_rows())
        steps = steps_to_threshold(curve, config.task.report_threshold)
        trained_on, model, start = cell_of(run)
        reach.append((trained_on, model, start, config.seed, steps, config.steps))
    return pd.DataFrame(reach, columns=["arm", "model", "start", "seed", "steps", "budget"])


def fine_tuning_verdicts(table: pd.DataFrame) -> pd.DataFrame:
    """Each arm's fine-tuned cells against its cell from scratch (the same model), from
    ``steps_to_reach``'s table: a run that never reaches the threshold counts as its budget."""
    rows = []
    for (arm, model), group in table.groupby(["arm", "model"]):
        scratch = group[group["start"] == "scratch"]
        for start, tuned in group[group["start"] != "scratch"].groupby("start"):
            tuned_steps = tuned["steps"].fillna(tuned["budget"])
            scratch_steps = scratch["steps"].fillna(scratch["budget"])
            seeds = min(len(tuned), len(scratch))
            if seeds < MIN_SEEDS:
                verdict = f"inconclusive ({seeds_text(seeds)})"
            elif (tuned_steps < scratch_steps.min()).all():
                verdict = "fine-tuning saves steps"
            else:
                verdict = "no saving shown"
            rows.append(
                {
                    "arm": arm,
                    "model": model,
                    "start": start,
                    "fine_tuned_steps": " ".join(f"{s:,.0f}" for s in tuned_steps),
                    "scratch_steps": " ".join(f"{s:,.0f}" for s in scratch_steps),
                    "verdict": verdict,
                }
            )
    return pd.DataFrame(rows)


def cell_runs(runs: list[Path]) -> list[Run]:
    """Each run's training evaluations on each arm it trained on, labelled by its cell."""
    labelled = []
    for path in runs:
        folder = RunFolder(path)
        trained_on, model, start = cell_of(folder)
        label = f"{model} on {trained_on}" + ("" if start == "scratch" else f", {start}")
        try:
            arm_runs = read_run(folder)
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from error
        labelled += [dataclasses.replace(run, label=label) for run in arm_runs]
    return labelled


def markdown(table: pd.DataFrame, runs: list[Path]) -> str:
    """The success table and the three rules' verdicts (``training.transfer``'s docstring)."""
    cell = ["trained_on", "model", "start"]
    success = table.pivot_table(index=cell, columns="arm", values="success_rate", aggfunc="mean")
    arms = list(success.columns)
    success.insert(0, "seeds", table.groupby(cell)["seed"].nunique())
    parts = [
        "Success on each arm, the mean over the cell's seeds, "
        f"{int(table['episodes'].iloc[0])} episodes on each arm (`{PROG}`).",
        "",
        _percent(success.reset_index(), arms).to_markdown(index=False),
    ]
    rates = ["own_arms", "zero_shot", "difference", "low", "high"]
    for title, verdicts in (
        ("Transfer to an arm never trained on", transfer_verdicts(table)),
        ("More arms against one", more_arms_verdicts(table)),
        ("Fine-tuned against from scratch", fine_tuning_verdicts(steps_to_reach(runs))),
    ):
        parts += ["", f"## {title}", ""]
        shown = _percent(verdicts, rates).to_markdown(index=False) if len(verdicts) else "none"
        parts.append(shown)
    return "\n".join(parts) + "\n"


def _percent(frame: pd.DataFrame, columns: list[str]) -> pd.DataFrame:
    """``frame`` with its rate ``columns`` (those it has) as whole percentages; NaN blank."""
    shown = frame.copy()
    for column in set(columns) & set(frame.columns):
        shown[column] = [f"{v:.0%}" if pd.notna(v) else "" for v in frame[column]]
    return shown


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("runs", type=Path, nargs="+", metavar="RUN")
    parser.add_argument(
        "--arms", required=True, help="comma-separated tasks or task files%(default).0s"
    )
    parser.add_argument(
        "--out", type=Path, required=True, help="the table (.csv); .md beside%(default).0s"
    )
    parser.add_argument("--episodes", type=int, default=100, help="episodes on each arm")
    parser.add_argument("--model", default="best", help="best, final, latest or a step")
    parser.add_argument("--seed", type=int, default=0, help="seeds the episodes' targets")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    if args.out.suffix != ".csv":
        parser.error(f"--out {args.out}: the table is a .csv file")
    arms = [arm.strip() for arm in args.arms.split(",") if arm.strip()]
    try:
        for path in args.runs:
            if not path.is_dir():
                raise FileNotFoundError(f"run folder {path} does not exist")
        curves = cell_runs(args.runs)
        table = evaluations(args.runs, arms, args.episodes, args.model, args.seed, args.out)
        if table.empty:
            raise ValueError(f"none of the runs can act on any of {', '.join(arms)}")
        text = markdown(table, args.runs)
    except (ValueError, FileNotFoundError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    write_text_atomic(args.out.with_suffix(".md"), text)
    figures = plot_arm_curves(curves, args.out.parent / f"{args.out.stem}_curves")
    print(text)
    print(f"wrote {args.out}, {args.out.with_suffix('.md')} and {len(figures)} figures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
