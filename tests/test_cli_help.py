"""The command line's help: every option with a default says it; the vehicles are named."""

from __future__ import annotations

import argparse

import pytest

from rollcan.cli import build_parser, main


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def test_every_option_that_takes_a_value_says_its_default() -> None:
    missing = []
    for name, parser in _subparsers().items():
        for action in parser._actions:
            flag = isinstance(action, argparse._StoreTrueAction | argparse._HelpAction)
            optional = action.option_strings and not action.required and not flag
            if optional and "default" not in (action.help or ""):
                missing.append(f"rollcan {name} {'/'.join(action.option_strings)}")
    assert not missing, missing


def test_simulate_names_the_vehicles_and_lists_the_scenarios_aligned(capsys) -> None:
    plant = pytest.importorskip("rollcan.sim.plant", reason="needs rollcan[sim]")
    help_text = " ".join(_subparsers()["simulate"].format_help().split())
    assert ", ".join(f"{k} {v}" for k, v in plant.VEHICLE_NAMES.items()) in help_text
    assert main(["simulate", "--list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    from rollcan.sim.scenarios import SCENARIOS

    assert len(lines) == len(SCENARIOS)
    # every description starts in the same column, after the longest name and two spaces
    column = max(map(len, SCENARIOS)) + 2
    for line, (name, (description, _)) in zip(lines, SCENARIOS.items(), strict=True):
        assert line[:column].rstrip() == name and line[column:] == description
