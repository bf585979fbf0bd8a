"""The policies inside real PPO on the real Drake envs: updates, save/load, the feature buffer."""

import copy

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

import diagrams
from models import VARIANTS, ImageFeatureRolloutBuffer, PolicyOptions, ReachPolicy
from models.input_models import FEATURES_KEY
from training.learning.algorithm import EncoderPPO
from training.learning.checkpoints import load_policy
from training.settings.config import EncoderConfig, train_config

CASES = [
    ("cnn-gn", {}),
    ("cnn-mlp", {}),
    ("cnn-mlp-img", {}),
    ("gn", {}),
    ("mlp", {}),
    ("cnn-gn", {"input_models": False}),
    ("gn", {"input_models": False}),
    ("gn", {"node_actions": "shared"}),
    ("gn", {"node_actions": "dedicated"}),
    ("gn-id", {}),
    ("gn-any-arm", {}),
    ("cnn-gn-any-arm", {}),
]


@pytest.fixture(scope="module")
def envs():
    """Two real envs per (task, camera), built once for the module; each model seeds them."""
    built = {}

    def get(task: str, camera: bool):
        if (task, camera) not in built:
            kwargs = {"task": task, "camera": camera}
            built[task, camera] = make_vec_env(diagrams.ReachEnv, 2, seed=0, env_kwargs=kwargs)
        return built[task, camera]

    yield get
    for venv in built.values():
        venv.close()


def _ppo(envs, variant, task="planar", n_steps=64, algorithm=EncoderPPO, encoder=None, **options):
    """EncoderPPO (PPO and the encoder's own epochs) or plain PPO on two real envs."""
    venv = envs(task, VARIANTS[variant].uses_images)
    graph = venv.envs[0].unwrapped.kinematic_graph
    model = algorithm(
        ReachPolicy,
        venv,
        n_steps=n_steps,
        batch_size=32,
        n_epochs=2,
        policy_kwargs=PolicyOptions(variant, graph, **options).kwargs(),
        seed=0,
        device="cpu",
        **({"encoder": encoder} if encoder else {}),
    )
    return model


@pytest.mark.slow
@pytest.mark.parametrize(("variant", "options"), CASES)
def test_each_variant_trains_one_ppo_update(variant, options, envs):
    model = _ppo(envs, variant, algorithm=PPO, **options)
    encoder = model.policy.encoder
    before = [p.detach().clone() for p in model.policy.ppo_parameters()]
    encoder_before = [p.detach().clone() for p in encoder.parameters()] if encoder else []
    model.learn(total_timesteps=128)
    after = list(model.policy.ppo_parameters())
    assert any(not th.equal(a, b) for a, b in zip(before, after, strict=True))
    for a, b in zip(encoder_before, encoder.parameters() if encoder else [], strict=True):
        assert th.equal(a, b)  # PPO leaves the encoder alone


def test_iiwa_cnn_gn_trains_one_ppo_update(envs):
    model = _ppo(envs, "cnn-gn", task="iiwa")
    model.learn(total_timesteps=128)
    assert model.num_timesteps == 128


@pytest.mark.slow
@pytest.mark.parametrize(
    ("variant", "options"), [("cnn-gn", {}), ("gn", {"node_actions": "dedicated"})]
)
def test_save_load_gives_identical_deterministic_actions(tmp_path, variant, options, envs):
    model = _ppo(envs, variant, **options)
    model.learn(total_timesteps=128)
    env = diagrams.ReachEnv("planar", camera=variant.startswith("cnn"))
    observations = [env.reset(seed=s)[0] for s in range(5)]
    path = tmp_path / "model.zip"
    model.save(path)
    config = train_config(env="planar", model=variant, **options)
    loaded, step = load_policy(path, config, env.observation_space, env.action_space,
                               env.kinematic_graph)  # fmt: skip
    assert isinstance(loaded, ReachPolicy) and step == 128
    assert loaded.graph == model.policy.graph
    for obs in observations:
        expected, _ = model.predict(obs, deterministic=True)
        actual, _ = loaded.predict(obs, deterministic=True)
        np.testing.assert_array_equal(actual, expected)
        with th.no_grad():
            mean = model.policy.get_distribution(model.policy.obs_to_tensor(obs)[0]).mode()
        np.testing.assert_allclose(expected, np.clip(mean.numpy()[0], -1, 1), atol=1e-6)


def _learn_recording_ppo_features(model, steps: int = 128) -> th.Tensor:
    """``model.learn(steps)``, returning the image features of every minibatch PPO trained on."""
    seen = []
    evaluate_actions = model.policy.evaluate_actions

    def recording(obs, actions):
        seen.append(obs[FEATURES_KEY].detach().clone())
        return evaluate_actions(obs, actions)

    model.policy.evaluate_actions = recording
    model.learn(total_timesteps=steps)
    return th.cat(seen)


def _rows_of(rows: th.Tensor, table: th.Tensor, atol: float = 1e-5) -> bool:
    """Whether every row of ``rows`` is a row of ``table``."""
    distances = th.cdist(rows, table, compute_mode="donot_use_mm_for_euclid_dist")
    return bool((distances.min(dim=1).values < atol).all())


@pytest.mark.slow
def test_encoder_ppo_hands_ppo_the_features_of_the_encoder_before_its_update(envs):
    """Tested through EncoderPPO itself: in Algorithm 1's order (the encoder trains after PPO),
    PPO's minibatches carry the features the encoder had at the rollout's end, not the frames."""
    model = _ppo(envs, "cnn-gn")
    before = copy.deepcopy(model.policy.encoder)
    trained_on = _learn_recording_ppo_features(model)  # one rollout (2 envs x 64), one update
    buffer = model.rollout_buffer
    assert isinstance(buffer, ImageFeatureRolloutBuffer)
    sample = next(buffer.get(batch_size=16))
    assert "image" not in sample.observations and FEATURES_KEY in sample.observations
    frames, targets = buffer.frames_and_labels()
    assert frames.dtype == th.uint8 and frames.shape == (128, 1, 100, 100)
    assert targets.shape == (128, 2)
    with th.no_grad():
        expected = before.features(frames)
    assert len(trained_on) == 2 * 128 and _rows_of(trained_on, expected)  # 2 epochs
    assert not th.allclose(model.policy.image_features(frames), expected)  # then it trained
    # They are those computed while collecting, each with its own frame, in the buffer's order.
    collected = buffer.collected_features()
    np.testing.assert_allclose(collected, expected, atol=1e-5)
    assert th.equal(buffer._features, collected)
    # The encoder's loss on these frames before its fit (most targets new to it).
    with th.no_grad():
        assert model.encoder_loss_before_fit == pytest.approx(float(before.loss(frames, targets)))


def test_encoder_fitted_before_ppo_hands_ppo_the_fitted_encoders_features(envs):
    """The authors' order: the encoder trains first, and PPO's epochs use its new features of
    the rollout's frames, those the next rollout acts with."""
    model = _ppo(envs, "cnn-gn", encoder=EncoderConfig(fit_before_ppo=True))
    before = copy.deepcopy(model.policy.encoder)
    trained_on = _learn_recording_ppo_features(model)
    buffer = model.rollout_buffer
    frames, targets = buffer.frames_and_labels()
    with th.no_grad():
        collected = before.features(frames)
        fitted = model.policy.encoder.features(frames)
    assert not th.allclose(fitted, collected)
    assert len(trained_on) == 2 * 128 and _rows_of(trained_on, fitted)
    # Each with its own frame, in the buffer's order.
    np.testing.assert_allclose(buffer._features, fitted, atol=1e-5)
    with th.no_grad():
        assert model.encoder_loss_before_fit == pytest.approx(float(before.loss(frames, targets)))
    assert model.encoder_loss is not None and model.encoder_loss_step == 128


@pytest.mark.parametrize(
    ("preset", "before_ppo"), [("paper", False), ("authors-code", True), ("table1", True)]
)
def test_presets_fit_the_encoder_in_their_own_order(preset, before_ppo):
    assert train_config(preset).encoder.fit_before_ppo is before_ppo
    overridden = train_config(preset, encoder={"fit_before_ppo": not before_ppo})
    assert overridden.encoder.fit_before_ppo is not before_ppo
    # The other order is an ablation of an image model, named as one; a state model has none.
    order = "encoder-before-ppo" if not before_ppo else "encoder-after-ppo"
    assert order in overridden.cell and order not in train_config(preset).cell
    words = order.replace("-", " ").replace("ppo", "PPO")
    assert overridden.key.label.startswith(f"cnn-gn ({words})")
    state = train_config(preset, model="gn", encoder={"fit_before_ppo": not before_ppo})
    assert state.cell == train_config(preset, model="gn").cell


class _ForwardOnOtherFrames(BaseCallback):
    """An action step on other frames between collection's own and the buffer's ``add``."""

    def _on_step(self) -> bool:
        observation = self.model.observation_space.sample()
        self.model.policy(self.model.policy.obs_to_tensor(observation)[0])
        return True


def test_features_are_computed_again_when_collections_do_not_match_the_frames(envs):
    model = _ppo(envs, "cnn-gn")
    before = copy.deepcopy(model.policy.encoder)
    model.learn(total_timesteps=128, callback=_ForwardOnOtherFrames())
    buffer = model.rollout_buffer
    assert buffer.collected_features() is None
    frames, _ = buffer.frames_and_labels()
    with th.no_grad():
        np.testing.assert_allclose(buffer._features, before.features(frames), atol=1e-5)


def test_a_new_encoder_objective_is_one_registry_entry(monkeypatch, envs):
    """An objective registered by name reaches the encoder's head, its labels and its loss
    through EncoderPPO, with nothing else changed: here, the joint state (6 x 5 on the iiwa)."""
    from models import objectives

    joints = objectives.Objective("joint_state", 30, "linear", "mse", abandon_loss=10.0)
    monkeypatch.setitem(objectives.OBJECTIVES, "joints", joints)
    model = _ppo(envs, "cnn-gn", task="iiwa", encoder_objective="joints")
    head = model.policy.encoder.head_out
    assert head.out_features == 30
    before = head.weight.detach().clone()
    model.learn(total_timesteps=128)
    frames, labels = model.rollout_buffer.frames_and_labels("joint_state")
    assert labels.shape == (128, 30) and not th.equal(head.weight, before)
    with th.no_grad():  # the loss it reports is the objective's, on those labels
        after_fit = float(model.policy.encoder.loss(frames, labels))
    assert np.isfinite(model.encoder_loss) and after_fit == pytest.approx(
        model.encoder_loss, rel=0.5
    )
    with pytest.raises(ValueError, match="unknown encoder objective 'depth'; valid: target"):
        monkeypatch.delitem(objectives.OBJECTIVES, "joints")
        train_config(encoder={"objective": "depth"})
