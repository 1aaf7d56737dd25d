"""Every number of [estimator] has a lower and an upper bound with a physical reason
(rollcan.estimation.config.BOUNDS): beyond either, check-config and replay refuse it in one
line with the reason; at either, a replay of a real drive gives finite estimates.

Beyond the bounds these once passed check-config and failed the replay: sigma_ay = 1e300
(OverflowError), adapt_bandwidth = 1e308 (NaN in a Lyapunov solve) and 1e-300 (a
singular matrix), speed_filter_hz = 1e300 (NaN rows, exit status 0).
"""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from dataclasses import fields, replace
from pathlib import Path

import pytest

from rollcan.cli import main
from rollcan.estimation import EstimatorConfig
from rollcan.estimation.config import BOUNDS
from rollcan.gateway.config import default_config
from rollcan.offline.replay import replay
from rollcan.vehicle import ConfigError

ROOT = Path(__file__).parents[2]
NUMBERS = [f.name for f in fields(EstimatorConfig) if f.type not in ("bool", "str")]
ONCE_ACCEPTED = [
    ("sigma_ay", "1e300"),
    ("adapt_bandwidth", "1e308"),
    ("adapt_bandwidth", "1e-300"),
    ("speed_filter_hz", "1e300"),
]


@pytest.fixture(scope="module")
def drive(scenario_files) -> Path:
    """A double lane change (about 8 s: excited roll, a_y up to 0.5 g): the adaptation,
    E5 and E6 all work on it."""
    return scenario_files("dlc").log


def test_every_number_has_bounds_that_hold_its_default() -> None:
    assert sorted(BOUNDS) == sorted(NUMBERS)
    defaults = EstimatorConfig()
    for name in NUMBERS:
        bound = BOUNDS[name]
        assert 0.0 <= bound.lo < bound.hi < math.inf, name
        assert len(bound.reason) > 20, name
        value = getattr(defaults, name)
        assert value is None or bound.lo <= value <= bound.hi, (name, value)


@pytest.mark.parametrize("name", NUMBERS)
def test_beyond_either_bound_is_refused_with_the_reason(name) -> None:
    bound = BOUNDS[name]
    below = [-1e-300] if bound.lo == 0 else [bound.lo * (1 - 1e-9), bound.lo / 1e300]
    for value in [*below, bound.hi * (1 + 1e-9), bound.hi * 1e300, 1e308]:
        with pytest.raises(ConfigError) as info:
            EstimatorConfig(**{name: value})
        text = str(info.value)
        assert text.startswith(f"{name} = {value!r}: must be in [{bound.lo:g}, {bound.hi:g}]")
        assert bound.reason in text


@pytest.mark.parametrize(("name", "value"), ONCE_ACCEPTED)
def test_check_config_and_replay_refuse_them_in_one_line(tmp_path, capsys, name, value) -> None:
    config = tmp_path / "gw.toml"
    config.write_text(f"[estimator]\n{name} = {value}\n")
    assert main(["check-config", str(config)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    expected = f"{config}: [estimator]: {name} = {float(value)!r}: must be in ["
    assert err.startswith(f"error: {expected}")
    assert BOUNDS[name].reason in err


@pytest.mark.parametrize(("name", "value"), ONCE_ACCEPTED)
def test_replay_refuses_them_before_writing(tmp_path, drive, name, value) -> None:
    config = tmp_path / "gw.toml"
    config.write_text(f"[estimator]\n{name} = {value}\n")
    out = tmp_path / "out"
    command = ["replay", str(drive), "--config", str(config), "-o", str(out)]
    proc = subprocess.run(
        [sys.executable, "-m", "rollcan", *command],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert f"{name} = {float(value)!r}: must be in [" in proc.stderr
    assert BOUNDS[name].reason in proc.stderr
    assert not (out / "estimates.csv").exists()


def _ends() -> list[tuple[str, float]]:
    """(field, value) at every bound a config can hold by itself (an end that breaks a
    rule between fields with the other defaults, ltr_caution = 1, is refused by it)."""
    ends = []
    for name in NUMBERS:
        for value in (BOUNDS[name].lo, BOUNDS[name].hi):
            try:
                EstimatorConfig(**{name: value})
            except ConfigError as exc:
                assert "must hold" in str(exc) or "at least vx_quantum" in str(exc), exc
                continue
            ends.append((name, value))
    return ends


@pytest.mark.slow  # about a hundred replays of an 8 s drive
def test_a_replay_at_every_bound_gives_finite_estimates(tmp_path, drive) -> None:
    base = default_config()
    ends = _ends()
    assert len(ends) >= 2 * len(NUMBERS) - 8
    bad = []
    for name, value in ends:
        config = replace(base, estimator=replace(base.estimator, **{name: value}))
        out = tmp_path / f"{name}-{value:g}"
        try:
            replay(drive, out, config, progress=None)
        except Exception as exc:  # collected, then reported together
            bad.append((name, value, f"{type(exc).__name__}: {exc}"))
            continue
        with open(out / "estimates.csv", newline="") as f:
            for row in csv.DictReader(f):
                numbers = [v for v in row.values() if v[:1].isdigit() or v[:1] in "-ni"]
                if not all(math.isfinite(float(v)) for v in numbers):
                    bad.append((name, value, f"not finite at t = {row['t']}"))
                    break
    assert not bad, "\n".join(map(str, bad))
