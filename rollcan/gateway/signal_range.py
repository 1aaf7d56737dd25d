"""A value held to a DBC signal's range, as every encoder of rollcan clips."""

from __future__ import annotations

from cantools.database.can import Signal


def clip(value: float, lo: float | None, hi: float | None) -> float:
    """`value` held to [lo, hi]; a bound that is None is no bound. NaN passes unchanged."""
    if lo is not None and value < lo:
        return lo
    if hi is not None and value > hi:
        return hi
    return value


def clip_to_signal(signal: Signal, value: float) -> float:
    """`value` held to the signal's DBC range [minimum, maximum]."""
    return clip(value, signal.minimum, signal.maximum)


def dbc_range(signal: Signal) -> tuple[float, float]:
    """The signal's DBC [minimum, maximum]; ValueError if the DBC gives no range."""
    lo, hi = signal.minimum, signal.maximum
    if lo is None or hi is None:
        raise ValueError(f"{signal.name}: no DBC range")
    return lo, hi
