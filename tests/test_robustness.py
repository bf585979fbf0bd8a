"""The visual-shift suite: shifts as data, and ``training.robustness`` on a trained image run."""

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from diagrams.camera import project
from diagrams.config import task_config
from diagrams.shifts import SHIFTS, changes_the_scene, shift
from tests.helpers import trained_run
from training.evaluate import evaluate
from training.robustness import main


def test_a_shift_changes_the_scene_or_the_image_only():
    planar, iiwa = task_config("planar"), task_config("iiwa")
    assert shift("plain floor").scene(iiwa).scene_sdfs == ("floor_plain.sdf",)  # replaced
    assert shift("distractors").scene(iiwa).scene_sdfs == ("floor.sdf", "distractors_floor.sdf")
    assert shift("distractors").scene(planar).scene_sdfs == ("distractors_below.sdf",)
    assert shift("plain floor").scene(planar).scene_sdfs == ("floor_plain_below.sdf",)
    higher = shift("camera 5 cm higher").scene(iiwa).camera
    assert higher.height == pytest.approx(iiwa.camera.height + 0.05)
    assert higher.fov_y == pytest.approx(iiwa.camera.fov_y)  # the same lens
    for name in SHIFTS:  # the targets' places and the arm stay
        moved = SHIFTS[name].scene(iiwa)
        assert (moved.robot_sdf, moved.target_radius) == (iiwa.robot_sdf, iiwa.target_radius)
        assert moved.target_sdf == iiwa.target_sdf or name == "green target"
    assert shift("green target").scene(planar).target_sdf.endswith("target_disc_green.sdf")
    assert shift("green target").scene(iiwa).target_sdf.endswith("target_cube_green.sdf")
    # The camera moved or turned: the world origin lands elsewhere in the image.
    for name, moved_px in (("camera 5 cm sideways", (-0.05, 0)), ("camera tilted", (0, 1))):
        camera = shift(name).scene(iiwa).camera
        before, after = project(iiwa.camera, np.zeros(3)), project(camera, np.zeros(3))
        assert np.sign(after - before).tolist() == np.sign(moved_px).tolist(), name
    assert not changes_the_scene(shift("sun"), iiwa)  # lit by a sun already
    assert changes_the_scene(shift("sun"), planar) and changes_the_scene(shift("darker"), planar)
    grey = np.full((4, 4), 200, np.uint8)
    assert (shift("darker").image(grey, np.random.default_rng(0)) == 160).all()
    assert (shift("brighter").image(grey, np.random.default_rng(0)) == 240).all()
    noisy = [shift("noise").image(grey, np.random.default_rng(3)) for _ in range(2)]
    assert np.array_equal(*noisy) and noisy[0].dtype == np.uint8 and not (noisy[0] == 200).all()
    with pytest.raises(ValueError, match="unknown shift 'fog'; valid: none, darker"):
        shift("fog")


def test_against_gives_each_shift_its_verdict_by_the_difference_interval(tmp_path):
    from training.robustness import against, read_baseline

    ours = pd.DataFrame(
        {"shift": ["none", "darker", "noise"], "success_rate": [0.9, 0.2, 0.5]}
    ).assign(episodes=50, seed=0)
    theirs = ours.assign(success_rate=[0.5, 0.6, 0.5]).iloc[::-1]  # rows in another order
    theirs.to_csv(tmp_path / "robustness.csv", index=False)
    compared = against(ours, *read_baseline(tmp_path))
    assert compared["verdict"].tolist() == ["helps", "hurts", "no clear difference"]
    assert compared["other_success_rate"].tolist() == [0.5, 0.6, 0.5]
    assert (compared["low"] < compared["high"]).all()
    pd.DataFrame({"step": [1]}).to_csv(tmp_path / "eval.csv", index=False)
    with pytest.raises(ValueError, match="not a robustness table"):
        read_baseline(tmp_path / "eval.csv")
    pd.concat([theirs, theirs]).to_csv(tmp_path / "twice.csv", index=False)
    with pytest.raises(ValueError, match="a shift has more than one row"):
        read_baseline(tmp_path / "twice.csv")
    theirs.assign(seed="zero").to_csv(tmp_path / "words.csv", index=False)
    with pytest.raises(ValueError, match="must be numbers"):
        read_baseline(tmp_path / "words.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(ValueError, match=r"empty\.csv is not a readable CSV table"):
        read_baseline(tmp_path / "empty.csv")
    (tmp_path / "link.csv").symlink_to(tmp_path / "robustness.csv")  # a file from elsewhere
    with pytest.raises(ValueError, match="not a plain file"):
        read_baseline(tmp_path / "link.csv")


@pytest.fixture(scope="module")
def image_run(tmp_path_factory):
    return trained_run(tmp_path_factory.mktemp("runs"), model="cnn-gn")


@pytest.mark.slow
def test_robustness_tables_every_shift_on_the_same_targets(image_run, tmp_path, capsys):
    shifts = "none,darker,no sun,distractors"
    assert main([str(image_run.path), "--episodes", "2", "--shifts", shifts]) == 0
    table = pd.read_csv(image_run.path / "robustness.csv")
    assert list(table["shift"]) == ["none", "darker", "distractors"]  # "no sun": no change
    assert (table["episodes"] == 2).all() and table["encoder_error_m"].notna().all()
    assert "Left out, as they change nothing of this scene: no sun." in capsys.readouterr().out
    assert (image_run.path / "robustness.png").stat().st_size > 0
    targets = []
    for name in ("none", "distractors"):
        export = tmp_path / f"{name}.parquet"
        evaluate(image_run.path, 2, export=export, progress=False, shift=shift(name))
        rows = pq.read_table(export).to_pandas().drop_duplicates("episode")
        targets.append(np.stack(rows["target"]))
    np.testing.assert_array_equal(*targets)
    # A rerun keeps the shifts done with the same model, episodes and seed, and runs the rest.
    assert main([str(image_run.path), "--episodes", "2", "--shifts", "none,noise"]) == 0
    out = capsys.readouterr().out
    assert "shift 'none': kept from robustness.csv" in out and "shift 'noise': Gaussian" in out
    again = pd.read_csv(image_run.path / "robustness.csv")
    assert list(again["shift"]) == ["none", "noise"]
    assert again.iloc[0].to_dict() == table.iloc[0].to_dict()
    # Against another model's table: here one whose "none" reached every target.
    other = tmp_path / "other.csv"
    table.assign(success_rate=[1.0, 0.0, 0.5]).to_csv(other, index=False)
    assert (
        main([str(image_run.path), "--episodes", "2", "--shifts", "none", "--against", str(other)])
        == 0
    )
    text = (image_run.path / "robustness.md").read_text()
    success = f"{table['success_rate'].iloc[0]:.0%}"
    assert f"| none | {success} | 100% | " in text and "Mean success over these 1 shifts" in text
    table.assign(episodes=3).to_csv(other, index=False)
    assert (
        main([str(image_run.path), "--episodes", "2", "--shifts", "none", "--against", str(other)])
        == 2
    )
    assert "shift 'none' was run with episodes 3, this one with 2" in capsys.readouterr().err
    assert main([str(image_run.path), "--against", str(tmp_path / "missing.csv")]) == 2
    assert "--against: no robustness table at" in capsys.readouterr().err
    assert main([str(image_run.path), "--episodes", "1", "--shifts", "none"]) == 0
    assert "kept" not in capsys.readouterr().out  # other episodes: run again


@pytest.mark.slow
def test_robustness_refuses_a_state_model_and_an_unknown_shift(tmp_path, tiny_run, capsys):
    assert main([str(tiny_run().path), "--episodes", "1", "--shifts", "none"]) == 2
    assert "it sees no images" in capsys.readouterr().err
    assert main([str(tmp_path), "--shifts", "fog"]) == 2
    assert "unknown shift 'fog'" in capsys.readouterr().err
