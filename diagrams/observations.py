"""The one place that knows the task's ports: observations from them, commands into them.

ReachEnv, PolicySystem and ClosedLoop all build their observations and velocity commands here,
and PolicySystem's input ports are declared here, so adding an observation means the task's
output port, its entry in ``OBSERVED`` and its shape in ``ObservationSpec.shapes``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import InputPort, LeafSystem
from pydrake.systems.sensors import ImageGrey8U

# The vector observations, each an output port of the reaching Diagram of that name, with the
# bounds of its observation space (plus "image" when the policy sees).
OBSERVED: dict[str, tuple[float, float]] = {
    "joint_state": (-np.inf, np.inf),
    "target": (-1.0, 1.0),
}
IMAGE = "image"
# Output ports that describe the outcome of a step (Gymnasium's info, the closed loop's logs).
OUTCOME = ("distance", "success", "end_effector", "target_position")


@dataclass(frozen=True)
class ObservationSpec:
    """Shapes of one task's observation and action, and the rules between ports and policy.

    Observation: ``joint_state`` (n, k) and ``target`` (2,) float32, and ``image`` (1, H, W)
    uint8 when ``image_shape`` is set. Action: n values in [-1, 1] (clipped), scaled by each
    joint's velocity limit into rad/s; NaN, infinite, non-float or mis-shaped actions raise.
    """

    joint_shape: tuple[int, int]
    velocity_limits: tuple[float, ...]
    image_shape: tuple[int, int] | None = None  # (H, W)

    @property
    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Each vector observation's shape (its port holds the flattened values)."""
        return {"joint_state": self.joint_shape, "target": (2,)}

    @property
    def ports(self) -> tuple[str, ...]:
        """The Diagram output ports an observation is read from."""
        return (*OBSERVED, IMAGE) if self.image_shape is not None else tuple(OBSERVED)

    def observation_space(self) -> spaces.Dict:
        observation = {}
        if self.image_shape is not None:
            observation[IMAGE] = spaces.Box(0, 255, (1, *self.image_shape), np.uint8)
        for name, (low, high) in OBSERVED.items():
            observation[name] = spaces.Box(low, high, self.shapes[name], np.float32)
        return spaces.Dict(observation)

    def declare_inputs(self, system: LeafSystem) -> dict[str, InputPort]:
        """Declare on ``system`` one input port per observed port (``ports``), of its size."""
        inputs = {
            name: system.DeclareVectorInputPort(name, int(np.prod(self.shapes[name])))
            for name in OBSERVED
        }
        if self.image_shape is not None:
            height, width = self.image_shape
            image = AbstractValue.Make(ImageGrey8U(width, height))
            inputs[IMAGE] = system.DeclareAbstractInputPort(IMAGE, image)
        return inputs

    def action_space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(self.joint_shape[0],), dtype=np.float32)

    def observation(self, values: dict[str, Any]) -> dict[str, np.ndarray]:
        """The observation from the ports' values (vectors, and the ImageGrey8U), copied.

        Drake owns the memory behind port values: everything returned here is a copy.
        """
        shapes = self.shapes
        observation = {
            name: np.array(values[name], np.float32).reshape(shapes[name]) for name in OBSERVED
        }
        if self.image_shape is not None:
            observation[IMAGE] = np.moveaxis(values[IMAGE].data, -1, 0).copy()  # (1, H, W)
        return observation

    def command(self, action: Any) -> np.ndarray:
        """The velocity command (rad/s) for ``action``: checked, clipped, scaled."""
        return self.clipped(action) * np.asarray(self.velocity_limits)

    def clipped(self, action: Any) -> np.ndarray:
        """``action`` checked and clipped to [-1, 1]."""
        action = np.asarray(action)
        n = self.joint_shape[0]
        if action.shape != (n,):
            raise ValueError(f"action has shape {action.shape}; this env expects ({n},)")
        if not np.issubdtype(action.dtype, np.floating):
            raise ValueError(f"action has dtype {action.dtype}; expected floating-point values")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action contains NaN or infinite values: {action}")
        return np.clip(action.astype(float), -1.0, 1.0)
