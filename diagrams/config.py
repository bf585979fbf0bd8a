"""Task configurations, read from task files: every number of a reaching task, and its presets.

A task is a TOML file beside its SDF (``sdf/<name>.task.toml``; format in
docs/environments.md): the fields of ``TaskConfig``, a ``[camera]`` table, and
``[presets.<name>]`` tables of overrides on top (the ``paper`` preset is the file itself). A
file may ``inherits = "<task or task file>"``: its values go on top of that task's. The
registry (``TASKS``) is every task file under sdf/; ``task_config`` also takes the path of a task
file anywhere, so a new arm is data only.

Observation normalisation:
  - joint angle: ``wrap(q + angle_offset) / angle_scale`` where ``wrap`` maps into [-pi, pi) when
    ``wrap_angles`` is set; otherwise ``(q + angle_offset) / angle_scale``;
  - joint velocity: ``qdot / velocity_scale`` (``None`` means each joint's velocity limit);
  - end-effector position (when ``end_effector_scale`` is set): ``p_WE / end_effector_scale``;
  - the joint's Jacobian column (when ``jacobian_scale`` is set): the end effector's velocity in
    the world frame per unit velocity of the joint, ``a_W x (p_WE - p_WJ)`` (m/rad), divided by
    ``jacobian_scale``: what the joint does to the end effector, the same kind of number on
    every arm (a joint's axis and place, which a shared node-level head cannot otherwise tell);
  - target: ``(x, y) / target_scale``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import sdf

TASK_SUFFIX = ".task.toml"
TARGET_SAMPLERS = ("disc-uniform-area", "signed-radius", "annulus")
BASE_PRESET = "paper"
MAX_EPISODE_STEPS = 100_000
MAX_PLANT_STEPS_PER_CONTROL = 1_000
# Plant steps in an episode: 200 times the tasks' 251-501, short of a scripted-reach report or
# an evaluation that runs for days (seen: 284 ms a step at 1,000 plant steps each).
MAX_PLANT_STEPS_PER_EPISODE = 100_000
MAX_TARGET_RADIUS = 100.0  # m: far beyond any arm's reach, short of what overflows a pose


@dataclass(frozen=True)
class CameraConfig:
    """A top-down pinhole camera looking along -z; image rows run along -y, columns along +x."""

    height: float  # metres above the world origin
    view_half_width: float  # half the side of the square seen at z = 0, metres
    width_px: int = 100
    height_px: int = 100
    clear_color: tuple[float, float, float] = (0.9, 0.9, 1.0)
    sun: bool = False  # a sun and a fill light instead of the flat headlight
    blur: bool = False  # 3x3 Gaussian on the grey image (the authors' 3D pipeline)
    # The encoder's input normalisation, (grey / 255 - pixel_mean) / pixel_std; by default the
    # authors' 2D one. Check a new scene's with `python -m training.encoder_probe --env TASK`.
    pixel_mean: float = 0.885
    pixel_std: float = 0.14
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # metres along world x, y, z
    tilt: tuple[float, float] = (0.0, 0.0)  # degrees about the camera's own x and y axes

    def __post_init__(self) -> None:
        check_fields(self)
        _finite(self)
        _positive(self, "height", "view_half_width", "width_px", "height_px", "pixel_std")
        if max(map(abs, self.offset)) > 1.0 or max(map(abs, self.tilt)) > 30.0:
            raise ValueError(
                f"camera offset (at most 1 m a coordinate) or tilt (at most 30 degrees) out of "
                f"range: offset {list(self.offset)}, tilt {list(self.tilt)}"
            )

    @property
    def fov_y(self) -> float:
        return 2.0 * math.atan(self.view_half_width / self.height)


Range = tuple[float, float]
MAX_DISTRACTORS = 3  # the blocks of sdf/distractors_random.sdf


@dataclass(frozen=True)
class RandomiseConfig:
    """What a randomised scene draws at each episode's start (a task file's ``[randomise]``
    table; ``diagrams.randomise`` draws and sets it). Ranges are ``[low, high]``, drawn
    uniformly, each quantity from its own RNG stream; ``[0, 0]`` (or an empty ``floors``)
    leaves that part as the task file has it. The light, the colours and the target's size are
    drawn every ``reconfigure_every`` episodes (0: never), the rest every episode."""

    reconfigure_every: int = 5  # episodes between draws of the light, colours and target size
    light_intensity: Range = (0.5, 1.0)  # of a directional light, beside a 0.35 headlight
    light_tilt: Range = (0.0, 45.0)  # degrees from straight down; its azimuth is uniform
    floors: tuple[str, ...] = ("plain", "floor_tiles.png", "floor_checker.png", "floor_speckle.png")
    floor_grey: Range = (0.3, 0.9)  # a plain floor's grey, a texture's tint
    link_tint: Range = (-0.15, 0.15)  # added to each colour channel of each arm link
    target_tint: Range = (-0.1, 0.1)  # added to each colour channel of the target
    target_size: Range = (0.85, 1.15)  # the target's width, as a factor
    camera_shift: Range = (-0.02, 0.02)  # metres, along each world axis
    camera_tilt: Range = (-2.0, 2.0)  # degrees, about the camera's x and y axes
    distractors: tuple[int, int] = (0, MAX_DISTRACTORS)  # blocks on the floor, in view
    noise: Range = (0.0, 4.0)  # standard deviation of Gaussian pixel noise, grey levels
    blur: float = 0.25  # the chance of a 3x3 Gaussian blur in an episode

    def __post_init__(self) -> None:
        check_fields(self)
        bounds = {
            "light_intensity": (0.0, 2.0),
            "light_tilt": (0.0, 80.0),
            "floor_grey": (0.0, 1.0),
            "link_tint": (-1.0, 1.0),
            "target_tint": (-1.0, 1.0),
            "target_size": (0.25, 3.0),
            "camera_shift": (-0.5, 0.5),
            "camera_tilt": (-20.0, 20.0),
            "distractors": (0, MAX_DISTRACTORS),
            "noise": (0.0, 64.0),
        }
        for name, (lowest, highest) in bounds.items():
            low, high = getattr(self, name)
            if not (lowest <= low <= high <= highest):
                raise ValueError(
                    f"randomise.{name} must be [low, high] with {lowest:g} <= low <= high <= "
                    f"{highest:g}, got {[low, high]}"
                )
        if not 0.0 <= self.blur <= 1.0:
            raise ValueError(f"randomise.blur is a chance in [0, 1], got {self.blur}")
        if self.reconfigure_every < 0:
            raise ValueError(
                f"randomise.reconfigure_every must be 0 or more, got {self.reconfigure_every}"
            )
        for floor in self.floors:
            if floor != "plain" and not (floor.endswith(".png") and _shipped(floor)):
                raise ValueError(
                    f"randomise.floors: {floor!r} is neither 'plain' nor a PNG texture (a file "
                    f"name under {sdf.DIR}, or an absolute path)"
                )


@dataclass(frozen=True)
class TaskConfig:
    """One reaching task: robot, scene, control, target distribution, reward, observations."""

    name: str
    robot_sdf: str  # file name under sdf/, or an absolute path
    target_sdf: str
    camera: CameraConfig
    control_period: float  # seconds per env step
    plant_time_step: float
    velocity_gain: float  # 1/s; commanded acceleration = gain * (v_cmd - v)
    max_steps: int
    success_distance: float  # metres
    success_bonus: float
    target_sampler: str
    target_radius: tuple[float, float]  # metres, (low, high)
    target_scale: float  # the normalised target is (x, y) / target_scale
    wrap_angles: bool
    angle_offset: float
    angle_scale: float
    scene_sdfs: tuple[str, ...] = ()
    held_joints: tuple[str, ...] = ()  # actuated joints held at 0 by the controller
    velocity_scale: float | None = None  # None: each joint's velocity limit
    end_effector_scale: tuple[float, float, float] | None = None  # None: no end-effector features
    jacobian_scale: float | None = None  # m/rad; None: no Jacobian-column features
    # Joint angles (rad) at the start of every episode, by joint name; others start at 0.
    initial_positions: tuple[tuple[str, float], ...] = ()
    report_threshold: float | None = None  # the evaluation return the report counts as solved
    randomise: RandomiseConfig | None = None  # what a randomised env draws; None: it cannot be

    def __post_init__(self) -> None:
        check_fields(self)
        if not is_plain_name(self.name):
            raise ValueError(
                f"task name {self.name!r} must be one plain name (no '/', '..' or control "
                "characters): it names run folders"
            )
        if self.target_sampler not in TARGET_SAMPLERS:
            raise ValueError(
                f"unknown target_sampler {self.target_sampler!r}; "
                f"valid: {', '.join(TARGET_SAMPLERS)}"
            )
        low, high = self.target_radius
        lowest = -MAX_TARGET_RADIUS if self.target_sampler == "signed-radius" else 0.0
        if not (lowest <= low <= high <= MAX_TARGET_RADIUS and high > 0):
            raise ValueError(
                f"target_radius must be [low, high] with {lowest:g} <= low <= high <= "
                f"{MAX_TARGET_RADIUS:g} m and high > 0 (target_sampler {self.target_sampler}); "
                f"got {list(self.target_radius)}"
            )
        _finite(self)
        _positive(self, "control_period", "plant_time_step", "velocity_gain", "max_steps")
        _positive(self, "success_distance", "target_scale", "angle_scale")
        for name in ("velocity_scale", "jacobian_scale"):
            if getattr(self, name) is not None:
                _positive(self, name)
        check_within(self, "velocity_gain", "(0", "1e12]")  # (1e9 diverges: the guard's tests)
        check_within(self, "success_bonus", "[-1e6", "1e6]")
        for name in ("target_scale", "angle_scale", "velocity_scale", "jacobian_scale"):
            if getattr(self, name) is not None:
                check_within(self, name, "[1e-6", "1e6]")
        steps = self.control_period / self.plant_time_step
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ValueError(
                f"control_period {self.control_period} must be a whole multiple of "
                f"plant_time_step {self.plant_time_step}"
            )
        # Bounds that keep an episode finite in time: a config.json from someone else could
        # otherwise make one evaluation (or the report's scripted reach) run for ever.
        plant_steps = round(steps) * self.max_steps
        if (
            steps > MAX_PLANT_STEPS_PER_CONTROL
            or self.max_steps > MAX_EPISODE_STEPS
            or plant_steps > MAX_PLANT_STEPS_PER_EPISODE
        ):
            raise ValueError(
                f"an episode may have at most {MAX_EPISODE_STEPS:,} steps of at most "
                f"{MAX_PLANT_STEPS_PER_CONTROL:,} plant steps each, and "
                f"{MAX_PLANT_STEPS_PER_EPISODE:,} plant steps in all; got max_steps "
                f"{self.max_steps:,} and {steps:g} plant steps a control period"
            )

    @property
    def joint_features(self) -> int:
        """Features per joint node: [q, qdot], then [ee_x, ee_y, ee_z] with
        ``end_effector_scale``, then the Jacobian column [j_x, j_y, j_z] with ``jacobian_scale``."""
        return 2 + 3 * (self.end_effector_scale is not None) + 3 * (self.jacobian_scale is not None)

    def replace(self, **changes) -> TaskConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-ready: what a run folder's config.json keeps, so the run's env can be rebuilt."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict, where: str = "task") -> TaskConfig:
        """The inverse of ``to_dict`` (lists for tuples), with errors that name ``where``."""
        return from_dict(cls, data, where)


def is_plain_name(name: str) -> bool:
    """Whether ``name`` is one plain file or folder name: not empty, ``.`` or ``..``, no ``/``
    or control characters (a task's name becomes part of its run folders' names)."""
    return name not in ("", ".", "..") and "/" not in name and name.isprintable()


def from_dict(cls: type, data: Any, where: str) -> Any:
    """A (nested) config dataclass from plain data, checking keys and types."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a table of settings, got {data!r}")
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - fields
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; valid: {', '.join(fields)}")
    hints = typing.get_type_hints(cls)
    values = {key: _convert(hints[key], value, f"{where}.{key}") for key, value in data.items()}
    try:
        return cls(**values)
    except (TypeError, ValueError) as error:  # a required key is missing, or a bad value
        raise ValueError(f"{where}: {error}") from error


def _convert(hint: Any, value: Any, where: str) -> Any:
    """``value`` as ``hint`` (lists become tuples, tables dataclasses); else a ValueError."""
    if dataclasses.is_dataclass(hint):
        return from_dict(hint, value, where)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple and isinstance(value, list | tuple):
        items = args[:1] * len(value) if args[-1:] == (Ellipsis,) else args
        if len(items) != len(value):
            raise ValueError(f"{where}: expected {len(items)} values, got {value!r}")
        pairs = enumerate(zip(items, value, strict=True))
        return tuple(_convert(h, v, f"{where}[{i}]") for i, (h, v) in pairs)
    if origin in (types.UnionType, typing.Union):
        if value is None and type(None) in args:
            return None
        (hint,) = [a for a in args if a is not type(None)]
        return _convert(hint, value, where)
    return value  # scalars: checked by check_fields


def parse_settings(cls: type, items: list[str], flag: str = "--set") -> dict[str, Any]:
    """``["a=1", "camera.b=true"]`` -> ``{"a": 1, "camera": {"b": True}}``, each value converted
    by its field's annotation in ``cls`` (``parse_setting``); errors name the key."""
    settings: dict[str, Any] = {}
    for item in items:
        key, equals, text = item.partition("=")
        if not equals or not key:
            raise ValueError(f"{flag} {item!r}: expected KEY=VALUE")
        *groups, name = key.split(".")
        owner, table = cls, settings
        for group in groups:
            owner = _field_hints(owner, key, flag).get(group)
            if not dataclasses.is_dataclass(owner):
                raise ValueError(f"{flag} {key}: {group} is not a table of settings")
            table = table.setdefault(group, {})
        hint = _field_hints(owner, key, flag).get(name)
        if hint is None or dataclasses.is_dataclass(hint):
            valid = ", ".join(_field_hints(owner, key, flag))
            raise ValueError(f"unknown setting {key!r} in {flag}; valid here: {valid}")
        try:
            table[name] = parse_setting(text, hint, key)
        except ValueError as error:
            raise ValueError(f"{flag} {item}: {error}") from None
    return settings


def _field_hints(cls: Any, key: str, flag: str) -> dict[str, Any]:
    if not dataclasses.is_dataclass(cls):
        raise ValueError(f"{flag} {key}: not a setting")
    return typing.get_type_hints(cls)


def parse_setting(text: str, hint: Any, where: str) -> Any:
    """Command-line ``text`` as a value of the annotation ``hint``: bools true/false, ints also
    as 1e6 or 1_000_000, ``none`` for an optional setting, tuples comma-separated."""
    lowered = text.strip().lower()
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (types.UnionType, typing.Union):
        if lowered == "none" and type(None) in args:
            return None
        (hint,) = [a for a in args if a is not type(None)]
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple:
        items = [item for item in text.split(",") if item.strip()]
        hints = args[:1] * len(items) if args[-1:] == (Ellipsis,) else args
        if len(hints) != len(items):
            raise ValueError(f"{where} takes {len(hints)} comma-separated values, not {text!r}")
        return tuple(parse_setting(t, h, where) for t, h in zip(items, hints, strict=True))
    try:
        if hint is bool:
            return {"true": True, "false": False}[lowered]
        if hint is int:
            number = float(text)
            if not number.is_integer():
                raise ValueError
            return int(number)
        if hint is float:
            return float(text)
    except (ValueError, KeyError, OverflowError):
        kind = {bool: "true or false", int: "an integer", float: "a number"}[hint]
        raise ValueError(f"{where} takes {kind}, not {text!r}") from None
    if hint is str:
        return text
    raise ValueError(f"{where} cannot be set from the command line")


def replace_settings(config: Any, settings: dict[str, Any]) -> Any:
    """``config`` with ``settings`` (``parse_settings``'s nested dicts) in place."""
    changes = {
        key: replace_settings(getattr(config, key), value) if isinstance(value, dict) else value
        for key, value in settings.items()
    }
    return dataclasses.replace(config, **changes)


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    """``typing.get_type_hints``, once a class: it costs 0.3 ms a call, and an episode's
    randomised camera makes a config."""
    return typing.get_type_hints(cls)


def check_fields(config: Any) -> None:
    """Raise a ValueError naming the field whose value is not of its declared scalar type."""
    hints = _type_hints(type(config))
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if not _matches(hints[field.name], value):
            raise ValueError(
                f"{type(config).__name__}.{field.name} must be {_describe(hints[field.name])}, "
                f"got {value!r}"
            )


def _matches(hint: Any, value: Any) -> bool:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (types.UnionType, typing.Union):
        return any(_matches(a, value) for a in args)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if origin is tuple:
        if not isinstance(value, tuple):
            return False
        items = args[:1] * len(value) if args[-1:] == (Ellipsis,) else args
        return len(items) == len(value) and all(map(_matches, items, value))
    if isinstance(hint, type):
        return isinstance(value, hint)
    return True


def _describe(hint: Any) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


def _shipped(name: str) -> bool:
    """Whether ``sdf.path`` finds ``name`` (a file name under sdf/, or an absolute path)."""
    try:
        sdf.path(name)
    except FileNotFoundError:
        return False
    return True


def _finite(config: Any) -> None:
    """Raise a ValueError naming the first float field (or float in a tuple) that is not
    finite: NaN or infinite settings surface only later, as a policy that is no longer finite."""
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        values = value if isinstance(value, tuple) else (value,)
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            raise ValueError(f"{type(config).__name__}.{field.name} must be finite, got {value!r}")


def check_within(config: Any, name: str, low: str, high: str, label: str | None = None) -> None:
    """Raise a ValueError unless the setting ``name`` is finite and in the interval ``low``,
    ``high`` (written "(0", "1]"); the message calls it ``label`` (default: Class.name)."""
    value = getattr(config, name)
    lo, hi = float(low[1:]), float(high[:-1])
    above = value > lo if low[0] == "(" else value >= lo
    below = value < hi if high[-1] == ")" else value <= hi
    if not (math.isfinite(value) and above and below):
        label = label or f"{type(config).__name__}.{name}"
        raise ValueError(f"{label} must be in {low}, {high}, got {value}")


def _positive(config: Any, *names: str) -> None:
    for name in names:
        if not (0 < getattr(config, name) < math.inf):
            raise ValueError(
                f"{type(config).__name__}.{name} must be positive and finite, "
                f"got {getattr(config, name)}"
            )


def _registry() -> dict[str, Path]:
    return {p.name.removesuffix(TASK_SUFFIX): p for p in sorted(sdf.DIR.glob(f"*{TASK_SUFFIX}"))}


TASK_FILES: dict[str, Path] = _registry()
TASKS: tuple[str, ...] = tuple(TASK_FILES)


def task_file(task: str | Path) -> Path:
    """The task file of a registered task name, or ``task`` itself if it is a task file."""
    if isinstance(task, str) and task in TASK_FILES:
        return TASK_FILES[task]
    path = Path(task)
    if path.suffix == ".toml" or path.is_file():
        if not path.is_file():
            raise FileNotFoundError(f"task file not found: {path}")
        return path.resolve()
    raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(TASKS)}, or a task file")


def presets(task: str | Path) -> tuple[str, ...]:
    """The presets of a task: ``paper`` (the file itself) and its ``[presets.*]`` tables (its
    base's too)."""
    return (BASE_PRESET, *_load(task_file(task)).get("presets", {}))


def task_config(task: str | Path, preset: str = BASE_PRESET, **overrides) -> TaskConfig:
    """The configuration of ``task`` (a registered name or a task file) under ``preset``, with
    any field overridden by keyword."""
    path = task_file(task)
    data = _load(path)
    table = data.pop("presets", {})
    if preset != BASE_PRESET:
        if preset not in table:
            valid = ", ".join((BASE_PRESET, *table))
            raise ValueError(
                f"unknown preset {preset!r} of task {path.name}; valid presets: {valid}"
            )
        data = _merge(data, table[preset])
    data.setdefault("name", path.name.removesuffix(TASK_SUFFIX).removesuffix(".toml"))
    data.setdefault("scene_sdfs", [])
    if isinstance(data.get("initial_positions"), dict):
        data["initial_positions"] = list(data["initial_positions"].items())
    config = TaskConfig.from_dict(data, where=str(path))
    unknown = set(overrides) - {f.name for f in dataclasses.fields(TaskConfig)}
    if unknown:
        raise ValueError(f"unknown TaskConfig fields: {', '.join(sorted(unknown))}")
    return config.replace(**overrides) if overrides else config


def _load(path: Path, chain: tuple[Path, ...] = ()) -> dict:
    """A task file's data on top of its base's (``inherits``), SDF paths resolved beside the
    file that names them."""
    if path in chain:
        cycle = " -> ".join(p.name for p in (*chain, path))
        raise ValueError(f"task files inherit in a cycle: {cycle}")
    data = _resolve_sdfs(path, _read(path))
    for name, table in data.get("presets", {}).items():
        if not isinstance(table, dict):
            raise ValueError(f"{path}: presets.{name} must be a table of settings")
        data["presets"][name] = _resolve_sdfs(path, table)
    base = data.pop("inherits", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ValueError(f"{path}: inherits must be a task name or a task file, got {base!r}")
    base_path = TASK_FILES.get(base) or (path.parent / base).resolve()
    if not base_path.is_file():
        raise ValueError(
            f"{path}: inherits {base!r}, which is neither a registered task "
            f"({', '.join(TASKS)}) nor a task file beside it"
        )
    inherited = _load(base_path, (*chain, path))
    inherited.pop("name", None)
    return _merge(inherited, data)


def _read(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError) as error:
        raise ValueError(f"cannot read task file {path}: {error}") from error


def _resolve_sdfs(path: Path, data: dict) -> dict:
    """``data`` with its SDF paths relative to the task file ``path``."""
    data = dict(data)
    for key in ("robot_sdf", "target_sdf"):
        if isinstance(data.get(key), str):
            data[key] = _sdf_beside(path, data[key])
    if "scene_sdfs" in data:
        scene = data["scene_sdfs"]
        if not isinstance(scene, list) or not all(isinstance(s, str) for s in scene):
            raise ValueError(f"{path}: scene_sdfs must be a list of SDF files, got {scene!r}")
        data["scene_sdfs"] = [_sdf_beside(path, s) for s in scene]
    return data


def _merge(base: dict, changes: dict) -> dict:
    """``base`` with ``changes`` on top, tables merged key by key."""
    merged = dict(base)
    for key, value in changes.items():
        both_tables = isinstance(value, dict) and isinstance(base.get(key), dict)
        merged[key] = _merge(base[key], value) if both_tables else value
    return merged


def _sdf_beside(task_path: Path, name: str) -> str:
    """A relative SDF path beside its task file, else a shipped SDF of that name (kept as a
    plain name under sdf/); the error for a file in neither place names the one beside."""
    beside = task_path.parent / name
    if Path(name).is_absolute() or task_path.parent == sdf.DIR:
        return name
    if not beside.is_file() and (sdf.DIR / name).is_file():
        return name
    return str(beside)
