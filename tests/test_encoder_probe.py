"""The encoder learns the target from each task's frames with the task's own normalisation."""

import pytest

from diagrams.config import task_config
from training.encoder_probe import collect_frames, main, probe


def test_the_iiwa_encoder_learns_with_its_normalisation_and_not_with_the_scenes_statistics():
    """Regression: with the iiwa scene's own statistics (0.620 / 0.082) Adam saturated the
    encoder's tanh head in its first fit and it never learned (the first iiwa CNN-GN pilot's
    encoder loss stayed at 1.1-1.5 for 200k steps)."""
    config = task_config("iiwa")
    frames, targets = collect_frames(config)  # 96 episodes: about 960 frames
    camera = config.camera
    for seed in (0, 1):
        result = probe(frames, targets, camera.pixel_mean, camera.pixel_std, seed)
        assert result.learned, result
    stuck = probe(frames, targets, 0.620, 0.082, seed=0)
    assert not stuck.learned
    assert max(stuck.train_losses) - min(stuck.train_losses) < 1e-4  # frozen from the start


def test_the_probe_command_and_its_bad_input(capsys):
    assert main(["--env", "planar", "--episodes", "6", "--seeds", "1", "--fits", "1"]) == 0
    out = capsys.readouterr().out
    assert "0.885/0.14 | 0 |" in out and "predicting 0" in out
    with pytest.raises(SystemExit):
        main(["--env", "planar", "--stats", "0.5/0"])
    assert "STD > 0" in capsys.readouterr().err
