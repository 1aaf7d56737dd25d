"""`rollcan demo`: simulator -> virtual bus in real time -> daemon -> listener, vs truth."""

import io

import pytest

from rollcan.estimation import EstimatorConfig
from rollcan.offline.demo import levels_line, run_demo


@pytest.mark.slow  # the fishhook in real time
def test_demo_runs_the_daemon_live_and_matches_the_offline_replay(tmp_path, monkeypatch):
    (tmp_path / "run").mkdir(mode=0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "run"))
    out = io.StringIO()
    figures = run_demo(tmp_path, "fishhook", stream=out)
    text = out.getvalue()
    # Its daemon leaves the user's stats file (a running `rollcan run`'s) alone.
    assert not (tmp_path / "run" / "rollcan").exists()
    assert "(the first 1 s left out)" in text  # live and offline alike
    assert "roll" in text and "warning" in text
    evaluation = figures["evaluation"]
    steps_in_log = evaluation.duration * 100
    # The live loop ran through the log (on a loaded machine it skips late deadlines).
    assert figures["samples"] >= 0.5 * steps_in_log
    # Live and replay run the same step: the live primary roll error is close to the
    # replay's; frames that arrive just before or after a step live make the difference.
    offline = evaluation.figure("phi")
    assert figures["roll_rms_deg"] < 2 * offline.rms + 0.1
    assert figures["roll_rms_deg"] < 0.3 * offline.truth_peak
    assert (tmp_path / "fishhook.png").stat().st_size > 10_000
    assert "| roll (deg) | E2_phi |" in text


@pytest.mark.slow  # two fishhooks played in real time
def test_demo_runs_on_the_calibrated_vehicle_by_default_and_says_so(tmp_path):
    out = io.StringIO()
    figures = run_demo(tmp_path / "calibrated", "fishhook", stream=out)
    text = out.getvalue()
    assert "calibrated by rollcan calibrate" in text
    evaluation = figures["evaluation"]
    assert evaluation.figure("phi").rms <= 0.10  # the fishhook target, calibrated vehicle
    assert evaluation.warning.false_warnings == 0
    assert evaluation.ltr.rms <= 0.05
    nominal = io.StringIO()
    figures = run_demo(tmp_path / "nominal", "fishhook", stream=nominal, vehicle="nominal")
    assert "from its data sheet, uncalibrated" in nominal.getvalue()
    assert figures["evaluation"].figure("phi").rms > evaluation.figure("phi").rms


def test_a_level_that_differs_live_and_offline_is_explained_by_its_threshold():
    config = EstimatorConfig()
    same = levels_line(2, 0.91, 2, 0.905, config)
    assert same.startswith("highest level: WARNING live and offline alike")
    differ = levels_line(3, 0.952, 2, 0.947, config)
    assert "CRITICAL live, WARNING offline" in differ
    assert f"CRITICAL's threshold {config.ltr_critical:g}" in differ
    assert "live 0.952, offline 0.947" in differ and "knife-edge" in differ
