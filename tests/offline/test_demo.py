"""`rollcan demo`: simulator -> virtual bus in real time -> daemon -> listener, vs truth."""

import io

from rollcan.offline.demo import run_demo


def test_demo_runs_the_daemon_live_and_matches_the_offline_replay(tmp_path):
    out = io.StringIO()
    figures = run_demo(tmp_path, "fishhook", speed=1.0, stream=out)
    text = out.getvalue()
    assert "roll" in text and "warning" in text
    evaluation = figures["evaluation"]
    steps_in_log = evaluation.duration * 100
    # The live loop ran for the whole log (a few steps may be lost to start-up).
    assert figures["samples"] >= 0.9 * steps_in_log
    # Live and replay run the same step: the live primary roll error is the replay's,
    # up to scheduling (frames arrive a little before or after a step live).
    offline = evaluation.figure("phi").rms
    assert abs(figures["roll_rms_deg"] - offline) < 0.25 * offline + 0.05
    assert (tmp_path / "fishhook.png").stat().st_size > 10_000
    assert "| roll (deg) | E2_phi |" in text
