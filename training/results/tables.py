"""Table 1 from the runs: one row per (task, model), as CSV and Markdown, beside the paper's
cells; the abandoned seeds; rliable's interquartile means."""

from __future__ import annotations

import numpy as np
import pandas as pd

from training.results import paper
from training.results.runs import MODEL_ORDER, Run, ordered_labels
from training.results.stats import (
    budget_mark,
    final_performance,
    fresh_target_std,
    seeds_text,
    steps_to_threshold,
    t_interval,
    within_run_std,
)


def table(runs: list[Run], window: int, threshold: float | None) -> pd.DataFrame:
    """One row per (task, model): mean over seeds and the spreads, as in the paper's Table 1."""
    rows = []
    for env in sorted({r.env for r in runs}):
        for label in ordered_labels(r.label for r in runs if r.env == env):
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


def paper_comparison(summary: pd.DataFrame, scenes: dict[str, str] = paper.IMAGE_SCENES) -> str:
    """Table 1 beside the paper's: ours (mean +- within-run std) and theirs, per cell; a paper
    task's image cells from our runs on ``scenes``' task for it (``paper.cell_task``)."""
    ours_on = set(summary.task)
    tasks = [t for t in ("planar", "iiwa") if {t, scenes.get(t, t)} & ours_on]
    lines = ["| task | " + " | ".join(MODEL_ORDER) + " |", "|---|" + "---|" * len(MODEL_ORDER)]
    notes = []
    for task in tasks:
        cells = []
        for model in MODEL_ORDER:
            theirs = "{:.0f} +- {:.1f}".format(*paper.TABLE1[(task, model)])
            row = summary[(summary.task == paper.cell_task(task, model, scenes))
                          & (summary.model == model)]  # fmt: skip
            ours = "pending" if row.empty else _cell(row.iloc[0])
            cells.append(f"{ours} (paper {theirs})")
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
        if scenes.get(task, task) != task and scenes[task] in ours_on:
            notes.append(f"{task}'s image cells: our runs on `{scenes[task]}`.")
    return "\n".join([*lines, *(["", *notes] if notes else [])]) + "\n"


def _cell(row) -> str:
    text = f"**{row.return_mean:.0f} +- {row.return_within_std:.1f}**"
    if row.finished < row.seeds:
        text += f" ({row.seeds - row.finished} of {row.seeds} seeds unfinished)"
    return text + f", {seeds_text(row.finished)}" + budget_mark(row.budget)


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
            for label in ordered_labels(r.label for r in runs if r.env == env)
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
