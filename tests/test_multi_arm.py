"""One policy on several arms: the padded joint axis, its mask, and training across arms."""

import dataclasses
import json

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

import diagrams
from models import PolicyOptions, ReachPolicy
from models.policies import ARM_KEY
from tests.helpers import cli_run_dir, rows, tiny_args, tiny_config
from training.learning.envs import make_vec_env
from training.runs.folder import RunFolder

PLANAR_ARMS = {
    2: {"num_nodes": 2, "edges": [(0, 1)], "end_effector_node": 1},
    3: {"num_nodes": 3, "edges": [(0, 1), (1, 2)], "end_effector_node": 2},
}


def _policy(joints: int, more: tuple = ()) -> ReachPolicy:
    """A gn-any-arm policy on a planar arm of ``joints`` joints (and ``more`` arms, padded)."""
    n = max([joints, *(g["num_nodes"] for g in more)])
    observation = {
        "joint_state": spaces.Box(-np.inf, np.inf, (n, 2), np.float32),
        "target": spaces.Box(-1, 1, (2,), np.float32),
    }
    if more:
        observation[ARM_KEY] = spaces.Box(0, len(more), (1,), np.float32)
    kwargs = PolicyOptions("gn-any-arm", PLANAR_ARMS[joints], more_graphs=more).kwargs()
    action = spaces.Box(-1, 1, (n,), np.float32)
    policy = ReachPolicy(spaces.Dict(observation), action, lambda _: 2.5e-4, **kwargs)
    with th.no_grad():  # larger actions than the 0.01 init, so that differences show
        th.nn.init.normal_(policy.action_net.linear.weight)
    return policy


def _observations(joints: int, batch: int = 16, seed: int = 0) -> dict[str, th.Tensor]:
    gen = th.Generator().manual_seed(seed)
    return {
        "joint_state": th.rand((batch, joints, 2), generator=gen) * 2 - 1,
        "target": th.rand((batch, 2), generator=gen) * 2 - 1,
    }


def _padded(obs: dict, joints: int, arm: int, fill: float = 0.0) -> dict:
    batch, n, k = obs["joint_state"].shape
    state = th.full((batch, joints, k), fill)
    state[:, :n] = obs["joint_state"]
    return {**obs, "joint_state": state, ARM_KEY: th.full((batch, 1), float(arm))}


@pytest.mark.parametrize("arm, joints", [(0, 2), (1, 3)])
def test_padding_changes_nothing_of_an_arms_actions_values_and_probabilities(arm, joints):
    """A planar2+planar3 policy acts on each arm as that arm's own policy with its weights: the
    same action means, values, log-probabilities and entropies, whatever the padded rows hold."""
    both = _policy(2, more=(PLANAR_ARMS[3],))
    alone = _policy(joints)
    state = both.state_dict()
    state["mlp_extractor.gcn.a_hat"] = alone.state_dict()["mlp_extractor.gcn.a_hat"]
    state["mlp_extractor.critic_gcn.a_hat"] = alone.state_dict()["mlp_extractor.critic_gcn.a_hat"]
    alone.load_state_dict(state)
    obs = _observations(joints)
    actions = th.rand(16, joints) * 2 - 1
    with th.no_grad():
        for fill in (0.0, 7.0):  # padded rows are zeros from the env; they must not matter
            padded = _padded(obs, 3, arm, fill)
            padded_actions = th.cat([actions, th.full((16, 3 - joints), 5.0)], dim=1)
            value, log_prob, entropy = both.evaluate_actions(padded, padded_actions)
            value_1, log_prob_1, entropy_1 = alone.evaluate_actions(obs, actions)
            for ours, theirs in ((value, value_1), (log_prob, log_prob_1), (entropy, entropy_1)):
                assert th.allclose(ours, theirs, atol=1e-5)
            mean = both.get_distribution(padded).distribution.mean[:, :joints]
            assert th.allclose(mean, alone.get_distribution(obs).distribution.mean, atol=1e-6)


def test_a_padded_joint_gets_no_action_and_no_gradient():
    policy = _policy(2, more=(PLANAR_ARMS[3],))
    padded = _padded(_observations(2), 3, arm=0)
    actions, _, _ = policy(padded)
    assert th.all(actions[:, 2] == 0) and th.all(actions[:, :2] != 0)
    assert th.all(policy(padded, deterministic=True)[0][:, 2] == 0)
    means = []
    policy.action_net.register_forward_hook(
        lambda _m, _i, out: means.append(out) or out.retain_grad()
    )
    values, log_prob, entropy = policy.evaluate_actions(padded, th.full((16, 3), 0.5))
    (values.sum() - log_prob.sum() - entropy.sum()).backward()
    (mean,) = means
    assert th.all(mean.grad[:, 2] == 0) and th.all(mean.grad[:, :2] != 0)


def test_a_policy_on_several_arms_is_an_any_arm_one():
    with pytest.raises(ValueError, match="sized by the joint count"):
        PolicyOptions("gn", PLANAR_ARMS[2], node_actions="shared", more_graphs=(PLANAR_ARMS[3],))
    with pytest.raises(ValueError, match="training on several arms: model 'gn' cannot act"):
        tiny_config(env="planar,planar3", model="gn")
    with pytest.raises(ValueError, match="names a task twice"):
        tiny_config(env="planar,planar", model="gn-any-arm")
    with pytest.raises(ValueError, match="n_envs 1 is fewer than the 2 arms"):
        tiny_config(env="planar,planar3", model="gn-any-arm", n_envs=1)


def test_the_envs_are_dealt_out_over_the_arms_and_padded():
    config = tiny_config(env="planar3,planar", model="gn-any-arm")
    venv = make_vec_env(config, 4, workers=0)
    try:
        assert venv.observation_space["joint_state"].shape == (3, 2)
        assert venv.action_space.shape == (3,)
        graphs = venv.get_attr("kinematic_graph")
        assert [g.num_nodes for g in graphs] == [3, 2, 3, 2]
        obs = venv.reset()
        assert obs[ARM_KEY][:, 0].tolist() == [0, 1, 0, 1]
        assert np.all(obs["joint_state"][1::2, 2] == 0)  # planar's padded joint
        _, _, _, infos = venv.step(np.full((4, 3), 0.5, np.float32))
        assert [info[ARM_KEY] for info in infos] == [0, 1, 0, 1]
    finally:
        venv.close()
    with pytest.raises(ValueError, match="shape"):
        padded = diagrams.PaddedArm(diagrams.ReachEnv("planar"), 3, 0, 2)
        padded.reset(seed=0)
        padded.step(np.zeros(2, np.float32))


def test_arms_whose_joints_carry_other_features_are_refused():
    with pytest.raises(
        ValueError, match=r"joints carry different features \(planar 2, iiwa 5 per joint\)"
    ):
        make_vec_env(tiny_config(env="planar,iiwa", model="gn-any-arm"), 2, workers=0)


@pytest.mark.slow
def test_one_run_trains_on_two_arms_and_logs_each(tmp_path, capsys):
    """From the command line: one folder, eval.csv and the monitor per arm (an episode of each
    arm ends in 1,280 steps of 4 envs); it resumes; the
    trained policy acts zero-shot on an arm it never saw."""
    from tests.helpers import train_process

    args = [
        "--env",
        "planar,planar3",
        "--model",
        "gn-any-arm",
        *tiny_args(steps=1280, eval_every=640),
        "--out",
        str(tmp_path),
    ]
    process = train_process(*args)
    out, _ = process.communicate(timeout=600)
    assert process.returncode == 0, out
    run = RunFolder(cli_run_dir(tmp_path, *args))
    assert run.path.name.startswith("planar+planar3-gn-any-arm-")
    assert run.config.arms == "planar+planar3"
    (row, *_) = rows(run.eval_log)
    assert {"planar/mean_return", "planar3/success_rate"} <= set(row)
    evaluation = run.eval_rows()[-1]
    means = [evaluation[f"{arm}/mean_return"] for arm in ("planar", "planar3")]
    assert evaluation["mean_return"] == pytest.approx(np.mean(means))
    (monitor,) = run.monitor_files()
    episodes = rows_after_header(monitor)
    assert {row["arm"] for row in episodes} == {"0", "1"}
    assert json.loads(run.config.to_json())["more_tasks"][0]["name"] == "planar3"
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(run.tensorboard))
    accumulator.Reload()
    tags = set(accumulator.Tags()["scalars"])
    for arm in ("planar", "planar3"):
        assert {f"eval/{arm}/mean_return", f"rollout/{arm}/ep_rew_mean"} <= tags, tags
    process = train_process("--resume", str(run.path), "--steps", "1536")
    out, _ = process.communicate(timeout=600)
    assert process.returncode == 0, out
    assert run.eval_rows()[-1]["step"] == 1536 and "planar3/mean_return" in run.eval_rows()[-1]
    from training.results.runs import find_runs

    runs = find_runs(tmp_path)  # the report: a run of each arm, on its own columns
    assert sorted(r.env for r in runs) == ["planar", "planar3"]
    for r in runs:
        assert r.label.endswith(", trained on planar+planar3"), r.label
        assert r.curve["mean_return"].iloc[-1] == evaluation_at(run, 1536)[f"{r.env}/mean_return"]
    from training.evaluate import main as evaluate

    evaluate([str(run.path), "--env", "planar4", "--episodes", "2"])
    evaluate([str(run.path), "--episodes", "1"])
    assert "on planar, the first of its arms planar+planar3" in capsys.readouterr().out


def evaluation_at(run: RunFolder, step: int) -> dict:
    return next(row for row in run.eval_rows() if row["step"] == step)


def rows_after_header(path) -> list[dict]:
    """A monitor CSV's episodes (its first line is SB3's JSON header)."""
    import csv

    with open(path) as f:
        next(f)
        return list(csv.DictReader(f))


def test_each_arms_task_is_part_of_the_trial_as_the_first_arms_is():
    """A second arm's task is compared field by field, named by its arm, with what the model
    never sees (a state model's camera) left out, as for the first arm."""
    config = tiny_config(env="planar,planar3", model="gn-any-arm")
    planar3 = config.more_tasks[0]
    unseen = config.replace(
        more_tasks=(planar3.replace(camera=dataclasses.replace(planar3.camera, pixel_mean=0.5)),)
    )
    assert unseen.key == config.key and unseen.name == config.name
    longer = config.replace(more_tasks=(planar3.replace(max_steps=100),))
    assert dict(longer.key.changes)["planar3.max_steps"] == 100
    assert "planar3.max_steps=100" in longer.name and longer.key.digest != config.key.digest
    with pytest.raises(ValueError, match="names 2 arms; more_tasks holds 0 tasks"):
        config.replace(more_tasks=())
