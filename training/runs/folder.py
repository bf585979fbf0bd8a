"""A run folder, as an object: its configuration, lock, checkpoints, evaluation log and models.

Layout (docs/run_folders.md):
  config.json          the TrainConfig, the task included (JSON)
  eval.csv             one row per evaluation (rewritten whole, atomically)
  monitor/N.monitor.csv  SB3's per-episode monitor, one file per session
  tb/                  TensorBoard event files
  checkpoints/step_S.zip + step_S.rng.json   model (SB3 zip) and RNG states (JSON)
  best_model.zip, final_model.zip
  abandoned.json       why the run was abandoned (the restart rule), if it was
  .lock                held by the process training in the folder

Nothing here unpickles: configs and RNG states are JSON, models are loaded by rebuilding the
policy from config.json and reading the zip's tensors with ``weights_only``
(``training.learning.checkpoints``).
"""

from __future__ import annotations

import csv
import io
import json
import re
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from enum import StrEnum
from pathlib import Path

from filelock import FileLock, Timeout

from diagrams.config import TaskConfig, is_plain_name
from models.variants import variant
from training.files import TEMPORARY, read_json, read_record, stale, write_text_atomic
from training.settings.config import TrainConfig

CONFIG = "config.json"
ABANDONED = "abandoned.json"
# abandoned.json's keys and their JSON types (a NaN loss is null).
ABANDONED_KEYS = {
    "step": (int,),
    "encoder_loss": (float, int, type(None)),
    "abandon_steps": (int,),
    "abandon_loss": (float, int, type(None)),  # None: a diverged encoder, not a loss limit
    "reason": (str,),
}
EVAL_FIELDS = ("step", "mean_return", "std_return", "mean_length", "success_rate")
ARM_COLUMN = re.compile(r".+/(mean_return|std_return|success_rate)")  # an arm's, on several
_STEP = re.compile(r"^step_(\d+)\.zip$")
# The subfolders a run writes into: never through a symbolic link (a shared folder's link
# could point anywhere).
SUBFOLDERS = ("checkpoints", "monitor", "tb")


class Status(StrEnum):
    """A trial's state on disk (``trial_state``), or how a training session ended."""

    NEW = "new"
    INTERRUPTED = "interrupted"  # by a signal: resumable from its checkpoint
    STOPPED = "stopped"  # by a callback: resumable
    ABANDONED = "abandoned"  # by the restart rule: never resumed
    FINISHED = "finished"
    FAILED = "failed"  # an error (a grid reports it and goes on)


def trial_state(run_dir: Path, steps: int | None = None) -> Status:
    """NEW, INTERRUPTED (resumable), ABANDONED (the restart rule) or FINISHED (at ``steps``,
    if given) of the run folder ``run_dir``."""
    if not (run_dir / CONFIG).exists():
        return Status.NEW
    run = RunFolder(run_dir)
    if (run.path / ABANDONED).exists():
        return Status.ABANDONED
    finished = run.finished and (steps is None or run.config.steps >= steps)
    return Status.FINISHED if finished else Status.INTERRUPTED


class RunLocked(RuntimeError):
    """Another process is training in this run folder."""


class RunFolder:
    """One training run's folder; ``RunFolder.create`` a new one, ``RunFolder(path)`` an old one."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"{self.path} does not exist")
        if not (self.path / CONFIG).is_file():
            raise FileNotFoundError(f"{self.path} is not a run folder: it has no {CONFIG}")
        self.config = TrainConfig.from_json(self.path / CONFIG)

    @classmethod
    def create(cls, config: TrainConfig, out: Path, name: str | None = None) -> RunFolder:
        """A new run folder ``out / name`` (default: the trial's name), which must be one
        folder name: a run folder stays under ``out``."""
        name = name or config.name
        if not is_plain_name(name):
            raise ValueError(
                f"run folder name {name!r} is not one plain folder name (no '/', '..' or "
                "control characters; a task file's name becomes part of it)"
            )
        path = Path(out) / name
        exists = FileExistsError(
            f"run folder {path} exists: continue it with --resume {path}, "
            "or choose another --name or --out"
        )
        path.mkdir(parents=True, exist_ok=True)
        lock = FileLock(path / ".lock", blocking=False)
        try:
            lock.acquire()
        except Timeout:
            raise exists from None
        try:
            # Only a lock and leftovers (a creation killed before config.json) is new.
            if any(p.name != ".lock" and not stale(p) for p in path.iterdir()):
                raise exists
            for tmp in path.iterdir():
                if stale(tmp):
                    tmp.unlink()
            write_text_atomic(path / CONFIG, config.to_json())
        finally:
            lock.release()
        return cls(path)

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    def set_config(self, config: TrainConfig) -> None:
        """Replace config.json (e.g. a longer budget on resume)."""
        write_text_atomic(self.path / CONFIG, config.to_json())
        self.config = config

    @contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the folder's lock; a second process gets RunLocked at once.

        The lock is an flock, which the kernel drops when its process dies: a killed run leaves
        no stale lock. Temporary files of a killed write are removed once the lock is held.
        A subfolder that is a symbolic link is a ValueError (nothing is written or removed).
        """
        lock = FileLock(self.path / ".lock", blocking=False)
        try:
            lock.acquire()
        except Timeout:
            raise RunLocked(
                f"{self.path} is in use by another process (training or resuming it); "
                "wait for it to finish or stop it first"
            ) from None
        try:
            for name in SUBFOLDERS:
                if (self.path / name).is_symlink():
                    raise ValueError(
                        f"{self.path / name} is a symbolic link: refusing to write through it "
                        "(make it a plain folder)"
                    )
            for tmp in self.path.rglob(TEMPORARY):
                if stale(tmp):
                    tmp.unlink(missing_ok=True)
            yield
        finally:
            lock.release()

    # Files.
    @property
    def tensorboard(self) -> Path:
        return self.path / "tb"

    def model_file(self, which: str) -> Path:
        """The model zip ``which`` ("best" or "final") names."""
        files = {"best": self.best_model, "final": self.final_model}
        if which not in files:
            raise ValueError(f"unknown model {which!r}; valid: {', '.join(files)}")
        return files[which]

    @property
    def best_model(self) -> Path:
        return self.path / "best_model.zip"

    @property
    def final_model(self) -> Path:
        return self.path / "final_model.zip"

    @property
    def finished(self) -> bool:
        return self.final_model.exists()

    @property
    def abandoned(self) -> dict | None:
        """Why the run was abandoned (abandoned.json, ``ABANDONED_KEYS``); None if it was not."""
        path = self.path / ABANDONED
        if not path.exists() and not path.is_symlink():
            return None
        try:
            record = read_json(path)
        except (OSError, ValueError) as error:
            raise ValueError(f"cannot read {path}: {error}") from error
        if not isinstance(record, dict):
            raise ValueError(f"{path}: expected a JSON object")
        for key, kinds in ABANDONED_KEYS.items():
            if type(record.get(key)) not in kinds:
                names = " or ".join(kind.__name__ for kind in kinds)
                raise ValueError(f"{path}: {key} is missing or not of type {names}")
        return record

    def mark_abandoned(self, record: dict) -> None:
        """Write abandoned.json (strict JSON: a loss that is not finite is null)."""
        text = json.dumps(record, indent=2, allow_nan=False)
        write_text_atomic(self.path / ABANDONED, text + "\n")

    def monitor_files(self) -> list[Path]:
        """The monitor CSVs, one per training process (start or resume), in name order."""
        return sorted((self.path / "monitor").glob("*.monitor.csv"))

    def monitor_file(self) -> Path:
        """The monitor CSV of a new session: numbered after the highest one there."""
        numbers = [
            int(p.name.split(".")[0])
            for p in self.monitor_files()
            if p.name.split(".")[0].isdigit()
        ]
        path = self.path / "monitor" / f"{max(numbers, default=-1) + 1}.monitor.csv"
        if path.is_symlink():
            raise ValueError(f"{path} is a symbolic link: refusing to write through it")
        return path

    # Checkpoints.
    @property
    def checkpoint_dir(self) -> Path:
        return self.path / "checkpoints"

    def checkpoint_path(self, step: int) -> Path:
        return self.checkpoint_dir / f"step_{step:09d}.zip"

    def holds_only_its_start(self) -> bool:
        """Whether the folder holds nothing a run wrote beyond its start: config.json, the lock,
        empty subfolders and monitor CSVs without an episode (a start that failed)."""
        for path in self.path.rglob("*"):
            if path.is_dir() and not path.is_symlink():
                continue
            if path.parent == self.path and path.name in (CONFIG, ".lock"):
                continue
            if path.parent.name == "monitor" and path.name.endswith(".monitor.csv"):
                if not path.is_symlink() and len(path.read_bytes().splitlines()) <= 2:
                    continue  # SB3's two header lines
            return False
        return True

    def remove_start(self) -> None:
        """Undo a start that failed (``holds_only_its_start``): the folder is left holding its
        lock only, which a new ``create`` takes over."""
        for name in SUBFOLDERS:
            folder = self.path / name
            if folder.is_dir() and not folder.is_symlink():
                shutil.rmtree(folder)
        (self.path / CONFIG).unlink(missing_ok=True)

    def checkpoints(self) -> list[tuple[int, Path]]:
        """(step, model zip) of every checkpoint, newest first; intact or not."""
        found = [
            (int(m.group(1)), p)
            for p in self.checkpoint_dir.glob("step_*.zip")
            if (m := _STEP.match(p.name))
        ]
        return sorted(found, reverse=True)

    @staticmethod
    def rng_path(checkpoint: Path) -> Path:
        return checkpoint.with_name(checkpoint.stem + ".rng.json")

    # The evaluation log.
    @property
    def eval_log(self) -> Path:
        return self.path / "eval.csv"

    def eval_rows(self) -> list[dict]:
        """The evaluation rows (typed).

        A file that is empty is no rows; a row that does not parse (a cut-off write) is an error
        that names the file and the line.
        """
        if not self.eval_log.exists():
            return []
        text = read_record(self.eval_log)
        if not text.strip():
            return []
        rows = []
        reader = csv.DictReader(io.StringIO(text))
        missing = set(EVAL_FIELDS) - set(reader.fieldnames or ())
        if missing:
            raise ValueError(f"{self.eval_log}: no column {sorted(missing)} in its header")
        # A run on several arms has each arm's columns after EVAL_FIELDS; others are not ours.
        columns = [*EVAL_FIELDS, *(k for k in reader.fieldnames if ARM_COLUMN.fullmatch(k))]
        for line, row in enumerate(reader, start=2):
            try:
                typed = {k: (int if k == "step" else float)(row[k]) for k in columns}
            except (TypeError, ValueError):
                raise ValueError(f"{self.eval_log}, line {line}: cannot read {row}") from None
            rows.append(typed)
        return rows

    def write_eval_rows(self, rows: list[dict]) -> None:
        """Rewrite eval.csv whole and atomically: a kill never leaves half a row."""
        buffer = io.StringIO()
        columns = [*EVAL_FIELDS, *(k for k in (rows[0] if rows else {}) if k not in EVAL_FIELDS)]
        writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        writer.writerows({k: row[k] for k in columns} for row in rows)
        write_text_atomic(self.eval_log, buffer.getvalue())


def is_step(text: str) -> bool:
    """Whether ``text`` names a checkpoint by its step (plain ASCII digits)."""
    return text.isascii() and text.isdigit()


def same_arm(a: TaskConfig, b: TaskConfig) -> bool:
    """Whether two tasks control the same arm: the same robot and the same held joints."""
    return (a.robot_sdf, a.held_joints) == (b.robot_sdf, b.held_joints)


def init_source(config: TrainConfig) -> RunFolder:
    """The run folder ``config.init_from`` names, checked before anything is written: the same
    model and options, a best model, and the same arm unless the model is an ``any_arm`` one
    (a ValueError says which fails)."""
    source = RunFolder(config.init_from)
    where = f"--init-from {source.path}"
    ours, theirs = config, source.config
    for name in ("model", "input_models", "node_actions"):
        if getattr(theirs, name) != getattr(ours, name):
            raise ValueError(
                f"{where} has {name} {getattr(theirs, name)!r}, this run {getattr(ours, name)!r}"
            )
    if theirs.encoder.objective != ours.encoder.objective:
        objectives = f"{theirs.encoder.objective!r}, this run's {ours.encoder.objective!r}"
        raise ValueError(f"{where}'s encoder predicts {objectives}")
    if not source.best_model.exists():
        raise ValueError(f"{where} has no best model yet")
    if not same_arm(theirs.task, ours.task) and not variant(ours.model).any_arm:
        raise ValueError(
            f"{where} was trained on another arm ({theirs.task.name}): model {ours.model!r} is "
            "sized by its arm's joint count (only the *-any-arm models are not)"
        )
    return source
