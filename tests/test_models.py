"""The models: shapes, the graph, the GCN, parameter counts, the encoder kept outside PPO."""

import math

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from models import (
    GCN,
    VARIANTS,
    EncoderTrainer,
    ImageEncoder,
    PolicyOptions,
    ReachPolicy,
    Variant,
    adjacency,
    normalized_adjacency,
)

CHAIN = {n: [(i, i + 1) for i in range(n - 1)] for n in (2, 3, 4, 6)}
K = {2: 2, 3: 2, 4: 2, 6: 5}  # features per joint: planar arms 2, the iiwa 5


def _spaces(n, camera=True):
    obs = {
        "joint_state": spaces.Box(-np.inf, np.inf, (n, K[n]), np.float32),
        "target": spaces.Box(-1, 1, (2,), np.float32),
    }
    if camera:
        obs["image"] = spaces.Box(0, 255, (1, 100, 100), np.uint8)
    return spaces.Dict(obs), spaces.Box(-1, 1, (n,), np.float32)


def _graph(n):
    return {"num_nodes": n, "edges": CHAIN[n], "end_effector_node": n - 1}


def _policy(variant, n, **options):
    obs_space, act_space = _spaces(n, camera=VARIANTS[variant].global_input == "image")
    kwargs = PolicyOptions(variant, _graph(n), **options).kwargs()
    return ReachPolicy(obs_space, act_space, lambda _: 2.5e-4, **kwargs)


def _batch(policy, batch=8, seed=0):
    gen = th.Generator().manual_seed(seed)
    obs = {}
    for key, space in policy.observation_space.spaces.items():
        if key == "image":
            obs[key] = th.randint(0, 256, (batch, *space.shape), generator=gen, dtype=th.uint8)
        else:
            obs[key] = th.rand((batch, *space.shape), generator=gen) * 2 - 1
    return obs


@pytest.mark.parametrize("n", [2, 6])
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_output_shapes(variant, n):
    policy = _policy(variant, n)
    actions, values, log_prob = policy(_batch(policy))
    assert actions.shape == (8, n) and values.shape == (8, 1) and log_prob.shape == (8,)


@pytest.mark.parametrize("node_actions", ["shared", "dedicated"])
def test_node_level_action_shapes(node_actions):
    policy = _policy("gn", 6, node_actions=node_actions)
    actions, _, _ = policy(_batch(policy))
    assert actions.shape == (8, 6)


def test_normalized_adjacency_of_the_six_node_graph_by_hand():
    # Chain 0-1-2-3-4-5 both ways, self loops, node 5 (the last joint) sends to every node.
    # Rows (receivers) and their neighbours: 0:{0,1,5} 1:{0,1,2,5} 2:{1,2,3,5} 3:{2,3,4,5}
    # 4:{3,4,5} 5:{4,5}; degrees 3, 4, 4, 4, 3, 2; entry (i, j) = 1 / sqrt(d_i d_j).
    d = [3, 4, 4, 4, 3, 2]
    neighbours = [{0, 1, 5}, {0, 1, 2, 5}, {1, 2, 3, 5}, {2, 3, 4, 5}, {3, 4, 5}, {4, 5}]
    expected = th.zeros(6, 6)
    for i in range(6):
        for j in neighbours[i]:
            expected[i, j] = 1 / math.sqrt(d[i] * d[j])
    np.testing.assert_allclose(normalized_adjacency(6, CHAIN[6], 5), expected, atol=1e-7)
    assert expected[0, 5] == pytest.approx(1 / math.sqrt(6))
    assert expected[5, 0] == 0  # the extra edges are directed: node 0 does not send to 5


def test_two_node_graph_is_fully_connected():
    np.testing.assert_allclose(normalized_adjacency(2, CHAIN[2], 1), th.full((2, 2), 0.5))


def test_gcn_is_permutation_equivariant():
    th.manual_seed(0)
    a = adjacency(6, CHAIN[6], 5)
    a_hat = normalized_adjacency(6, CHAIN[6], 5)
    gcn = GCN(160, 256, a_hat)
    nodes = th.randn(4, 6, 160)
    perm = th.tensor([3, 0, 5, 1, 4, 2])
    p = th.eye(6)[perm]
    a_perm = p @ a @ p.T
    d = a_perm.sum(1).rsqrt()
    permuted = GCN(160, 256, d[:, None] * a_perm * d[None, :])
    permuted.load_state_dict({**gcn.state_dict(), "a_hat": permuted.a_hat})
    with th.no_grad():
        np.testing.assert_allclose(permuted(nodes[:, perm]), gcn(nodes)[:, perm], atol=1e-5)


def test_value_input_size_and_layer_parameter_counts():
    n, k = 6, 5
    policy = _policy("cnn-gn", n)
    count = lambda module: sum(p.numel() for p in module.parameters())  # noqa: E731
    encoder = policy.encoder
    assert count(encoder.conv1) == 6 * 1 * 25 + 6
    assert count(encoder.conv2) == 16 * 6 * 25 + 16
    assert count(encoder.fc1) == 7744 * 128 + 128
    assert count(encoder.head_hidden) == 128 * 84 + 84
    assert count(encoder.head_out) == 84 * 2 + 2
    extractor = policy.features_extractor
    assert count(extractor.global_model) == 128 * 128 + 128
    assert count(extractor.joint_model) == k * 32 + 32
    gcn = policy.mlp_extractor.gcn
    assert count(gcn.layer1) == 160 * 256 + 256
    assert count(gcn.layer2) == 256 * 256 + 256
    critic = policy.mlp_extractor.critic
    assert critic[0].in_features == 128 + 32 * n
    assert count(critic) == (128 + 32 * n) * 256 + 256 + 256 * 256 + 256
    assert count(policy.action_net) == 256 * n + n
    assert count(policy.value_net) == 256 + 1
    assert policy.log_std.shape == (n,)


def _gram(weight):
    """W W^T or W^T W, whichever is the smaller identity for an orthogonal matrix."""
    return weight @ weight.T if weight.shape[0] <= weight.shape[1] else weight.T @ weight


def test_orthogonal_initialisation_gains():
    policy = _policy("cnn-gn", 6)
    for layer, gain in [
        (policy.mlp_extractor.gcn.layer1.linear, math.sqrt(2)),
        (policy.mlp_extractor.gcn.layer2.linear, math.sqrt(2)),
        (policy.features_extractor.global_model, math.sqrt(2)),
        (policy.mlp_extractor.critic[2], math.sqrt(2)),
        (policy.encoder.fc1, math.sqrt(2)),
        (policy.action_net, 0.01),
        (policy.value_net, 1.0),
    ]:
        gram = _gram(layer.weight.detach())
        np.testing.assert_allclose(gram, gain**2 * th.eye(len(gram)), atol=1e-5)
        assert th.all(layer.bias == 0)
    assert th.all(policy.log_std == 0)


def test_encoder_gets_no_ppo_gradient_and_is_not_in_ppo_optimizer():
    policy = _policy("cnn-gn", 6)
    obs = _batch(policy)
    actions = th.rand(8, 6) * 2 - 1
    values, log_prob, entropy = policy.evaluate_actions(obs, actions)
    (-(log_prob.mean()) + values.pow(2).mean() - entropy.mean()).backward()
    assert all(p.grad is None for p in policy.encoder.parameters())
    assert policy.mlp_extractor.gcn.layer1.linear.weight.grad is not None
    optimised = {id(p) for group in policy.optimizer.param_groups for p in group["params"]}
    assert not optimised & {id(p) for p in policy.encoder.parameters()}
    assert optimised == {id(p) for p in policy.ppo_parameters()}


@pytest.mark.slow
def test_encoder_trainer_learns_the_target_from_real_frames():
    import diagrams  # the frames come from the real env; models itself never imports Drake

    env = diagrams.ReachEnv("planar", camera=True)
    frames, targets = [], []
    for seed in range(256):
        obs, _ = env.reset(seed=seed)
        frames.append(obs["image"])
        targets.append(obs["target"])
    images, targets = th.as_tensor(np.stack(frames)), th.as_tensor(np.stack(targets))
    th.manual_seed(0)
    trainer = EncoderTrainer(ImageEncoder(), lr=2.5e-4, epochs=1, batch_size=64)
    first = trainer.fit(images, targets)
    for _ in range(8):
        last = trainer.fit(images, targets)
    assert last < 0.2 * first


def test_encoder_features_and_prediction_shapes():
    encoder = ImageEncoder()
    images = th.randint(0, 256, (3, 1, 100, 100), dtype=th.uint8)
    assert encoder.features(images).shape == (3, 128)
    prediction = encoder.predict(images)
    assert prediction.shape == (3, 2) and th.all(prediction.abs() <= 1)


def test_unknown_names_and_bad_combinations_raise():
    obs_space, act_space = _spaces(2)
    with pytest.raises(ValueError, match=r"unknown model .*; valid: cnn-gn"):
        PolicyOptions("resnet", _graph(2))
    with pytest.raises(ValueError, match="graph models only"):
        _policy("mlp", 2, input_models=False)
    with pytest.raises(ValueError, match="node_actions"):
        _policy("gn", 2, node_actions="both")
    with pytest.raises(ValueError, match="needs graph"):
        ReachPolicy(obs_space, act_space, lambda _: 1e-4, variant="gn")
    obs_space, act_space = _spaces(2, camera=False)
    with pytest.raises(ValueError, match="needs image observations"):
        ReachPolicy(
            obs_space, act_space, lambda _: 1e-4, **PolicyOptions("cnn-gn", _graph(2)).kwargs()
        )
    # A variant's parts are checked: a typo is an error, not an MLP.
    with pytest.raises(ValueError, match=r"unknown actor 'gnc'; valid: gcn, mlp"):
        Variant("image", True, True, "gnc")
    with pytest.raises(ValueError, match=r"unknown global_input 'images'"):
        Variant("images", True, True, "gcn")
    with pytest.raises(ValueError, match="node_identity"):
        Variant("target", True, True, "mlp", node_identity=True)


def test_a_policy_saves_its_options_whole():
    obs_space, act_space = _spaces(2)
    options = PolicyOptions("cnn-gn", _graph(2), False, "shared", 0.5, 0.25)
    policy = ReachPolicy(obs_space, act_space, lambda _: 1e-4, **options.kwargs())
    saved = {k: policy._get_constructor_parameters()[k] for k in options.kwargs()}
    assert PolicyOptions(**saved) == options == policy.options
    assert (policy.encoder.pixel_mean, policy.encoder.pixel_std) == (0.5, 0.25)
    assert policy.features_extractor.node_dim == 2  # raw [q, qdot]: no joint input model


def test_fast_inference_pooling_equals_max_pool2d():
    from models.encoder import _max_pool_2x2

    x = th.relu(th.randn(4, 6, 96, 96)).contiguous(memory_format=th.channels_last)  # with ties
    np.testing.assert_array_equal(_max_pool_2x2(x), th.nn.functional.max_pool2d(x, 2))
    encoder = ImageEncoder()
    images = th.randint(0, 256, (5, 1, 100, 100), dtype=th.uint8)
    with th.no_grad():
        inference = encoder.features(images)
    np.testing.assert_allclose(inference, encoder.features(images).detach(), atol=1e-6)


def test_node_identity_breaks_the_two_joint_symmetry_of_the_gn_actor():
    """On 2 nodes the normalised adjacency is 0.5 everywhere: with mean pooling the GN actor
    cannot tell which joint is at which angle, unless each node carries its identity."""
    import gymnasium as gym

    from models.variants import VARIANTS

    space = gym.spaces.Dict(
        joint_state=gym.spaces.Box(-np.inf, np.inf, (2, 2), np.float32),
        target=gym.spaces.Box(-1, 1, (2,), np.float32),
    )
    actions = gym.spaces.Box(-1, 1, (2,), np.float32)
    graph = {"num_nodes": 2, "edges": [[0, 1]], "end_effector_node": 1}
    th.manual_seed(0)
    joints = th.randn(8, 2, 2)
    observation = {"joint_state": joints, "target": th.rand(8, 2)}
    swapped = {**observation, "joint_state": joints.flip(1)}
    for name, symmetric in (("gn", True), ("gn-id", False)):
        assert VARIANTS[name].node_identity is not symmetric
        policy = ReachPolicy(space, actions, lambda _: 1e-3, **PolicyOptions(name, graph).kwargs())
        with th.no_grad():
            for layer in policy.action_net.modules():  # larger outputs than the 0.01 init
                if isinstance(layer, th.nn.Linear):
                    th.nn.init.normal_(layer.weight)
            a = policy.get_distribution(observation).mode()
            b = policy.get_distribution(swapped).mode()
        assert th.allclose(a, b, atol=1e-6) is symmetric, name


def test_an_any_arm_policy_has_the_same_parameters_on_every_arm_and_tells_its_joints_apart():
    """Its weights fit chains of any length (of joints with the same features); with a shared
    head and no skip, the first two of three nodes (the same neighbourhood) would always get
    the same action."""
    shapes = []
    for n in (2, 3, 4):
        policy = _policy("gn-any-arm", n)
        shapes.append({name: p.shape for name, p in policy.named_parameters()})
        with th.no_grad():
            for layer in policy.action_net.modules():  # larger outputs than the 0.01 init
                if isinstance(layer, th.nn.Linear):
                    th.nn.init.normal_(layer.weight)
            actions = policy.get_distribution(_batch(policy)).distribution.mean
        assert th.all(actions[:, 0] != actions[:, 1])  # joints of the same neighbourhood
    assert all(s == shapes[0] for s in shapes)
    shared = _policy("gn", 3, node_actions="shared")
    with th.no_grad():
        actions = shared.get_distribution(_batch(shared)).distribution.mean
    assert th.equal(actions[:, 0], actions[:, 1])  # the paper's shared head cannot


def test_an_any_arm_model_takes_no_action_head_ablation():
    with pytest.raises(ValueError, match="its own action head"):
        PolicyOptions("gn-any-arm", _graph(3), node_actions="dedicated")


@pytest.mark.slow
def test_docs_models_md_is_what_describe_models_writes(tmp_path):
    """docs/models.md is generated from the code: a new variant or layer must regenerate it."""
    from tests.helpers import ROOT
    from training.describe_models import main

    main(["--out", str(tmp_path / "models.md")])
    assert (tmp_path / "models.md").read_text() == (ROOT / "docs" / "models.md").read_text()
