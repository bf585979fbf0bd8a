"""The scripted reach: a reference return that needs no training, on every shipped arm."""

import numpy as np
import pytest

import diagrams
from diagrams.config import task_config
from diagrams.scripted_reach import ScriptedReach, main, reference_score


@pytest.mark.parametrize("task", diagrams.TASKS)
def test_scripted_reach_solves_every_shipped_arm(task):
    score = reference_score(task_config(task), episodes=10)
    assert score.success_rate == 1.0
    assert score.mean_length < 0.5 * task_config(task).max_steps


def test_both_references_are_on_the_paper_scale():
    # The paper's caption: "a reward of 270 is near optimal" in 2D, "a comparably
    # well-performing policy achieves a reward of -50" in 3D.
    assert reference_score(task_config("planar"), episodes=20).mean_return > 270
    assert -75 < reference_score(task_config("iiwa"), episodes=20).mean_return < -45


def test_the_same_reach_takes_twice_the_steps_at_twice_the_control_rate():
    at_100hz = reference_score(task_config("iiwa"), episodes=10)
    at_50hz = reference_score(task_config("iiwa", "50hz"), episodes=10)
    assert task_config("iiwa", "50hz").control_period == 2 * task_config("iiwa").control_period
    assert 1.8 < at_100hz.mean_length / at_50hz.mean_length < 2.2
    assert at_100hz.mean_return < 2 * at_50hz.mean_return  # about twice the distance summed


def test_half_speed_is_slower_and_actions_stay_in_bounds():
    env = diagrams.ReachEnv("iiwa", camera=False)
    policy = ScriptedReach(env, speed=0.5)
    _, info = env.reset(seed=1)
    action = policy(info)
    assert np.abs(action).max() == pytest.approx(0.5)
    env.close()
    full = reference_score(task_config("iiwa"), episodes=5)
    half = reference_score(task_config("iiwa"), episodes=5, speed=0.5)
    assert half.mean_length > 1.5 * full.mean_length


def test_bad_speed_and_settings_are_named(capsys):
    env = diagrams.ReachEnv("planar", camera=False)
    with pytest.raises(ValueError, match="speed"):
        ScriptedReach(env, speed=2.0)
    env.close()
    with pytest.raises(SystemExit):
        main(["--env", "planar", "--episodes", "1", "--set", "control_perod=0.01"])
    assert "control_perod" in capsys.readouterr().err
    # One dialect with training's --set: by each field's annotation, camera.* nested.
    with pytest.raises(SystemExit):
        main(["--env", "planar", "--episodes", "1", "--set", "max_steps=1.5"])
    assert "max_steps takes an integer, not '1.5'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--env", "planar", "--episodes", "1", "--set", "camera.height=-1"])
    assert "height must be positive" in capsys.readouterr().err


def test_command_line_prints_the_score(capsys):
    assert main(["--env", "planar", "--episodes", "2", "--set", "control_period=0.05"]) == 0
    assert "success_rate 100%" in capsys.readouterr().out


def test_image_statistics_on_the_command_line(capsys):
    assert main(["--env", "planar", "--episodes", "2", "--image-statistics"]) == 0
    mean, std = (float(line.split("=")[1]) for line in capsys.readouterr().out.splitlines())
    assert 0.85 < mean < 0.95 and 0.03 < std < 0.15  # a light background, a few dark links


@pytest.mark.parametrize("task", ["planar", "iiwa"])
def test_the_reach_goes_where_it_is_aimed(task):
    """Aimed at an estimate of the target, the reach ends at the estimate, not the target."""
    env = diagrams.ReachEnv(task, camera=False)
    reach = ScriptedReach(env)
    target, aim = np.array([0.5, 0.3]), np.array([-0.3, 0.5])
    _, info = env.reset(options={"target": target})
    for _ in range(150):
        _, _, terminated, _, info = env.step(reach(info, aim=aim))
        assert not terminated  # the true target is 0.82 m from the aim
    end = info["end_effector"][:2]
    assert np.linalg.norm(end - aim) < 0.2 < np.linalg.norm(end - target)
    _, info = env.reset(options={"target": target})  # aimed at the truth again
    steps = 0
    while not info["is_success"]:
        _, _, _, _, info = env.step(reach(info))
        steps += 1
    assert steps < 150
    # An estimate no pose reaches (5 m out): the arm stays, where the true target would raise.
    _, info = env.reset(options={"target": target})
    action = ScriptedReach(env)(info, aim=np.array([5.0, 5.0]))
    np.testing.assert_allclose(action, 0.0, atol=1e-12)
    env.close()
