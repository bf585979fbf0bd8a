"""The policies inside real PPO on the real Drake envs: updates, save/load, the feature buffer."""

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import diagrams
from models import ImageFeatureRolloutBuffer, ReachPolicy, policy_kwargs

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
]


def _ppo(variant, task="planar", n_steps=64, **options):
    camera = variant.startswith("cnn")
    venv = make_vec_env(lambda: diagrams.ReachEnv(task, camera=camera), n_envs=2, seed=0)
    graph = venv.envs[0].unwrapped.kinematic_graph
    model = PPO(
        ReachPolicy,
        venv,
        n_steps=n_steps,
        batch_size=32,
        n_epochs=2,
        policy_kwargs=policy_kwargs(variant, graph, **options),
        rollout_buffer_class=ImageFeatureRolloutBuffer,
        seed=0,
        device="cpu",
    )
    if camera:
        model.rollout_buffer.feature_fn = model.policy.image_features
    return model


@pytest.mark.parametrize(("variant", "options"), CASES)
def test_each_variant_trains_one_ppo_update(variant, options):
    model = _ppo(variant, **options)
    encoder = model.policy.encoder
    before = [p.detach().clone() for p in model.policy.ppo_parameters()]
    encoder_before = [p.detach().clone() for p in encoder.parameters()] if encoder else []
    model.learn(total_timesteps=128)
    after = list(model.policy.ppo_parameters())
    assert any(not th.equal(a, b) for a, b in zip(before, after, strict=True))
    for a, b in zip(encoder_before, encoder.parameters() if encoder else [], strict=True):
        assert th.equal(a, b)  # PPO leaves the encoder alone


def test_iiwa_cnn_gn_trains_one_ppo_update():
    model = _ppo("cnn-gn", task="iiwa")
    model.learn(total_timesteps=128)
    assert model.num_timesteps == 128


@pytest.mark.parametrize(
    ("variant", "options"), [("cnn-gn", {}), ("gn", {"node_actions": "dedicated"})]
)
def test_save_load_gives_identical_deterministic_actions(tmp_path, variant, options):
    model = _ppo(variant, **options)
    model.learn(total_timesteps=128)
    env = diagrams.ReachEnv("planar", camera=variant.startswith("cnn"))
    observations = [env.reset(seed=s)[0] for s in range(5)]
    path = tmp_path / "model.zip"
    model.save(path)
    loaded = PPO.load(path, device="cpu")
    assert isinstance(loaded.policy, ReachPolicy)
    assert loaded.policy.graph == model.policy.graph
    for obs in observations:
        expected, _ = model.predict(obs, deterministic=True)
        actual, _ = loaded.predict(obs, deterministic=True)
        np.testing.assert_array_equal(actual, expected)
        with th.no_grad():
            mean = model.policy.get_distribution(model.policy.obs_to_tensor(obs)[0]).mode()
        np.testing.assert_allclose(expected, np.clip(mean.numpy()[0], -1, 1), atol=1e-6)


def test_feature_buffer_matches_features_from_images():
    model = _ppo("cnn-gn")
    model.learn(total_timesteps=64)  # one rollout, one update; the buffer keeps its data
    buffer = model.rollout_buffer
    sample = next(buffer.get(batch_size=16))
    assert "image" not in sample.observations
    full = model.policy.image_features(th.as_tensor(buffer.observations["image"]))
    np.testing.assert_allclose(buffer._features, full, atol=1e-5)
    frames, targets = buffer.frames_and_targets()
    assert frames.dtype == th.uint8 and frames.shape == (128, 1, 100, 100)
    assert targets.shape == (128, 2)
