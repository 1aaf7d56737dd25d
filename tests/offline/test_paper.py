"""The whole study on the reference simulator: calibrate, replay, evaluate, check.

Runs `scripts/reproduce-paper`'s library call into a temporary folder (about a minute):
the paper's six findings and the accuracy and warning targets that rollcan meets must
keep holding on figures this test computes from the simulator's truth.
"""

import pytest

from rollcan.offline.paper import findings, reproduce, targets


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    return reproduce(out / "logs", out / "docs", log=lambda _text: None), out


def test_the_papers_six_findings_hold(study):
    result, _ = study
    checked = findings(result["rows"])
    assert len(checked) == 6
    failing = [(claim, why) for claim, holds, why in checked if not holds]
    assert not failing


@pytest.mark.parametrize(
    "target",
    [
        "linear, gyro: primary roll (E5) RMS <= 0.06 deg",
        "linear, gyro: roll rate (E5) RMS <= 0.2 deg/s",
        "linear, gyro: v_y (E6) RMS <= 0.03 m/s",
        "linear: E1 yaw rate RMS within 5 % of its peak",
        "linear, no gyro: roll (E5) RMS <= 0.08 deg",
        "fishhook, gyro: roll (E5) RMS <= 0.12 deg",
        "fishhook, gyro: v_y (E6) RMS <= 1.0 m/s",
        "fishhook, gyro: E5 roll beats the paper's best",
        "fishhook, gyro: E6 v_y beats the paper's best",
        "rollover, gyro: WARNING or higher before the first wheel lift",
        "rollover, no gyro: WARNING or higher before the first wheel lift",
        "linear, gyro: nothing above NONE",
        "straight, gyro: nothing above NONE",
        "straight, no gyro: nothing above NONE",
    ],
)
def test_targets_met_on_the_reference_simulator(study, target):
    result, _ = study
    met = {name: (ok, figure) for name, ok, figure in targets(result["rows"])}
    ok, figure = met[target]
    assert ok, figure


def test_results_page_and_calibrated_vehicle_are_written(study):
    _, out = study
    text = (out / "docs" / "results.md").read_text()
    assert "## Headline" in text and "## The paper's findings" in text
    assert (out / "docs" / "figures" / "fishhook.png").stat().st_size > 10_000
    assert "[vehicle.roll]" in (out / "docs" / "calibrated-vehicle.toml").read_text()
