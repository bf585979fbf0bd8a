"""Checkpoints and models, saved atomically and loaded without unpickling anything; a loaded
policy as the callable the closed loop drives (``TrainedPolicy``).

A checkpoint is an SB3 zip (model, both optimisers, step count; ``PPO.load`` reads it too) and,
beside it, the RNG states of Python, NumPy, torch (and each GPU's, once used) and every env as
JSON. Loading never calls SB3's ``load``, whose ``data`` entries may be cloudpickled code: the
policy is rebuilt from the run's config.json and the zip's tensors are read with
``torch.load(weights_only=True)``; of ``data`` only plain JSON numbers are read.
"""

from __future__ import annotations

import json
import random
import re
import sys
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.vec_env import VecEnv

from models import ReachPolicy, variant
from models.input_models import FEATURES_KEY
from models.variants import SIZED_BY_JOINTS
from training.files import atomic_path, check_plain_file, read_json
from training.learning.algorithm import EncoderPPO, build_model
from training.runs.folder import RunFolder, init_source, is_step
from training.settings.config import TrainConfig

# Plain counters of the algorithm restored from a checkpoint's data (the rest is rebuilt).
COUNTERS = ("num_timesteps", "_n_updates", "_episode_num")


def save_model(model: EncoderPPO, path: Path) -> None:
    with atomic_path(path) as tmp:
        model.save(tmp)


def save_policy_only(source: Path, target: Path) -> None:
    """A copy of a model zip without the optimisers' states (two thirds of an image model's
    zip): enough for ``load_policy`` (evaluation, export, video), not for resuming."""
    _read_data(source)  # a plain file whose members are of bounded size
    try:
        with zipfile.ZipFile(source) as archive, atomic_path(target) as tmp:
            with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as slim:
                for info in archive.infolist():
                    if not info.filename.endswith("optimizer.pth"):
                        # The member's own time, not now's: a slim zip exported again (a
                        # committed run copied back) keeps its bytes.
                        member = zipfile.ZipInfo(info.filename, info.date_time)
                        member.compress_type = zipfile.ZIP_DEFLATED
                        member.external_attr = 0o600 << 16  # as writestr gives a name
                        slim.writestr(member, archive.read(info))
    except (zipfile.BadZipFile, OSError) as error:
        raise ValueError(f"corrupt model file {source}: {error}") from error


def save_checkpoint(
    model: EncoderPPO, env: VecEnv, run: RunFolder, states: dict | None = None
) -> Path:
    """RNG states (``states``: taken earlier by ``rng_states``; default: now), then the model
    zip: a checkpoint counts once its zip exists."""
    path = run.checkpoint_path(model.num_timesteps)
    with atomic_path(run.rng_path(path)) as tmp:
        tmp.write_text(json.dumps(states if states is not None else rng_states(env)))
    save_model(model, path)
    return path


# The most a model zip's member may hold unpacked: an image model's is about 15 MB; more is a
# zip bomb, which would exhaust memory when read.
MAX_MEMBER_BYTES = 2**28


def _read_data(path: Path) -> dict:
    """The plain JSON ``data`` of an SB3 zip, after checking that the zip is a plain file whose
    members are of bounded size (``MAX_MEMBER_BYTES``); ValueError if it does not read."""
    try:
        check_plain_file(path, limit=4 * MAX_MEMBER_BYTES)
        with zipfile.ZipFile(path) as archive:
            for member in archive.infolist():
                if member.file_size > MAX_MEMBER_BYTES:
                    raise ValueError(f"member {member.filename} unpacks to {member.file_size:,} B")
            return json.loads(archive.read("data").decode())
    except Exception as error:  # zipfile and json each raise their own
        raise ValueError(f"corrupt model file {path}: {type(error).__name__}: {error}") from error


def _read_zip(path: Path) -> tuple[dict, dict]:
    """(plain data, tensors) of an SB3 zip, unpickling nothing; ValueError if corrupt."""
    data = _read_data(path)
    try:
        _, params, _ = load_from_zip_file(path, load_data=False, device="cpu")
    except Exception as error:  # zipfile and torch each raise their own
        raise ValueError(f"corrupt model file {path}: {type(error).__name__}: {error}") from error
    return data, params


def _step_of(path: Path, data: dict) -> int:
    step = data.get("num_timesteps")
    if not isinstance(step, int):
        raise ValueError(f"corrupt model file {path}: num_timesteps is {step!r}")
    return step


def model_step(path: Path) -> int:
    """The step count a model zip was saved at (its JSON data only: nothing unpickled)."""
    return _step_of(path, _read_data(path))


def _check_variant(path: Path, data: dict, config: TrainConfig) -> None:
    found = (data.get("policy_kwargs") or {}).get("variant")
    if found != config.model:
        raise ValueError(f"{path} is a {found!r} model, the run {config.model!r}")


def _load_state(module: th.nn.Module, state: dict, path: Path, what: str) -> None:
    try:
        module.load_state_dict(state)
    except (RuntimeError, ValueError, KeyError) as error:
        raise ValueError(f"{path} does not fit this run ({what}): {error}") from error


def _policy_state(params: dict, policy: ReachPolicy) -> dict:
    """A zip's policy tensors, with the normalised adjacency of the arm ``policy`` acts on
    instead of the file's (the one buffer that depends on the arm)."""
    own = policy.named_buffers(remove_duplicate=False)
    return {**params.get("policy", {}), **{k: v for k, v in own if k.endswith(".a_hat")}}


def load_policy(
    path: Path,
    config: TrainConfig,
    observation_space: spaces.Dict,
    action_space: spaces.Box,
    graph,
    other_arm: bool = False,
) -> tuple[ReachPolicy, int]:
    """The policy of a model zip (best, final or a checkpoint), for inference, and its step.

    ``other_arm``: the policy acts on another arm than it was trained on (``graph``, the
    spaces and ``config.task`` are that arm's), which only an ``any_arm`` variant can."""
    data, params = _read_zip(path)
    _check_variant(path, data, config)
    if other_arm and not variant(config.model).any_arm:
        raise ValueError(f"model {config.model!r} {SIZED_BY_JOINTS}")
    kwargs = config.policy_kwargs(graph)
    policy = ReachPolicy(observation_space, action_space, lambda _: 0.0, **kwargs)
    what = f"policy, on {config.task.name}: its joints' features differ" if other_arm else "policy"
    _load_state(policy, _policy_state(params, policy), path, what)
    return policy.eval(), _step_of(path, data)


def init_policy(model: EncoderPPO, config: TrainConfig) -> tuple[Path, int]:
    """Load the best model of the run ``config.init_from`` into ``model``'s policy (its
    optimisers stay new): the zip's path and step. On another arm, an ``any_arm`` model only."""
    path = model_path(init_source(config), "best")
    data, params = _read_zip(path)
    _check_variant(path, data, config)
    state = _policy_state(params, model.policy)
    _load_state(model.policy, state, path, f"policy, on {config.task.name}")
    return path, _step_of(path, data)


def load_model(path: Path, config: TrainConfig, env: VecEnv) -> EncoderPPO:
    """The whole algorithm of a checkpoint: policy, both optimisers and the step counters."""
    data, params = _read_zip(path)
    _check_variant(path, data, config)
    model = build_model(config, env)
    _load_state(model.policy, params.get("policy", {}), path, "policy")
    _load_state(model.policy.optimizer, params.get("policy.optimizer", {}), path, "optimizer")
    if model.encoder_trainer is not None:
        optimizer = model.encoder_trainer.optimizer
        _load_state(optimizer, params.get("encoder_trainer.optimizer", {}), path, "encoder")
    for name in COUNTERS:
        value = data.get(name)
        if not isinstance(value, int):
            raise ValueError(f"corrupt model file {path}: {name} is {value!r}")
        setattr(model, name, value)
    return model


def intact_checkpoints(run: RunFolder, n_envs: int | None = None) -> Iterator[Path]:
    """The run's intact checkpoints, newest first: those whose zip and RNG file both read, of
    the run's model, whose step is its name's (with ``n_envs`` env states, if given). Skipped
    ones are reported on stderr (``skip``), never passed over silently."""
    for step, path in run.checkpoints():
        try:
            data, _ = _read_zip(path)
            _check_variant(path, data, run.config)
            if _step_of(path, data) != step:
                raise ValueError(f"it holds step {_step_of(path, data):,}, its name {step:,}")
            states = read_rng(run, path)
            if n_envs is not None and len(states["envs"]) != n_envs:
                raise ValueError(f"it has {len(states['envs'])} envs, this run {n_envs}")
        except ValueError as error:
            skip(path, error)
            continue
        yield path


def latest_checkpoint(run: RunFolder, n_envs: int | None = None) -> Path | None:
    """The newest of ``intact_checkpoints``, or None."""
    return next(intact_checkpoints(run, n_envs), None)


def skip(checkpoint: Path, error: Exception) -> None:
    print(f"skipping checkpoint {checkpoint.name}: {error}", file=sys.stderr)


def read_rng(run: RunFolder, checkpoint: Path) -> dict:
    path = run.rng_path(checkpoint)
    try:
        states = read_json(path)
        _check_rng(states)
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ValueError(f"missing or corrupt RNG states {path.name}: {error}") from error
    return states


def _check_ints(values: Any, high: int, what: str) -> None:
    if not isinstance(values, list) or not all(
        type(v) is int and 0 <= v < high for v in values
    ):  # type(v) is int: no bools, no floats truncated on the way in
        raise ValueError(f"{what} must be a list of integers in [0, {high})")


def _check_rng(states: dict) -> None:
    _check_ints(states["python"][1], 2**32, "Python's RNG state")
    _check_ints(states["numpy"][1], 2**32, "NumPy's RNG keys")
    _check_ints(states["torch"], 256, "torch's RNG state")
    cuda = states.get("cuda", [])
    if not isinstance(cuda, list):
        raise ValueError("the GPUs' RNG states must be a list")
    for state in cuda:
        _check_ints(state, 256, "a GPU's RNG state")
    if not isinstance(states["envs"], list) or not all(
        isinstance(s, dict) and s.get("bit_generator") == "PCG64" for s in states["envs"]
    ):
        raise ValueError("env RNG states must be PCG64 states")
    looks = states.get("looks")  # a randomised run's: each env's streams and episode count
    if looks is not None and not (isinstance(looks, list) and all(map(_is_look_state, looks))):
        raise ValueError("randomisation states must be episode counts and PCG64 states")
    monitor = states.get("monitor")
    if monitor is not None and not (
        isinstance(monitor, dict)
        and re.fullmatch(r"\d+\.monitor\.csv", str(monitor.get("file")))
        and isinstance(monitor.get("episodes"), int)
        and monitor["episodes"] >= 0
    ):
        raise ValueError(f"bad monitor entry {monitor!r}")


def _is_look_state(state: Any) -> bool:
    return (
        isinstance(state, dict)
        and isinstance(state.get("episode"), int)
        and state["episode"] >= 0
        and isinstance(state.get("streams"), dict)
        and all(
            isinstance(s, dict) and s.get("bit_generator") == "PCG64"
            for s in state["streams"].values()
        )
    )


def restore_rng(run: RunFolder, checkpoint: Path, env: VecEnv) -> None:
    """Restore Python's, NumPy's, torch's (and the GPUs') and every env's RNG to the checkpoint's
    states."""
    states = read_rng(run, checkpoint)
    try:
        version, internal, gauss = states["python"]
        random.setstate((version, tuple(internal), gauss))
        name, keys, pos, has_gauss, cached = states["numpy"]
        np.random.set_state((name, np.array(keys, np.uint32), pos, has_gauss, cached))  # noqa: NPY002
        th.set_rng_state(th.tensor(states["torch"], dtype=th.uint8))
        cuda = states.get("cuda", [])  # absent in older checkpoints
        gpus = th.cuda.device_count() if th.cuda.is_available() else 0
        if cuda and len(cuda) == gpus:
            th.cuda.set_rng_state_all([th.tensor(g, dtype=th.uint8) for g in cuda])
        elif cuda:
            print(
                f"{checkpoint.name} has the RNG states of {len(cuda)} GPUs, this machine {gpus}: "
                "not restored, so the resumed run samples differently",
                file=sys.stderr,
            )
        generators = []
        for state in states["envs"]:
            generator = np.random.Generator(np.random.PCG64())
            generator.bit_generator.state = state
            generators.append(generator)
    except (ValueError, TypeError, KeyError, OverflowError, RuntimeError) as error:
        # RuntimeError: torch's "cannot be converted to type uint8 without overflow"
        raise ValueError(f"corrupt RNG states {run.rng_path(checkpoint).name}: {error}") from error
    if len(generators) != env.num_envs:
        raise ValueError(
            f"checkpoint {checkpoint} has {len(generators)} envs, this run {env.num_envs}"
        )
    looks = states.get("looks")
    if looks is not None and len(looks) != env.num_envs:
        raise ValueError(f"checkpoint {checkpoint} has {len(looks)} looks, this run {env.num_envs}")
    for i, generator in enumerate(generators):
        env.set_attr("np_random", generator, indices=[i])
        if looks is not None:
            env.env_method("set_look_state", looks[i], indices=[i])
    # Building the model seeded the envs for their next reset, which would draw the targets
    # from the start again: drop those pending seeds (SB3's VecEnv keeps them in _seeds).
    venv = env
    while hasattr(venv, "venv"):
        venv = venv.venv
    venv._reset_seeds()


def rng_states(env: VecEnv) -> dict:
    """The RNG states, and how many episodes the session's monitor CSV holds by now."""
    version, internal, gauss = random.getstate()
    name, keys, pos, has_gauss, cached = np.random.get_state()  # noqa: NPY002
    states = {
        "python": [version, list(internal), gauss],
        "numpy": [name, keys.tolist(), int(pos), int(has_gauss), float(cached)],
        "torch": th.get_rng_state().tolist(),
        # Each GPU's generator, once a model on the GPU has used it (it samples the actions).
        "cuda": [g.tolist() for g in th.cuda.get_rng_state_all()]
        if th.cuda.is_initialized()
        else [],
        "envs": [g.bit_generator.state for g in env.get_attr("np_random")],
    }
    looks = env.get_attr("look_state")  # a randomised env's streams (None: not randomised)
    if any(look is not None for look in looks):
        states["looks"] = looks
    writer = getattr(env, "results_writer", None)  # a VecMonitor writing a CSV
    if writer is not None:
        states["monitor"] = {
            "file": Path(writer.file_handler.name).name,
            "episodes": env.episode_count,
        }
    return states


class TrainedPolicy:
    """A ReachPolicy as the callable PolicySystem expects; the encoder's target estimate too.

    It acts with its Gaussian's mean (the evaluations during training do too), or with
    ``deterministic=False`` samples actions as training does, from torch's global generator.
    The encoder runs once a camera frame: the action and the estimate of one control step share
    the last frame's features (BENCHMARKS.md, "Closed-loop evaluation").
    """

    def __init__(self, policy, deterministic: bool = True) -> None:
        self.policy, self.deterministic = policy, deterministic
        self._frame: tuple[np.ndarray, th.Tensor] | None = None  # the last image, its features

    def _features(self, image: np.ndarray) -> th.Tensor:
        if self._frame is None or not np.array_equal(self._frame[0], image):
            features = self.policy.image_features(th.as_tensor(image[None]))
            self._frame = (image.copy(), features)
        return self._frame[1]

    def __call__(self, observation: dict) -> np.ndarray:
        if self.policy.uses_images:
            observation = {**observation, FEATURES_KEY: self._features(observation["image"])}
        return self.policy.predict(observation, deterministic=self.deterministic)[0]

    @property
    def estimates_target(self) -> bool:
        """Whether its encoder predicts the target (its objective's labels)."""
        encoder = getattr(self.policy, "encoder", None)
        return encoder is not None and encoder.objective.labels == "target"

    def predict_target(self, observation: dict) -> np.ndarray:
        if not self.estimates_target:
            raise ValueError("this policy's encoder does not predict the target")
        with th.no_grad():
            return self.policy.encoder.head(self._features(observation["image"]))[0].numpy()


def model_path(run, which: str) -> Path:
    """The model zip ``which`` names: best, final, latest (checkpoint) or a checkpoint's step."""
    if is_step(which):
        path = run.checkpoint_path(int(which))
        if not path.exists():
            steps = ", ".join(f"{step:,}" for step, _ in sorted(run.checkpoints())) or "none"
            raise FileNotFoundError(
                f"{run.path} has no checkpoint at step {int(which):,} (checkpoints: {steps})"
            )
        return path
    path = latest_checkpoint(run) if which == "latest" else run.model_file(which)
    if path is None or not path.exists():
        raise FileNotFoundError(f"{run.path} has no {which} model")
    return path
