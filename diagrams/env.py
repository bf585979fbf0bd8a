"""The Gymnasium adapter: one reaching Diagram and one Simulator per env, reused across resets.

A thin adapter rather than ``pydrake.gym.DrakeGymEnv``: in Drake 1.51 that class ignores
``info_handler``, reports time limits as termination, rebuilds the simulator at every reset when
given a factory, and checks only vector observation ports, while this task needs a Dict
observation with an image, ``info``, and truncation kept apart from termination.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from pydrake.systems.analysis import Simulator

from diagrams.builder import ReachDiagram, build_reach_diagram
from diagrams.config import TaskConfig, task_config
from diagrams.kinematic_graph import KinematicGraph
from diagrams.observations import OBSERVED, OUTCOME
from diagrams.randomise import Look, SceneRandomiser, randomised_scene
from diagrams.task import sample_target


def given_target(target: Any, config: TaskConfig) -> np.ndarray:
    """``reset(options={"target": ...})``'s target, checked: two finite numbers within ten
    times the task's target radius (a far or non-finite one stops Drake with an assertion)."""
    try:
        xy = np.array(target, dtype=float).reshape(2)
    except (TypeError, ValueError) as error:
        raise ValueError(f"options['target'] must be two numbers (x, y), got {target!r}") from error
    limit = 10 * max(abs(r) for r in config.target_radius)
    if not np.all(np.isfinite(xy)) or np.abs(xy).max() > limit:
        raise ValueError(f"options['target'] must be finite and within {limit:g} m, got {target!r}")
    return xy


class ReachEnv(gym.Env):
    """Move the end effector to a random target (paper III-A).

    Actions in [-1, 1]^n (clipped; NaN, infinite, non-float or mis-shaped actions raise) are
    scaled by each controlled joint's velocity limit into velocity commands held for one control
    period. ``reset(options={"target": (x, y)})`` places the target there instead of drawing
    it. ``randomise``: each episode's start draws a new look of the scene from the task's
    ``[randomise]`` table (``diagrams.randomise``); a seed draws the same targets either way.
    Observations: ``image`` (1, H, W) uint8 when ``camera``, ``joint_state`` (n, k)
    float32 and ``target`` (2,) float32, normalised as ``diagrams.config`` documents (built by
    ``diagrams.observations``). ``info`` has ``distance``, ``is_success``, ``end_effector`` and
    ``target_position`` (world coordinates). A step whose simulation fails or whose observation
    or reward is not finite ends the episode as truncated, with ``info["sim_error"]``; stepping
    again before ``reset`` (or after ``close``) raises.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        task: str = "planar",
        preset: str = "paper",
        camera: bool = True,
        render_mode: str | None = None,
        config: TaskConfig | None = None,
        randomise: bool = False,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"unknown render_mode {render_mode!r}; valid: {self.metadata['render_modes']}"
            )
        self.config = config if config is not None else task_config(task, preset)
        self.camera = camera
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.config.control_period)}
        if randomise and not camera:
            raise ValueError("randomise=True changes what the camera sees: it needs camera=True")
        scene = randomised_scene(self.config) if randomise else self.config
        built = build_reach_diagram(scene, camera=camera or render_mode == "rgb_array")
        self._randomiser = SceneRandomiser(built) if randomise else None
        self.look: Look | None = None  # this episode's, when randomised
        self.reach_diagram: ReachDiagram = built  # the Diagram, its plant and model instances
        self.kinematic_graph: KinematicGraph = built.graph
        self._spec = built.observation_spec(images=camera)
        self._diagram = built.diagram
        self._simulator = Simulator(self._diagram)
        self._context = self._simulator.get_mutable_context()
        self.plant_context = built.plant.GetMyMutableContextFromRoot(self._context)
        self._initial_context = self._context.Clone()
        self._command = self._diagram.GetInputPort("velocity_command").FixValue(
            self._context, np.zeros(len(built.controlled_joints))
        )
        self._ports = {
            name: self._diagram.GetOutputPort(name)
            for name in (*self._spec.ports, *OUTCOME, "reward")
        }
        if self._diagram.HasOutputPort("color_image"):
            self._color_port = self._diagram.GetOutputPort("color_image")
        self.action_space = self._spec.action_space()
        self.observation_space = self._spec.observation_space()
        self._steps = 0
        self._target = np.zeros(2)
        self._running = False  # between reset and the end of the episode

    @property
    def target(self) -> np.ndarray:
        """This episode's target (x, y) on the ground plane, metres."""
        return self._target.copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if self._simulator is None:
            raise RuntimeError("reset() on a closed ReachEnv")
        super().reset(seed=seed)
        if self._randomiser is not None and seed is not None:
            self._randomiser.seed(seed)
        if options and "target" in options:  # a given target (x, y), e.g. to replay an episode
            self._target = given_target(options["target"], self.config)
        else:
            self._target = sample_target(self.config, self.np_random)
        self.reach_diagram.start_episode(self._context, self._initial_context, self._target)
        if self._randomiser is not None:
            self.look = self._randomiser.start_episode(self._context)
        self._command.GetMutableData().set_value(np.zeros(self.action_space.shape[0]))
        self._simulator.Initialize()
        self._steps = 0
        self._running = True
        self._last_observation, self._last_info = self._observation(), self._info()
        return self._last_observation, self._last_info

    def step(self, action):
        if self._simulator is None:
            raise RuntimeError("step() on a closed ReachEnv")
        if not self._running:
            raise RuntimeError("step() after the episode ended: call reset() first")
        self._command.GetMutableData().set_value(self._spec.command(action))
        self._steps += 1
        try:
            self._simulator.AdvanceTo(self._steps * self.config.control_period)
            observation, info = self._observation(), self._info()
            reward = float(self._ports["reward"].Eval(self._context)[0])
            _check_finite(observation, reward, info)
        except RuntimeError as error:  # diverged: end here, with the last good observation
            self._running = False
            info = {**self._last_info, "sim_error": str(error)}
            return self._last_observation, 0.0, False, True, info
        terminated = bool(info["is_success"])
        truncated = not terminated and self._steps >= self.config.max_steps
        self._running = not (terminated or truncated)
        self._last_observation, self._last_info = observation, info
        return observation, reward, terminated, truncated, info

    @property
    def look_state(self) -> dict | None:
        """The randomisation's RNG states (None: not randomised), for a checkpoint."""
        return None if self._randomiser is None else self._randomiser.state()

    def set_look_state(self, state: dict) -> None:
        """Restore ``look_state`` (from a checkpoint)."""
        if self._randomiser is None:
            raise ValueError("this env is not randomised")
        self._randomiser.set_state(state)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self._color_port.Eval(self._context).data[..., :3].copy()

    def close(self) -> None:
        self._simulator = None
        self._running = False
        super().close()

    def _observation(self) -> dict[str, np.ndarray]:
        values = {name: self._ports[name].Eval(self._context) for name in self._spec.ports}
        return self._spec.observation(values)

    def _info(self) -> dict:
        value = {name: self._ports[name].Eval(self._context) for name in OUTCOME}
        return {
            "distance": float(value["distance"][0]),
            "is_success": bool(value["success"][0]),
            "end_effector": np.array(value["end_effector"]),
            "target_position": np.array(value["target_position"]),
        }


# Normalised features beyond this (a joint at 1,000 times its velocity limit) mean the simulation
# diverged: finite but huge observations overflow the networks' float32 (seen: 3e24 at step 4).
RUNAWAY = 1e3


def _check_finite(observation: dict[str, np.ndarray], reward: float, info: dict) -> None:
    values = [reward, info["distance"], *(observation[k] for k in OBSERVED)]
    if not all(np.all(np.isfinite(v)) for v in values):
        raise RuntimeError(f"non-finite observation or reward (the simulation diverged): {values}")
    if np.abs(observation["joint_state"]).max() > RUNAWAY:
        joint_state = observation["joint_state"]
        raise RuntimeError(f"joint state past {RUNAWAY:g} (the simulation diverged): {joint_state}")
