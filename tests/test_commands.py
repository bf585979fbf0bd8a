"""The commands' own words: what ``--help`` tells a user."""

import importlib
import re

import pytest

COMMANDS = ("train", "evaluate", "experiment", "report", "robustness", "encoder_probe",
            "encoder_reach", "export_results", "describe_models")  # fmt: skip


@pytest.mark.parametrize("command", COMMANDS)
def test_a_commands_help_states_each_default_once(command, capsys):
    module = importlib.import_module(f"training.{command}")
    with pytest.raises(SystemExit) as stop:
        module.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
    assert stop.value.code == 0
    assert not re.search(r"\(default: [^()]*\) \(default:", text), text
