"""Several envs per worker process, workers sized to the cores.

SB3's SubprocVecEnv runs one process per env: 20 envs would be 20 processes of 250+ MB each on
2 cores. Here each worker holds a DummyVecEnv of its share of the envs, so the results are the
same as the single-process DummyVecEnv path, env by env, for the same seeds.
"""

from __future__ import annotations

import atexit
import itertools
import multiprocessing as mp
import os
import signal
import time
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


# A pipe whose other end is gone (a worker, or the main process) says so in one of these ways.
_DEAD = (BrokenPipeError, ConnectionResetError, EOFError)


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
            if _serve(remote, envs, command, data):
                return
        except _DEAD:  # the main process is gone (killed): nothing left to serve, quietly
            envs.close()
            return
        except Exception:  # the env's error goes to the main process, which raises it
            try:
                remote.send(WorkerError(traceback.format_exc()))
            except _DEAD:
                envs.close()
                return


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
        try:
            envs.close()
        finally:  # the pipe closes and the worker ends even if an env's close raises
            remote.close()
        return True
    return False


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
        self._closed = False
        self._broken: str | None = None  # why the workers are out of service, after an error
        atexit.register(self.close)  # before multiprocessing's own exit handler waits on them
        try:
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
            observation_space = self._ask({0: ("get_attr", ("observation_space", [0]))})[0][0]
            action_space = self._ask({0: ("get_attr", ("action_space", [0]))})[0][0]
            super().__init__(len(env_fns), observation_space, action_space)  # asks every env
        except BaseException:
            self.close()
            raise

    def _send(self, messages: dict[int, tuple]) -> None:
        """Send each worker its message; a dead worker puts the venv out of service (the
        replies of those already sent to are read first, so no pipe is left out of step)."""
        if self._broken:
            raise RuntimeError(self._broken)
        sent = []
        for worker, message in messages.items():
            try:
                self._remotes[worker].send(message)
            except _DEAD:
                self._receive(sent, drain=True)
                self._broken = f"env worker {worker} died (see its output above)"
                raise RuntimeError(self._broken) from None
            sent.append(worker)
        self._pending = sent

    def _receive(self, workers: list[int], drain: bool = False) -> list[Any]:
        """Every worker's reply, all read before the first error (an env's exception, with its
        traceback, or a dead worker) is raised; after one, the venv is out of service."""
        replies, errors = [], []
        for worker in workers:
            try:
                reply = self._remotes[worker].recv()
            except _DEAD:
                reply = None
                errors.append(f"env worker {worker} died (see its output above)")
            if isinstance(reply, WorkerError):
                errors.append(f"an env in worker {worker} raised:\n{reply.text}")
            replies.append(reply)
        if errors and not drain:
            self._broken = errors[0].splitlines()[0]
            raise RuntimeError(errors[0])
        return replies

    def _ask(self, messages: dict[int, tuple]) -> list[Any]:
        self._send(messages)
        return self._receive(list(messages))

    def _by_worker(self, indices) -> dict[int, list[int]]:
        """The local indices in each worker holding some of ``indices``."""
        chosen = self._get_indices(indices)
        groups = {}
        for worker, part in enumerate(self._slices):
            local = [i - part.start for i in chosen if part.start <= i < part.stop]
            if local:
                groups[worker] = local
        return groups

    def step_async(self, actions: np.ndarray) -> None:
        self._send({worker: ("step", actions[part]) for worker, part in enumerate(self._slices)})

    def step_wait(self):
        results = self._receive(self._pending)
        observations, rewards, dones, infos = zip(*results, strict=True)
        return (
            _concatenate(observations),
            np.concatenate(rewards),
            np.concatenate(dones),
            [info for part in infos for info in part],
        )

    def reset(self):
        results = self._ask(
            {
                worker: ("reset", (self._seeds[part], self._options[part]))
                for worker, part in enumerate(self._slices)
            }
        )
        observations, reset_infos = zip(*results, strict=True)
        self.reset_infos = [info for part in reset_infos for info in part]
        self._reset_seeds()
        self._reset_options()
        return _concatenate(observations)

    def _ask_envs(self, command: str, indices, *args) -> list[Any]:
        """``command`` to the workers of the envs at ``indices``; one reply per env, in order."""
        groups = self._by_worker(indices)
        replies = self._ask({w: (command, (*args, local)) for w, local in groups.items()})
        return [value for reply in replies for value in reply]

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return self._ask_envs("get_attr", indices, attr_name)

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        groups = self._by_worker(indices)
        self._ask({w: ("set_attr", (attr_name, value, local)) for w, local in groups.items()})

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        return self._ask_envs("env_method", indices, method_name, args, kwargs)

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return self._ask_envs("env_is_wrapped", indices, wrapper_class)

    def close(self) -> None:
        """Close every worker, also after one died or raised; those not gone within
        ``CLOSE_TIMEOUT`` s in all are killed (the workers ignore SIGTERM). Runs at exit too."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        for remote in self._remotes:
            try:
                remote.send(("close", None))
            except (*_DEAD, OSError):
                pass  # a dead worker: nothing to close
        deadline = time.monotonic() + CLOSE_TIMEOUT
        for process in self._processes:
            process.join(max(0.0, deadline - time.monotonic()))
            if process.is_alive():
                process.kill()
                process.join()
        for remote in self._remotes:
            remote.close()


def _concatenate(parts):
    if isinstance(parts[0], dict):
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    return np.concatenate(parts)
