"""The accuracy study on three vehicles: every figure computed here from the simulator's
truth, every target asserted (the ones rollcan misses are pinned at their measured figure,
so they cannot get worse unnoticed, and listed in docs/results.md)."""

from __future__ import annotations

import math

import pytest

from rollcan.studies.accuracy import SCENARIOS, VEHICLES, run_study
from rollcan.studies.accuracy_checks import findings, regressions, targets
from rollcan.studies.accuracy_report import results_markdown, write_results
from rollcan.vehicle import load_vehicle

pytestmark = pytest.mark.slow

MISSED = {
    # (vehicle, target): the figure measured when it was pinned (RMS in deg or deg/s, a
    # ratio, or s of warning lead).
    # Roll beyond 0.7 g on the small cars: the linear 1-DOF model, calibrated to 0.4 g,
    # reads a sustained limit turn's roll 1.5-2 % low, and with the gyro's bias held in
    # the turn-in (e5_bias_hold) E5 follows the model there. A gain-error state was tried
    # and dropped (docs/paper.md).
    (1, "fishhook, calibrated, gyro: roll <= 0.1 deg"): 0.110,
    (1, "j-turn, calibrated, gyro: roll <= 0.1 deg"): 0.112,
    (2, "fishhook (spin-out), calibrated, gyro: roll <= 0.1 deg"): 0.107,
    (2, "j-turn, calibrated, gyro: roll <= 0.1 deg"): 0.101,
    # The double lane change and sine with dwell without a roll gyro: the open-loop model's
    # phase in the quick reversals (E5 without the gyro is the 1-DOF model with its bias
    # removed); the ratios grew when the gyro's figures fell (0.047 -> 0.040 deg on the
    # Escort's dlc, 0.043 -> 0.037 on the BMW's, 0.040 -> 0.028 on the Vanagon's sine).
    (1, "dlc, calibrated: roll without gyro <= 1.5x with"): 1.78,
    (2, "dlc, calibrated: roll without gyro <= 1.5x with"): 1.91,
    (3, "sine-dwell, calibrated: roll without gyro <= 1.5x with"): 1.68,
    # The BMW 320i's rollover: its first turn peaks at a true LTR of 0.79, just under
    # WARNING's 0.8. With the gyro and the calibrated vehicle the estimate reaches 0.80
    # there (WARNING 0.80 s before the lift at 1.61 s); otherwise the WARNING comes in the
    # counter-steer, 0.26-0.28 s before it. The LTR error is mostly in the last 0.3 s
    # before the run ends (0.10 RMS there, 0.035 before), where the tyres leave the
    # linear range; the rollover log has only 0.7 s after the skipped first second.
    # With the gyro and the calibrated vehicle 0.054 (0.048 before the bias hold: the
    # bias then drifted 0.49 -> 0.05 deg/s through the run and happened to offset the
    # model's error near lift).
    (2, "calibrated, gyro: LTR RMS <= 0.05 in every scenario"): 0.054,
    (2, "calibrated, no gyro: LTR RMS <= 0.05 in every scenario"): 0.062,
    (2, "calibrated, production: LTR RMS <= 0.05 in every scenario"): 0.062,
    (2, "data sheet, gyro: LTR RMS <= 0.05 in every scenario"): 0.056,
    (2, "data sheet, no gyro: LTR RMS <= 0.05 in every scenario"): 0.067,
    (2, "data sheet, production: LTR RMS <= 0.05 in every scenario"): 0.067,
    # ... and so its WARNING comes 0.52-0.54 s after the counter-steer that lifts it starts
    # (0.26-0.28 s before the lift): the rise of a_y is predicted only while a_y,m grows
    # away from zero, and it is still falling from the first turn while the driver
    # counter-steers. Its CRITICAL comes at the lift or not before the run ends; the
    # Vanagon's 0.07-0.08 s after it.
    **{
        (2, f"rollover, {f}, {s}: WARNING <= 0.1 s after the steering that lifts starts"): x
        for f, s, x in (
            ("calibrated", "no gyro", 0.53),
            ("calibrated", "production", 0.53),
            ("data sheet", "gyro", 0.52),
            ("data sheet", "no gyro", 0.54),
            ("data sheet", "production", 0.54),
        )
    },
    **{
        (2, f"rollover, {f}, {s}: CRITICAL before the first wheel lift"): -math.inf
        for f in ("calibrated", "data sheet")
        for s in ("gyro", "no gyro", "production")
    },
    **{
        (3, f"rollover, {f}, {s}: CRITICAL before the first wheel lift"): x
        for f, s, x in (
            ("calibrated", "gyro", -0.08),
            ("calibrated", "no gyro", -0.08),
            ("calibrated", "production", -0.07),
            ("data sheet", "gyro", -0.08),
            ("data sheet", "no gyro", -0.07),
            ("data sheet", "production", -0.07),
        )
    },
    # The fast rollover on the BMW 320i: WARNING 0.11 s after the steering starts (lift at
    # 0.25 s), with the data sheet.
    **{
        (2, f"fast-rollover, {f}, {s}: WARNING <= 0.1 s after the steering that lifts starts"): 0.11
        for f, s in (
            ("data sheet", "gyro"),
            ("data sheet", "no gyro"),
            ("data sheet", "production"),
        )
    },
    # The Vanagon's LTR just before the fast rollover's lift, with the gyro and the
    # calibrated vehicle.
    (3, "calibrated, gyro: LTR RMS <= 0.05 in every scenario"): 0.054,
    # Levels without cause, by the judge of every study (the level's own threshold within
    # +/-0.2 s, or a lift within 0.5 s): the Ford Escort's fishhook peaks at a true |LTR|
    # of 0.76-0.79 within 0.2 s of a WARNING entered at an index of 0.80-0.81: a
    # knife-edge inside the LTR's 0.03 error.
    (1, "calibrated, gyro: no level without cause (by the true LTR) in any scenario"): 1,
    (1, "calibrated, no gyro: no level without cause (by the true LTR) in any scenario"): 1,
    (1, "calibrated, production: no level without cause (by the true LTR) in any scenario"): 1,
    (1, "data sheet, gyro: no level without cause (by the true LTR) in any scenario"): 1,
    (1, "data sheet, no gyro: no level without cause (by the true LTR) in any scenario"): 1,
    (1, "data sheet, production: no level without cause (by the true LTR) in any scenario"): 1,
    # The same LTR error near lift-off on the van without a gyro (0.07 RMS in the last
    # 0.3 s, 0.033 before).
    (3, "data sheet, no gyro: LTR RMS <= 0.05 in every scenario"): 0.055,
    (3, "data sheet, production: LTR RMS <= 0.05 in every scenario"): 0.056,
}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    return run_study(tmp_path_factory.mktemp("study"), log=lambda _text: None)


def test_every_target_is_met_or_pinned_at_its_measured_figure(study):
    checked = targets(study)
    assert {t.vehicle for t in checked} == set(VEHICLES)
    assert not regressions(checked, MISSED)  # a pinned miss may get at most 10 % worse


def test_the_papers_six_findings_hold(study):
    checked = findings(study)
    assert len(checked) == 6
    assert not [(claim, why) for claim, holds, why in checked if not holds]


def test_calibration_accepts_the_multisine_drive_on_every_vehicle(study):
    for vehicle in VEHICLES:
        report = study.calibration_reports[vehicle]
        assert "roll gain K" in report
        calibrated = study.vehicles[(vehicle, "calibrated")]
        assert calibrated.roll is not None
        assert calibrated != study.vehicles[(vehicle, "data sheet")]


def test_the_shipped_calibrated_vehicles_are_what_the_study_calibrates(study, tmp_path):
    """rollcan/data/vehicles/*.calibrated.toml (the demo's vehicle among them) come from
    this study: regenerated here, they agree with the shipped ones."""
    from rollcan.resources import package_data

    for path in write_results(study, tmp_path / "docs", tmp_path / "vehicles"):
        assert path.stat().st_size > 0
        if path.suffix == ".toml":
            shipped = load_vehicle(package_data() / "vehicles" / path.name)
            fresh = load_vehicle(path)
            assert shipped.roll.d_r1 == pytest.approx(fresh.roll.d_r1, rel=1e-6)
            assert shipped.roll.c_r2 == pytest.approx(fresh.roll.c_r2, rel=1e-6)
            assert shipped.C_f == pytest.approx(fresh.C_f, rel=1e-6)
    text = (tmp_path / "docs" / "results.md").read_text()
    assert text == results_markdown(study)
    for name in ("## Headline", "## Targets", "## The paper's findings"):
        assert name in text
    for scenario in SCENARIOS:
        assert (tmp_path / "docs" / "figures" / f"{scenario}.png").stat().st_size > 10_000
