"""Each named scenario does what its name promises; the CLI writes them."""

from __future__ import annotations

import json

import can
import numpy as np
import pytest

from rollcan.cli import main
from rollcan.offline.evaluate import steer_start
from rollcan.sim.scenarios import SCENARIOS
from rollcan.sim.truth import read_truth_csv

G = 9.81
SLOW_SCENARIOS = {"linear", "linear-multisine", "gentle-linear", "gentle-multisine", "parking"}
"""The calibration drives (100 s of driving and more each) and parking (40 s to simulate:
the tyres are stiff at 2 m/s)."""


def _load(scenario_files, name: str) -> tuple[dict[str, np.ndarray], dict]:
    files = scenario_files(name)
    return read_truth_csv(files.truth), json.loads(files.sidecar.read_text())


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.slow) if n in SLOW_SCENARIOS else n
        for n in SCENARIOS
        if n not in ("rollover", "fast-rollover")
    ],
)
def test_no_lift_off_except_in_rollover(scenario_files, name: str) -> None:
    truth, side = _load(scenario_files, name)
    assert side["ended"] == "duration" and not side["ended_at_lift_off"]
    assert side["lift_off_t_s"] is None
    assert not truth["wheel_lift"].any()
    assert min(truth[k].min() for k in ("fz_fl", "fz_fr", "fz_rl", "fz_rr")) > 50.0


def test_the_fast_rollover_lifts_within_a_quarter_second_of_the_steering(scenario_files) -> None:
    truth, side = _load(scenario_files, "fast-rollover")
    assert side["ended"] == "lift-off"
    start = steer_start(truth, side["lift_off_t_s"])
    assert start == pytest.approx(2.0, abs=0.011)
    assert 0.1 < side["lift_off_t_s"] - start <= 0.25
    # the first steer lifts it: the steering has not reversed
    assert np.all(truth["delta_f"][truth["t"] <= side["lift_off_t_s"]] >= 0)


def test_rollover_ends_at_lift_off_and_says_so(scenario_files) -> None:
    truth, side = _load(scenario_files, "rollover")
    assert side["ended"] == "lift-off" and side["ended_at_lift_off"]
    lift = side["lift_off_t_s"]
    assert truth["t"][-1] == pytest.approx(lift + 0.1, abs=0.011)
    first = truth["t"][np.argmax(truth["wheel_lift"] > 0)]
    assert first == pytest.approx(lift, abs=0.011)
    # it lifts on the counter-steer, the inner (left, in a right turn) wheels
    at_lift = truth["t"] >= lift
    assert np.all(truth["delta_f"][at_lift] < 0)
    assert truth["phi"][at_lift][0] < 0


@pytest.mark.slow
def test_linear_multisine_is_a_broadband_linear_drive_over_the_speed_range(
    scenario_files,
) -> None:
    truth, side = _load(scenario_files, "linear-multisine")
    assert side["duration_s"] == pytest.approx(120.0)
    assert 7.5 < truth["vx"].min() < 9.0 and 29.0 < truth["vx"].max() < 31.0
    assert 0.3 * G < np.abs(truth["ay"]).max() < 0.5 * G  # calibrate's linear range
    # broadband: a tenth of the steering's power at least below 0.2 Hz and above 0.6 Hz
    spectrum = np.abs(np.fft.rfft(truth["delta_f"])) ** 2
    f = np.fft.rfftfreq(len(truth["delta_f"]), 0.01)
    for band in (f < 0.2, f > 0.6):
        assert spectrum[band].sum() > 0.1 * spectrum.sum()


def test_fishhook_spins_out(scenario_files) -> None:
    truth, side = _load(scenario_files, "fishhook")
    assert truth["ay"].max() > 5.0 and truth["ay"].min() < -5.0
    assert np.max(np.abs(truth["vy"])) > 4.0  # m/s: the rear lets go
    assert truth["vx"][-1] < 0.8 * truth["vx"][0]
    assert side["plant"]["friction_scale"] == pytest.approx(0.65)


def test_sine_dwell_holds_the_second_peak(scenario_files) -> None:
    truth, _side = _load(scenario_files, "sine-dwell")
    d = truth["delta_f"]
    low = np.isclose(d, d.min(), atol=1e-6)
    assert np.sum(low) * 0.01 == pytest.approx(0.5, abs=0.03)  # 500 ms dwell
    assert d.max() == pytest.approx(-d.min(), rel=1e-3)


def test_dlc_goes_both_ways_and_returns_straight(scenario_files) -> None:
    truth, _side = _load(scenario_files, "dlc")
    assert truth["ay"].max() > 3.0 and truth["ay"].min() < -3.0
    assert abs(truth["r"][-1]) < 0.01 and abs(truth["phi"][-1]) < 1e-3


def test_j_turn_reaches_the_friction_limit(scenario_files) -> None:
    truth, side = _load(scenario_files, "j-turn")
    assert 0.55 * G < truth["ay"].max() < 0.8 * G
    assert side["manoeuvre"]["friction_scale"] == pytest.approx(0.65)


def test_straight_is_quiet(scenario_files) -> None:
    truth, _side = _load(scenario_files, "straight")
    assert np.max(np.abs(truth["phi"])) < np.radians(0.05)
    assert np.max(np.abs(truth["ay"])) < 0.05


def test_cli_list(capsys) -> None:
    assert main(["simulate", "--list"]) == 0
    out = capsys.readouterr().out
    assert [line.split()[0] for line in out.splitlines()] == list(SCENARIOS)


def test_cli_writes_log_truth_and_sidecar(tmp_path, capsys) -> None:
    args = ["simulate", "rollover", "-o", str(tmp_path), "--format", "blf", "--seed", "3"]
    assert main([*args, "--no-roll-rate", "--vehicle", "3"]) == 0
    side = json.loads((tmp_path / "rollover.json").read_text())
    assert side["seed"] == 3 and side["format"] == "blf" and side["ended_at_lift_off"]
    assert side["sensors"]["roll_rate"] is False
    assert side["vehicle"]["commonroad_parameter_set"] == 3
    frames = list(can.LogReader(str(tmp_path / "rollover.blf")))
    assert len(frames) > 100 and 0x131 not in {f.arbitration_id for f in frames}
    assert (tmp_path / "rollover.truth.csv").stat().st_size > 0
    assert "rollover.blf" in capsys.readouterr().out


def test_cli_unknown_scenario(tmp_path, capsys) -> None:
    assert main(["simulate", "nope", "-o", str(tmp_path)]) == 2
    assert "known:" in capsys.readouterr().err


def test_a_kept_run_is_read_back_whole_and_not_simulated_again(tmp_path, monkeypatch) -> None:
    from dataclasses import fields

    from rollcan.sim import scenarios
    from rollcan.sim.plant import Load
    from rollcan.sim.truth import Truth

    first = scenarios.run_scenario("fast-rollover", cache=tmp_path)
    assert len(list(tmp_path.glob("fast-rollover-3-*.npz"))) == 1

    def no_simulation(*_args, **_kwargs):
        raise AssertionError("simulated again")

    monkeypatch.setattr(scenarios, "simulate", no_simulation)
    again = scenarios.run_scenario("fast-rollover", cache=tmp_path)
    for f in fields(Truth):
        a, b = getattr(first.truth, f.name), getattr(again.truth, f.name)
        assert a.dtype == b.dtype and np.array_equal(a, b), f.name
    assert (again.ended, again.lift_off_t) == (first.ended, first.lift_off_t)
    assert first.lift_off_t is not None
    # another vehicle or a load is another run
    with pytest.raises(AssertionError, match="simulated again"):
        scenarios.run_scenario("fast-rollover", vehicle=1, cache=tmp_path)
    with pytest.raises(AssertionError, match="simulated again"):
        scenarios.run_scenario("fast-rollover", load=Load.on_roof(3, 100.0, 0.2), cache=tmp_path)
