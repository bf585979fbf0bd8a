"""A trial's identity: which settings define it, and the folder name and report label it gets.

Each field of the training configuration has a role, in its dataclass metadata (``role``):
  - ``trial``: defines the experiment (PPO's and the encoder's settings, the task, the
    ablations, the evaluation protocol); two runs that differ in one are different trials;
  - ``execution``: how it runs (workers, threads, device, checkpoints, the budget): a rerun
    may change them;
  - ``selection``: which trials are kept (the authors' restart rule);
  - ``axis``: what a grid names by itself (task, model, preset, seed).
A field without a role defines the trial, so a new setting is safe by default.

``TrialKey`` is derived from those roles alone: the settings a run changes from its preset
(the task from its task file), with the seed. Its ``slug`` names the run folder and its
``label`` the report's row, so that runs differing in any defining setting never share either.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import PurePath
from typing import Any

ROLE = "role"
TRIAL, EXECUTION, SELECTION, AXIS = "trial", "execution", "selection", "axis"
# The preset a report leaves unmarked: the one Table 1 uses, and the command line's default.
DEFAULT_PRESET = "table1"
# The paper's ablations keep their own words: (slug token, label words) for a value.
NAMED = {
    "input_models": lambda v: ("input-models", "input models") if v else
    ("no-input-models", "no input models"),
    "node_actions": lambda v: (f"{v}-node-actions", f"{v} node actions"),
    "encoder.fit_before_ppo": lambda v: ("encoder-before-ppo", "encoder before PPO") if v else
    ("encoder-after-ppo", "encoder after PPO"),
    "init_from": lambda v: (f"from-{v}", f"from {v}"),  # the folder's name (IDENTITY)
    "randomise": lambda v: ("randomised", "randomised") if v else ("plain", "plain"),
}  # fmt: skip
# Settings whose identity is less than their value: a fine-tune is the same trial wherever the
# folder it starts from lies (a committed run copied to another machine), as its slug says.
IDENTITY = {"init_from": lambda v: PurePath(v).name}
MAX_SLUG = 120  # longer: the settings' tokens give way to a hash of them


def role(kind: str, **kwargs: Any) -> Any:
    """A dataclass field of role ``kind`` (``field``'s keyword arguments pass through)."""
    if kind not in (TRIAL, EXECUTION, SELECTION, AXIS):
        raise ValueError(f"unknown role {kind!r}")
    return dataclasses.field(metadata={ROLE: kind}, **kwargs)


def role_of(field: dataclasses.Field) -> str:
    return field.metadata.get(ROLE, TRIAL)


def defining(config: Any, prefix: str = "") -> dict[str, Any]:
    """``{dotted name: value}`` of the trial-defining fields, sub-configs flattened."""
    values: dict[str, Any] = {}
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if role_of(field) != TRIAL:
            continue
        if dataclasses.is_dataclass(value):
            values.update(defining(value, f"{prefix}{field.name}."))
        else:
            values[f"{prefix}{field.name}"] = value
    return values


def execution(config: Any) -> dict[str, Any]:
    """``{name: value}`` of the fields of role ``execution``: what a rerun may change (top-level
    fields only: no sub-config has one)."""
    return {
        f.name: getattr(config, f.name)
        for f in dataclasses.fields(config)
        if role_of(f) == EXECUTION
    }


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple | list):
        return ",".join(_text(v) for v in value)
    return str(value)


@dataclass(frozen=True)
class TrialKey:
    """What a trial is: task, model, preset, the settings it changes from them, and its seed."""

    task: str
    model: str
    preset: str
    changes: tuple[tuple[str, Any], ...]  # (dotted setting, value), in field order
    seed: int | None = None  # None: the cell (every seed of it)
    # The whole task, for equality where no task file says what changed (an unregistered arm).
    task_json: str = ""

    @property
    def cell(self) -> TrialKey:
        return dataclasses.replace(self, seed=None)

    def _tokens(self) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
        named, other = [], []
        for name, value in self.changes:
            if name in NAMED:
                named.append(NAMED[name](value))
            else:
                other.append((f"{name.removeprefix('ppo.')}={_text(value)}",) * 2)
        return named, other

    @property
    def slug(self) -> str:
        """The run folder's name: task, model, ablations, preset, other changes, seed."""
        named, other = self._tokens()
        parts = [self.task, self.model, *(t for t, _ in named), self.preset]
        parts += [t for t, _ in other]
        if len("-".join(parts)) > MAX_SLUG:
            parts = [*parts[: 3 + len(named)], f"h{self.digest}"]
        if self.seed is not None:
            parts.append(f"seed{self.seed}")
        return "-".join(parts)

    @property
    def label(self) -> str:
        """The report's row: the model, ablations in (), another preset in [], changes in {}."""
        named, other = self._tokens()
        label = self.model + "".join(f" ({words})" for _, words in named)
        if self.preset != DEFAULT_PRESET:
            label += f" [{self.preset}]"
        if other:
            label += " {" + ", ".join(words for _, words in other) + "}"
        return label

    @property
    def digest(self) -> str:
        """8 hex digits of the cell's whole identity."""
        text = json.dumps([self.task, self.model, self.preset, self.changes, self.task_json])
        return hashlib.sha256(text.encode()).hexdigest()[:8]
