"""Named visual shifts: changes a camera on a real bench could see, as data.

A shift changes the scene (a ``TaskConfig`` change: the floor, the light, objects, the camera's
height or lens) and, after the camera, the grey image (exposure, pixel noise). The targets, the
arm and its control stay as they are, so one seed gives the same targets under every shift.
``training.robustness`` evaluates a trained policy under each.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from diagrams.config import TaskConfig

FLOORS = ("floor.sdf", "floor_plain.sdf", "floor_tiles_wide.sdf")
# The same floors 5 cm lower, for a scene without one: under a planar arm, not over its base.
BELOW = {
    "floor_plain.sdf": "floor_plain_below.sdf",
    "floor_tiles_wide.sdf": "floor_tiles_below.sdf",
}


def _camera(**changes) -> Callable[[TaskConfig], TaskConfig]:
    return lambda task: task.replace(camera=dataclasses.replace(task.camera, **changes))


def _higher(metres: float) -> Callable[[TaskConfig], TaskConfig]:
    """The camera ``metres`` higher, its lens the same: the scene looks smaller."""

    def change(task: TaskConfig) -> TaskConfig:
        camera = task.camera
        height = camera.height + metres
        wider = camera.view_half_width * height / camera.height
        return _camera(height=height, view_half_width=wider)(task)

    return change


def _wider(factor: float) -> Callable[[TaskConfig], TaskConfig]:
    """A lens whose field of view is ``factor`` times as wide, from the same place."""
    return lambda task: _camera(view_half_width=task.camera.view_half_width * factor)(task)


def has_floor(task: TaskConfig) -> bool:
    return any(s.rsplit("/", 1)[-1] in FLOORS for s in task.scene_sdfs)


def _floor(sdf: str) -> Callable[[TaskConfig], TaskConfig]:
    """Another floor; where the scene has none, one under the arm (``BELOW``)."""

    def change(task: TaskConfig) -> TaskConfig:
        if not has_floor(task):
            return task.replace(scene_sdfs=(*task.scene_sdfs, BELOW[sdf]))
        others = tuple(s for s in task.scene_sdfs if s.rsplit("/", 1)[-1] not in FLOORS)
        return task.replace(scene_sdfs=(*others, sdf))

    return change


GREEN_TARGETS = {
    "target_disc.sdf": "target_disc_green.sdf",
    "target_cube.sdf": "target_cube_green.sdf",
}


def _green_target(task: TaskConfig) -> TaskConfig:
    """The shipped target in green instead of red (another target is left as it is)."""
    name = task.target_sdf.rsplit("/", 1)[-1]
    if name not in GREEN_TARGETS:
        return task
    return task.replace(target_sdf=task.target_sdf.removesuffix(name) + GREEN_TARGETS[name])


def _distractors(task: TaskConfig) -> TaskConfig:
    """Three flat blocks in view: on the floor, or below the arm's plane where there is none."""
    blocks = "distractors_floor.sdf" if has_floor(task) else "distractors_below.sdf"
    return task.replace(scene_sdfs=(*task.scene_sdfs, blocks))


@dataclass(frozen=True)
class Shift:
    name: str
    description: str
    scene: Callable[[TaskConfig], TaskConfig] = lambda task: task
    exposure: float = 1.0  # grey levels multiplied by it (clipped to 255)
    noise: float = 0.0  # standard deviation of Gaussian pixel noise, in grey levels

    def image(self, grey: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The camera's uint8 grey image as this shift's camera would give it."""
        if self.exposure == 1.0 and self.noise == 0.0:
            return grey
        shifted = grey.astype(np.float64) * self.exposure
        if self.noise:
            shifted += rng.normal(0.0, self.noise, grey.shape)
        return np.clip(np.rint(shifted), 0, 255).astype(np.uint8)


SHIFTS: dict[str, Shift] = {
    shift.name: shift
    for shift in (
        Shift("none", "the scene trained on"),
        Shift("darker", "exposure 20 % lower", exposure=0.8),
        Shift("brighter", "exposure 20 % higher (clipped at white)", exposure=1.2),
        Shift("noise", "Gaussian pixel noise, 8 grey levels", noise=8.0),
        Shift("blur", "a 3x3 Gaussian blur (a camera out of focus)", _camera(blur=True)),
        Shift("sun", "a sun and a fill light instead of the flat headlight", _camera(sun=True)),
        Shift("no sun", "the flat headlight instead of a sun", _camera(sun=False)),
        Shift("plain floor", "a plain floor of one colour", _floor("floor_plain.sdf")),
        Shift("tiled floor", "a floor of concrete tiles", _floor("floor_tiles_wide.sdf")),
        Shift("camera 5 cm higher", "the same lens 5 cm higher", _higher(0.05)),
        Shift("wider lens", "a field of view 5 % wider", _wider(1.05)),
        Shift(
            "camera 5 cm sideways",
            "the camera moved 5 cm along x",
            _camera(offset=(0.05, 0.0, 0.0)),
        ),
        Shift(
            "camera tilted",
            "the camera tilted 3 degrees about its x axis",
            _camera(tilt=(3.0, 0.0)),
        ),
        Shift("green target", "the target green instead of red", _green_target),
        Shift("distractors", "three flat blocks in view", _distractors),
    )
}


def shift(name: str) -> Shift:
    """The shift ``name``; a ValueError lists the valid ones."""
    if name not in SHIFTS:
        raise ValueError(f"unknown shift {name!r}; valid: {', '.join(SHIFTS)}")
    return SHIFTS[name]


def changes_the_scene(shift: Shift, task: TaskConfig) -> bool:
    """Whether ``shift`` changes anything of ``task``'s scene or images (``sun`` on a sunlit
    scene does not)."""
    return shift.scene(task) != task or shift.exposure != 1.0 or shift.noise != 0.0
