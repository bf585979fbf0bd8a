"""PolicySystem: a trained policy (any callable) as a Drake LeafSystem, for closed-loop runs."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from diagrams.observations import ObservationSpec

Policy = Callable[[dict[str, np.ndarray]], np.ndarray]


class PolicySystem(LeafSystem):
    """Observations in, velocity commands out, through ``policy(observation) -> action``.

    ``observation`` is the env's, built by ``spec`` (``diagrams.observations``) from input ports
    named as the reaching Diagram's outputs (``spec.ports``); the action goes through the same
    checks, clipping and scaling as in the env. The output is a direct function of the inputs,
    so the plant's step at t uses the action chosen from the observation at t, as in the
    Gymnasium env (with plant step = control period, the policy runs once per control step).
    ``predict_target``, if given, is exposed on the ``predicted_target`` port (e.g. the
    encoder's estimate).

    Output ports: ``action`` (clipped to [-1, 1]), ``velocity_command``, ``predicted_target``.
    """

    def __init__(
        self, policy: Policy, spec: ObservationSpec, predict_target: Policy | None = None
    ) -> None:
        super().__init__()
        self._policy, self._predict_target, self._spec = policy, predict_target, spec
        n = spec.joint_shape[0]
        self._inputs = spec.declare_inputs(self)
        self._action = self.DeclareVectorOutputPort("action", n, self._calc_action)
        self.DeclareVectorOutputPort("velocity_command", n, self._calc_command)
        if predict_target is not None:
            self.DeclareVectorOutputPort("predicted_target", 2, self._calc_predicted_target)

    def observation(self, context: Context) -> dict[str, np.ndarray]:
        return self._spec.observation(
            {name: port.Eval(context) for name, port in self._inputs.items()}
        )

    def _calc_action(self, context: Context, output: BasicVector) -> None:
        action = np.asarray(self._policy(self.observation(context)), dtype=float).reshape(-1)
        if not np.all(np.isfinite(action)):
            raise RuntimeError(f"the policy returned a non-finite action: {action}")
        output.SetFromVector(self._spec.clipped(action))

    def _calc_command(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._spec.command(self._action.Eval(context)))

    def _calc_predicted_target(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(np.asarray(self._predict_target(self.observation(context))))
