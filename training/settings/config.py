"""Training configurations: the paper's PPO and encoder settings, the authors' code's, Table 1's.

Presets (docs/table1.md says why Table 1 uses ``table1``):
  - ``paper``: the paper's env and the training its text states (32 minibatches of 160, 4
    epochs, lr 2.5e-4 min(1, 5/4 - t/T); Algorithm 1's encoder fit after PPO's epochs);
  - ``authors-code``: what the authors' code ran, env and training (SB3's defaults, batch 64
    and 10 epochs; lr offset 0.2; the encoder fitted before PPO's epochs);
  - ``table1``: the paper's env with the authors' training, the setting that produced Table 1.

A run's whole configuration, the task's included, is its config.json: ``training.evaluate`` and
``--resume`` rebuild exactly the env it trained on, for an arm that is not registered too.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from diagrams.config import TASKS, TaskConfig, check_fields, check_within, from_dict, task_config
from diagrams.config import parse_settings as parse_task_settings
from models.objectives import DEFAULT_OBJECTIVE, OBJECTIVES, objective
from models.variants import (
    IMAGE_SIZE,
    SIZED_BY_JOINTS,
    PolicyOptions,
    check_ablations,
    variant,
)
from training.files import read_json
from training.settings.trial import (
    AXIS,
    DEFAULT_PRESET,
    EXECUTION,
    IDENTITY,
    SELECTION,
    TrialKey,
    defining,
    role,
)

TRAIN_PRESETS = ("paper", "authors-code", "table1")
# The env preset (the task file's) each training preset runs on.
ENV_PRESET = {"paper": "paper", "authors-code": "authors-code", "table1": "paper"}


@dataclass(frozen=True)
class PPOConfig:
    """Stable-Baselines3 PPO's own arguments, by their names (paper III-D), and the lr schedule.

    ``learning_rate`` is alpha_0 of alpha_t = alpha_0 min(1, lr_offset + 1 - t/T): offset 0.25 is
    the paper's 5/4 - t/T, 0.2 the authors' code's.
    """

    n_steps: int = 256
    batch_size: int = 160
    n_epochs: int = 4
    learning_rate: float = 2.5e-4
    lr_offset: float = 0.25
    clip_range: float = 0.2
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    gamma: float = 0.99
    gae_lambda: float = 0.95
    max_grad_norm: float = 0.5

    def __post_init__(self) -> None:
        check_fields(self)
        _at_least_one(self, "n_steps", "batch_size", "n_epochs")
        for name, low, high in PPO_RANGES:
            _within(self, name, low, high)


# (setting, low, high) of PPO's numbers; "(" and ")" exclude the end (SB3 checks none of them).
# A learning rate above 1 makes Adam's steps as large: the policy's weights blow up, and each
# resume of their checkpoint would crash in its first forward pass (no guard catches it).
PPO_RANGES = (
    ("learning_rate", "(0", "1]"), ("lr_offset", "[0", "1]"), ("clip_range", "(0", "inf)"),
    ("vf_coef", "[0", "inf)"), ("ent_coef", "[0", "inf)"), ("gamma", "(0", "1]"),
    ("gae_lambda", "[0", "1]"), ("max_grad_norm", "(0", "inf)"),
)  # fmt: skip


# The authors' code passed no batch size or epochs to PPO, so SB3's defaults ran.
AUTHORS_PPO = {"batch_size": 64, "n_epochs": 10, "lr_offset": 0.2}
PRESET_PPO = {"paper": {}, "authors-code": AUTHORS_PPO, "table1": AUTHORS_PPO}
# Whether each preset fits the encoder before PPO's epochs: the authors' encoder trained in a
# callback at each rollout's end, which SB3 runs before PPO's epochs; Algorithm 1 fits it after.
FIT_BEFORE_PPO = {"paper": False, "authors-code": True, "table1": True}


@dataclass(frozen=True)
class EncoderConfig:
    """The encoder's own supervised training on each rollout's frames."""

    # What its head predicts (``models.objectives``): the normalised target by default.
    objective: str = DEFAULT_OBJECTIVE
    lr: float = 2.5e-4
    epochs: int = 2
    batch_size: int = 64
    # When it trains: after PPO's epochs (False, the paper's Algorithm 1: the policy then acts
    # with an encoder it was not updated with), or before them (True, the authors' code: PPO's
    # epochs use the fitted encoder's features, those the next rollout acts with).
    fit_before_ppo: bool = False
    # The authors' restart rule: a run whose loss is still above ``abandon_loss`` after the
    # update that passes ``abandon_steps`` is abandoned, and a grid runs the next seed in its
    # place (docs/table1.md). None: never abandon.
    abandon_steps: int = role(SELECTION, default=50_000)
    abandon_loss: float | None = role(SELECTION, default=OBJECTIVES[DEFAULT_OBJECTIVE].abandon_loss)

    def __post_init__(self) -> None:
        check_fields(self)
        _at_least_one(self, "epochs", "batch_size", "abandon_steps")
        _within(self, "lr", "(0", "inf)")  # (an encoder that diverges abandons its run)
        objective(self.objective)
        if self.abandon_loss is not None and not 0 <= self.abandon_loss < math.inf:
            raise ValueError(
                f"encoder.abandon_loss must be a number >= 0, or none, got {self.abandon_loss}"
            )


def preset_ppo(preset: str, **changes: Any) -> PPOConfig:
    return PPOConfig(**{**PRESET_PPO[preset], **changes})


def preset_encoder(preset: str, **changes: Any) -> EncoderConfig:
    return EncoderConfig(**{"fit_before_ppo": FIT_BEFORE_PPO[preset], **changes})


@dataclass(frozen=True)
class TrainConfig:
    """Everything a run needs; saved as config.json in its run folder."""

    # A registered task, or the path of a task file; several, comma-separated, train one policy
    # on every arm ("planar,planar3": an any-arm model, its envs dealt out over the arms).
    env: str = role(AXIS, default="planar")
    model: str = role(AXIS, default="cnn-gn")
    input_models: bool | None = None  # None: the model's default (False only for "mlp")
    node_actions: str = "pooled"
    preset: str = role(AXIS, default=DEFAULT_PRESET)
    steps: int = role(EXECUTION, default=1_000_000)  # the budget: a rerun may train on
    seed: int = role(AXIS, default=0)
    n_envs: int = 20
    # env worker processes; None: one per core; 0: in-process
    workers: int | None = role(EXECUTION, default=None)
    ppo: PPOConfig = field(default_factory=lambda: preset_ppo(DEFAULT_PRESET))
    encoder: EncoderConfig = field(default_factory=lambda: preset_encoder(DEFAULT_PRESET))
    # Evaluation and checkpoints, in env steps.
    eval_every: int = 25_000
    eval_episodes: int = 20
    eval_seed: int = 1_000_000
    checkpoint_every: int = role(EXECUTION, default=50_000)
    device: str = role(EXECUTION, default="cpu")
    # PyTorch threads for the PPO and encoder updates; None: the cores that other processes
    # leave idle, measured before each update (every core on a machine of its own, one beside
    # another training). Inference during collection and evaluation always runs on one
    # thread, as the env workers hold the cores. One by default: beside another training, two
    # threads slowed each (BENCHMARKS.md).
    update_threads: int | None = role(EXECUTION, default=1)
    # The task, whole; None: read from ``env``'s task file under the preset's env preset.
    task: TaskConfig | None = None
    # The other arms' tasks on several arms (``env``'s second and later); None: read as ``task``.
    more_tasks: tuple[TaskConfig, ...] | None = None
    # A run folder whose best model the policy starts from (fine-tuning, also on another arm
    # for the *-any-arm models); None: from scratch.
    init_from: str | None = None
    # Domain randomisation of the training envs (the task's [randomise] table); evaluation
    # always sees the scene as the task file builds it.
    randomise: bool = False

    def __post_init__(self) -> None:
        check_fields(self)
        _check("preset", self.preset, TRAIN_PRESETS)
        check_ablations(self.model, self.input_models, self.node_actions)
        _at_least_one(self, "steps", "n_envs", "eval_every", "eval_episodes", "checkpoint_every")
        if self.workers is not None and self.workers < 0:
            raise ValueError(f"workers must be 0 (in-process) or more, got {self.workers}")
        if self.update_threads is not None and self.update_threads < 1:
            raise ValueError(f"update_threads must be 1 or more, got {self.update_threads}")
        if self.eval_seed < 0:
            raise ValueError(f"eval_seed must be 0 or more, got {self.eval_seed}")
        if not re.fullmatch(r"cpu|cuda(:\d+)?|mps", self.device):
            raise ValueError(f"device must be cpu, cuda, cuda:N or mps, got {self.device!r}")
        names = self.env.split(",")
        if self.task is None:
            object.__setattr__(self, "task", task_config(names[0], ENV_PRESET[self.preset]))
        if self.more_tasks is None:
            more = tuple(task_config(name, ENV_PRESET[self.preset]) for name in names[1:])
            object.__setattr__(self, "more_tasks", more)
        if len(names) > 1 and len(self.more_tasks) != len(names) - 1:
            raise ValueError(
                f"env {self.env!r} names {len(names)} arms; more_tasks holds "
                f"{len(self.more_tasks)} tasks, not the {len(names) - 1} others"
            )
        if self.more_tasks:
            self._check_arms()
        if self.randomise and not self.camera:
            raise ValueError(
                f"randomise changes what the camera sees; model {self.model!r} sees no images"
            )
        if self.randomise and self.task.randomise is None:
            raise ValueError(f"task {self.task.name} has no [randomise] table to randomise with")
        camera = self.task.camera
        if self.camera and (camera.width_px, camera.height_px) != IMAGE_SIZE:
            raise ValueError(
                f"model {self.model!r} sees {IMAGE_SIZE[0]}x{IMAGE_SIZE[1]} images; task "
                f"{self.task.name}'s camera gives {camera.width_px}x{camera.height_px}"
            )

    def _check_arms(self) -> None:
        """A run on several arms: an any-arm model, distinct arms, one camera for all, an env
        of each arm at least."""
        if not variant(self.model).any_arm:
            raise ValueError(f"training on several arms: model {self.model!r} {SIZED_BY_JOINTS}")
        names = [task.name for task in self.tasks]
        if len(set(names)) < len(names):
            raise ValueError(f"--env names a task twice: {self.env}")
        if self.camera and any(task.camera != self.task.camera for task in self.more_tasks):
            raise ValueError(f"the arms' cameras differ ({', '.join(names)}): the encoder sees one")
        if self.n_envs < len(names):
            raise ValueError(f"n_envs {self.n_envs} is fewer than the {len(names)} arms")
        if self.randomise and any(task.randomise is None for task in self.more_tasks):
            raise ValueError("randomise needs a [randomise] table in every arm's task")

    @property
    def tasks(self) -> tuple[TaskConfig, ...]:
        """Every arm's task: ``task`` first."""
        return (self.task, *self.more_tasks)

    @property
    def arms(self) -> str:
        """The arms' task names, joined by "+" (one name on one arm)."""
        return "+".join(task.name for task in self.tasks)

    def policy_kwargs(self, graph: Any, more_graphs: tuple = ()) -> dict:
        """The policy's ``policy_kwargs`` for this run, on the env's kinematic graph (and, on
        several arms, the others' graphs)."""
        camera = self.task.camera
        return PolicyOptions(
            self.model, graph, self.input_models, self.node_actions,
            camera.pixel_mean, camera.pixel_std, self.encoder.objective, more_graphs,
        ).kwargs()  # fmt: skip

    @property
    def camera(self) -> bool:
        return variant(self.model).uses_images

    @property
    def rollout(self) -> int:
        """Env steps per PPO rollout."""
        return self.n_envs * self.ppo.n_steps

    @property
    def key(self) -> TrialKey:
        """The trial's identity (``training.settings.trial``): what it changes from its preset's
        defaults and its task file (a model that does not see ignores the camera and the
        encoder), and its seed."""
        registered = all(task.name in TASKS for task in self.tasks)
        files = self.tasks
        if registered:
            files = tuple(task_config(task.name, ENV_PRESET[self.preset]) for task in self.tasks)
        base = train_config(
            self.preset, env=self.env, model=self.model, task=files[0], more_tasks=files[1:]
        )
        ours, theirs = defining(self), defining(base)
        default = variant(self.model).input_models
        for values, config in ((ours, self), (theirs, base)):
            values["input_models"] = default if config.input_models is None else config.input_models
            del values["more_tasks"]  # each other arm's task field by field, named by the arm
            for task in config.more_tasks:
                values.update(defining(task, f"task.{task.name}."))
        tasks = ("task.", *(f"task.{task.name}." for task in self.more_tasks))
        ignored = () if self.camera else ("encoder.", *(f"{t}camera." for t in tasks))
        if not self.randomise:  # a table it never drew from
            ignored += tuple(f"{t}randomise" for t in tasks)
        changes = tuple(
            (name.removeprefix("task."), IDENTITY.get(name, lambda v: v)(value))
            for name, value in ours.items()
            if not name.startswith(ignored) and value != theirs[name]
        )
        seen = [task.to_dict() for task in self.tasks]
        for task in seen:
            if not self.camera:
                task.pop("camera")
            if not self.randomise:
                task.pop("randomise")
        seen = seen[0] if len(seen) == 1 else seen
        task_json = "" if registered else json.dumps(seen, sort_keys=True)
        return TrialKey(self.arms, self.model, self.preset, changes, self.seed, task_json)

    @property
    def cell(self) -> str:
        """What the trial is, without its seed (``key``'s slug)."""
        return self.key.cell.slug

    @property
    def name(self) -> str:
        """The default run folder name: the cell and the seed."""
        return self.key.slug

    def replace(self, **changes) -> TrainConfig:
        if {"env", "preset"} & set(changes):  # read the tasks again, unless given
            changes.setdefault("task", None)
            changes.setdefault("more_tasks", None)
        return dataclasses.replace(self, **changes)

    def to_json(self) -> str:
        return json.dumps({"schema": SCHEMA, **dataclasses.asdict(self)}, indent=2)

    @classmethod
    def from_json(cls, path: Path) -> TrainConfig:
        try:
            data = read_json(Path(path))
        except (OSError, ValueError) as error:
            raise ValueError(f"cannot read the run configuration {path}: {error}") from error
        return cls.from_dict(data, str(path))

    @classmethod
    def from_dict(cls, data: dict, where: str = "configuration") -> TrainConfig:
        """From config.json's data (also of before the sub-configs), checking keys and types."""
        try:
            data = _upgrade(data)
        except ValueError as error:
            raise ValueError(f"{where}: {error}") from error
        return from_dict(cls, data, where)


# How each task file has changed since flat config.json files (which hold no task) were written:
# such a run ran on its task file with these values.
TASK_CHANGES_SINCE_FLAT = {
    "iiwa": {
        "control_period": 0.02,
        "plant_time_step": 0.02,
        "camera": {"pixel_mean": 0.885, "pixel_std": 0.14},
    }
}


# config.json's layout: files without "schema" are older (read by their shape in _upgrade).
SCHEMA = 1


def _upgrade(data: Any) -> Any:
    """A config.json of an older shape in today's (the one place that reads old files): before
    the sub-configs (flat PPO and encoder_* keys, no task), with the task as it was then; the
    encoder's renamed keys."""
    if not isinstance(data, dict):
        return data
    data = dict(data)
    schema = data.pop("schema", None)
    if schema is not None:
        if type(schema) is not int or not 1 <= schema <= SCHEMA:
            raise ValueError(
                f"schema {schema!r}: this graphreach reads config.json schemas up to {SCHEMA}"
            )
        return data
    data = {"preset": "paper", **data}  # written before the presets, or when paper was the default
    if "ppo" in data:
        return {**data, "encoder": _renamed(data["encoder"])} if "encoder" in data else data
    data = dict(data)
    env, preset = data.get("env"), data["preset"]
    if "task" not in data and env in TASK_CHANGES_SINCE_FLAT and preset in ENV_PRESET:
        now = task_config(env, ENV_PRESET[preset]).to_dict()
        changes = TASK_CHANGES_SINCE_FLAT[env]
        data["task"] = {
            **now,
            **changes,
            "camera": {**now["camera"], **changes.get("camera", {})},
        }
    ppo = {f.name: data.pop(f.name) for f in dataclasses.fields(PPOConfig) if f.name in data}
    encoder = {
        key.removeprefix("encoder_"): data.pop(key)
        for key in list(data)
        if key.startswith("encoder_")
    }
    return {**data, "ppo": ppo, "encoder": _renamed(encoder)}


# The restart rule's settings were a warning's before it was enforced (same values).
ENCODER_RENAMED = {"warn_steps": "abandon_steps", "warn_loss": "abandon_loss"}


def _renamed(encoder: Any) -> Any:
    """The encoder's settings under today's names."""
    if not isinstance(encoder, dict):
        return encoder
    both = [old for old, new in ENCODER_RENAMED.items() if old in encoder and new in encoder]
    if both:
        raise ValueError(f"encoder: {both[0]} is {ENCODER_RENAMED[both[0]]}'s old name; keep one")
    return {ENCODER_RENAMED.get(key, key): value for key, value in encoder.items()}


def _check(what: str, value: str, valid: tuple[str, ...]) -> None:
    if value not in valid:
        raise ValueError(f"unknown {what} {value!r}; valid: {', '.join(valid)}")


def _within(config: Any, name: str, low: str, high: str) -> None:
    """``check_within``, the setting named as on the command line (``ppo.gamma``)."""
    owner = {PPOConfig: "ppo.", EncoderConfig: "encoder."}.get(type(config), "")
    check_within(config, name, low, high, f"{owner}{name}")


def _at_least_one(config: Any, *names: str) -> None:
    for name in names:
        if getattr(config, name) < 1:
            raise ValueError(f"{name} must be at least 1, got {getattr(config, name)}")


SUB_CONFIGS = {"ppo": PPOConfig, "encoder": EncoderConfig}


def setting_names() -> list[str]:
    """Every key ``--set`` takes: top-level fields, and ``ppo.*`` / ``encoder.*`` (PPO's also
    without the prefix)."""
    top = [
        f.name
        for f in dataclasses.fields(TrainConfig)
        if f.name not in (*SUB_CONFIGS, "task", "more_tasks")
    ]
    nested = [f"{p}.{f.name}" for p, c in SUB_CONFIGS.items() for f in dataclasses.fields(c)]
    return top + nested


def parse_settings(items: list[str]) -> dict:
    """``["batch_size=64", "encoder.lr=1e-4"]`` -> TrainConfig overrides (sub-configs as dicts),
    converted by the fields' annotations (``diagrams.config.parse_settings``); PPO's settings
    also without ``ppo.``. The task is set by its task file, not here."""
    valid = setting_names()
    for item in items:
        key, equals, _ = item.partition("=")
        if equals and key not in valid and f"ppo.{key}" not in valid:
            raise ValueError(f"unknown setting {key!r} in --set; valid: {', '.join(valid)}")
    ppo = {f.name for f in dataclasses.fields(PPOConfig)}
    named = [
        f"ppo.{item}" if item.partition("=")[0] in ppo and "=" in item else item for item in items
    ]
    return parse_task_settings(TrainConfig, named)


def train_config(preset: str = DEFAULT_PRESET, **overrides) -> TrainConfig:
    """The preset's configuration with any field overridden (``ppo``/``encoder`` as dicts of
    their fields).

    ``paper``: 32 minibatches of 160, 4 epochs, lr 2.5e-4 min(1, 5/4 - t/T), the encoder fitted
    after PPO's epochs. ``authors-code``: what their code ran (SB3's defaults, batch 64 and 10
    epochs; lr offset 0.2; the encoder fitted before PPO's epochs) on the authors-code env
    preset. ``table1``: the authors' training on the paper's env.
    """
    _check("preset", preset, TRAIN_PRESETS)
    unknown = set(overrides) - {f.name for f in dataclasses.fields(TrainConfig)}
    if unknown:
        raise ValueError(f"unknown training settings: {', '.join(sorted(unknown))}")
    ppo = preset_ppo(preset, **overrides.pop("ppo", {}))
    encoder = preset_encoder(preset, **overrides.pop("encoder", {}))
    return TrainConfig(preset=preset, ppo=ppo, encoder=encoder, **overrides)
