"""The commands' own words: what ``--help`` tells a user."""

import importlib
import re

import pytest

COMMANDS = ("train", "evaluate", "experiment", "report", "robustness", "transfer", "encoder_probe",
            "encoder_reach", "export_results", "describe_models")  # fmt: skip


@pytest.mark.parametrize("command", COMMANDS)
def test_a_commands_help_states_each_default_once(command, capsys):
    module = importlib.import_module(f"training.{command}")
    with pytest.raises(SystemExit) as stop:
        module.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
    assert stop.value.code == 0
    assert not re.search(r"\(default: [^()]*\) \(default:", text), text


@pytest.mark.parametrize("command", ["evaluate", "report", "export_results"])
def test_a_missing_folder_is_named_before_anything_loads(command, tmp_path, capsys):
    module = importlib.import_module(f"training.{command}")
    missing = tmp_path / "nowhere"
    extra = [str(tmp_path / "out")] if command == "export_results" else []
    assert module.main([str(missing), *extra]) == 2
    assert f"{missing} does not exist" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
