"""A value held to a DBC signal's range, as every encoder of rollcan clips; the range a
decoded value is checked against."""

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


def decoded_range(signal: Signal) -> tuple[float | None, float | None]:
    """The DBC [minimum, maximum] a decoded value of `signal` is checked against (None: no
    bound), widened by half a scale step for a signal of integer raws.

    A DBC writes its bounds in decimal and a decoder computes raw * scale + offset in
    binary: raw 32767 at scale 0.1 is 3276.7000000000003, above the 3276.7 the DBC
    gives, and the largest raw would be taken for one beyond it. Raws are a whole scale
    step apart, so half a step takes in the bound's own raw and no raw beyond it. IEEE
    float signals are checked against the bounds as written.
    """
    lo, hi = signal.minimum, signal.maximum
    if signal.is_float:
        return lo, hi
    half = abs(signal.conversion.scale) / 2
    return (None if lo is None else lo - half), (None if hi is None else hi + half)
