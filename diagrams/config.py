"""Task configurations: every number of the reaching tasks, in the paper's and the authors' presets.

Observation normalisation (documented in docs/environments.md):
  - joint angle: ``wrap(q + angle_offset) / angle_scale`` where ``wrap`` maps into [-pi, pi) when
    ``wrap_angles`` is set; otherwise ``(q + angle_offset) / angle_scale``;
  - joint velocity: ``qdot / velocity_scale`` (``None`` means each joint's velocity limit);
  - end-effector position (3D task only): ``p_WE / end_effector_scale`` component-wise;
  - target: ``(x, y) / target_scale``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

TASKS = ("planar", "iiwa")
PRESETS = ("paper", "authors-code")
TARGET_SAMPLERS = ("disc-uniform-area", "signed-radius", "annulus")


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

    @property
    def fov_y(self) -> float:
        return 2.0 * math.atan(self.view_half_width / self.height)


@dataclass(frozen=True)
class TaskConfig:
    """One reaching task: robot, scene, control, target distribution, reward, observations."""

    name: str
    robot_sdf: str  # file name under sdf/, or an absolute path
    target_sdf: str
    scene_sdfs: tuple[str, ...]
    held_joints: tuple[str, ...]  # actuated joints held at 0 by the controller, not commanded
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
    velocity_scale: float | None  # None: each joint's velocity limit
    end_effector_scale: tuple[float, float, float] | None  # None: no end-effector features

    def __post_init__(self) -> None:
        if self.target_sampler not in TARGET_SAMPLERS:
            raise ValueError(
                f"unknown target_sampler {self.target_sampler!r}; "
                f"valid: {', '.join(TARGET_SAMPLERS)}"
            )
        steps = self.control_period / self.plant_time_step
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ValueError(
                f"control_period {self.control_period} must be a whole multiple of "
                f"plant_time_step {self.plant_time_step}"
            )

    @property
    def joint_features(self) -> int:
        """Features per joint node: [q, qdot] or [q, qdot, ee_x, ee_y, ee_z]."""
        return 2 if self.end_effector_scale is None else 5

    def replace(self, **changes) -> TaskConfig:
        return dataclasses.replace(self, **changes)


_PLANAR_PAPER = TaskConfig(
    name="planar",
    robot_sdf="planar_2link.sdf",
    target_sdf="target_disc.sdf",
    scene_sdfs=(),
    held_joints=(),
    # Seen from 10 m, the arm's 3 cm of height shift it by under 0.2 px: nearly orthographic.
    camera=CameraConfig(height=10.0, view_half_width=1.25),
    control_period=0.02,
    plant_time_step=0.02,
    velocity_gain=25.0,
    max_steps=300,
    success_distance=0.2,
    success_bonus=300.0,
    target_sampler="disc-uniform-area",
    target_radius=(0.0, 1.0),
    target_scale=1.0,
    wrap_angles=True,
    angle_offset=0.0,
    angle_scale=math.pi,
    velocity_scale=math.pi,
    end_effector_scale=None,
)

_IIWA_PAPER = TaskConfig(
    name="iiwa",
    robot_sdf="iiwa14.sdf",
    target_sdf="target_cube.sdf",
    scene_sdfs=("floor.sdf",),
    held_joints=("iiwa_joint_7",),
    camera=CameraConfig(height=2.9, view_half_width=1.0, clear_color=(0.75, 0.8, 0.9), sun=True),
    # 50 Hz, as in 2D: with the iiwa's velocity limits a reach then takes 50-100 steps, which
    # puts a good policy's return near the paper's -50 to -60.
    control_period=0.02,
    plant_time_step=0.02,
    velocity_gain=25.0,
    max_steps=500,
    success_distance=0.2,
    success_bonus=10.0,
    target_sampler="annulus",
    target_radius=(0.25, 0.9),
    target_scale=0.9,
    wrap_angles=False,
    angle_offset=0.0,
    angle_scale=math.pi,
    velocity_scale=None,
    end_effector_scale=(1.306, 1.306, 1.306),  # the end effector's height at q = 0
)

_PRESETS: dict[tuple[str, str], TaskConfig] = {
    ("planar", "paper"): _PLANAR_PAPER,
    ("iiwa", "paper"): _IIWA_PAPER,
    # The authors' code: 251-step limit, signed-radius targets, angles as (q mod 2pi - pi) / pi.
    ("planar", "authors-code"): _PLANAR_PAPER.replace(
        max_steps=251,
        target_sampler="signed-radius",
        target_radius=(-1.0, 1.0),
        angle_offset=-math.pi,
    ),
    # The authors' code: 501-step limit, q / 2pi, qdot / 1.9, ee * (1, 1/1.4, 1), target / 1.0.
    ("iiwa", "authors-code"): _IIWA_PAPER.replace(
        max_steps=501,
        target_scale=1.0,
        angle_scale=2.0 * math.pi,
        velocity_scale=1.9,
        end_effector_scale=(1.0, 1.4, 1.0),
        camera=dataclasses.replace(_IIWA_PAPER.camera, blur=True),
    ),
}


def task_config(task: str, preset: str = "paper", **overrides) -> TaskConfig:
    """The configuration of ``task`` under ``preset``, with any field overridden by keyword."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(TASKS)}")
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; valid presets: {', '.join(PRESETS)}")
    config = _PRESETS[(task, preset)]
    unknown = set(overrides) - {f.name for f in dataclasses.fields(TaskConfig)}
    if unknown:
        raise ValueError(f"unknown TaskConfig fields: {', '.join(sorted(unknown))}")
    return config.replace(**overrides) if overrides else config
