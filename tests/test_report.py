"""The report's aggregation, against numbers worked out by hand from small fixture CSVs."""

import dataclasses

import numpy as np
import pandas as pd
import pytest

from diagrams.config import task_config
from diagrams.scripted_reach import reference_score
from tests.helpers import ROOT
from training.report import main
from training.results.curves import mean_curve, plot_curves
from training.results.findings import findings
from training.results.runs import find_runs, label_of
from training.results.stats import final_performance, steps_to_threshold
from training.results.tables import paper_comparison, table
from training.settings.config import TrainConfig, train_config

# Two seeds of one model, evaluated every 50k steps up to 300k.
SEED0 = [(0, -350, 0.0), (50_000, -100, 0.2), (100_000, 150, 0.5), (150_000, 210, 0.7),
         (200_000, 240, 0.8), (250_000, 250, 0.9), (300_000, 260, 1.0)]  # fmt: skip
SEED1 = [(0, -340, 0.0), (50_000, -200, 0.1), (100_000, 50, 0.3), (150_000, 190, 0.6),
         (200_000, 230, 0.8), (250_000, 220, 0.8), (300_000, 240, 0.9)]  # fmt: skip

SHORT = " (budget 600,000, not the paper's 1M)"  # the mark of these tests' 600k trials


def _curve(rows):
    return pd.DataFrame(rows, columns=["step", "mean_return", "success_rate"])


def _write_run(root, model, seed, rows, env="planar", steps=300_000, episode_std=0.0, **options):
    config = train_config("table1", env=env, model=model, seed=seed, steps=steps, **options)
    folder = root / config.name
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(config.to_json())
    frame = _curve(rows)
    frame["std_return"] = episode_std
    frame["mean_length"] = 100.0
    frame.to_csv(folder / "eval.csv", index=False)


def test_last_window_mean_by_hand():
    # The last 100k steps of a 300k run: the evaluations at 200k, 250k and 300k.
    assert final_performance(_curve(SEED0), 100_000) == pytest.approx(
        ((240 + 250 + 260) / 3, (0.8 + 0.9 + 1.0) / 3)
    )
    assert final_performance(_curve(SEED1), 100_000)[0] == pytest.approx((230 + 220 + 240) / 3)


def test_steps_to_threshold_by_hand():
    assert steps_to_threshold(_curve(SEED0), 200) == 150_000
    assert steps_to_threshold(_curve(SEED1), 200) == 200_000
    assert np.isnan(steps_to_threshold(_curve(SEED1), 300))


def test_table_mean_and_std_over_seeds_by_hand(tmp_path):
    _write_run(tmp_path, "cnn-gn", 0, SEED0)
    _write_run(tmp_path, "cnn-gn", 1, SEED1)
    _write_run(tmp_path, "mlp", 0, SEED0)
    summary = table(find_runs(tmp_path), window=100_000, threshold=200)
    row = summary[summary.model == "cnn-gn"].iloc[0]
    finals = np.array([250.0, 230.0])  # 750 / 3 and 690 / 3
    assert row.return_mean == pytest.approx(finals.mean())  # 240
    assert row.return_std == pytest.approx(10.0 * np.sqrt(2))  # over seeds, ddof = 1
    assert row.steps_to_threshold_mean == pytest.approx(175_000)
    assert row.steps_to_threshold_std == pytest.approx(25_000 * np.sqrt(2))
    # The 95 % t-interval: 240 +- t(0.975, 1) * 10 = 240 +- 127.06.
    assert (row.return_ci_low, row.return_ci_high) == pytest.approx((112.94, 367.06), abs=0.01)
    assert row.seeds == 2 and row.steps == 300_000
    assert list(summary.model) == ["cnn-gn", "mlp"]  # the paper's column order


def test_fresh_target_std_by_hand(tmp_path):
    # 240, 250, 260 over the last 100k (within-run std sqrt(200 / 3)), each evaluation's 20
    # episodes spread by 20: sqrt(200 / 3 + 20^2 / 20) on fresh targets.
    _write_run(tmp_path, "gn", 0, SEED0, episode_std=20.0)
    row = table(find_runs(tmp_path), window=100_000, threshold=None).iloc[0]
    assert row.return_within_std == pytest.approx(np.sqrt(200 / 3))
    assert row.return_within_std_fresh_targets == pytest.approx(np.sqrt(200 / 3 + 20.0))


def test_mean_curve_by_hand(tmp_path):
    _write_run(tmp_path, "cnn-gn", 0, SEED0)
    _write_run(tmp_path, "cnn-gn", 1, SEED1[:-1])  # one evaluation short: shared steps only
    from training.results.runs import find_runs

    curve = mean_curve(find_runs(tmp_path))
    assert list(curve.step) == [0, 50_000, 100_000, 150_000, 200_000, 250_000]
    assert curve["mean"].iloc[2] == pytest.approx(100.0)
    assert curve["std"].iloc[2] == pytest.approx(50.0 * np.sqrt(2))  # 150 and 50, ddof = 1


def test_report_writes_table_and_figures(tmp_path):
    _write_run(tmp_path / "runs", "cnn-gn", 0, SEED0)
    _write_run(tmp_path / "runs", "gn", 0, SEED1)
    out = tmp_path / "results"
    assert main([str(tmp_path / "runs"), "--out", str(out)]) == 0
    for name in ("table1.md", "table1.csv", "curves_planar.png", "curves_planar.svg"):
        assert (out / name).stat().st_size > 0
    assert not list(out.glob("curves_planar_*"))  # no ablation runs, no ablation figures
    # 250 over 200k-300k (240, 250, 260), +- the within-run std of those three.
    assert (
        "| planar | cnn-gn | 1 (1) | 300,000 | 250.0 +- 8.2 | 8.2 | - | - |"
        in (out / "table1.md").read_text()
    )
    findings = (out / "findings.md").read_text()
    assert "2D: CNN-GN matches GN" in findings and "inconclusive (under 3 seeds)" in findings


def test_ablation_runs_get_a_figure_of_their_own(tmp_path):
    runs = tmp_path / "runs"
    _write_run(runs, "cnn-gn", 0, SEED0)
    _write_run(runs, "cnn-gn", 0, SEED1, input_models=False)
    written = [p.name for p in plot_curves(find_runs(runs), tmp_path)]
    assert written == [
        "curves_planar.png", "curves_planar.svg",
        "curves_planar_input_models.png", "curves_planar_input_models.svg",
    ]  # fmt: skip


def test_report_of_an_empty_folder_is_a_clear_error(tmp_path, capsys):
    assert main([str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    assert "no run folders" in capsys.readouterr().err


@pytest.mark.parametrize("config", ["{not json", "[" * 200_000])  # the second: too deep
def test_one_unreadable_run_is_skipped_and_named(tmp_path, capsys, config):
    _write_run(tmp_path / "runs", "cnn-gn", 0, SEED0)
    broken = tmp_path / "runs" / "broken"
    broken.mkdir()
    (broken / "config.json").write_text(config)
    (broken / "eval.csv").write_text("step,mean_return\n0,")
    assert main([str(tmp_path / "runs"), "--out", str(tmp_path / "out")]) == 0
    assert f"skipped {broken}" in capsys.readouterr().err
    assert (tmp_path / "out" / "table1.md").exists()


@pytest.mark.slow
def test_the_scripted_reach_gives_each_row_its_scale_and_one_seed_is_inconclusive(tmp_path):
    scripted = reference_score(task_config("iiwa"), episodes=100).mean_return
    steps = range(0, 600_001, 100_000)
    _write_run(tmp_path, "gn", 0, [(s, -62.0, 1.0) for s in steps], "iiwa", 600_000)
    _write_run(tmp_path, "mlp", 0, [(s, 2.0 * scripted, 1.0) for s in steps], "iiwa", 600_000)
    runs = find_runs(tmp_path)
    assert table(runs, 100_000, None).scripted_reach.tolist() == pytest.approx([scripted] * 2)
    verdicts = findings(runs, 100_000).set_index("claim").verdict
    assert verdicts["3D: GN near -60 after 400-500k steps"] == "inconclusive (1 seed)" + SHORT
    assert verdicts["Table 1 iiwa gn: -61"].startswith("inconclusive (1 seed) (budget 600,000")


def test_runs_of_another_env_setting_are_labelled_apart(tmp_path, capsys):
    # The iiwa at 50 Hz (its task file now says 100 Hz) is not averaged with 100 Hz runs.
    steps = range(0, 300_001, 100_000)
    _write_run(tmp_path, "gn", 0, [(s, -60.0, 1.0) for s in steps], "iiwa")
    at_50hz = train_config("table1", env="iiwa", model="gn", seed=1, steps=300_000)
    at_50hz = at_50hz.replace(task=task_config("iiwa", "50hz"))
    folder = tmp_path / "iiwa-gn-50hz"
    folder.mkdir()
    (folder / "config.json").write_text(at_50hz.to_json())
    _curve([(s, -25.0, 1.0) for s in steps]).assign(std_return=0.0, mean_length=50.0).to_csv(
        folder / "eval.csv", index=False
    )
    summary = table(find_runs(tmp_path), 100_000, None).set_index("model")
    assert summary.loc["gn", "seeds"] == 1
    labelled = "gn {control_period=0.02, plant_time_step=0.02}"
    assert summary.loc[labelled, "seeds"] == 1
    assert summary.loc[labelled, "scripted_reach"] > summary.loc["gn", "scripted_reach"]


def test_the_camera_marks_only_models_that_see(tmp_path):
    config = train_config("table1", env="iiwa", model="gn")
    camera = dataclasses.replace(config.task.camera, pixel_mean=0.885, pixel_std=0.14)
    assert label_of(config.replace(task=config.task.replace(camera=camera))) == "gn"
    cnn = train_config("table1", env="iiwa", model="cnn-gn")
    changed = "cnn-gn {camera.pixel_mean=0.885, camera.pixel_std=0.14}"
    assert label_of(cnn.replace(task=cnn.task.replace(camera=camera))) == changed


def test_the_order_of_the_encoder_fit_marks_an_image_run_of_the_other_order():
    """The pilot of tag -v5 (table1, encoder after PPO's epochs, as the paper's Algorithm 1)
    is reported apart from Table 1's cnn-gn (the authors' order: before them)."""
    pilot = ROOT / "docs/results/table1/runs-algorithm1-order"
    pilot /= "iiwa-cnn-gn-encoder-after-ppo-table1-seed0"
    config = TrainConfig.from_json(pilot / "config.json")
    assert label_of(config) == "cnn-gn (encoder after PPO)" and config.name == pilot.name
    assert label_of(train_config("table1", env="iiwa", model="cnn-gn")) == "cnn-gn"
    assert label_of(train_config("paper", env="iiwa", model="cnn-gn")) == "cnn-gn [paper]"


def test_a_run_without_a_scripted_reach_is_still_reported(tmp_path, capsys):
    config = train_config("table1", env="planar", model="gn", steps=300_000)
    config = config.replace(task=config.task.replace(robot_sdf="/nowhere/arm.sdf"))
    folder = tmp_path / "moved-arm"
    folder.mkdir()
    (folder / "config.json").write_text(config.to_json())
    _curve(SEED0).assign(std_return=0.0, mean_length=100.0).to_csv(folder / "eval.csv", index=False)
    (run,) = find_runs(tmp_path)
    assert np.isnan(run.reference) and run.label == "gn {robot_sdf=/nowhere/arm.sdf}"
    assert "no scripted reach for" in capsys.readouterr().err


def test_other_runs_and_dotted_task_names_get_their_own_figures(tmp_path):
    _write_run(tmp_path, "gn", 0, SEED0)
    _write_run(tmp_path, "gn", 0, SEED1, input_models=False)  # no figure of its own: "other"
    runs = [dataclasses.replace(r, task=r.task.replace(name="ur5.v2")) for r in find_runs(tmp_path)]
    assert [p.name for p in plot_curves(runs, tmp_path)] == [
        "curves_ur5.v2.png", "curves_ur5.v2.svg",
        "curves_ur5.v2_other.png", "curves_ur5.v2_other.svg",
    ]  # fmt: skip


def test_band_verdicts_need_three_seeds(tmp_path):
    steps = range(0, 600_001, 100_000)
    for seed in (0, 1):
        _write_run(tmp_path, "gn", seed, [(s, -62.0, 1.0) for s in steps], "iiwa", 600_000)
    verdicts = findings(find_runs(tmp_path), 100_000).set_index("claim").verdict
    assert verdicts["3D: GN near -60 after 400-500k steps"] == "inconclusive (2 seeds)" + SHORT
    _write_run(tmp_path, "gn", 2, [(s, -62.0, 1.0) for s in steps], "iiwa", 600_000)
    verdicts = findings(find_runs(tmp_path), 100_000).set_index("claim").verdict
    assert verdicts["3D: GN near -60 after 400-500k steps"] == "reproduced" + SHORT


def test_the_verdict_rule_is_the_papers_mean_inside_our_t_interval_by_hand():
    from training.results.stats import against_paper, t_interval

    # 250, 260, 270: mean 260, sem 10 / sqrt(3), t(0.975, 2) = 4.303: 260 +- 24.84.
    assert t_interval(np.array([250.0, 260.0, 270.0])) == pytest.approx((235.16, 284.84), abs=0.01)
    assert against_paper(np.array([250.0, 260.0, 270.0]), 262) == "reproduced"
    # 270, 275, 280: 275 +- 12.42, which leaves out 262.
    assert against_paper(np.array([270.0, 275.0, 280.0]), 262).startswith("not reproduced (higher")
    assert against_paper(np.array([270.0, 275.0]), 262) == "inconclusive (2 seeds)"
    assert against_paper(np.array([]), 262) == "pending"


def test_success_rate_intervals_match_newcombes_published_examples():
    from training.results.stats import difference_interval, wilson_interval

    # Newcombe, Stat. Med. 17 (1998): 81/263, Wilson score interval (his paper on one rate);
    # 56/70 - 48/80, the hybrid score interval (method 10 of his paper on differences).
    assert wilson_interval(81, 263) == pytest.approx((0.2553, 0.3662), abs=1e-4)
    assert difference_interval((56, 70), (48, 80)) == pytest.approx((0.0524, 0.3339), abs=1e-4)
    low, high = difference_interval((48, 80), (56, 70))  # the other way round: mirrored
    assert (low, high) == pytest.approx((-0.3339, -0.0524), abs=1e-4)


def test_a_table1_cell_off_the_papers_mean_says_which_side(tmp_path):
    # Planar MLP at 279-281 on three seeds, against the paper's 272: significantly higher.
    steps = range(0, 300_001, 100_000)
    for seed, value in enumerate((279.0, 280.0, 281.0)):
        _write_run(tmp_path, "mlp", seed, [(s, value, 1.0) for s in steps])
        _write_run(tmp_path, "gn", seed, [(s, value - 40.0, 1.0) for s in steps])
    verdicts = findings(find_runs(tmp_path), 100_000).set_index("claim").verdict
    higher = "not reproduced (higher than the paper's) (budget 300,000, not the paper's 1M)"
    assert verdicts["Table 1 planar mlp: 272"] == higher
    assert verdicts["Table 1 planar gn: 262"].startswith("not reproduced (lower than the paper's)")


def test_a_short_budget_is_scored_on_what_was_trained_and_marked(tmp_path):
    """Regression: a 2,048-step budget trains to 5,120 (whole rollouts), and its window held
    only the untrained policy's evaluation at step 0 (-352.8), with no word of the budget."""
    rows = [(0, -352.8, 0.0), (2_560, -295.0, 0.0), (5_120, -286.4, 0.1)]
    for seed in range(3):
        _write_run(tmp_path, "gn", seed, rows, steps=2_048)
    runs = find_runs(tmp_path)
    row = table(runs, 100_000, None).iloc[0]
    assert row.return_mean == pytest.approx((-295.0 - 286.4) / 2) and row.budget == 2_048
    verdicts = findings(runs, 100_000).set_index("claim").verdict
    assert verdicts["Table 1 planar gn: 262"].endswith("(budget 2,048, not the paper's 1M)")
    assert "(budget 2,048, not the paper's 1M)" in paper_comparison(table(runs, 100_000, None))
    # The comparisons' verdicts too (a Welch's t with "p = 0.000" said nothing of the budget).
    for seed in range(3):
        _write_run(tmp_path, "cnn-gn", seed, rows, steps=2_048)
    verdicts = findings(find_runs(tmp_path), 100_000).set_index("claim").verdict
    assert verdicts["2D: CNN-GN matches GN"].endswith("(budget 2,048, not the paper's 1M)")


def test_the_iiwa_image_cells_come_from_the_authors_scene_unless_told(tmp_path, capsys):
    """Stage 2's scene rule moved the iiwa's image cells to ``iiwa-authors-scene``: the paper's
    iiwa CNN-GN is scored on those runs, not on the tiled scene's pilot (nor averaged with it)."""
    steps = range(0, 300_001, 100_000)
    for seed, value in enumerate((-90.0, -94.0, -98.0)):
        rows = [(s, value, 0.85) for s in steps]
        _write_run(tmp_path, "cnn-gn", seed, rows, "iiwa-authors-scene")
    _write_run(tmp_path, "cnn-gn", 0, [(s, -190.0, 0.66) for s in steps], "iiwa")
    runs = find_runs(tmp_path)
    short = " (budget 300,000, not the paper's 1M)"
    ours = findings(runs, 100_000).set_index("claim")
    cell = ours.loc["Table 1 iiwa cnn-gn: -94 (on iiwa-authors-scene)"]
    assert cell.ours == "-94.0 (3 seeds)" and cell.verdict == "reproduced" + short
    success = "3D: CNN-GN reaches the target in ~85 % of episodes (on iiwa-authors-scene)"
    assert ours.loc[success, "verdict"] == "reproduced" + short
    tiled = findings(runs, 100_000, scenes={}).set_index("claim")
    assert tiled.loc["Table 1 iiwa cnn-gn: -94", "ours"] == "-190.0 (1 seed)"
    summary = pd.DataFrame(
        [("iiwa-authors-scene", "cnn-gn", -94.0), ("iiwa", "cnn-gn", -190.0)],
        columns=["task", "model", "return_mean"],
    ).assign(return_within_std=1.0, finished=3, seeds=3, budget=1_000_000)
    iiwa = paper_comparison(summary).splitlines()[2]
    assert iiwa.startswith("| iiwa | **-94 +- 1.0**, 3 seeds (paper -94")
    assert "iiwa's image cells: our runs on `iiwa-authors-scene`." in paper_comparison(summary)
    assert "**-190 +- 1.0**" in paper_comparison(summary, scenes={})
    (tmp_path / "figures").mkdir()
    figures = {p.name for p in plot_curves(runs, tmp_path / "figures")}
    assert {"curves_iiwa_table1.png", "curves_iiwa.png", "curves_iiwa-authors-scene.png"} <= figures
    assert not any("table1" in p.name for p in plot_curves(runs, tmp_path / "figures", {}))
    with pytest.raises(SystemExit):
        main([str(tmp_path), "--images-on", "mars=iiwa"])
    assert "--images-on mars=iiwa: give PAPER_TASK=OUR_TASK" in capsys.readouterr().err


def test_the_same_runs_draw_the_same_figure_files(tmp_path):
    """An SVG held the time it was drawn and random element ids: every report rewrote them."""
    _write_run(tmp_path / "runs", "gn", 0, SEED0)
    runs = find_runs(tmp_path / "runs")
    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    first, second = plot_curves(runs, tmp_path / "a"), plot_curves(runs, tmp_path / "b")
    assert [p.read_bytes() for p in first] == [p.read_bytes() for p in second]
