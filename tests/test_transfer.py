"""``training.transfer``: models on other arms, and the verdict rules applied to the table."""

import pandas as pd
import pytest

from tests.helpers import trained_run
from training.results.curves import mean_curve, plot_arm_curves
from training.runs.folder import RunFolder
from training.settings.config import train_config
from training.transfer import (
    cell_of,
    cell_runs,
    fine_tuning_verdicts,
    main,
    more_arms_verdicts,
    seen_arms,
    transfer_verdicts,
)


def cell(trained_on: str, results: dict[str, list[float]], start: str = "scratch") -> list:
    """A cell's rows: each arm's success rate for seeds 0, 1, ..."""
    own = trained_on.split("+")
    return [
        {"trained_on": trained_on, "model": "gn-any-arm", "start": start, "seed": seed,
         "arm": arm, "zero_shot": arm not in own, "success_rate": rate, "episodes": 100}
        for arm, rates in results.items()
        for seed, rate in enumerate(rates)
    ]  # fmt: skip


TABLE = pd.DataFrame(
    cell("planar+planar3", {"planar": [0.9] * 3, "planar3": [0.8] * 3, "planar4": [0.7, 0.75, 0.8]})
    + cell("planar3", {"planar3": [0.9] * 3, "planar4": [0.3, 0.35, 0.4], "planar": [0, 0.05, 0.1]})
    + cell("planar", {"planar": [0.9, 0.9], "planar4": [0.8, 0.8]})
)


def test_each_cell_gets_the_transfer_rules_verdict_on_each_arm_it_never_saw():
    verdicts = transfer_verdicts(TABLE).set_index(["trained_on", "arm"])["verdict"]
    assert verdicts["planar+planar3", "planar4"] == "transfers"  # 0.75 >= 0.85 / 2, above 10 %
    assert verdicts["planar3", "planar4"] == "partial"  # 0.35 < 0.9 / 2, above 10 %
    assert verdicts["planar3", "planar"] == "fails"  # the interval reaches below 10 %
    assert verdicts["planar", "planar4"] == "inconclusive (2 seeds)"
    assert len(verdicts) == 4  # no verdict on an arm a cell trained on


def test_more_arms_are_compared_with_each_of_their_arms_alone_on_an_arm_neither_saw():
    verdicts = more_arms_verdicts(TABLE).set_index(["one", "arm"])
    assert verdicts.loc[("planar3", "planar4"), "verdict"] == "2 arms help"
    assert verdicts.loc[("planar3", "planar4"), "difference"] == pytest.approx(0.4)
    assert verdicts.loc[("planar", "planar4"), "verdict"] == "inconclusive (2 seeds)"
    worse = pd.DataFrame(
        cell("planar+planar3", {"planar": [0.9] * 3, "planar4": [0.05, 0.1, 0.15]})
        + cell("planar3", {"planar3": [0.9] * 3, "planar4": [0.3, 0.35, 0.4]})
    )
    (row,) = more_arms_verdicts(worse).to_dict("records")
    assert row["verdict"] == "2 arms hurt" and row["high"] < 0


def test_fine_tuning_saves_steps_only_if_every_seed_beats_the_fastest_from_scratch():
    def reach(start, steps):
        return [
            ("planar4", "gn-any-arm", start, seed, s, 1_000_000) for seed, s in enumerate(steps)
        ]

    columns = ["arm", "model", "start", "seed", "steps", "budget"]
    tuned = "fine-tuned from planar+planar3"
    faster = pd.DataFrame(
        reach(tuned, [0, 25_000, 50_000]) + reach("scratch", [75_000, 1e5, None]), columns=columns
    )
    assert fine_tuning_verdicts(faster)["verdict"].tolist() == ["fine-tuning saves steps"]
    # A fine-tuned seed that never reaches the threshold counts as its whole budget.
    slower = pd.DataFrame(
        reach(tuned, [0, 25_000, None]) + reach("scratch", [75_000, 1e5, 1e5]), columns=columns
    )
    (row,) = fine_tuning_verdicts(slower).to_dict("records")
    assert row["verdict"] == "no saving shown" and row["fine_tuned_steps"] == "0 25,000 1,000,000"
    few = pd.DataFrame(reach(tuned, [0]) + reach("scratch", [75_000, 1e5, 1e5]), columns=columns)
    assert fine_tuning_verdicts(few)["verdict"].tolist() == ["inconclusive (1 seed)"]


@pytest.mark.slow
def test_the_command_runs_each_model_on_the_arms_it_can_act_on(tmp_path, capsys):
    graph = trained_run(tmp_path, env="planar3", model="gn-any-arm")
    mlp = trained_run(tmp_path, env="planar3", model="mlp")
    out = tmp_path / "transfer.csv"
    args = [str(graph.path), str(mlp.path), "--arms", "planar3,planar4", "--episodes", "1"]
    assert main([*args, "--out", str(out)]) == 0
    table = pd.read_csv(out)
    assert list(zip(table["run"], table["arm"], table["zero_shot"], strict=True)) == [
        (graph.path.name, "planar3", False), (graph.path.name, "planar4", True),
        (mlp.path.name, "planar3", False),
    ]  # fmt: skip
    assert (table["wilson_low"] <= table["success_rate"]).all()
    assert (table["success_rate"] <= table["wilson_high"]).all()
    text = out.with_suffix(".md").read_text()
    assert "| planar3 " in text and "## More arms against one\n\nnone" in text
    # Curves on the arm the runs trained on, none on the arm neither did.
    assert sorted(p.name for p in tmp_path.glob("transfer_curves_*")) == [
        f"transfer_curves_planar3_{what}.{suffix}"
        for what in ("return", "success")
        for suffix in ("png", "svg")
    ]
    assert "inconclusive (1 seed)" in text  # the graph model on planar4
    capsys.readouterr()
    assert main([*args, "--out", str(out)]) == 0  # a rerun keeps what it made
    assert capsys.readouterr().out.count("kept from transfer.csv") == 3
    assert pd.read_csv(out).equals(table)
    # A kept row's zero_shot is the run's, as the code sees it now (a fine-tune's source's arms
    # were once counted zero-shot), and the table file says so.
    table.assign(zero_shot=~table["zero_shot"]).to_csv(out, index=False)
    assert main([*args, "--out", str(out)]) == 0
    assert pd.read_csv(out)["zero_shot"].tolist() == table["zero_shot"].tolist()
    assert main([str(tmp_path / "nothing"), "--arms", "planar", "--out", str(out)]) == 2
    assert "run folder" in capsys.readouterr().err
    assert (
        main([str(graph.path), "--arms", "planar4,sdf/planar4.task.toml", "--out", str(out)]) == 2
    )
    assert "--arms names a task twice: planar4, planar4" in capsys.readouterr().err


def test_a_copied_fine_tune_finds_its_source_beside_it(tmp_path):
    """Its config names the source where it was trained; copied with its grid to another
    folder, the source is the sibling of that name, so every seed keeps one cell (each seed
    was a cell of its own, named by its source's folder)."""
    two_arms = train_config("table1", env="planar,planar3", model="gn-any-arm")
    for seed in (0, 1):
        source = RunFolder.create(two_arms.replace(seed=seed), tmp_path)
        tuned = two_arms.replace(
            env="planar4", seed=seed, init_from=f"/elsewhere/{source.path.name}"
        )
        run = RunFolder.create(tuned, tmp_path)
        assert cell_of(run) == ("planar4", "gn-any-arm", "fine-tuned from planar+planar3")
        # Its source's arms were trained on too: on them it is not zero-shot.
        assert seen_arms(run) == {"planar4", "planar", "planar3"}
        assert seen_arms(source) == {"planar", "planar3"}


def _evaluated(config, root, success: dict[str, list[float]]) -> RunFolder:
    """A run folder of ``config`` whose eval.csv has, at steps 0, 50k, 100k, these success
    rates on each arm (several arms: their own columns, as training writes them)."""
    run = RunFolder.create(config, root)
    rows = pd.DataFrame({"step": [0, 50_000, 100_000], "std_return": 0.0, "mean_length": 100.0})
    for arm, rates in success.items():
        prefix = f"{arm}/" if len(success) > 1 else ""
        rows[f"{prefix}success_rate"] = rates
        rows[f"{prefix}mean_return"] = [100 * r for r in rates]
        rows[f"{prefix}std_return"] = 0.0
    if len(success) > 1:  # the mean over the arms, as training writes it
        rows["success_rate"] = rows[[f"{a}/success_rate" for a in success]].mean(axis=1)
        rows["mean_return"] = 100 * rows["success_rate"]
    rows.to_csv(run.path / "eval.csv", index=False)
    return run


def test_curves_show_each_cell_on_each_arm_it_trained_on(tmp_path):
    one = train_config("table1", env="planar3", model="gn-any-arm", steps=100_000)
    two = one.replace(env="planar,planar3")
    runs = [
        _evaluated(one.replace(seed=0), tmp_path, {"planar3": [0.0, 0.4, 0.8]}),
        _evaluated(one.replace(seed=1), tmp_path, {"planar3": [0.0, 0.6, 1.0]}),
        source := _evaluated(two, tmp_path, {"planar": [0.1, 0.5, 0.9], "planar3": [0, 0.2, 0.6]}),
        _evaluated(
            one.replace(env="planar4", init_from=str(source.path)), tmp_path,
            {"planar4": [0.5, 0.7, 0.9]},
        ),
    ]  # fmt: skip
    curves = cell_runs([run.path for run in runs])
    assert [(r.env, r.label) for r in curves] == [
        ("planar3", "gn-any-arm on planar3"), ("planar3", "gn-any-arm on planar3"),
        ("planar", "gn-any-arm on planar+planar3"), ("planar3", "gn-any-arm on planar+planar3"),
        ("planar4", "gn-any-arm on planar4, fine-tuned from planar+planar3"),
    ]  # fmt: skip
    alone = mean_curve(curves[:2], "success_rate")
    assert alone["mean"].tolist() == pytest.approx([0.0, 0.5, 0.9])
    assert alone["std"].tolist() == pytest.approx([0.0, 0.1 * 2**0.5, 0.1 * 2**0.5])
    both = mean_curve([curves[3]], "success_rate")  # the two-arm run's own planar3 column
    assert both["mean"].tolist() == pytest.approx([0.0, 0.2, 0.6])
    written = [p.name for p in plot_arm_curves(curves, tmp_path / "t_curves")]
    assert written == [
        f"t_curves_{arm}_{what}.{suffix}"
        for arm in ("planar3", "planar", "planar4")
        for what in ("return", "success")
        for suffix in ("png", "svg")
    ]


def test_a_run_without_evaluations_is_named(tmp_path):
    config = train_config("table1", env="planar3", model="gn-any-arm")
    run = RunFolder.create(config, tmp_path)
    with pytest.raises(ValueError, match=f"{run.path}: no evaluations yet"):
        cell_runs([run.path])
