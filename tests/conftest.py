"""Shared fixtures: real envs and diagrams, built once per test module where they are reused;
one finished tiny run, trained once per session, that tests copy instead of training again."""

import shutil
import signal
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import diagrams
from tests.helpers import trained_run
from training.runs.folder import RunFolder


def pytest_configure(config) -> None:
    # A shell starts a background job (`make test &`, `nohup ... &`) with SIGINT ignored, and
    # its children inherit that: the tests that Ctrl-C a training would find it ignored.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def finished_tiny_run(tmp_path_factory) -> RunFolder:
    """A finished run of the tiny settings (``tests.helpers.TINY``), trained once: read only."""
    return trained_run(tmp_path_factory.mktemp("finished"))


@pytest.fixture
def tiny_run(finished_tiny_run, tmp_path) -> Callable[..., RunFolder]:
    """Copies of the session's finished tiny run: ``tiny_run(out=tmp_path, name=its name)``."""

    def copy(out: Path | None = None, name: str | None = None) -> RunFolder:
        source = finished_tiny_run.path
        return RunFolder(shutil.copytree(source, Path(out or tmp_path) / (name or source.name)))

    return copy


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
