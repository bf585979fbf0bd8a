"""The Gymnasium adapter: one reaching Diagram and one Simulator per env, reused across resets.

A thin adapter rather than ``pydrake.gym.DrakeGymEnv``: in Drake 1.51 that class ignores
``info_handler``, reports time limits as termination, rebuilds the simulator at every reset when
given a factory, and checks only vector observation ports, while this task needs a Dict
observation with an image, ``info``, and truncation kept apart from termination.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pydrake.systems.analysis import Simulator

from diagrams.builder import ReachDiagram, build_reach_diagram
from diagrams.config import TaskConfig, task_config
from diagrams.kinematic_graph import KinematicGraph
from diagrams.task import sample_target

VECTOR_OUTPUTS = ("joint_state", "target", "end_effector", "target_position", "distance", "reward")


class ReachEnv(gym.Env):
    """Move the end effector to a random target (paper III-A).

    Actions in [-1, 1]^n (clipped; NaN or infinite values raise) are scaled by each controlled
    joint's velocity limit into velocity commands held for one control period. Observations:
    ``image`` (1, H, W) uint8 when ``camera``, ``joint_state`` (n, k) float32 and ``target`` (2,)
    float32, normalised as ``diagrams.config`` documents. ``info`` has ``distance``,
    ``is_success`` and ``end_effector``; ``target_position``, too, in world coordinates.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        task: str = "planar",
        preset: str = "paper",
        camera: bool = True,
        render_mode: str | None = None,
        config: TaskConfig | None = None,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"unknown render_mode {render_mode!r}; valid: {self.metadata['render_modes']}"
            )
        self.config = config if config is not None else task_config(task, preset)
        self.camera = camera
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.config.control_period)}
        built = build_reach_diagram(self.config, camera=camera or render_mode == "rgb_array")
        self.reach_diagram: ReachDiagram = built  # the Diagram, its plant and model instances
        self.kinematic_graph: KinematicGraph = built.graph
        self._diagram = built.diagram
        self._simulator = Simulator(self._diagram)
        self._context = self._simulator.get_mutable_context()
        self.plant_context = built.plant.GetMyMutableContextFromRoot(self._context)
        self._initial_context = self._context.Clone()
        n = len(built.controlled_joints)
        self._velocity_limits = np.array(built.velocity_limits)
        self._command = self._diagram.GetInputPort("velocity_command").FixValue(
            self._context, np.zeros(n)
        )
        self._ports = {name: self._diagram.GetOutputPort(name) for name in VECTOR_OUTPUTS}
        if self._diagram.HasOutputPort("image"):
            self._image_port = self._diagram.GetOutputPort("image")
            self._color_port = self._diagram.GetOutputPort("color_image")

        self.action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        observation = {
            "joint_state": spaces.Box(-np.inf, np.inf, (n, self.config.joint_features), np.float32),
            "target": spaces.Box(-1.0, 1.0, (2,), np.float32),
        }
        if camera:
            shape = (1, self.config.camera.height_px, self.config.camera.width_px)
            observation = {"image": spaces.Box(0, 255, shape, np.uint8), **observation}
        self.observation_space = spaces.Dict(observation)
        self._steps = 0
        self._target = np.zeros(2)

    @property
    def target(self) -> np.ndarray:
        """This episode's target (x, y) on the ground plane, metres."""
        return self._target.copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._context.SetTimeStateAndParametersFrom(self._initial_context)
        self._target = sample_target(self.config, self.np_random)
        self.reach_diagram.plant.SetPositions(
            self.plant_context, self.reach_diagram.target, self._target
        )
        self._command.GetMutableData().set_value(np.zeros(self.action_space.shape[0]))
        self._simulator.Initialize()
        self._steps = 0
        return self._observation(), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=float)
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"action has shape {action.shape}; this env expects {self.action_space.shape}"
            )
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action contains NaN or infinite values: {action}")
        command = np.clip(action, -1.0, 1.0) * self._velocity_limits
        self._command.GetMutableData().set_value(command)
        self._steps += 1
        try:
            self._simulator.AdvanceTo(self._steps * self.config.control_period)
        except RuntimeError as error:
            info = {**self._last_info, "sim_error": str(error)}
            return self._last_observation, 0.0, False, True, info
        info = self._info()
        reward = float(self._ports["reward"].Eval(self._context)[0])
        terminated = bool(info["is_success"])
        truncated = not terminated and self._steps >= self.config.max_steps
        return self._observation(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self._color_port.Eval(self._context).data[..., :3].copy()

    def _observation(self) -> dict[str, np.ndarray]:
        n, k = self.observation_space["joint_state"].shape
        observation = {
            "joint_state": self._ports["joint_state"].Eval(self._context).reshape(n, k),
            "target": self._ports["target"].Eval(self._context),
        }
        observation = {key: value.astype(np.float32) for key, value in observation.items()}
        if self.camera:
            grey = self._image_port.Eval(self._context).data  # (H, W, 1), Drake's own memory
            observation["image"] = np.moveaxis(grey, -1, 0).copy()
        self._last_observation = observation
        return observation

    def _info(self) -> dict:
        distance = float(self._ports["distance"].Eval(self._context)[0])
        self._last_info = {
            "distance": distance,
            "is_success": distance < self.config.success_distance,
            "end_effector": self._ports["end_effector"].Eval(self._context).copy(),
            "target_position": self._ports["target_position"].Eval(self._context).copy(),
        }
        return self._last_info
