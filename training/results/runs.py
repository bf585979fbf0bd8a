"""Our run folders as the report reads them: one ``Run`` per readable folder, grouped by its
trial's label; the abandoned ones apart; the scripted reach's return as each task's scale."""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from diagrams.config import TaskConfig
from training.runs.folder import CONFIG, RunFolder
from training.settings.config import TrainConfig
from training.settings.trial import TrialKey

MODEL_ORDER = ("cnn-gn", "cnn-mlp", "cnn-mlp-img", "gn", "mlp")


@dataclass(frozen=True)
class Run:
    path: Path
    task: TaskConfig  # the arm these evaluations ran on
    label: str
    seed: int
    budget: int  # the run's steps setting
    curve: pd.DataFrame  # eval.csv's columns: step, mean_return, std_return, success_rate...
    trained: int  # steps trained: the newest checkpoint's, or the last evaluation's
    eval_episodes: int = 20  # episodes an evaluation

    @property
    def env(self) -> str:
        return self.task.name

    @property
    def threshold(self) -> float | None:
        """The task's report threshold."""
        return self.task.report_threshold

    @property
    def reference(self) -> float:
        """The scripted reach's mean return on the run's task (its scale; NaN where it cannot
        run): computed on first use, once a task and folder."""
        return _reference(self.task, self.path)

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
            arm_runs = read_run(folder)
        except (ValueError, FileNotFoundError) as error:
            print(f"skipped {config_path.parent}: {error}", file=sys.stderr)
            continue
        runs += arm_runs
        cells += [folder.config.key.cell] * len(arm_runs)
    if not runs:
        raise FileNotFoundError(f"no run folders with evaluations under {root}")
    return _distinct_labels(runs, cells)


def read_run(folder: RunFolder) -> list[Run]:
    """A run folder's ``Run`` on each arm it trained on (one, unless it trained on several)."""
    rows = folder.eval_rows()
    if not rows:
        raise ValueError("no evaluations yet")
    config = folder.config
    curve = pd.DataFrame(rows).drop_duplicates("step").sort_values("step")
    trained = max([int(curve["step"].max()), *(step for step, _ in folder.checkpoints()[:1])])
    episodes = config.eval_episodes
    return [
        Run(folder.path, task, label, config.seed, config.steps, task_curve, trained, episodes)
        for task, label, task_curve in _arm_curves(config, curve)
    ]


def _arm_curves(config: TrainConfig, curve: pd.DataFrame):
    """(task, label, curve) of each arm a run trained on: on several arms, each arm's own
    columns of eval.csv under the usual names, labelled with the arms it trained on."""
    if not config.more_tasks:
        yield config.task, label_of(config), curve
        return
    for task in config.tasks:
        names = ("mean_return", "std_return", "success_rate")
        own = curve.drop(columns=list(names)).rename(columns={f"{task.name}/{n}": n for n in names})
        yield task, f"{label_of(config)}, trained on {config.arms}", own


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
                    "task": config.arms,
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


def _reference(task: TaskConfig, path: Path) -> float:
    return _reference_of(json.dumps(task.to_dict(), sort_keys=True), str(path))


@functools.cache
def _reference_of(task_json: str, path: str) -> float:
    """``scripted_return``, or NaN (said once) where it cannot run."""
    try:
        return scripted_return(task_json)
    except (ValueError, FileNotFoundError, RuntimeError) as error:  # e.g. its SDF is elsewhere
        print(f"no scripted reach for {path}: {error}", file=sys.stderr)
        return float("nan")


@functools.cache
def scripted_return(task_json: str, episodes: int = 100) -> float:
    """The scripted reach's mean return on a task (``diagrams.scripted_reach``): its scale."""
    from diagrams.scripted_reach import reference_score

    return reference_score(TaskConfig.from_dict(json.loads(task_json)), episodes).mean_return


def ordered_labels(labels) -> list[str]:
    rank = {m: i for i, m in enumerate(MODEL_ORDER)}
    return sorted(set(labels), key=lambda s: (rank.get(s.split(" ")[0], 99), s))
