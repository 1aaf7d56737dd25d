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
    # The live loop ran through the log (on a loaded machine it skips late deadlines).
    assert figures["samples"] >= 0.5 * steps_in_log
    # Live and replay run the same step: the live primary roll error is close to the
    # replay's; frames that arrive just before or after a step live make the difference.
    offline = evaluation.figure("phi")
    assert figures["roll_rms_deg"] < 2 * offline.rms + 0.1
    assert figures["roll_rms_deg"] < 0.3 * offline.truth_peak
    assert (tmp_path / "fishhook.png").stat().st_size > 10_000
    assert "| roll (deg) | E2_phi |" in text
