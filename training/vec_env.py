"""Several envs per worker process, workers sized to the cores.

SB3's SubprocVecEnv runs one process per env: 20 envs would be 20 processes of 250+ MB each on
2 cores. Here each worker holds a DummyVecEnv of its share of the envs, so the results are the
same as the single-process DummyVecEnv path, env by env, for the same seeds.
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import os
import signal
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper

CLOSE_TIMEOUT = 30.0  # s: a worker closing its envs (and renderers) takes well under a second


class WorkerError:
    """An env's exception in a worker, sent back instead of the reply (the worker lives on)."""

    def __init__(self, text: str) -> None:
        self.text = text


def _worker(remote, parent_remote, env_fns: CloudpickleWrapper) -> None:
    # The main process handles Ctrl-C and SIGTERM (sent to the whole group by Slurm, systemd or
    # timeout) and checkpoints; a worker that died of them would take the envs with it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    parent_remote.close()
    envs = DummyVecEnv(env_fns.var)
    while True:
        try:
            command, data = remote.recv()
        except EOFError:  # the main process is gone (killed): nothing left to serve
            envs.close()
            return
        try:
            if _serve(remote, envs, command, data):
                return
        except Exception:  # the env's error goes to the main process, which raises it
            remote.send(WorkerError(traceback.format_exc()))


def _serve(remote, envs: DummyVecEnv, command: str, data: Any) -> bool:
    """Answer one command; True when it was ``close``."""
    if command == "step":
        remote.send(envs.step(data))
    elif command == "reset":
        envs._seeds, envs._options = data
        observations = envs.reset()
        remote.send((observations, envs.reset_infos))
    elif command == "get_attr":
        remote.send(envs.get_attr(*data))
    elif command == "set_attr":
        remote.send(envs.set_attr(*data))
    elif command == "env_method":
        name, args, kwargs, indices = data
        remote.send(envs.env_method(name, *args, indices=indices, **kwargs))
    elif command == "env_is_wrapped":
        remote.send(envs.env_is_wrapped(*data))
    elif command == "close":
        envs.close()
        remote.close()
        return True
    return False


def _send(remote, worker: int, message: tuple) -> None:
    try:
        remote.send(message)
    except (BrokenPipeError, ConnectionResetError, EOFError):
        raise RuntimeError(f"env worker {worker} died (see its output above)") from None


def _receive(remote, worker: int) -> Any:
    """A worker's reply; its env's exception raised here, or its death as an error."""
    try:
        reply = remote.recv()
    except EOFError:
        raise RuntimeError(f"env worker {worker} died (see its output above)") from None
    if isinstance(reply, WorkerError):
        raise RuntimeError(f"an env in worker {worker} raised:\n{reply.text}")
    return reply


class MultiEnvVecEnv(VecEnv):
    """A VecEnv of ``len(env_fns)`` envs split over ``workers`` processes (default: cores)."""

    def __init__(
        self,
        env_fns: Sequence[Callable[[], gym.Env]],
        workers: int | None = None,
        start_method: str = "forkserver",
    ) -> None:
        workers = min(workers or os.cpu_count() or 1, len(env_fns))
        bounds = np.linspace(0, len(env_fns), workers + 1).round().astype(int)
        self._slices = [slice(a, b) for a, b in itertools.pairwise(bounds)]
        context = mp.get_context(start_method)
        self._remotes, self._processes = [], []
        for part in self._slices:
            remote, work_remote = context.Pipe()
            process = context.Process(
                target=_worker,
                args=(work_remote, remote, CloudpickleWrapper(list(env_fns[part]))),
                daemon=True,
            )
            process.start()
            work_remote.close()
            self._remotes.append(remote)
            self._processes.append(process)
        _send(self._remotes[0], 0, ("get_attr", ("observation_space", [0])))
        observation_space = _receive(self._remotes[0], 0)[0]
        _send(self._remotes[0], 0, ("get_attr", ("action_space", [0])))
        action_space = _receive(self._remotes[0], 0)[0]
        super().__init__(len(env_fns), observation_space, action_space)
        self._closed = False

    def _by_worker(self, indices) -> list[tuple[Any, int, list[int]]]:
        """(remote, worker, local indices) for each worker holding some of ``indices``."""
        chosen = self._get_indices(indices)
        groups = []
        for worker, (remote, part) in enumerate(zip(self._remotes, self._slices, strict=True)):
            local = [i - part.start for i in chosen if part.start <= i < part.stop]
            if local:
                groups.append((remote, worker, local))
        return groups

    def step_async(self, actions: np.ndarray) -> None:
        for worker, (remote, part) in enumerate(zip(self._remotes, self._slices, strict=True)):
            _send(remote, worker, ("step", actions[part]))

    def step_wait(self):
        results = [_receive(remote, i) for i, remote in enumerate(self._remotes)]
        observations, rewards, dones, infos = zip(*results, strict=True)
        return (
            _concatenate(observations),
            np.concatenate(rewards),
            np.concatenate(dones),
            [info for part in infos for info in part],
        )

    def reset(self):
        for worker, (remote, part) in enumerate(zip(self._remotes, self._slices, strict=True)):
            _send(remote, worker, ("reset", (self._seeds[part], self._options[part])))
        results = [_receive(remote, i) for i, remote in enumerate(self._remotes)]
        observations, reset_infos = zip(*results, strict=True)
        self.reset_infos = [info for part in reset_infos for info in part]
        self._reset_seeds()
        self._reset_options()
        return _concatenate(observations)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        results = []
        for remote, worker, local in self._by_worker(indices):
            _send(remote, worker, ("get_attr", (attr_name, local)))
            results += _receive(remote, worker)
        return results

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for remote, worker, local in self._by_worker(indices):
            _send(remote, worker, ("set_attr", (attr_name, value, local)))
            _receive(remote, worker)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        results = []
        for remote, worker, local in self._by_worker(indices):
            _send(remote, worker, ("env_method", (method_name, args, kwargs, local)))
            results += _receive(remote, worker)
        return results

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        results = []
        for remote, worker, local in self._by_worker(indices):
            _send(remote, worker, ("env_is_wrapped", (wrapper_class, local)))
            results += _receive(remote, worker)
        return results

    def close(self) -> None:
        """Close every worker, also after one died or raised; one that does not exit within
        ``CLOSE_TIMEOUT`` s is killed (the workers ignore SIGTERM)."""
        if self._closed:
            return
        self._closed = True
        for remote in self._remotes:
            try:
                remote.send(("close", None))
            except (BrokenPipeError, ConnectionResetError, EOFError, OSError):
                pass  # a dead worker: nothing to close
        for process in self._processes:
            process.join(CLOSE_TIMEOUT)
            if process.is_alive():
                process.kill()
                process.join()
        for remote in self._remotes:
            remote.close()


def _concatenate(parts):
    if isinstance(parts[0], dict):
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    return np.concatenate(parts)
