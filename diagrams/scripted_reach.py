"""A scripted reach: a reference return for a task, with no training.

At each new target, Drake's inverse kinematics finds the joint goal nearest the current pose
(joint travel weighted by each joint's velocity limit, so in time) that puts the end effector
within ``margin`` of the success distance of the target; every joint then moves straight to
its goal at full speed. Not time-optimal (a trained policy may beat it), but it puts a number on
a task's scale: what a competent reach scores under its control period, limits and reward.

    python -m diagrams.scripted_reach --env iiwa --episodes 100 [--set control_period=0.01]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass

import numpy as np
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve

from diagrams.builder import END_EFFECTOR_FRAME, TARGET_FRAME
from diagrams.config import TaskConfig, parse_settings, replace_settings, task_config
from diagrams.env import ReachEnv


class ScriptedReach:
    """Actions in [-1, 1] for ``env``'s current state; ``speed`` scales them (1: full speed)."""

    def __init__(self, env: ReachEnv, speed: float = 1.0, margin: float = 0.8) -> None:
        if not 0.0 < speed <= 1.0:
            raise ValueError(f"speed must be in (0, 1], got {speed}")
        built = env.reach_diagram
        self._plant = built.plant
        self._live = env.plant_context  # the env's own: always its current state
        self._context = built.plant.CreateDefaultContext()  # for the inverse kinematics
        self._end_effector = built.plant.GetFrameByName(END_EFFECTOR_FRAME, built.robot)
        self._target_frame = built.plant.GetFrameByName(TARGET_FRAME, built.target)
        self._joints = [joint.position_start() for joint in built.controlled_joints]
        target_joints = (
            built.plant.get_joint(i) for i in built.plant.GetJointIndices(built.target)
        )
        self._target_q = sorted(j.position_start() for j in target_joints if j.num_positions())
        self._limits = np.asarray(built.velocity_limits)
        self._radius = margin * env.config.success_distance
        self._step = env.config.control_period
        self._speed = speed
        self._target: np.ndarray | None = None
        self._goal = np.zeros(len(self._joints))

    def __call__(self, info: dict, aim: np.ndarray | None = None) -> np.ndarray:
        """The action for the state ``info`` (the env's last info) describes, towards the
        target, or towards ``aim`` (x, y) if given (an estimate of it: the goal is solved again
        when the estimate moves by more than ``REAIM`` metres; the arm stays where it is while
        no pose reaches the estimate)."""
        q = self._plant.GetPositions(self._live)
        target = np.array(info["target_position"]) if aim is None else np.asarray(aim, float)
        if aim is not None:
            q[self._target_q] = target
        tolerance = 0.0 if aim is None else REAIM
        if self._target is None or not _near(self._target, target, tolerance):
            self._target = target
            try:
                self._goal = self._solve(q)
            except RuntimeError:
                if aim is None:
                    raise
                self._goal = q[self._joints]  # an estimate no pose reaches: stay
        # Full speed until a step or two from the goal, then proportionally.
        travel = (self._goal - q[self._joints]) / (self._limits * 2.0 * self._step)
        return self._speed * np.clip(travel, -1.0, 1.0)

    def _solve(self, q: np.ndarray) -> np.ndarray:
        ik = InverseKinematics(self._plant, self._context)
        variables = ik.q()
        others = np.setdiff1d(np.arange(len(q)), self._joints)
        ik.prog().AddBoundingBoxConstraint(q[others], q[others], variables[others])
        ik.AddPointToPointDistanceConstraint(
            self._end_effector, np.zeros(3), self._target_frame, np.zeros(3), 0.0, self._radius
        )
        weights = np.diag(1.0 / self._limits**2)
        ik.prog().AddQuadraticErrorCost(weights, q[self._joints], variables[self._joints])
        ik.prog().SetInitialGuess(variables, q)
        result = Solve(ik.prog())
        if not result.is_success():
            raise RuntimeError(f"inverse kinematics found no pose reaching {self._target}")
        return result.GetSolution(variables)[self._joints]


REAIM = 0.01  # m: an estimated target that moves less than this keeps the goal pose


def _near(a: np.ndarray, b: np.ndarray, tolerance: float) -> bool:
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= tolerance))


def scripted_episode(
    env: ReachEnv, policy: Callable[[dict], np.ndarray], seed: int
) -> Iterator[tuple[dict, float, dict]]:
    """(observation, reward, info) of the reset (reward 0), then of each step of ``policy``
    until the episode ends."""
    observation, info = env.reset(seed=seed)
    yield observation, 0.0, info
    done = False
    while not done:
        observation, reward, terminated, truncated, info = env.step(policy(info))
        done = terminated or truncated
        yield observation, float(reward), info


@dataclass(frozen=True)
class ReferenceScore:
    """A scripted reach's score over ``episodes`` episodes of a task."""

    episodes: int
    mean_return: float
    std_return: float
    success_rate: float
    mean_length: float


def reference_score(
    config: TaskConfig, episodes: int = 100, seed: int = 0, speed: float = 1.0
) -> ReferenceScore:
    """Run the scripted reach for ``episodes`` episodes (targets from ``seed``) and score it."""
    env = ReachEnv(config=config, camera=False)
    policy = ScriptedReach(env, speed=speed)
    returns, lengths, successes = [], [], []
    try:
        for episode in range(episodes):
            steps = list(scripted_episode(env, policy, seed + episode))[1:]
            returns.append(sum(reward for _, reward, _ in steps))
            lengths.append(len(steps))
            successes.append(bool(steps[-1][2]["is_success"]))
    finally:
        env.close()
    return ReferenceScore(
        episodes=episodes,
        mean_return=float(np.mean(returns)),
        std_return=float(np.std(returns)),
        success_rate=float(np.mean(successes)),
        mean_length=float(np.mean(lengths)),
    )


def image_statistics(config: TaskConfig, episodes: int = 20, seed: int = 0) -> tuple[float, float]:
    """Mean and std of grey / 255 over the frames of ``episodes`` scripted reaches: the poses a
    competent policy passes through, for the task camera's ``pixel_mean`` and ``pixel_std``."""
    env = ReachEnv(config=config, camera=True)
    policy = ScriptedReach(env)
    try:
        frames = [
            observation["image"]
            for episode in range(episodes)
            for observation, _, _ in scripted_episode(env, policy, seed + episode)
        ]
    finally:
        env.close()
    grey = np.stack(frames).astype(np.float64) / 255.0
    return float(grey.mean()), float(grey.std())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="planar", help="a task name or a task file")
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--speed", type=float, default=1.0, help="a fraction of full speed")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--image-statistics", action="store_true",
        help="print the mean and std of the camera's grey frames over the scripted reaches",
    )  # fmt: skip
    args = parser.parse_args(argv)
    try:
        settings = parse_settings(TaskConfig, args.set)
        if "control_period" in settings:  # one plant step per control step, as the tasks ship
            settings.setdefault("plant_time_step", settings["control_period"])
        config = replace_settings(task_config(args.env, args.preset), settings)
        if args.image_statistics:
            mean, std = image_statistics(config, args.episodes, args.seed)
            print(f"pixel_mean = {mean:.3f}\npixel_std = {std:.3f}")
            return 0
        score = reference_score(config, args.episodes, args.seed, args.speed)
    except (ValueError, FileNotFoundError) as error:
        parser.error(str(error))
    values = {key: f"{value:.4g}" for key, value in asdict(score).items()}
    values["success_rate"] = f"{score.success_rate:.0%}"
    print(", ".join(f"{key} {value}" for key, value in values.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
