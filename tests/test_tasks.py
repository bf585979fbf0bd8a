"""Tasks as data: the registry, task files anywhere, presets, and the arms added as data only."""

import dataclasses
import json
import math
import re
import shutil

import gymnasium as gym
import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

import diagrams
import sdf
from diagrams.builder import build_reach_diagram
from tests.helpers import ROOT, cli_run_dir, tiny_args
from training.evaluate import main as evaluate_main
from training.runs.folder import RunFolder
from training.train import main as train_main

TINY = tiny_args(steps=128, n_envs=2, eval_every=128)


def test_the_registry_is_the_task_files():
    assert set(diagrams.TASKS) == {
        p.name.removesuffix(".task.toml") for p in sdf.DIR.glob("*.task.toml")
    }
    assert {"planar", "iiwa"} <= set(diagrams.TASKS)
    for task in diagrams.TASKS:
        env = gym.make(diagrams.env_id(task), camera=False)
        assert env.unwrapped.config.name == task
        env.close()
    assert diagrams.presets("planar") == ("paper", "authors-code")


def _end_effector(built, q):
    plant = built.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, built.robot, q)
    frame = plant.GetFrameByName("end_effector", built.robot)
    return plant.CalcRelativeTransform(context, plant.world_frame(), frame).translation()


def _craig(a, d, alpha, theta):
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([[ct, -st, 0, a], [st * ca, ct * ca, -sa, -d * sa],
                     [st * sa, ct * sa, ca, d * ca], [0, 0, 0, 1]])  # fmt: skip


# Franka's documented DH table (Craig's convention): (a, d, alpha) of joints 1-7.
PANDA_DH = [(0, 0.333, 0), (0, 0, -np.pi / 2), (0, 0.316, np.pi / 2), (0.0825, 0, np.pi / 2),
            (-0.0825, 0.384, -np.pi / 2), (0, 0, np.pi / 2), (0.088, 0, np.pi / 2)]  # fmt: skip


@pytest.mark.parametrize(("task", "links"), [("planar3", 3), ("planar4", 4)])
def test_planar_n_link_kinematics_and_graph(task, links):
    """n links of 1/n m: the end effector by hand, a chain graph ending at the last joint."""
    built = build_reach_diagram(diagrams.task_config(task), camera=False)
    assert built.graph.joint_names == tuple(f"joint{i + 1}" for i in range(links))
    assert built.graph.edges == tuple((i, i + 1) for i in range(links - 1))
    assert built.graph.end_effector_node == links - 1
    rng = np.random.default_rng(1)
    for q in rng.uniform(-np.pi, np.pi, (10, links)):
        angles = np.cumsum(q)
        by_hand = [np.sin(angles).sum() / links, -np.cos(angles).sum() / links, 0.0]
        np.testing.assert_allclose(_end_effector(built, q), by_hand, atol=1e-12)


def test_panda_kinematics_graph_and_initial_pose():
    built = build_reach_diagram(diagrams.task_config("panda"), camera=False)
    assert built.graph.joint_names == tuple(f"panda_joint{i}" for i in range(1, 7))
    assert built.graph.edges == tuple((i, i + 1) for i in range(5))
    assert built.velocity_limits == (2.175,) * 4 + (2.61,) * 2
    rng = np.random.default_rng(2)
    for q in rng.uniform(-2.8, 2.8, (10, 7)):
        transform = np.eye(4)
        for (a, d, alpha), theta in zip(PANDA_DH, q, strict=True):
            transform = transform @ _craig(a, d, alpha, theta)
        flange = (transform @ _craig(0, 0.107, 0, 0))[:3, 3]
        np.testing.assert_allclose(_end_effector(built, q), flange, atol=1e-12)
    env = diagrams.ReachEnv("panda", camera=False)
    _, info = env.reset(seed=0)  # Franka's ready pose, from the task file
    np.testing.assert_allclose(info["end_effector"], [0.30689, 0, 0.59028], atol=1e-5)


def _jacobian_task(tmp_path, base: str, scale: float, robot_sdf: str | None = None) -> str:
    path = tmp_path / f"{base}-jacobian.task.toml"
    robot = f'robot_sdf = "{robot_sdf}"\n' if robot_sdf else ""
    path.write_text(f'inherits = "{base}"\n{robot}jacobian_scale = {scale}\n')
    return str(path)


@pytest.mark.parametrize(
    ("task", "base", "scale"),
    [("iiwa-jacobian", "iiwa", 1.306), ("panda-jacobian", "panda", 0.926), (None, "planar3", 0.5)],
)
def test_jacobian_features_are_the_end_effectors_jacobian_columns(tmp_path, task, base, scale):
    """Each joint's last three features are Drake's translational Jacobian column of the end
    effector for that joint (world frame) over the scale; the features before them are the
    base task's, step for step."""
    task = task or _jacobian_task(tmp_path, base, scale)
    env, plain = diagrams.ReachEnv(task), diagrams.ReachEnv(base)
    assert env.config.jacobian_scale == scale
    assert env.observation_space["joint_state"].shape[1] == plain.config.joint_features + 3
    obs, _ = env.reset(seed=4)
    plain_obs, _ = plain.reset(seed=4)
    built, plant = env.reach_diagram, env.reach_diagram.plant
    frame = plant.GetFrameByName("end_effector", built.robot)
    rng = np.random.default_rng(5)
    for step in range(40):
        if step % 10 == 9:
            jacobian = plant.CalcJacobianTranslationalVelocity(
                env.plant_context, JacobianWrtVariable.kV, frame, np.zeros(3),
                plant.world_frame(), plant.world_frame(),
            )  # fmt: skip
            columns = np.array([jacobian[:, j.velocity_start()] for j in built.controlled_joints])
            assert np.abs(columns).max() > 0.1
            np.testing.assert_allclose(obs["joint_state"][:, -3:] * scale, columns, atol=1e-6)
            np.testing.assert_array_equal(obs["joint_state"][:, :-3], plain_obs["joint_state"])
        action = rng.uniform(-1, 1, env.action_space.shape)
        obs, *_ = env.step(action)
        plain_obs, *_ = plain.step(action)


def test_jacobian_features_refuse_a_bad_scale_and_a_joint_that_is_not_revolute(tmp_path):
    with pytest.raises(ValueError, match=r"jacobian_scale must be positive"):
        diagrams.task_config(_jacobian_task(tmp_path, "planar", 0.0))
    _arm_copy(tmp_path, lambda t: t.replace('2" type="revolute"', '2" type="prismatic"'))
    task = _jacobian_task(tmp_path, "planar", 1.0, robot_sdf="arm.sdf")
    assert 'name="joint2" type="prismatic"' in (tmp_path / "arm.sdf").read_text()
    with pytest.raises(ValueError, match=r"joint 'joint2' is a prismatic joint"):
        build_reach_diagram(diagrams.task_config(task), camera=False)


@pytest.mark.slow
@pytest.mark.parametrize("task", ["planar3", "panda"])
def test_the_new_arms_train_through_the_cli(tmp_path, task):
    assert train_main(["--env", task, "--model", "gn", "--out", str(tmp_path), *TINY]) == 0
    run = RunFolder(cli_run_dir(tmp_path, "--env", task, "--model", "gn", *TINY))
    assert run.finished and run.config.task.name == task


@pytest.mark.slow
def test_an_unregistered_task_file_trains_evaluates_and_resumes(tmp_path):
    """A task file elsewhere, with its SDF beside it; config.json keeps the task whole."""
    arm = tmp_path / "arm"
    arm.mkdir()
    shutil.copy(
        diagrams.config.TASK_FILES["planar"].parent / "planar_2link.sdf", arm / "my_arm.sdf"
    )
    text = diagrams.config.TASK_FILES["planar"].read_text()
    task_file = arm / "my_arm.task.toml"
    task_file.write_text(text.replace('robot_sdf = "planar_2link.sdf"', 'robot_sdf = "my_arm.sdf"')
                         .replace('target_sdf = "target_disc.sdf"', 'target_sdf = "' + str(
                             diagrams.config.TASK_FILES["planar"].parent / "target_disc.sdf") + '"')
                         .replace("max_steps = 300 ", "max_steps = 40 "))  # fmt: skip
    out = tmp_path / "runs"
    assert train_main(["--env", str(task_file), "--model", "mlp", "--out", str(out), *TINY]) == 0
    run_dir = cli_run_dir(out, "--env", str(task_file), "--model", "mlp", *TINY)
    saved = json.loads((run_dir / "config.json").read_text())["task"]
    assert saved["robot_sdf"] == str(arm / "my_arm.sdf") and saved["max_steps"] == 40
    task_file.unlink()  # the run needs only its own folder (and the SDF) from here on
    assert evaluate_main([str(run_dir), "--episodes", "2"]) == 0
    assert train_main(["--resume", str(run_dir), "--steps", "256"]) == 0


def test_task_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.task.toml"
    bad.write_text('robot_sdf = "x.sdf"\nmax_steps = "many"\n')
    with pytest.raises(ValueError, match=r"bad\.task\.toml"):
        diagrams.task_config(bad)
    with pytest.raises(FileNotFoundError, match="task file not found"):
        diagrams.task_config(tmp_path / "missing.task.toml")
    with pytest.raises(ValueError, match="valid presets: paper, authors-code"):
        diagrams.task_config("planar", "fast")
    with pytest.raises(ValueError, match="velocity_gain must be positive"):
        diagrams.task_config("planar", velocity_gain=-1.0)
    # Bounds that keep an episode finite (a hostile config.json hung the report).
    with pytest.raises(ValueError, match="at most 1,000 plant steps each"):
        diagrams.task_config("planar", plant_time_step=2e-8)
    with pytest.raises(ValueError, match="got max_steps 9,223,372,036,854,775,807"):
        diagrams.task_config("planar", max_steps=2**63 - 1)
    with pytest.raises(ValueError, match="100,000 plant steps in all"):  # 1,000 x 300
        diagrams.task_config("planar", plant_time_step=0.02 / 1000)
    # Numbers that surfaced only as a policy no longer finite, or not at all.
    for key, value in [("success_bonus", 1e308), ("success_bonus", math.nan),
                       ("angle_offset", math.nan), ("velocity_gain", 1e300),
                       ("target_scale", 1e-300)]:  # fmt: skip
        with pytest.raises(ValueError, match=rf"TaskConfig\.{key} must be"):
            diagrams.task_config("planar", **{key: value})
    # Regressions: a reversed radius failed in NumPy ("high - low < 0"), an inf or 1e9 one
    # later; a file that is not UTF-8 gave a decode error without the file's name.
    for radius in ("[1.0, 0.5]", "[0.0, inf]", "[0.0, 1e9]", "[-0.5, 1.0]"):
        bad.write_text(f'inherits = "planar"\ntarget_radius = {radius}\n')
        with pytest.raises(ValueError, match=r"bad\.task\.toml.*target_radius must be"):
            diagrams.task_config(bad)
    bad.write_bytes(b'inherits = "planar"\nname = "\xff"\n')
    with pytest.raises(ValueError, match=r"cannot read task file .*bad\.task\.toml"):
        diagrams.task_config(bad)


def test_a_task_file_inherits_its_base_and_its_presets(tmp_path):
    scene = diagrams.task_config("iiwa-authors-scene")
    iiwa = diagrams.task_config("iiwa")
    assert scene.camera == dataclasses.replace(iiwa.camera, view_half_width=1.67)
    assert scene.replace(name="iiwa", scene_sdfs=iiwa.scene_sdfs, camera=iiwa.camera) == iiwa
    assert scene.scene_sdfs == ("floor_plain.sdf",)
    assert diagrams.presets("iiwa-authors-scene") == diagrams.presets("iiwa")
    authors = diagrams.task_config("iiwa-authors-scene", "authors-code")
    assert (
        authors.max_steps == 501 and authors.camera.blur and authors.camera.view_half_width == 1.67
    )
    # Elsewhere: paths stay beside the file that names them; a preset of its own on top.
    arm = tmp_path / "arms"
    arm.mkdir()
    (arm / "base.task.toml").write_text(
        'inherits = "planar"\nrobot_sdf = "my_arm.sdf"\nmax_steps = 40\n'
        "[presets.short]\nmax_steps = 20\n"
    )
    child = tmp_path / "child.task.toml"
    child.write_text(
        'inherits = "arms/base.task.toml"\nscene_sdfs = ["rug.sdf"]\n[camera]\nheight = 5.0\n'
    )
    config = diagrams.task_config(child)
    assert config.name == "child" and config.max_steps == 40
    assert config.robot_sdf == str(arm / "my_arm.sdf")
    assert config.scene_sdfs == (str(tmp_path / "rug.sdf"),)
    assert config.target_sdf == diagrams.task_config("planar").target_sdf
    # A file of its own names a shipped SDF by its name, as the shipped tasks do.
    (arm / "floor.task.toml").write_text(
        'inherits = "base.task.toml"\nscene_sdfs = ["floor.sdf"]\n'
    )
    assert diagrams.task_config(arm / "floor.task.toml").scene_sdfs == ("floor.sdf",)
    planar_camera = diagrams.task_config("planar").camera
    assert (
        config.camera.height == 5.0
        and config.camera.view_half_width == planar_camera.view_half_width
    )
    assert diagrams.task_config(child, "short").max_steps == 20
    assert diagrams.presets(child) == ("paper", "authors-code", "short")


def test_task_inheritance_errors_name_the_files(tmp_path):
    one, two = tmp_path / "one.task.toml", tmp_path / "two.task.toml"
    one.write_text('inherits = "two.task.toml"\n')
    two.write_text('inherits = "one.task.toml"\n')
    with pytest.raises(ValueError, match=r"cycle: one\.task\.toml -> two\.task\.toml -> one"):
        diagrams.task_config(one)
    one.write_text('inherits = "nowhere"\n')
    with pytest.raises(ValueError, match=r"one\.task\.toml: inherits 'nowhere'.*planar"):
        diagrams.task_config(one)


def _arm_copy(tmp_path, edit) -> str:
    """A task file whose robot is planar_2link.sdf with ``edit`` applied to its text."""
    sdf_text = (ROOT / "sdf" / "planar_2link.sdf").read_text()
    (tmp_path / "arm.sdf").write_text(edit(sdf_text))
    (tmp_path / "arm.task.toml").write_text('inherits = "planar"\nrobot_sdf = "arm.sdf"\n')
    return str(tmp_path / "arm.task.toml")


def test_an_arm_without_velocity_limits_is_refused_at_build(tmp_path):
    """Regression: every step then ended with sim_error (its commands are scaled by the
    limits), and training "finished" with 1-step episodes."""
    task = _arm_copy(tmp_path, lambda t: re.sub(r"<velocity>[^<]*</velocity>", "", t))
    with pytest.raises(
        ValueError, match=r"joints without a velocity limit.*\['joint1', 'joint2'\]"
    ):
        build_reach_diagram(diagrams.task_config(task), camera=False)


@pytest.mark.parametrize("uri", ["package://drake_models/x.sdf", "model://x"])
@pytest.mark.parametrize("nested", [False, True])
def test_a_package_uri_is_refused_before_drake_would_download_it(tmp_path, uri, nested):
    """Also one in a file the arm includes (only the named file was read)."""
    include = f"<include><uri>{uri}</uri></include>"
    if nested:
        (tmp_path / "part.sdf").write_text(
            f'<sdf version="1.9"><model name="p">{include}</model></sdf>'
        )
        include = "<include><uri>part.sdf</uri></include>"
    task = _arm_copy(tmp_path, lambda t: t.replace("</model>", include + "</model>"))
    with pytest.raises(ValueError, match=r"names a package:// or model:// URI"):
        build_reach_diagram(diagrams.task_config(task), camera=False)


def test_a_start_that_fails_on_the_arm_leaves_no_folder_in_the_way(tmp_path, capsys):
    """Regression: an error found while building the envs left config.json, monitor/ and the
    lock, and the corrected rerun was told to --resume the broken run."""
    task = _arm_copy(tmp_path, lambda t: re.sub(r"<velocity>[^<]*</velocity>", "", t))
    out = tmp_path / "runs"
    args = ["--env", task, "--model", "mlp", "--out", str(out), "--name", "arm", *TINY]
    assert train_main(args) == 2
    assert "joints without a velocity limit" in capsys.readouterr().err
    assert [p.name for p in (out / "arm").iterdir()] == [".lock"]
    _arm_copy(tmp_path, lambda t: t)  # the arm fixed
    assert train_main(args) == 0
    assert "finished" in capsys.readouterr().out


def test_a_task_file_nested_too_deeply_is_one_clear_error(tmp_path):
    path = tmp_path / "deep.task.toml"
    path.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(ValueError, match=r"cannot read task file .*deep\.task\.toml"):
        diagrams.task_config(path)
