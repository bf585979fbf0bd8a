"""Real rendering: the target appears where the camera's projection puts it."""

import numpy as np
import pytest

from diagrams.camera import project


def _red_centroid(rgb: np.ndarray) -> np.ndarray:
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    mask = (r > 100) & (r > 4 * g) & (r > 4 * b)  # red, not the iiwa's orange
    assert mask.sum() >= 4, "no target pixels found"
    rows, cols = np.nonzero(mask)
    return np.array([cols.mean(), rows.mean()])


@pytest.mark.parametrize("env_name", ["planar_env", "iiwa_env"])
@pytest.mark.parametrize("seed", [3, 11, 29])
def test_target_appears_at_the_projected_pixel(env_name, seed, request):
    env = request.getfixturevalue(env_name)
    _, info = env.reset(seed=seed)
    target = info["target_position"]
    top = target + np.array([0.0, 0.0, 0.035 if env_name == "planar_env" else 0.05])  # top face
    predicted = project(env.config.camera, top) - 0.5  # pixel centres sit at integer + 0.5
    np.testing.assert_allclose(_red_centroid(env.render()), predicted, atol=1.0)


def test_greyscale_image_matches_the_colour_view(planar_env):
    obs, _ = planar_env.reset(seed=0)
    rgb = planar_env.render().astype(float)
    luma = rgb @ np.array([0.299, 0.587, 0.114])
    assert obs["image"].shape == (1, 100, 100)
    np.testing.assert_allclose(obs["image"][0], luma, atol=1.5)


def test_planar_shades_separate_in_grey(planar_env):
    """Background, links, joints, end effector and target, each sampled where the camera's
    projection puts it (arm at rest, pointing down): grey levels at least 10 apart."""
    obs, info = planar_env.reset(seed=1)  # the target at (-0.68, 0.22), away from the arm
    image = obs["image"][0]
    points = {
        "background": (1.2, 1.2),
        "link": (0.0, -0.27),
        "joint": (0.0, -0.5),
        "end effector": (0.0, -1.0),
        "target": tuple(info["target_position"][:2]),
    }
    grey = {}
    for name, (x, y) in points.items():
        column, row = project(planar_env.config.camera, np.array([x, y, 0.03]))
        grey[name] = int(image[int(row), int(column)])
    levels = sorted(grey.values())
    assert np.min(np.diff(levels)) >= 10, grey


@pytest.mark.parametrize("task", ["iiwa", "panda"])
def test_the_encoder_normalises_with_the_tasks_camera_settings(task):
    # The policy's encoder takes the task camera's pixel_mean / pixel_std (grey mapped to
    # [-1, 1] on the 3D scenes), not the 2D default (tests/test_encoder_probe.py: why).
    import torch as th

    from diagrams.env import ReachEnv
    from models import ReachPolicy
    from training.settings.config import train_config

    config = train_config("table1", env=task, model="cnn-gn")
    env = ReachEnv(config=config.task)
    policy = ReachPolicy(
        env.observation_space, env.action_space, lambda _: 0.0,
        **config.policy_kwargs(env.kinematic_graph),
    )  # fmt: skip
    encoder = policy.encoder
    assert (encoder.pixel_mean, encoder.pixel_std) == (0.5, 0.5)
    observation, _ = env.reset(seed=0)
    images = th.as_tensor(observation["image"][None])
    x = (images.float() / 255.0 - encoder.pixel_mean) / encoder.pixel_std
    assert -1.0 <= float(x.min()) and float(x.max()) <= 1.0
