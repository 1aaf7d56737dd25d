"""What the estimators learnt, kept across restarts: the state file, the daemon's load
and save, `rollcan replay --state`."""

from __future__ import annotations

import dataclasses
import logging
import threading

import pytest

from rollcan.cli import main
from rollcan.estimation import EstimatorBank, EstimatorConfig
from rollcan.gateway.adapted_state import (
    default_state_path,
    load_state,
    save_state,
    state_path_from_config,
)
from rollcan.gateway.config import config_from_dict, with_bus
from rollcan.gateway.daemon import Daemon
from rollcan.gateway.notify import SystemdNotifier
from rollcan.vehicle import ConfigError, VehicleParams
from tests.gateway.scenario import left_turn, synthesise
from tests.gateway.test_daemon import play


def _learnt_bank(vehicle: VehicleParams) -> EstimatorBank:
    bank = EstimatorBank(vehicle)
    bank.restore_adaptation(
        {
            "gyro_bias": 0.0035,
            "gyro_bias_var": 1e-8,
            "accel_bias": 0.04,
            "accel_bias_var": 0.003,
            "roll": {
                "sums": [1.0, 0.1, 0.2, 2.0, 0.3, 3.0, 0.5, 0.6, 0.7, 9.0, 5000.0],
                "dt": 0.01,
            },
        }
    )
    return bank


def test_a_state_file_round_trips_and_belongs_to_its_vehicle(tmp_path, caplog):
    vehicle = VehicleParams()
    bank = _learnt_bank(vehicle)
    path = tmp_path / "state" / "adapted.toml"
    assert save_state(path, bank.adaptation_state(), vehicle)
    assert not list(path.parent.glob(".adapted.toml.*"))  # the temporary file is gone
    state = load_state(path, vehicle)
    assert state == bank.adaptation_state()
    other = dataclasses.replace(vehicle, h_s=0.7)
    with caplog.at_level(logging.WARNING):
        assert load_state(path, other) is None
    assert "learnt on another vehicle file" in caplog.text
    path.write_text("version = 1\n[biases\n")
    with caplog.at_level(logging.WARNING):
        assert load_state(path, vehicle) is None
    assert "not valid TOML" in caplog.text
    assert load_state(tmp_path / "none.toml", vehicle) is None


def test_the_unloaded_cars_roll_gain_is_kept_in_the_state_file(tmp_path):
    vehicle = VehicleParams()
    bank = _learnt_bank(vehicle)
    bank.unloaded.gain = 0.0105
    path = tmp_path / "adapted.toml"
    assert save_state(path, bank.adaptation_state(), vehicle)
    assert "[load]\nunloaded_gain = 0.0105" in path.read_text()
    state = load_state(path, vehicle)
    assert state is not None and state["unloaded_gain"] == 0.0105
    fresh = EstimatorBank(vehicle)
    fresh.restore_adaptation(state)
    assert fresh.unloaded.gain == 0.0105 and not fresh.unloaded.assumed
    # a car first learnt loaded: the data sheet's gain, kept as only assumed
    bank.unloaded.assumed = True
    assert save_state(path, bank.adaptation_state(), vehicle)
    assert "unloaded_assumed = true" in path.read_text()
    fresh = EstimatorBank(vehicle)
    fresh.restore_adaptation(load_state(path, vehicle))
    assert fresh.unloaded.gain == 0.0105 and fresh.unloaded.assumed
    with pytest.raises(ValueError, match="unloaded_assumed"):
        fresh.restore_adaptation({**state, "unloaded_assumed": "yes"})


def test_the_config_key_and_the_systemd_default(tmp_path, monkeypatch):
    monkeypatch.setenv("STATE_DIRECTORY", "/var/lib/rollcan")
    assert default_state_path() == state_path_from_config({}, tmp_path, "x")
    assert str(default_state_path()) == "/var/lib/rollcan/adapted.toml"
    assert state_path_from_config({"state_file": False}, tmp_path, "x") is None
    assert state_path_from_config({"state_file": "a.toml"}, tmp_path, "x") == tmp_path / "a.toml"
    with pytest.raises(ConfigError, match="state_file"):
        state_path_from_config({"state_file": 3}, tmp_path, "x")
    monkeypatch.delenv("STATE_DIRECTORY")
    assert config_from_dict({}, "x", tmp_path).state_file is None


def test_the_daemon_starts_from_the_state_file_and_saves_it_at_stop(
    project_config, channel, tmp_path
):
    state_file = tmp_path / "adapted.toml"
    vehicle = project_config.vehicle
    learnt = _learnt_bank(vehicle).adaptation_state()
    save_state(state_file, learnt, vehicle)
    config = dataclasses.replace(with_bus(project_config, channel=channel), state_file=state_file)
    daemon = Daemon(config, notifier=SystemdNotifier({}))
    before = state_file.stat().st_mtime_ns
    thread = threading.Thread(target=daemon.run)
    thread.start()
    try:
        assert daemon.running.wait(5.0)
        assert daemon.gateway.bank.e5.kf.x[2] == pytest.approx(learnt["gyro_bias"])
        carried = project_config.estimator.adapt_carry_over  # a load may have changed
        assert daemon.gateway.bank.adaptation.sums == pytest.approx(
            [carried * v for v in learnt["roll"]["sums"]]
        )
        play(channel, synthesise(project_config, left_turn, 1.0))
    finally:
        daemon.stop()
        thread.join(5.0)
    assert state_file.stat().st_mtime_ns > before
    saved = load_state(state_file, vehicle)
    # what the bank held when it stopped: its biases moved on with the drive
    assert saved == daemon.gateway.bank.adaptation_state()
    assert saved["gyro_bias"] != learnt["gyro_bias"]


def test_replay_warms_the_state_and_a_second_replay_starts_from_it(tmp_path, capsys):
    pytest.importorskip("rollcan.sim.scenarios", reason="needs rollcan[sim]")
    from rollcan.sim.scenarios import generate

    files = generate("dlc", tmp_path / "sim", seed=3)
    state = tmp_path / "adapted.toml"
    assert main(["replay", str(files.log), "-o", str(tmp_path / "a"), "--state", str(state)]) == 0
    assert capsys.readouterr().out.rstrip().endswith(f"summary.json, {state}")  # "wrote ..."
    first = load_state(state, VehicleParams())
    assert first is not None and first["roll"]["sums"][10] > 0
    import json

    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["roll_model"]["state_loaded"] is False
    assert summary["roll_model"]["state_saved"] is True
    assert main(["replay", str(files.log), "-o", str(tmp_path / "b"), "--state", str(state)]) == 0
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summary["roll_model"]["state_loaded"] is True
    second = load_state(state, VehicleParams())
    off = tmp_path / "off.toml"
    off.write_text("[estimator]\nadapt = false\n")
    out, args = tmp_path / "c", ["--state", str(tmp_path / "never.toml"), "--config", str(off)]
    assert main(["replay", str(files.log), "-o", str(out), *args]) == 0
    assert f"; state file {tmp_path / 'never.toml'} not written (adaptation is off)" in (
        capsys.readouterr().out
    )
    assert not (tmp_path / "never.toml").exists()
    # a share of the first run carried over (a load may have changed), then learnt on
    carried = first["roll"]["sums"][10] * EstimatorConfig().adapt_carry_over
    assert second["roll"]["sums"][10] > carried + 0.5 * first["roll"]["sums"][10]


def test_a_stats_style_check_config_line_names_the_adaptation(tmp_path, capsys):
    assert main(["check-config"]) == 0
    out = capsys.readouterr().out
    assert "adapt    roll model and sensor biases" in out
