"""The encoder learns the target from each task's frames with the task's own normalisation."""

import numpy as np
import pandas as pd
import pytest

from diagrams.config import task_config
from training.encoder_probe import ProbeResult, collect_frames, errors_in_metres, main, probe


@pytest.mark.slow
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


def test_errors_in_metres_by_ring_and_border_by_hand():
    config = task_config("iiwa")  # rings of 0.1625 m from 0.25 m; the view +-1.0 m over 100 px
    truth = np.array([[0.3, 0.0], [0.0, 0.5], [0.85, 0.0], [0.0, -0.85]]) / config.target_scale
    offsets = np.array([[0.1, 0.0], [0.0, 0.2], [0.0, 0.3], [0.4, 0.0]]) / config.target_scale
    result = ProbeResult(0.5, 0.5, 0, (0.0,), 0.0, 1.0, truth + offsets, truth)
    row = errors_in_metres(config, result)
    assert row["error_m"] == pytest.approx(0.25)
    rings = [value for key, value in row.items() if key.startswith("ring")]
    assert rings[0] == pytest.approx(0.1) and rings[1] == pytest.approx(0.2)
    assert np.isnan(rings[2]) and rings[3] == pytest.approx(0.35)
    assert row["outer_x_m"] == pytest.approx(0.3) and row["outer_y_m"] == pytest.approx(0.4)
    assert row["border_m"] == pytest.approx(0.35)  # 0.85 m is 7.5 px from the border


@pytest.mark.slow
def test_a_sweep_of_scenes_writes_one_row_per_scene_and_seed(tmp_path, capsys):
    path = tmp_path / "sweep.csv"
    args = ["--env", "planar", "--episodes", "4", "--seeds", "2", "--fits", "1"]
    vary = ["--frames", "scripted", "--vary", "camera.view_half_width=1.0|1.25"]
    assert main([*args, *vary, "--csv", str(path)]) == 0
    rows = pd.read_csv(path)
    assert list(rows["camera.view_half_width"]) == [1.0, 1.0, 1.25, 1.25]
    assert list(rows["seed"]) == [0, 1, 0, 1]
    assert rows.loc[0, "held_out_mse"] != rows.loc[1, "held_out_mse"]  # own episodes, own init
    assert {"error_m", "outer_x_m", "outer_y_m", "border_m"} <= set(rows.columns)
    with pytest.raises(SystemExit):
        main([*args, "--vary", "camera.view_half_width=wide"])
    assert "view_half_width takes a number, not 'wide'" in capsys.readouterr().err
