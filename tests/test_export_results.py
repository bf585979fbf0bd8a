"""Exporting finished trials' records for git: what is copied, and that git keeps it."""

import shutil
import subprocess
import zipfile

import pandas as pd
import pytest

from tests.helpers import ROOT, tiny_config, trained_run
from training.evaluate import main as evaluate_main
from training.export_results import main
from training.learning.checkpoints import save_policy_only
from training.runs.folder import RunFolder


@pytest.mark.slow
def test_finished_runs_are_exported_without_checkpoints(tmp_path, capsys):
    grid = tmp_path / "grid"
    trained_run(grid, "finished", steps=512)  # two rollouts: the first update is logged
    RunFolder.create(tiny_config(), grid, "unfinished")  # never trained
    assert main([str(grid), str(tmp_path / "out")]) == 0
    assert "exported 1 runs" in capsys.readouterr().out
    out = tmp_path / "out" / "finished"
    assert {p.name for p in out.iterdir()} == {"config.json", "eval.csv", "monitor", "scalars.csv"}
    assert not list((tmp_path / "out").rglob("*.zip"))
    assert not (tmp_path / "out" / "unfinished").exists()
    tags = set(pd.read_csv(out / "scalars.csv").tag)
    assert {"train/entropy_loss", "train/learning_rate"} <= tags


@pytest.mark.slow
def test_models_exported_without_optimisers_evaluate_as_the_originals(tmp_path, capsys):
    grid = tmp_path / "grid"
    run = trained_run(grid, "seeing", model="cnn-gn", steps=512)
    assert main([str(grid), str(tmp_path / "out"), "--models"]) == 0
    for which, original in (("best", run.best_model), ("final", run.final_model)):
        slim = tmp_path / "out" / "seeing" / original.name
        with zipfile.ZipFile(slim) as archive:
            assert not [n for n in archive.namelist() if "optimizer" in n]
        assert slim.stat().st_size < original.stat().st_size / 2
        capsys.readouterr()
        args = ["--episodes", "2", "--model", which]
        assert evaluate_main([str(run.path), *args]) == 0
        scored = capsys.readouterr().out
        assert evaluate_main([str(slim.parent), *args]) == 0
        exported = capsys.readouterr().out
        assert scored.splitlines()[1:] == exported.splitlines()[1:]  # all but the model's path


def test_an_exported_run_exported_again_keeps_its_scalars(tmp_path, capsys, tiny_run):
    """Regression: a committed run copied back into a grid (the campaign scripts do, so that a
    new machine skips it) has scalars.csv and no TensorBoard events, and its export wrote an
    empty table over the committed one."""
    run = tiny_run(tmp_path / "grid", "trained")
    assert main([str(tmp_path / "grid"), str(tmp_path / "first"), "--models"]) == 0
    first = tmp_path / "first" / "trained"
    assert len(pd.read_csv(first / "scalars.csv")) > 0
    shutil.copytree(first, tmp_path / "again" / "trained")
    assert not list((tmp_path / "again" / "trained").rglob("events.*"))
    assert RunFolder(tmp_path / "again" / "trained").finished and run.finished
    assert main([str(tmp_path / "again"), str(tmp_path / "second")]) == 0
    assert "exported 1 runs" in capsys.readouterr().out
    second = (tmp_path / "second" / "trained" / "scalars.csv").read_bytes()
    assert second == (first / "scalars.csv").read_bytes()


def test_a_slim_model_keeps_its_members_times_and_is_the_same_bytes_exported_again(
    tmp_path, tiny_run
):
    """Regression: every export stamped the members with the time of the export, so exporting
    the committed runs copied back into a grid changed every committed zip's bytes."""
    source = tiny_run(tmp_path / "grid", "trained").best_model
    dated = tmp_path / "dated.zip"
    with zipfile.ZipFile(source) as archive, zipfile.ZipFile(dated, "w") as copy:
        for info in archive.infolist():
            copy.writestr(zipfile.ZipInfo(info.filename, (2001, 2, 3, 4, 5, 6)), archive.read(info))
    save_policy_only(dated, tmp_path / "slim.zip")
    save_policy_only(tmp_path / "slim.zip", tmp_path / "again.zip")
    with zipfile.ZipFile(tmp_path / "slim.zip") as slim:
        assert {info.date_time for info in slim.infolist()} == {(2001, 2, 3, 4, 5, 6)}
    assert (tmp_path / "again.zip").read_bytes() == (tmp_path / "slim.zip").read_bytes()


def test_a_symlinked_record_is_not_exported(tmp_path, capsys, tiny_run):
    """A shared run folder's eval.csv that links elsewhere would copy that file into git."""
    grid = tmp_path / "grid"
    run = tiny_run(grid, "linked")
    secret = tmp_path / "secret.txt"
    secret.write_text("not a record")
    run.eval_log.unlink()
    run.eval_log.symlink_to(secret)
    assert main([str(grid), str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    assert "exported 0 runs" in captured.out and "eval.csv is not a plain file" in captured.err
    assert not (tmp_path / "out" / "linked").exists()


def test_a_fifo_among_the_tensorboard_files_is_refused_not_read(tmp_path, capsys, tiny_run):
    """Regression: TensorBoard's reader blocked on it for ever."""
    import os

    grid = tmp_path / "grid"
    run = tiny_run(grid, "fifo")
    os.mkfifo(run.tensorboard / "events.out.tfevents.0.fifo")
    assert main([str(grid), str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    assert "exported 0 runs" in captured.out and "is not a plain file" in captured.err


@pytest.mark.parametrize("link", ["eval.csv", "monitor"])
def test_nothing_is_written_through_a_link_in_the_destination(tmp_path, capsys, link, tiny_run):
    """A results folder in git can carry a link (a pulled commit): eval.csv -> a file outside,
    or monitor/ -> a folder outside; the export must not write through it."""
    grid = tmp_path / "grid"
    tiny_run(grid, "run")
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "precious.txt").write_text("keep me")
    out = tmp_path / "out" / "run"
    out.mkdir(parents=True)
    (out / link).symlink_to(outside / "precious.txt" if link == "eval.csv" else outside)
    assert main([str(grid), str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    assert "exported 0 runs" in captured.out and "refusing to write through it" in captured.err
    assert [p.name for p in outside.iterdir()] == ["precious.txt"]
    assert (outside / "precious.txt").read_text() == "keep me"


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="no git")
def test_git_keeps_the_exported_records():
    # A top-level "runs/" rule once matched docs/results/table1/runs/ too: no record landed.
    record = "docs/results/table1/runs/iiwa-gn-table1-seed0/eval.csv"
    ignored = subprocess.run(["git", "check-ignore", "-q", record], cwd=ROOT, check=False)
    assert ignored.returncode == 1, f"{record} is ignored by .gitignore"
    assert (
        subprocess.run(["git", "check-ignore", "-q", "runs/x/eval.csv"], cwd=ROOT).returncode == 0
    )
