"""Learning curves: mean evaluation return and a std band over seeds per model (paper Figs.
3-6), as PNG and SVG."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from training.files import atomic_path
from training.results import paper
from training.results.runs import MODEL_ORDER, Run, ordered_labels


def mean_curve(group: list[Run], column: str = "mean_return") -> pd.DataFrame:
    """Mean and std over seeds (ddof = 1; 0 for one seed) of an eval.csv ``column`` at the
    evaluation steps all runs share."""
    steps = sorted(set.intersection(*(set(r.curve["step"]) for r in group)))
    values = np.array([r.curve.set_index("step").loc[steps, column] for r in group])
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


def _file_name(task: str) -> str:
    """A task's name as part of a file name (it comes from a run's config.json)."""
    return re.sub(r"[^\w.-]", "_", task)


YLABELS = {"mean_return": "mean evaluation return", "success_rate": "evaluation success rate"}


def _figure(
    runs: list[Run],
    labels: list[str],
    black: str | None,
    title: str,
    path: Path,
    column: str = "mean_return",
    threshold: float | None = None,
    colours: dict[str, str] | None = None,
) -> list[Path]:
    """``path``.png and .svg: ``column`` against steps, mean and a std band per label (``black``
    drawn in black, the others in ``colours`` where given), with ``threshold`` as a dashed
    line."""
    figure, axes = plt.subplots(figsize=(6.4, 4.2))
    if threshold is not None:
        axes.axhline(threshold, color="grey", linestyle="--", linewidth=1, label="threshold")
    for label in labels:
        curve = mean_curve([r for r in runs if r.label == label], column)
        style = {"color": "black", "linewidth": 2.0} if label == black else {}
        if colours and label in colours and label != black:
            style["color"] = colours[label]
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
    axes.set_ylabel(YLABELS.get(column, column))
    axes.set_title(title)
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8)
    figure.tight_layout()
    written = []
    for suffix in ("png", "svg"):
        file = path.parent / f"{path.name}.{suffix}"  # not with_suffix: a task name may hold a dot
        # No date, and element ids from a fixed salt: the same runs make the same file.
        with atomic_path(file) as tmp, matplotlib.rc_context({"svg.hashsalt": "graphreach"}):
            figure.savefig(tmp, dpi=150, format=suffix, metadata={"Date": None})
        written.append(file)
    plt.close(figure)
    return written


def plot_curves(
    runs: list[Run], out: Path, scenes: dict[str, str] = paper.IMAGE_SCENES
) -> list[Path]:
    """Evaluation return against steps, mean and a std band per model: ``curves_TASK`` with the
    Table 1 models (paper Figs. 3-4; CNN-GN in black), ``curves_TASK_ABLATION`` for each
    ablation with runs beyond its reference (Figs. 5-6) and ``curves_TASK_other`` for any runs
    in neither; each task's own runs. Where a paper task's image cells come from another task
    (``scenes``, ``paper.cell_task``), ``curves_TASK_table1`` has Table 1's cells as the report
    scores them."""
    written = []
    for task, scene in scenes.items():
        cells = [r for r in runs if r.label in MODEL_ORDER
                 and r.env == paper.cell_task(task, r.label, scenes)]  # fmt: skip
        if scene == task or not any(r.env == scene for r in cells):
            continue
        labels = [m for m in MODEL_ORDER if any(r.label == m for r in cells)]
        title = f"{task}, Table 1 with images on {scene}: mean +- std"
        written += _figure(cells, labels, "cnn-gn", title, out / f"curves_{task}_table1")
    for env in sorted({r.env for r in runs}):
        here = [r for r in runs if r.env == env]
        labels = set(r.label for r in here)
        safe = _file_name(env)
        main_labels = [m for m in MODEL_ORDER if m in labels] or ordered_labels(labels)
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
        other = ordered_labels(labels - shown)
        if other:
            title = f"{env}, other runs: mean +- std over seeds"
            written += _figure(here, other, "cnn-gn", title, out / f"curves_{safe}_other")
    return written


def plot_arm_curves(runs: list[Run], stem: Path) -> list[Path]:
    """For each arm the runs trained on, ``STEM_ARM_return`` (with the task's report threshold)
    and ``STEM_ARM_success``: their evaluations on that arm against steps, mean and a std band
    per label, in the order the labels first come; a label has one colour on every arm."""
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    labels = dict.fromkeys(r.label for r in runs)
    colours = {label: cycle[i % len(cycle)] for i, label in enumerate(labels)}
    written = []
    for env in dict.fromkeys(r.env for r in runs):
        here = [r for r in runs if r.env == env]
        shown = list(dict.fromkeys(r.label for r in here))
        safe = _file_name(env)
        path = stem.parent / f"{stem.name}_{safe}"
        for what, column, threshold in (
            ("return", "mean_return", here[0].threshold),
            ("success", "success_rate", None),
        ):
            title = f"{env}: training evaluations ({what}), mean +- std over seeds"
            written += _figure(here, shown, None, title, Path(f"{path}_{what}"), column,
                               threshold, colours)  # fmt: skip
    return written
