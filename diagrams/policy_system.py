"""PolicySystem: a trained policy (any callable) as a Drake LeafSystem, for closed-loop runs."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem
from pydrake.systems.sensors import ImageGrey8U

Policy = Callable[[dict[str, np.ndarray]], np.ndarray]


class PolicySystem(LeafSystem):
    """Observations in, velocity commands out, through ``policy(observation) -> action``.

    ``observation`` is the env's: ``image`` (1, H, W) uint8 when ``image_shape`` is given,
    ``joint_state`` (n, k) and ``target`` (2,) float32. The action in [-1, 1]^n (clipped) is
    scaled by ``velocity_limits``. The output is a direct function of the inputs, so the plant's
    step at t uses the action chosen from the observation at t, as in the Gymnasium env (with
    plant step = control period, the policy runs once per control step). ``predict_target``, if
    given, is exposed on the ``predicted_target`` port (e.g. the encoder's estimate).

    Input ports: ``joint_state``, ``target``, and ``image`` when ``image_shape``.
    Output ports: ``action``, ``velocity_command``, ``predicted_target`` when given.
    """

    def __init__(
        self,
        policy: Policy,
        joint_shape: tuple[int, int],
        velocity_limits: np.ndarray,
        image_shape: tuple[int, int] | None = None,
        predict_target: Policy | None = None,
    ) -> None:
        super().__init__()
        self._policy, self._predict_target = policy, predict_target
        self._joint_shape = joint_shape
        self._limits = np.asarray(velocity_limits, dtype=float)
        n = joint_shape[0]
        if len(self._limits) != n:
            raise ValueError(f"{len(self._limits)} velocity limits for {n} joints")
        self._joint_state = self.DeclareVectorInputPort("joint_state", n * joint_shape[1])
        self._target = self.DeclareVectorInputPort("target", 2)
        self._image = None
        if image_shape is not None:
            height, width = image_shape
            self._image = self.DeclareAbstractInputPort(
                "image", AbstractValue.Make(ImageGrey8U(width, height))
            )
        self._action = self.DeclareVectorOutputPort("action", n, self._calc_action)
        self.DeclareVectorOutputPort("velocity_command", n, self._calc_command)
        if predict_target is not None:
            self.DeclareVectorOutputPort("predicted_target", 2, self._calc_predicted_target)

    def observation(self, context: Context) -> dict[str, np.ndarray]:
        observation = {
            "joint_state": self._joint_state.Eval(context)
            .reshape(self._joint_shape)
            .astype(np.float32),
            "target": self._target.Eval(context).astype(np.float32),
        }
        if self._image is not None:
            grey = self._image.Eval(context).data
            observation["image"] = np.moveaxis(grey, -1, 0).copy()
        return observation

    def _calc_action(self, context: Context, output: BasicVector) -> None:
        action = np.asarray(self._policy(self.observation(context)), dtype=float).reshape(-1)
        if not np.all(np.isfinite(action)):
            raise RuntimeError(f"the policy returned a non-finite action: {action}")
        output.SetFromVector(np.clip(action, -1.0, 1.0))

    def _calc_command(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._action.Eval(context) * self._limits)

    def _calc_predicted_target(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(np.asarray(self._predict_target(self.observation(context))))
