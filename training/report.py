"""The paper's Table 1, learning curves and sample efficiency, from our own run folders.

    python -m training.report RUN_DIR [--out DIR] [--window 100000] [--threshold 200] [--iqm]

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
over its own last window and marked.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from scipy import stats

from diagrams.config import TaskConfig
from training import paper
from training.config import TrainConfig
from training.files import atomic_path, write_text_atomic
from training.run import CONFIG, RunFolder
from training.trial import TrialKey

MODEL_ORDER = ("cnn-gn", "cnn-mlp", "cnn-mlp-img", "gn", "mlp")
ALPHA = 0.05  # significance level of the findings' tests and intervals
MIN_SEEDS = 3  # fewer seeds than this make a verdict inconclusive


@dataclass(frozen=True)
class Run:
    path: Path
    env: str
    label: str
    seed: int
    budget: int  # the run's steps setting
    threshold: float | None  # the task's report threshold
    curve: pd.DataFrame  # eval.csv's columns: step, mean_return, std_return, success_rate...
    trained: int  # steps trained: the newest checkpoint's, or the last evaluation's
    reference: float  # the scripted reach's mean return on the run's task (its scale)
    eval_episodes: int = 20  # episodes an evaluation

    @property
    def finished(self) -> bool:
        return bool(len(self.curve)) and self.curve["step"].max() >= self.budget


def label_of(config: TrainConfig) -> str:
    """The report's row of a run (``TrainConfig.key``'s label)."""
    return config.key.label


def find_runs(root: Path) -> list[Run]:
    """Every readable run folder under ``root`` but the abandoned ones (``abandoned_runs``);
    unreadable ones are named on stderr, skipped."""
    runs, cells = [], []
    for config_path in sorted(Path(root).rglob(CONFIG)):
        try:
            folder = RunFolder(config_path.parent)
            if folder.abandoned is not None:
                continue
            rows = folder.eval_rows()
        except (ValueError, FileNotFoundError) as error:
            print(f"skipped {config_path.parent}: {error}", file=sys.stderr)
            continue
        if not rows:
            print(f"skipped {config_path.parent}: no evaluations yet", file=sys.stderr)
            continue
        config = folder.config
        cells.append(config.key.cell)
        curve = pd.DataFrame(rows).drop_duplicates("step").sort_values("step")
        runs.append(
            Run(
                folder.path,
                config.task.name,
                label_of(config),
                config.seed,
                config.steps,
                config.task.report_threshold,
                curve,
                max([int(curve["step"].max()), *(step for step, _ in folder.checkpoints()[:1])]),
                _reference(config, folder.path),
                config.eval_episodes,
            )
        )
    if not runs:
        raise FileNotFoundError(f"no run folders with evaluations under {root}")
    return _distinct_labels(runs, cells)


def _distinct_labels(runs: list[Run], cells: list[TrialKey]) -> list[Run]:
    """The runs, where two cells share a task and label (an unregistered task edited between
    runs) with their digest added: seeds of different trials are never averaged together."""
    shared: dict[tuple[str, str], set[TrialKey]] = {}
    for run, cell in zip(runs, cells, strict=True):
        shared.setdefault((run.env, run.label), set()).add(cell)
    return [
        dataclasses.replace(run, label=f"{run.label} #{cell.digest}")
        if len(shared[run.env, run.label]) > 1
        else run
        for run, cell in zip(runs, cells, strict=True)
    ]


def abandoned_runs(root: Path) -> pd.DataFrame:
    """The runs under ``root`` that the restart rule abandoned: one row each, with why."""
    rows = []
    for config_path in sorted(Path(root).rglob(CONFIG)):
        try:
            folder = RunFolder(config_path.parent)
            record = folder.abandoned
        except (ValueError, FileNotFoundError):
            continue  # find_runs names it
        if record is not None:
            config = folder.config
            rows.append(
                {
                    "task": config.task.name,
                    "model": label_of(config),
                    "seed": config.seed,
                    "step": record["step"],
                    "encoder_loss": record["encoder_loss"],
                    "abandon_steps": record["abandon_steps"],
                    "abandon_loss": record["abandon_loss"],
                    "reason": record["reason"],
                    "run": str(folder.path),
                }
            )
    columns = ["task", "model", "seed", "step", "encoder_loss", "abandon_steps", "abandon_loss"]
    columns += ["reason", "run"]
    return pd.DataFrame(rows, columns=columns)


def _reference(config: TrainConfig, path: Path) -> float:
    try:
        return scripted_return(json.dumps(config.task.to_dict(), sort_keys=True))
    except (ValueError, FileNotFoundError, RuntimeError) as error:  # e.g. its SDF is elsewhere
        print(f"no scripted reach for {path}: {error}", file=sys.stderr)
        return float("nan")


@functools.cache
def scripted_return(task_json: str, episodes: int = 100) -> float:
    """The scripted reach's mean return on a task (``diagrams.scripted_reach``): its scale."""
    from diagrams.scripted_reach import reference_score

    return reference_score(TaskConfig.from_dict(json.loads(task_json)), episodes).mean_return


def final_window(curve: pd.DataFrame, window: int, budget: int | None = None) -> pd.DataFrame:
    """The evaluations in ``[end - window, end]`` of what was trained: ``end`` is the budget
    (or the last evaluation, for a run short of it), or the last evaluation where no trained
    one lies in the budget's window (a budget shorter than a rollout trains on to the rollout's
    end). The untrained policy's evaluation at step 0 counts only for a run that has no other."""
    steps = curve["step"]
    end = steps.max() if budget is None else min(budget, steps.max())
    if not ((steps > 0) & (steps >= end - window) & (steps <= end)).any():
        end = steps.max()
    chosen = curve[(steps >= end - window) & (steps <= end)]
    return chosen[chosen["step"] > 0] if (chosen["step"] > 0).any() else chosen


def final_performance(
    curve: pd.DataFrame, window: int, budget: int | None = None
) -> tuple[float, float]:
    """Mean evaluation return and success rate over the last ``window`` steps of one run."""
    last = final_window(curve, window, budget)
    return float(last["mean_return"].mean()), float(last["success_rate"].mean())


def within_run_std(curve: pd.DataFrame, window: int, budget: int | None = None) -> float:
    """The standard deviation of a run's evaluation returns over its final window."""
    return float(final_window(curve, window, budget)["mean_return"].std(ddof=0))


def fresh_target_std(
    curve: pd.DataFrame, window: int, episodes: int, budget: int | None = None
) -> float:
    """The within-run std that evaluations on fresh targets would have, estimated: our
    evaluations see the same targets each time, so add the episodes' spread over an
    evaluation of ``episodes`` episodes: sqrt(within^2 + mean(std_return)^2 / episodes)."""
    last = final_window(curve, window, budget)
    within = last["mean_return"].std(ddof=0)
    return float(np.sqrt(within**2 + last["std_return"].mean() ** 2 / episodes))


def _seeds(n: int) -> str:
    return f"{n} seed" + ("s" if n != 1 else "")


def t_interval(values: np.ndarray) -> tuple[float, float]:
    """The 95 % t-interval of the mean (Student's t, n - 1 degrees of freedom, the spread
    over seeds with ddof = 1); NaN for fewer than two values."""
    if len(values) < 2:
        return float("nan"), float("nan")
    half = stats.t.ppf(1 - ALPHA / 2, len(values) - 1) * stats.sem(values)
    return float(values.mean() - half), float(values.mean() + half)


def against_paper(values: np.ndarray, paper: float) -> str:
    """The verdict rule (docs/table1.md, fixed before stage 2's data): a cell is reproduced
    when the paper's mean lies inside the 95 % t-interval of our mean over at least
    ``MIN_SEEDS`` seeds; under that it is inconclusive."""
    if not len(values):
        return "pending"
    if len(values) < MIN_SEEDS:
        return f"inconclusive ({_seeds(len(values))})"
    low, high = t_interval(values)
    if low <= paper <= high:
        return "reproduced"
    return f"not reproduced ({'higher' if values.mean() > paper else 'lower'} than the paper's)"


def steps_to_threshold(curve: pd.DataFrame, threshold: float) -> float:
    """The first evaluation step whose mean return reaches ``threshold``; NaN if none does."""
    reached = curve[curve["mean_return"] >= threshold]
    return float(reached["step"].iloc[0]) if len(reached) else float("nan")


def _ordered(labels) -> list[str]:
    rank = {m: i for i, m in enumerate(MODEL_ORDER)}
    return sorted(set(labels), key=lambda s: (rank.get(s.split(" ")[0], 99), s))


def table(runs: list[Run], window: int, threshold: float | None) -> pd.DataFrame:
    """One row per (task, model): mean over seeds and the spreads, as in the paper's Table 1."""
    rows = []
    for env in sorted({r.env for r in runs}):
        for label in _ordered(r.label for r in runs if r.env == env):
            group = [r for r in runs if r.env == env and r.label == label]
            limit = threshold if threshold is not None else group[0].threshold
            finals = np.array([final_performance(r.curve, window, r.budget) for r in group])
            within = [within_run_std(r.curve, window, r.budget) for r in group]
            fresh = [fresh_target_std(r.curve, window, r.eval_episodes, r.budget) for r in group]
            reach = np.array(
                [steps_to_threshold(r.curve, limit) for r in group] if limit is not None else []
            )
            reached = reach[~np.isnan(reach)]
            low, high = t_interval(finals[:, 0])
            rows.append(
                {
                    "task": env,
                    "model": label,
                    "seeds": len(group),
                    "finished": sum(r.finished for r in group),
                    "budget": min(r.budget for r in group),
                    "steps": min(r.trained for r in group),
                    "return_mean": finals[:, 0].mean(),
                    "return_within_std": float(np.mean(within)),
                    "return_within_std_fresh_targets": float(np.mean(fresh)),
                    "return_std": _std(finals[:, 0]),
                    "return_ci_low": low,
                    "return_ci_high": high,
                    "success_mean": finals[:, 1].mean(),
                    "success_std": _std(finals[:, 1]),
                    "scripted_reach": group[0].reference,
                    "threshold": limit if limit is not None else np.nan,
                    "steps_to_threshold_mean": reached.mean() if len(reached) else np.nan,
                    "steps_to_threshold_std": _std(reached),
                    "seeds_reaching_threshold": len(reached),
                }
            )
    return pd.DataFrame(rows)


def _std(values: np.ndarray) -> float:
    """The spread over seeds (ddof = 1); NaN under two seeds."""
    return float(np.std(values, ddof=1)) if len(values) > 1 else float("nan")


def _number(value: float, spec: str = ".1f") -> str:
    return "-" if np.isnan(value) else format(value, spec)


def markdown(summary: pd.DataFrame, window: int) -> str:
    lines = [
        f"Final performance: the mean over seeds of each run's mean evaluation return over the "
        f'last {window:,} steps of its budget; "+-" as the paper\'s Table 1 (the within-run '
        "standard deviation over that window, averaged across runs); then the standard "
        "deviation over seeds (ddof = 1) and the 95 % t-interval of the mean over seeds; the "
        "success rate; the steps until the evaluation return first reaches the threshold "
        "(mean +- std over the seeds that did). `finished` counts the seeds that reached their "
        "budget. "
        "`+- fresh targets`: the within-run std that evaluations on fresh targets would have "
        "(ours see the same targets each time), sqrt(within^2 + episode std^2 / episodes), "
        "averaged across runs. "
        "`scripted reach`: the mean return of `diagrams.scripted_reach` on the same task (100 "
        "episodes), a competent reach with no training, for the task's return scale.",
        "",
        "| task | model | seeds (finished) | steps | return +- within-run std "
        "| +- fresh targets | std over seeds | 95 % CI | success | scripted reach | threshold "
        "| steps to threshold |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary.itertuples():
        if row.seeds_reaching_threshold:
            spread = _number(row.steps_to_threshold_std, ",.0f")
            reach = (
                f"{row.steps_to_threshold_mean:,.0f} +- {spread} "
                f"({row.seeds_reaching_threshold}/{row.seeds})"
            )
        else:
            reach = "not reached"
        ci = (
            "-"
            if np.isnan(row.return_ci_low)
            else f"[{row.return_ci_low:.1f}, {row.return_ci_high:.1f}]"
        )
        lines.append(
            f"| {row.task} | {row.model} | {row.seeds} ({row.finished}) | {row.steps:,} | "
            f"{row.return_mean:.1f} +- {row.return_within_std:.1f} | "
            f"{row.return_within_std_fresh_targets:.1f} | {_number(row.return_std)} | "
            f"{ci} | {row.success_mean:.0%} | {row.scripted_reach:.1f} | {row.threshold:g} | "
            f"{reach} |"
        )
    return "\n".join(lines) + "\n"


def abandoned_markdown(abandoned: pd.DataFrame) -> str:
    """The seeds the restart rule abandoned (not in the table: the next seed ran instead)."""
    lines = [
        "\nAbandoned seeds (the authors' restart rule: an encoder loss above the limit after "
        "the update that passes the rule's step, or an encoder whose weights are no longer "
        "finite; the cell's next seed ran instead, and these are not in the table): "
        + ("none." if abandoned.empty else ""),
    ]
    if not abandoned.empty:
        lines += ["", "| task | model | seed | step | encoder loss | limit |", "|" + "---|" * 6]
        lines += [
            f"| {r.task} | {r.model} | {r.seed} | {r.step:,} | {_loss(r.encoder_loss)} | "
            f"{_limit(r)} |"
            for r in abandoned.itertuples()
        ]
    return "\n".join(lines) + "\n"


def _limit(record) -> str:
    """The rule's limit an abandoned record was judged by (none where the encoder diverged)."""
    if record.abandon_loss is None or pd.isna(record.abandon_loss):
        return "none: weights not finite"
    return f"{record.abandon_loss} after {record.abandon_steps:,} steps"


def _loss(value: float | None) -> str:
    return "NaN" if value is None or np.isnan(value) else f"{value:.3f}"


def paper_comparison(summary: pd.DataFrame) -> str:
    """Table 1 beside the paper's: ours (mean +- within-run std) and theirs, per cell."""
    tasks = [t for t in ("planar", "iiwa") if t in set(summary.task)]
    lines = ["| task | " + " | ".join(MODEL_ORDER) + " |", "|---|" + "---|" * len(MODEL_ORDER)]
    for task in tasks:
        cells = []
        for model in MODEL_ORDER:
            theirs = "{:.0f} +- {:.1f}".format(*paper.TABLE1[(task, model)])
            row = summary[(summary.task == task) & (summary.model == model)]
            ours = "pending" if row.empty else _cell(row.iloc[0])
            cells.append(f"{ours} (paper {theirs})")
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _cell(row) -> str:
    text = f"**{row.return_mean:.0f} +- {row.return_within_std:.1f}**"
    if row.finished < row.seeds:
        text += f" ({row.seeds - row.finished} of {row.seeds} seeds unfinished)"
    return text + f", {_seeds(row.finished)}" + _short_budget(row.budget)


def _short_budget(budget: int) -> str:
    """A mark for trials of a shorter budget than the paper's 1M steps."""
    return f" (budget {budget:,}, not the paper's 1M)" if budget < paper.BUDGET else ""


def _finals(runs: list[Run], env: str, label: str, window: int) -> np.ndarray:
    """Final returns of the finished seeds of one cell."""
    return np.array(
        [
            final_performance(r.curve, window, r.budget)[0]
            for r in runs
            if r.env == env and r.label == label and r.finished
        ]
    )


def _mean_between(curve: pd.DataFrame, low: int, high: int) -> float:
    return float(curve[(curve["step"] >= low) & (curve["step"] <= high)]["mean_return"].mean())


def _early(runs: list[Run], env: str, label: str, up_to: int) -> np.ndarray:
    """Each seed's mean evaluation return over the evaluations up to ``up_to`` steps."""
    return np.array(
        [
            r.curve[r.curve["step"] <= up_to]["mean_return"].mean()
            for r in runs
            if r.env == env and r.label == label and r.curve["step"].max() >= up_to
        ]
    )


def _compare(a: np.ndarray, b: np.ndarray, claim: str) -> tuple[str, str]:
    """(test, verdict) of a claim about two groups: ``same``, ``less`` (a < b) or ``greater``."""
    if len(a) < MIN_SEEDS or len(b) < MIN_SEEDS:
        if not (len(a) and len(b)):
            return "-", "pending"
        return "-", f"inconclusive (under {MIN_SEEDS} seeds)"
    alternative = "two-sided" if claim == "same" else claim
    p = stats.ttest_ind(a, b, equal_var=False, alternative=alternative).pvalue
    test = f"Welch's t ({alternative}), p = {p:.3f}"
    if claim == "same":
        return test, "reproduced" if p >= ALPHA else "not reproduced"
    return test, "reproduced" if p < ALPHA else "not reproduced"


def findings(runs: list[Run], window: int) -> pd.DataFrame:
    """Each claim of the paper's Section IV (and its Table 1 cells) with our numbers and a
    verdict: reproduced, not reproduced (a band's test on one seed adds "(1 seed)"; a Table 1
    cell's says whether ours is higher or lower), inconclusive or pending."""
    rows = []

    def add(claim: str, ours: str, test: str, verdict: str) -> None:
        rows.append({"claim": claim, "ours": ours, "test": test, "verdict": verdict})

    def describe(values: np.ndarray) -> str:
        return f"{values.mean():.1f} ({_seeds(len(values))})" if len(values) else "-"

    for (task, model), (mean, _) in paper.TABLE1.items():
        ours = _finals(runs, task, model, window)
        low, high = t_interval(ours)
        test = "-" if np.isnan(low) else f"95 % t-interval [{low:.1f}, {high:.1f}]"
        budgets = [r.budget for r in runs if r.env == task and r.label == model and r.finished]
        verdict = against_paper(ours, mean) + _short_budget(min(budgets, default=paper.BUDGET))
        add(f"Table 1 {task} {model}: {mean}", describe(ours), test, verdict)
    for claim, task, a, b, kind in paper.COMPARISONS:
        x, y = _finals(runs, task, a, window), _finals(runs, task, b, window)
        add(claim, f"{a} {describe(x)} vs {b} {describe(y)}", *_compare(x, y, kind))
    until = paper.EARLY_UNTIL
    x, y = _early(runs, "iiwa", "cnn-gn", until), _early(runs, "iiwa", "cnn-mlp", until)
    add(
        f"3D: CNN-GN learns faster than CNN-MLP until ~{until // 1000}k steps "
        f"(mean return up to {until // 1000}k)",
        f"cnn-gn {describe(x)} vs cnn-mlp {describe(y)}",
        *_compare(x, y, "greater"),
    )
    target, within, (low, high) = paper.NEAR_OPTIMAL
    for model in ("gn", "mlp"):
        group = [
            r
            for r in runs
            if r.env == "iiwa" and r.label == model and r.curve["step"].max() >= high
        ]
        at = np.array([_mean_between(r.curve, low, high) for r in group])
        verdict = _band_verdict(at, abs(at.mean() - target) <= within if len(at) else False)
        add(f"3D: {model.upper()} near {target} after {low // 1000}-{high // 1000}k steps",
            describe(at),
            f"mean at {low // 1000}k-{high // 1000}k within {within} of {target} (about the "
            "paper's +- of GN, 15.9)",
            verdict)  # fmt: skip
    success = np.array(
        [
            final_performance(r.curve, window, r.budget)[1]
            for r in runs
            if r.env == "iiwa" and r.label == "cnn-gn" and r.finished
        ]
    )
    low, high = paper.SUCCESS_BAND
    verdict = _band_verdict(success, low <= success.mean() <= high if len(success) else False)
    ours = f"{success.mean():.0%} ({_seeds(len(success))})" if len(success) else "-"
    add("3D: CNN-GN reaches the target in ~85 % of episodes", ours,
        f"within {100 * low:.0f}-{100 * high:.0f} %", verdict)  # fmt: skip
    return pd.DataFrame(rows)


def _band_verdict(values: np.ndarray, inside: bool) -> str:
    """A claim tested by a band: pending without runs, inconclusive under ``MIN_SEEDS``."""
    if not len(values):
        return "pending"
    if len(values) < MIN_SEEDS:
        return f"inconclusive ({_seeds(len(values))})"
    return "reproduced" if inside else "not reproduced"


def mean_curve(group: list[Run]) -> pd.DataFrame:
    """Mean and std over seeds (ddof = 1; 0 for one seed) at the evaluation steps all runs
    share."""
    steps = sorted(set.intersection(*(set(r.curve["step"]) for r in group)))
    values = np.array([r.curve.set_index("step").loc[steps, "mean_return"] for r in group])
    spread = values.std(0, ddof=1) if len(group) > 1 else np.zeros(len(steps))
    return pd.DataFrame({"step": steps, "mean": values.mean(0), "std": spread})


# The figures beside Table 1's (paper Figs. 3-4: every model of a task): name -> the labels in
# it, the first in black (the paper's Fig. 5: CNN-GN with and without input models; Fig. 6:
# GN and MLP against GN with node-level action heads), for every task with runs of them.
ABLATION_FIGURES = {
    "input_models": ("cnn-gn", "cnn-gn (no input models)"),
    "node_actions": ("gn", "mlp", "gn (shared node actions)", "gn (dedicated node actions)"),
    "node_identity": ("gn", "gn-id", "cnn-gn", "cnn-gn-id"),
    "ppo_presets": ("gn", "gn [paper]", "cnn-gn", "cnn-gn [paper]"),
    "encoder_order": ("cnn-gn", "cnn-gn (encoder after PPO)"),
}


def _figure(runs: list[Run], labels: list[str], black: str, title: str, path: Path) -> list[Path]:
    figure, axes = plt.subplots(figsize=(6.4, 4.2))
    for label in labels:
        curve = mean_curve([r for r in runs if r.label == label])
        style = {"color": "black", "linewidth": 2.0} if label == black else {}
        marker = "o" if len(curve) == 1 else None  # a single evaluation is a point
        (line,) = axes.plot(curve["step"], curve["mean"], label=label, marker=marker, **style)
        axes.fill_between(
            curve["step"],
            curve["mean"] - curve["std"],
            curve["mean"] + curve["std"],
            color=line.get_color(),
            alpha=0.2,
        )
    axes.set_xlabel("environment steps")
    axes.set_ylabel("mean evaluation return")
    axes.set_title(title)
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8)
    figure.tight_layout()
    written = []
    for suffix in ("png", "svg"):
        file = path.parent / f"{path.name}.{suffix}"  # not with_suffix: a task name may hold a dot
        with atomic_path(file) as tmp:
            figure.savefig(tmp, dpi=150, format=suffix)
        written.append(file)
    plt.close(figure)
    return written


def plot_curves(runs: list[Run], out: Path) -> list[Path]:
    """Evaluation return against steps, mean and a std band per model: ``curves_TASK`` with the
    Table 1 models (paper Figs. 3-4; CNN-GN in black), ``curves_TASK_ABLATION`` for each
    ablation with runs beyond its reference (Figs. 5-6) and ``curves_TASK_other`` for any runs
    in neither."""
    written = []
    for env in sorted({r.env for r in runs}):
        here = [r for r in runs if r.env == env]
        labels = set(r.label for r in here)
        safe = re.sub(r"[^\w.-]", "_", env)  # the task's name comes from a run's config.json
        main_labels = [m for m in MODEL_ORDER if m in labels] or _ordered(labels)
        title = f"{env}: mean +- std over seeds"
        written += _figure(here, main_labels, "cnn-gn", title, out / f"curves_{safe}")
        for name, figure_labels in ABLATION_FIGURES.items():
            present = [label for label in figure_labels if label in labels]
            if not set(present) - set(MODEL_ORDER):  # no ablation run: nothing to compare
                continue
            title = f"{env}, {name.replace('_', ' ')}: mean +- std over seeds"
            path = out / f"curves_{safe}_{name}"
            written += _figure(here, present, present[0], title, path)
        shown = {*main_labels, *(label for group in ABLATION_FIGURES.values() for label in group)}
        other = _ordered(labels - shown)
        if other:
            title = f"{env}, other runs: mean +- std over seeds"
            written += _figure(here, other, "cnn-gn", title, out / f"curves_{safe}_other")
    return written


def interquartile_means(runs: list[Run], window: int) -> pd.DataFrame:
    """rliable's IQM of the final returns with stratified-bootstrap 95 % intervals."""
    try:
        from rliable import library as rly
        from rliable import metrics
    except ImportError as error:
        raise RuntimeError("--iqm needs the rliable package: pip install rliable") from error
    rows = []
    for env in sorted({r.env for r in runs}):
        scores = {
            label: np.array(
                [
                    [final_performance(r.curve, window, r.budget)[0]]
                    for r in runs
                    if r.env == env and r.label == label
                ]
            )
            for label in _ordered(r.label for r in runs if r.env == env)
        }
        point, interval = rly.get_interval_estimates(
            scores, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=2000
        )
        for label in scores:
            low, high = interval[label][:, 0]
            rows.append(
                {"task": env, "model": label, "iqm": point[label][0], "low": low, "high": high}
            )
    return pd.DataFrame(rows)


def report(root: Path, out: Path, window: int, threshold: float | None, iqm: bool) -> pd.DataFrame:
    runs = find_runs(root)
    out.mkdir(parents=True, exist_ok=True)
    summary = table(runs, window, threshold)
    abandoned = abandoned_runs(root)
    write_text_atomic(out / "table1.csv", summary.to_csv(index=False))
    write_text_atomic(out / "abandoned.csv", abandoned.to_csv(index=False))
    write_text_atomic(
        out / "table1.md",
        markdown(summary, window)
        + "\nBeside the paper:\n\n"
        + paper_comparison(summary)
        + abandoned_markdown(abandoned),
    )
    verdicts = findings(runs, window)
    write_text_atomic(out / "findings.csv", verdicts.to_csv(index=False))
    write_text_atomic(out / "findings.md", verdicts.to_markdown(index=False) + "\n")
    plot_curves(runs, out)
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
        "--threshold", type=float, help="return for sample efficiency (default: the task's)"
    )
    parser.add_argument("--iqm", action="store_true", help="rliable IQM with bootstrap CIs")
    args = parser.parse_args(argv)
    args.out = args.out or args.run_dir
    try:
        summary = report(args.run_dir, args.out, args.window, args.threshold, args.iqm)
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
