"""Shared fixtures: real envs and diagrams, built once per test module where they are reused."""

import numpy as np
import pytest

import diagrams


@pytest.fixture(scope="module")
def planar_env():
    env = diagrams.ReachEnv("planar", camera=True, render_mode="rgb_array")
    yield env
    env.close()


@pytest.fixture(scope="module")
def iiwa_env():
    env = diagrams.ReachEnv("iiwa", camera=True, render_mode="rgb_array")
    yield env
    env.close()


def planar_forward_kinematics(q: np.ndarray) -> np.ndarray:
    """End effector of the planar arm (links 0.5 m, pointing along -y at q = 0), by hand."""
    a, b = q[0], q[0] + q[1]
    return np.array([0.5 * np.sin(a) + 0.5 * np.sin(b), -0.5 * np.cos(a) - 0.5 * np.cos(b)])
