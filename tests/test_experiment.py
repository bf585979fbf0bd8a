"""The experiment grid on a local Ray: a tiny grid runs, reports, skips and resumes."""

import dataclasses

import pytest

from tests.helpers import tiny_args, trained_run
from training.experiment import GRIDS, TABLE1_TASKS, main, other_settings, run_trial, trials
from training.export_results import main as export_main
from training.report import main as report_main
from training.runs.folder import RunFolder, trial_state
from training.settings.config import parse_settings, train_config

TINY = [
    "--cpus-per-trial",
    "1",
    *tiny_args(preset="table1", n_envs=2, eval_every=128, checkpoint_every=128),
]


def tiny_name(model: str, seed: int, args: list[str] = TINY) -> str:
    """The run folder of a planar trial of a grid run with ``args``' settings."""
    settings = parse_settings([args[i + 1] for i, arg in enumerate(args) if arg == "--set"])
    grid = [{"env": "planar", "model": model}]
    return trials(grid, seeds=[seed], steps=256, **settings)[0].name


def test_named_grids_expand_to_their_trials_seed_by_seed():
    configs = trials(GRIDS["ablation-node-actions"], seeds=2, steps=1000)
    assert [(c.env, c.model, c.node_actions, c.seed) for c in configs] == [
        (env, "gn", mode, seed)
        for seed in (0, 1)
        for mode in ("pooled", "shared", "dedicated")
        for env in TABLE1_TASKS
    ]
    settings = {(c.preset, c.ppo.batch_size, c.ppo.n_epochs, c.ppo.lr_offset) for c in configs}
    assert settings == {("table1", 64, 10, 0.2)}
    assert len(trials(GRIDS["table1-planar"], seeds=5, steps=1)) == 25
    state = trials(GRIDS["table1-state"], seeds=5, steps=1)
    assert {(c.env, c.model) for c in state} == {
        (e, m) for e in TABLE1_TASKS for m in ("gn", "mlp")
    }
    assert [c.seed for c in state[:4]] == [0] * 4  # every cell's first seed comes first
    presets = trials(GRIDS["ppo-presets"], seeds=2, steps=1)
    assert {(c.env, c.preset, c.ppo.batch_size) for c in presets} == {
        ("planar", "paper", 160),
        ("iiwa", "paper", 160),
    }
    # Algorithm 1's order against the authors' code's, each its own cell; --set adds to the
    # grid's encoder settings instead of replacing them.
    orders = trials(GRIDS["ablation-encoder-order"], seeds=1, steps=1, encoder={"lr": 1e-4})
    assert [(c.name, c.encoder.fit_before_ppo, c.encoder.lr) for c in orders] == [
        ("planar-cnn-gn-table1-encoder.lr=0.0001-seed0", True, 1e-4),
        ("iiwa-cnn-gn-table1-encoder.lr=0.0001-seed0", True, 1e-4),
        ("planar-cnn-gn-encoder-after-ppo-table1-encoder.lr=0.0001-seed0", False, 1e-4),
        ("iiwa-cnn-gn-encoder-after-ppo-table1-encoder.lr=0.0001-seed0", False, 1e-4),
    ]


def test_the_transfer_grid_trains_one_policy_on_two_arms_beside_the_single_arm_cells():
    configs = trials(GRIDS["transfer-planar"], seeds=3, steps=1000)
    assert [c.name for c in configs[:3]] == [
        "planar+planar3-gn-any-arm-table1-seed0",
        "planar3-gn-any-arm-table1-seed0",
        "planar3-mlp-table1-seed0",
    ]
    assert [t.name for t in configs[0].tasks] == ["planar", "planar3"]
    assert len(configs) == 9
    jacobian = trials(GRIDS["transfer-3d-jacobian"], seeds=1, steps=1000)
    assert [c.name for c in jacobian] == [
        "iiwa-jacobian-gn-any-arm-table1-seed0",
        "panda-jacobian-gn-any-arm-table1-seed0",
    ]


@pytest.mark.slow
def test_a_grid_without_an_address_runs_its_own_ray_beside_a_running_cluster(tmp_path):
    """Regression: with a cluster on the machine (as `ray start` leaves one), ray.init() without
    an address joined it and refused num_cpus, so the grid failed at once."""
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1}, enable_token_auth=False)
    try:
        args = ["--env", "planar", "--models", "mlp", "--seeds", "1", "--out", str(tmp_path)]
        assert main([*args, *TINY]) == 0
    finally:
        cluster.shutdown()
    assert trial_state(tmp_path / tiny_name("mlp", 0)) == "finished"


@pytest.mark.slow
def test_tiny_grid_on_local_ray_produces_table_and_figures(tmp_path, capsys):
    out = tmp_path / "grid"
    args = ["--env", "planar", "--models", "gn,mlp", "--seeds", "2", "--out", str(out), *TINY]
    assert main(args) == 0
    names = [tiny_name(m, s) for m in ("gn", "mlp") for s in (0, 1)]
    assert all(trial_state(out / name) == "finished" for name in names)
    assert report_main([str(out), "--out", str(tmp_path / "results")]) == 0
    table = (tmp_path / "results" / "table1.md").read_text()
    labels = [RunFolder(out / tiny_name(m, 0)).config.key.label for m in ("gn", "mlp")]
    assert labels[0].startswith("gn {n_envs=2, n_steps=64")  # the tiny settings, named
    assert all(f"| planar | {label} | 2 (2) |" in table for label in labels)
    assert (tmp_path / "results" / "curves_planar.png").exists()
    # Rerunning skips the finished trials; a longer --steps trains them on.
    capsys.readouterr()
    assert main(args) == 0
    assert capsys.readouterr().out.count("skipped (finished)") == 4
    longer = [a if a != "256" else "512" for a in args]
    assert main(longer) == 0
    assert "skipped" not in capsys.readouterr().out
    assert all(trial_state(out / name, 512) == "finished" for name in names)
    # Other workers are the same trials; a folder holding another experiment under this
    # one's name (its config.json edited) is refused, not taken for it.
    assert main([*longer, "--set", "workers=1"]) == 0
    assert capsys.readouterr().out.count("skipped (finished)") == 4
    edited = RunFolder(out / names[0])
    edited.set_config(edited.config.replace(eval_seed=7))
    assert main(longer) == 1
    assert capsys.readouterr().out.count("was run with other settings") == 1


@pytest.mark.slow
def test_failed_trial_is_reported_and_the_others_go_on(tmp_path, capsys):
    out = tmp_path / "grid"
    broken = out / tiny_name("mlp", 0)
    broken.mkdir(parents=True)
    (broken / "config.json").write_text("{broken")  # looks interrupted, cannot be resumed
    args = ["--env", "planar", "--models", "mlp", "--seeds", "2", "--out", str(out), *TINY]
    assert main([*args, "--set", "workers=0"]) == 1  # --set workers=0 is a setting like others
    captured = capsys.readouterr()
    assert f"{tiny_name('mlp', 0)}: FAILED" in captured.out
    assert trial_state(out / tiny_name("mlp", 1)) == "finished"


def test_which_differences_make_another_experiment():
    gn, cnn = (train_config("table1", env="iiwa", model=m) for m in ("gn", "cnn-gn"))
    new_camera = dataclasses.replace(gn.task.camera, pixel_mean=gn.task.camera.pixel_mean + 0.1)
    assert not other_settings(gn.replace(workers=1, update_threads=2, steps=5), gn)
    assert not other_settings(gn.replace(task=gn.task.replace(camera=new_camera)), gn)
    assert other_settings(cnn.replace(task=cnn.task.replace(camera=new_camera)), cnn)
    assert other_settings(gn.replace(task=gn.task.replace(control_period=0.02)), gn)
    assert other_settings(gn.replace(seed=1), gn)
    # The restart rule picks which trials are kept; encoder settings matter only to images.
    rule = dataclasses.replace(cnn.encoder, abandon_loss=None, abandon_steps=7)
    assert not other_settings(cnn.replace(encoder=rule), cnn)
    lr = dataclasses.replace(cnn.encoder, lr=1e-3)
    assert other_settings(cnn.replace(encoder=lr), cnn)
    assert not other_settings(gn.replace(encoder=lr), gn)
    algorithm1 = dataclasses.replace(cnn.encoder, fit_before_ppo=False)  # the order of the fits
    assert other_settings(cnn.replace(encoder=algorithm1), cnn)


def test_a_resumed_trial_runs_with_the_reruns_execution_settings(tmp_path, capsys):
    """Regression: a resume kept the folder's workers, threads and checkpoint interval, and
    took only the rerun's budget."""
    run = trained_run(tmp_path, steps=256)  # in-process envs, checkpoints every 10,000
    rerun = run.config.replace(steps=512, workers=1, checkpoint_every=256, update_threads=2)
    assert run_trial(rerun.to_json(), str(run.path))["status"] == "finished"
    said = capsys.readouterr().out
    assert all(
        f in said
        for f in ("workers: 0 -> 1", "checkpoint_every: 10000 -> 256", "update_threads: 1 -> 2")
    )
    assert RunFolder(run.path).config == rerun
    assert run.eval_rows()[-1]["step"] == 512


def test_a_fine_tune_is_the_same_trial_wherever_its_source_folder_lies():
    """A committed fine-tune copied into an OUT on another machine names its source by another
    absolute path: it is still the trial the grid asks for (it was "run with other settings")."""
    gn = train_config("table1", env="planar4", model="gn-any-arm")
    here = gn.replace(init_from="/work/out/planar+planar3-gn-any-arm-table1-seed0")
    there = gn.replace(init_from="/home/someone/grid/planar+planar3-gn-any-arm-table1-seed0")
    assert not other_settings(here, there)
    source = "planar+planar3-gn-any-arm-table1-seed0"
    assert here.name == there.name == f"planar4-gn-any-arm-from-{source}-table1-seed0"
    assert other_settings(here, gn.replace(init_from="/work/out/planar3-gn-any-arm-table1-seed0"))
    assert other_settings(here, gn)


@pytest.mark.slow
def test_an_abandoned_trial_is_replaced_by_its_cells_next_seed(tmp_path, capsys):
    out = tmp_path / "grid"
    args = ["--env", "planar", "--models", "cnn-gn", "--out", str(out), *TINY]
    names = [tiny_name("cnn-gn", s) for s in range(4)]
    # A limit of 0 abandons every seed: seed 0, then seed 1 in its place; then the cell fails.
    rule = ["--set", "encoder.abandon_steps=1", "--set", "encoder.abandon_loss=0"]
    assert main([*args, "--seeds", "1", *rule]) == 1
    output = capsys.readouterr().out
    assert f"{names[0]}: abandoned at step 128" in output and f"{names[1]}: abandoned" in output
    assert f"{names[0].removesuffix('-seed0')} (cell): FAILED 2 seeds abandoned" in output
    assert "0 of 0 trials done" in output
    assert [trial_state(out / n) for n in names] == ["abandoned"] * 2 + ["new"] * 2
    # Two seeds asked, under the authors' rule (not reached in 256 steps): the abandoned
    # seeds are kept as they are, and seeds 2 and 3 run in their place.
    assert main([*args, "--seeds", "2"]) == 0
    output = capsys.readouterr().out
    assert "2 of 2 trials done" in output and "abandoned by the restart rule" in output
    assert [trial_state(out / n) for n in names] == ["abandoned"] * 2 + ["finished"] * 2
    # The report leaves them out of the table and lists them; the export keeps their records.
    assert report_main([str(out), "--out", str(tmp_path / "results")]) == 0
    table = (tmp_path / "results" / "table1.md").read_text()
    label = RunFolder(out / names[0]).config.key.label
    assert f"| planar | {label} | 2 (2) |" in table
    assert f"| planar | {label} | 0 | 128 |" in table and f"| planar | {label} | 1 | 128 |" in table
    assert export_main([str(out), str(tmp_path / "records")]) == 0
    assert (tmp_path / "records" / names[0] / "abandoned.json").exists()
    assert (tmp_path / "records" / names[3] / "eval.csv").exists()


@pytest.mark.slow
def test_a_replacement_seed_abandoned_before_is_replaced_in_turn(tmp_path, capsys):
    """Regression: a rerun replaced abandoned seed 0 by seed 2, abandoned too, then by seed 2
    again (the next seed was counted after the replacement), and gave the cell up."""
    out = tmp_path / "grid"
    settings = parse_settings([TINY[i + 1] for i, arg in enumerate(TINY) if arg == "--set"])
    configs = trials([{"env": "planar", "model": "cnn-gn"}], seeds=3, steps=256, **settings)
    for config in (configs[0], configs[2]):  # abandoned in an earlier session
        run = RunFolder.create(config, out)
        record = {"step": 51_200, "encoder_loss": 0.9, "abandon_steps": 50_000}
        run.mark_abandoned({**record, "abandon_loss": 0.5, "reason": "frozen"})
    args = ["--env", "planar", "--models", "cnn-gn", "--seeds", "2", "--out", str(out), *TINY]
    assert main(args) == 0
    output = capsys.readouterr().out
    assert output.count("seed2: abandoned") == 1 and "2 of 2 trials done" in output
    states = [trial_state(out / tiny_name("cnn-gn", s)) for s in range(4)]
    assert states == ["abandoned", "finished", "abandoned", "finished"]


def test_bad_grid_arguments(capsys):
    assert main(["--out", "x"]) == 2
    assert "give --grid, or --env and --models" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--grid", "table1-state", "--out", "x", "--seeds", "0"])
    assert "'0' names no seed" in capsys.readouterr().err
    assert main(["--grid", "table1-state", "--out", "x", "--set", "seed=3"]) == 2
    assert "--set seed: the grid sets it" in capsys.readouterr().err
    # A setting that makes a grid's variants alike would run two trials in one folder.
    same = [
        "--grid",
        "ablation-encoder-order",
        "--out",
        "x",
        "--set",
        "encoder.fit_before_ppo=true",
    ]
    assert main(same) == 2
    assert "the grid names one trial twice, planar-cnn-gn-table1-seed0" in capsys.readouterr().err
    assert main(["--env", "planar", "--models", "gn,gn", "--out", "x"]) == 2
    assert "names one trial twice, planar-gn-table1-seed0: check --models" in (
        capsys.readouterr().err
    )
    with pytest.raises(SystemExit):
        main(["--grid", "table2", "--out", "x"])


@pytest.mark.slow
def test_grid_on_a_two_node_cluster_survives_a_killed_worker_node(tmp_path):
    """Two Ray nodes on this machine (a head and a worker, one CPU each, as ``ray start
    --head`` and ``ray start --address`` make them), the grid driven by ``--address``; the
    worker node is killed mid-trial and its trial finishes on the head node, resumed from its
    checkpoint."""
    import subprocess
    import sys
    import time

    from ray.cluster_utils import Cluster

    from tests.helpers import ROOT

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1}, enable_token_auth=False)
    worker = cluster.add_node(num_cpus=1)
    out = tmp_path / "grid"
    args = [
        sys.executable, "-m", "training.experiment", "--address", cluster.address,
        "--env", "planar", "--models", "mlp", "--seeds", "2", "--out", str(out),
        "--cpus-per-trial", "1",
        *tiny_args(preset="table1", steps=3072, n_envs=2, eval_every=1024, checkpoint_every=128),
    ]  # fmt: skip
    process = subprocess.Popen(
        args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        deadline = time.monotonic() + 240
        names = [tiny_name("mlp", s, args) for s in (0, 1)]
        while not all(any((out / n / "checkpoints").glob("step_*.zip")) for n in names):
            assert time.monotonic() < deadline and process.poll() is None, process.stdout.read()
            time.sleep(0.5)
        cluster.remove_node(worker, allow_graceful=False)  # one of the two trials dies with it
        output, _ = process.communicate(timeout=300)
    finally:
        if process.poll() is None:
            process.kill()
        cluster.shutdown()
    assert process.returncode == 0, output
    assert "2 of 2 trials done" in output
    assert all(trial_state(out / n, 3072) == "finished" for n in names)
    sessions = [len(list((out / n / "monitor").glob("*.monitor.csv"))) for n in names]
    assert max(sessions) == 2, sessions  # the killed trial was resumed in a second session


def test_a_grid_takes_any_task_and_a_range_of_seeds(tmp_path, capsys):
    configs = trials([{"env": "panda", "model": "gn"}], seeds=range(1, 3), steps=1)
    assert [(c.task.name, c.seed) for c in configs] == [("panda", 1), ("panda", 2)]
    out = str(tmp_path / "grid")
    assert main(["--env", "nosuch", "--models", "gn", "--seeds", "1-4", "--out", out]) == 2
    assert "unknown task 'nosuch'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--env", "panda", "--models", "gn", "--seeds", "4-1", "--out", out])
    assert "'4-1' names no seed" in capsys.readouterr().err


def test_a_grid_checks_its_init_from_before_anything_runs(tmp_path, capsys, tiny_run):
    """As training.train does: a source that is missing, or of another model, is one line and
    nothing is made (the grid did not check it, and every trial failed in its worker)."""
    out = tmp_path / "grid"
    args = ["--env", "planar", "--models", "gn", "--out", str(out), "--set"]
    assert main([*args, f"init_from={tmp_path / 'nowhere'}"]) == 2
    assert "nowhere" in capsys.readouterr().err
    source = tiny_run(tmp_path / "runs", "mlp-run")  # a planar MLP
    assert main([*args, f"init_from={source.path}"]) == 2
    assert f"--init-from {source.path} has model 'mlp', this run 'gn'" in capsys.readouterr().err
    assert not out.exists()
