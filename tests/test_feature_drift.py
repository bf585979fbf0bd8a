"""training.feature_drift: how far the features move between a run's saved models, on a real
tiny image run."""

import numpy as np
import pytest

from tests.helpers import rows, trained_run
from training.feature_drift import change, main


def test_change_is_relative_and_counts_a_frame_without_features_as_unlike():
    features = np.random.default_rng(0).uniform(0.0, 1.0, (5, 128))
    assert change(features, features) == (0.0, pytest.approx(1.0))
    relative, cosine = change(features, 3 * features)
    assert relative == pytest.approx(2.0) and cosine == pytest.approx(1.0)
    silent = features.copy()
    silent[0] = 0.0  # one frame whose features are all 0 (ReLU)
    assert change(features, silent)[1] == pytest.approx(0.8)


@pytest.fixture(scope="module")
def image_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    return trained_run(out, model="cnn-gn", steps=512, checkpoint_every=256)


@pytest.mark.slow
def test_every_saved_model_in_step_order_against_the_previous_and_the_first(
    image_run, capsys, tmp_path
):
    assert main([str(image_run.path), "--frames", "2", "--episodes", "1"]) == 0
    table = rows(image_run.path / "feature_drift.csv")
    steps = [int(row["step"]) for row in table]
    assert steps == sorted(steps) and {"256", "best", "final"} <= {r["model"] for r in table}
    first, second = table[0], table[1]
    assert first["change_from_previous"] == "" and float(first["change_from_first"]) == 0.0
    assert float(first["cosine_to_first"]) == pytest.approx(1.0)
    assert second["change_from_previous"] == second["change_from_first"]
    final = next(row for row in table if row["model"] == "final")
    assert float(final["change_from_first"]) > 0  # the encoder was fitted after step 256
    for row in table:
        assert float(row["encoder_error_m"]) > 0 and 0 <= float(row["success_rate"]) <= 1
    capsys.readouterr()
    assert main([str(image_run.path), "--frames", "2", "--episodes", "1"]) == 0
    assert capsys.readouterr().out.count("scores kept from feature_drift.csv") == len(table)
    assert rows(image_run.path / "feature_drift.csv") == table
    numbers = [str(image_run.path), "--models", "256", "--frames", "2", "--episodes", "1"]
    numbers += ["--out", str(tmp_path / "numbers.csv")]  # a column of numbers only
    assert main(numbers) == 0
    capsys.readouterr()
    assert main(numbers) == 0
    assert "256: scores kept from numbers.csv" in capsys.readouterr().out


@pytest.mark.slow
def test_bad_models_and_a_state_run_are_clear_errors(image_run, tiny_run, capsys):
    assert main([str(image_run.path), "--models", "best,best", "--episodes", "0"]) == 2
    assert "names a model twice" in capsys.readouterr().err
    assert main([str(image_run.path), "--models", "999", "--episodes", "0"]) == 2
    assert "no checkpoint at step 999" in capsys.readouterr().err
    assert main([str(tiny_run().path), "--episodes", "0"]) == 2
    assert "state model" in capsys.readouterr().err
    assert main([str(image_run.path), "--episodes", "0", "--out", str(image_run.path)]) == 2
    assert "is a folder" in capsys.readouterr().err
