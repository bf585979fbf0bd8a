"""A trial's identity: from the settings' roles, shared by run names, grids and the report."""

import dataclasses
import shutil

import pytest

import sdf
from diagrams.config import task_config
from tests.test_report import SEED0, _write_run
from training.experiment import other_settings
from training.results.runs import find_runs
from training.results.tables import table
from training.settings.config import EncoderConfig, PPOConfig, TrainConfig, train_config
from training.settings.trial import EXECUTION, SELECTION, TRIAL, defining, role_of


def test_runs_that_differ_in_one_setting_are_different_trials():
    base = train_config("table1", env="planar", model="cnn-gn")
    others = [
        base.replace(ppo=dataclasses.replace(base.ppo, ent_coef=0.01)),
        base.replace(encoder=dataclasses.replace(base.encoder, lr=1e-3)),
        base.replace(n_envs=8),
        base.replace(eval_seed=7),
    ]
    names = {c.name for c in [base, *others]}
    labels = {c.key.label for c in [base, *others]}
    assert len(names) == len(labels) == 5
    assert others[0].name == "planar-cnn-gn-table1-ent_coef=0.01-seed0"
    assert others[0].key.label == "cnn-gn {ent_coef=0.01}"
    assert all(other_settings(other, base) for other in others)


def test_how_a_trial_runs_and_which_are_kept_do_not_change_it():
    base = train_config("table1", env="iiwa", model="cnn-gn")
    rule = dataclasses.replace(base.encoder, abandon_loss=None, abandon_steps=7)
    same = base.replace(
        workers=0, update_threads=2, device="cuda", steps=5, checkpoint_every=9, encoder=rule
    )
    assert same.key == base.key and same.name == base.name
    # A model that does not see ignores the camera and the encoder.
    gn = train_config("table1", env="iiwa", model="gn")
    camera = dataclasses.replace(gn.task.camera, view_half_width=1.5)
    lr = dataclasses.replace(gn.encoder, lr=1e-3)
    assert gn.replace(task=gn.task.replace(camera=camera), encoder=lr).key == gn.key


def test_every_setting_has_a_role_and_one_without_defines_the_trial():
    roles = {
        f"{prefix}{f.name}": role_of(f)
        for cls, prefix in ((TrainConfig, ""), (PPOConfig, "ppo."), (EncoderConfig, "encoder."))
        for f in dataclasses.fields(cls)
    }
    assert roles["encoder.abandon_loss"] == roles["encoder.abandon_steps"] == SELECTION
    assert {roles[n] for n in ("workers", "update_threads", "device", "steps")} == {EXECUTION}
    assert roles["ppo.ent_coef"] == roles["encoder.lr"] == roles["n_envs"] == TRIAL

    @dataclasses.dataclass(frozen=True)
    class New:
        plain: int = 1  # a setting added without a role

    assert defining(New()) == {"plain": 1}


def test_presets_are_named_in_folders_and_the_default_one_goes_unmarked_in_labels():
    paper = train_config("paper", env="planar", model="cnn-gn")
    table1 = train_config("table1", env="planar", model="cnn-gn")
    assert (paper.name, table1.name) == ("planar-cnn-gn-paper-seed0", "planar-cnn-gn-table1-seed0")
    assert (paper.key.label, table1.key.label) == ("cnn-gn [paper]", "cnn-gn")


def test_a_task_changed_from_its_file_is_named_by_its_changes():
    config = train_config("table1", env="iiwa", model="gn").replace(
        task=task_config("iiwa", "50hz")
    )
    assert config.key.label == "gn {control_period=0.02, plant_time_step=0.02}"
    assert config.name == "iiwa-gn-table1-control_period=0.02-plant_time_step=0.02-seed0"


def test_a_long_list_of_changes_gives_a_bounded_name():
    base = train_config("table1", env="planar", model="gn")
    ppo = dataclasses.replace(base.ppo, ent_coef=0.01, gamma=0.98, gae_lambda=0.9, vf_coef=0.4)
    many = base.replace(ppo=ppo, n_envs=8, eval_episodes=7, eval_every=1000, eval_seed=3)
    assert len(many.name) <= 130 and many.name.startswith("planar-gn-table1-h")
    assert many.name != base.replace(ppo=ppo).name


def test_the_report_never_averages_two_trials_as_seeds_of_one(tmp_path):
    _write_run(tmp_path, "gn", 0, SEED0)
    _write_run(tmp_path, "gn", 0, SEED0, ppo={"ent_coef": 0.01})
    summary = table(find_runs(tmp_path), 100_000, None).set_index("model")
    assert summary.loc["gn", "seeds"] == summary.loc["gn {ent_coef=0.01}", "seeds"] == 1


def test_an_unregistered_task_edited_between_runs_gets_two_rows(tmp_path):
    for name in ("planar.task.toml", "planar_2link.sdf", "target_disc.sdf"):
        shutil.copy(sdf.DIR / name, tmp_path)
    task_file = (tmp_path / "planar.task.toml").rename(tmp_path / "arm.task.toml")
    runs = tmp_path / "runs"
    for seed, steps in enumerate((300, 250)):
        config = train_config("table1", env=str(task_file), model="gn", seed=seed)
        config = config.replace(task=config.task.replace(max_steps=steps))
        folder = runs / config.name
        folder.mkdir(parents=True)
        (folder / "config.json").write_text(config.to_json())
        (folder / "eval.csv").write_text(
            "step,mean_return,std_return,mean_length,success_rate\n0,1.0,0.0,10.0,1.0\n"
        )
    labels = sorted(run.label for run in find_runs(runs))
    assert len(set(labels)) == 2 and all(label.startswith("gn #") for label in labels)


@pytest.mark.parametrize("preset", ["paper", "table1"])
def test_a_preset_alone_changes_nothing(preset):
    assert train_config(preset, env="iiwa", model="cnn-gn").key.changes == ()


def test_the_configuration_imports_neither_torch_nor_drake():
    import subprocess
    import sys

    from tests.helpers import ROOT

    code = (
        "import sys, training.settings.config, training.settings.trial, diagrams.config; "
        "print(sorted({'torch', 'pydrake', 'stable_baselines3'} & set(sys.modules)))"
    )
    loaded = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert loaded.stdout.strip() == "[]"


def test_a_new_model_variant_is_one_registry_entry(tmp_path, monkeypatch):
    """An entry in ``VARIANTS`` reaches the command line, the run's folder name, its policy and
    the report's label, with nothing else changed: here an MLP actor with the input models."""
    from models import VARIANTS, Variant
    from tests.helpers import cli_run_dir, tiny_args
    from training.runs.folder import RunFolder
    from training.train import main

    monkeypatch.setitem(VARIANTS, "mlp-in", Variant("target", True, True, "mlp"))
    args = ["--env", "planar", "--model", "mlp-in", "--out", str(tmp_path), *tiny_args()]
    assert main(args) == 0
    run = RunFolder(cli_run_dir(tmp_path, *args))
    assert run.path.name.startswith("planar-mlp-in-paper-") and run.finished
    (found,) = find_runs(tmp_path)
    assert found.label.startswith("mlp-in [paper] {n_envs=4")  # the tiny settings follow


def test_the_pooled_action_head_config_json_stores_is_a_choice_of_the_command_line():
    from training.train import config_from_args, parser

    def config(*args: str):
        return config_from_args(parser().parse_args(["--model", "gn", *args]))

    assert config("--node-actions", "pooled").name == config().name
    assert config().node_actions == "pooled"
