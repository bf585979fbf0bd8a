"""One arm's env in a run on several arms: SB3 takes one observation and action space for all
envs, so each arm's joint axis is padded to the largest arm's."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

# The observation naming the env's arm: its index among the run's arms (models' ARM_KEY).
ARM = "arm"


class PaddedArm(gym.Wrapper):
    """``env`` with ``num_joints`` joints: ``joint_state`` rows of zeros past its own joints,
    the actions past them dropped, and ``ARM`` (its index ``arm`` of ``arms``) observed and in
    each step's info. The policy is told which joints are real by its arm's graph."""

    def __init__(self, env: gym.Env, num_joints: int, arm: int, arms: int) -> None:
        super().__init__(env)
        n, k = env.observation_space["joint_state"].shape
        if not 0 <= arm < arms:
            raise ValueError(f"arm {arm} is not one of {arms} arms")
        if num_joints < n:
            raise ValueError(f"the joint axis of {num_joints} is shorter than the arm's {n}")
        self.joints, self.arm = n, arm
        observation = dict(env.observation_space.spaces)
        observation["joint_state"] = spaces.Box(-np.inf, np.inf, (num_joints, k), np.float32)
        observation[ARM] = spaces.Box(0.0, float(arms - 1), (1,), np.float32)
        self.observation_space = spaces.Dict(observation)
        self.action_space = spaces.Box(-1.0, 1.0, (num_joints,), np.float32)

    def _padded(self, observation: dict) -> dict:
        joints = np.zeros(self.observation_space["joint_state"].shape, np.float32)
        joints[: self.joints] = observation["joint_state"]
        return {**observation, "joint_state": joints, ARM: np.array([self.arm], np.float32)}

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        return self._padded(observation), {**info, ARM: self.arm}

    def step(self, action):
        action = np.asarray(action)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action has shape {action.shape}; expected {self.action_space.shape}")
        observation, reward, terminated, truncated, info = self.env.step(action[: self.joints])
        return self._padded(observation), reward, terminated, truncated, {**info, ARM: self.arm}
