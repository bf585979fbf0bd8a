"""The statistics of a run's curve and of a cell's seeds: the final window, the spreads, the
t-interval and the verdict rule against the paper (docs/table1.md); intervals of success rates
and of their differences."""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from training.results import paper

ALPHA = 0.05  # significance level of the findings' tests and intervals


MIN_SEEDS = 3  # fewer seeds than this make a verdict inconclusive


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


def seeds_text(n: int) -> str:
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
        return f"inconclusive ({seeds_text(len(values))})"
    low, high = t_interval(values)
    if low <= paper <= high:
        return "reproduced"
    return f"not reproduced ({'higher' if values.mean() > paper else 'lower'} than the paper's)"


def steps_to_threshold(curve: pd.DataFrame, threshold: float) -> float:
    """The first evaluation step whose mean return reaches ``threshold``; NaN if none does."""
    reached = curve[curve["mean_return"] >= threshold]
    return float(reached["step"].iloc[0]) if len(reached) else float("nan")


def budget_mark(budget: int) -> str:
    """A mark for trials of a shorter budget than the paper's 1M steps."""
    return f" (budget {budget:,}, not the paper's 1M)" if budget < paper.BUDGET else ""


def wilson_interval(successes: int, trials: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of a success rate."""
    interval = stats.binomtest(successes, trials).proportion_ci(1 - ALPHA, method="wilson")
    return float(interval.low), float(interval.high)


def difference_interval(a: tuple[int, int], b: tuple[int, int]) -> tuple[float, float]:
    """The 95 % interval of the difference of two success rates, ``a`` less ``b``, each given
    as (successes, trials): Newcombe's hybrid score interval (1998, his method 10), from the
    two Wilson intervals. (scipy has no such interval; statsmodels' would be a dependency for
    one function.)"""
    (p, (p_low, p_high)), (q, (q_low, q_high)) = ((k / n, wilson_interval(k, n)) for k, n in (a, b))
    low = p - q - np.hypot(p - p_low, q_high - q)
    high = p - q + np.hypot(p_high - p, q - q_low)
    return float(low), float(high)
