"""Each claim of the paper's Section IV (and its Table 1 cells) tested on our runs."""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from training.results import paper
from training.results.runs import Run
from training.results.stats import (
    ALPHA,
    MIN_SEEDS,
    against_paper,
    budget_mark,
    final_performance,
    seeds_text,
    t_interval,
)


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


def _mark(runs: list[Run], *cells: tuple[str, str]) -> str:
    """``budget_mark`` of the shortest budget among the runs of those (task, label) cells (none:
    no mark)."""
    budgets = [r.budget for r in runs if (r.env, r.label) in cells]
    return budget_mark(min(budgets, default=paper.BUDGET))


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


def findings(
    runs: list[Run], window: int, scenes: dict[str, str] = paper.IMAGE_SCENES
) -> pd.DataFrame:
    """Each claim of the paper's Section IV (and its Table 1 cells) with our numbers and a
    verdict: reproduced, not reproduced (a band's test on one seed adds "(1 seed)"; a Table 1
    cell's says whether ours is higher or lower), inconclusive or pending. A paper task's image
    cells are our runs on ``scenes``' task for it (``paper.cell_task``), named in the claim."""
    rows = []

    def on(task: str, label: str) -> str:
        return paper.cell_task(task, label, scenes)

    def where(task: str, *labels: str) -> str:
        """`` (on TASK)`` where the cells' runs come from another task than ``task``."""
        tasks = sorted({on(task, label) for label in labels} - {task})
        return f" (on {', '.join(tasks)})" if tasks else ""

    def add(claim: str, ours: str, test: str, verdict: str) -> None:
        rows.append({"claim": claim, "ours": ours, "test": test, "verdict": verdict})

    def describe(values: np.ndarray) -> str:
        return f"{values.mean():.1f} ({seeds_text(len(values))})" if len(values) else "-"

    for (task, model), (mean, _) in paper.TABLE1.items():
        ours = _finals(runs, on(task, model), model, window)
        low, high = t_interval(ours)
        test = "-" if np.isnan(low) else f"95 % t-interval [{low:.1f}, {high:.1f}]"
        finished = [r for r in runs if r.finished]
        verdict = against_paper(ours, mean) + _mark(finished, (on(task, model), model))
        add(f"Table 1 {task} {model}: {mean}{where(task, model)}", describe(ours), test, verdict)
    for claim, task, a, b, kind in paper.COMPARISONS:
        x, y = _finals(runs, on(task, a), a, window), _finals(runs, on(task, b), b, window)
        test, verdict = _compare(x, y, kind)
        mark = _mark(runs, (on(task, a), a), (on(task, b), b))
        add(claim + where(task, a, b), f"{a} {describe(x)} vs {b} {describe(y)}", test,
            verdict + mark)  # fmt: skip
    until = paper.EARLY_UNTIL
    images = on("iiwa", "cnn-gn")
    x, y = _early(runs, images, "cnn-gn", until), _early(runs, images, "cnn-mlp", until)
    test, verdict = _compare(x, y, "greater")
    add(
        f"3D: CNN-GN learns faster than CNN-MLP until ~{until // 1000}k steps "
        f"(mean return up to {until // 1000}k){where('iiwa', 'cnn-gn')}",
        f"cnn-gn {describe(x)} vs cnn-mlp {describe(y)}",
        test,
        verdict + _mark(runs, (images, "cnn-gn"), (images, "cnn-mlp")),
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
        verdict += _mark(group, ("iiwa", model))
        add(f"3D: {model.upper()} near {target} after {low // 1000}-{high // 1000}k steps",
            describe(at),
            f"mean at {low // 1000}k-{high // 1000}k within {within} of {target} (about the "
            "paper's +- of GN, 15.9)",
            verdict)  # fmt: skip
    success = np.array(
        [
            final_performance(r.curve, window, r.budget)[1]
            for r in runs
            if r.env == images and r.label == "cnn-gn" and r.finished
        ]
    )
    low, high = paper.SUCCESS_BAND
    verdict = _band_verdict(success, low <= success.mean() <= high if len(success) else False)
    verdict += _mark([r for r in runs if r.finished], (images, "cnn-gn"))
    ours = f"{success.mean():.0%} ({seeds_text(len(success))})" if len(success) else "-"
    add(f"3D: CNN-GN reaches the target in ~85 % of episodes{where('iiwa', 'cnn-gn')}", ours,
        f"within {100 * low:.0f}-{100 * high:.0f} %", verdict)  # fmt: skip
    return pd.DataFrame(rows)


def _band_verdict(values: np.ndarray, inside: bool) -> str:
    """A claim tested by a band: pending without runs, inconclusive under ``MIN_SEEDS``."""
    if not len(values):
        return "pending"
    if len(values) < MIN_SEEDS:
        return f"inconclusive ({seeds_text(len(values))})"
    return "reproduced" if inside else "not reproduced"
