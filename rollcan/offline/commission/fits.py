"""Least-squares fits with the evidence a finding quotes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rollcan.offline.commission.grid import STEP


@dataclass(frozen=True)
class Fit:
    """y = sum(coef_i x_i) over `n` grid steps (`seconds` of the drive, `share` of it).

    se: standard errors of coef (from the residuals, inflated for the smoothing's
    correlated samples: `EFFECTIVE` steps per independent one); corr: correlation of y with
    the fit; spread: standard deviation of the first regressor (its excitation).
    """

    coef: tuple[float, ...]
    se: tuple[float, ...]
    corr: float
    n: int
    seconds: float
    share: float
    spread: float
    rms_residual: float

    def evidence(self, names: tuple[str, ...]) -> dict[str, float]:
        """The fit's figures by name, for a finding."""
        out: dict[str, float] = {}
        for name, c, s in zip(names, self.coef, self.se, strict=True):
            out[name] = c
            out[f"{name}_se"] = s
        out.update(
            corr=self.corr, seconds=self.seconds, share=self.share, rms_residual=self.rms_residual
        )
        return out


EFFECTIVE = 20
"""Grid steps per independent sample after smoothing (0.2 s at 0.01 s)."""


def fit(y: np.ndarray, xs: list[np.ndarray], mask: np.ndarray, total: int) -> Fit | None:
    """Least squares of y on the columns xs over `mask` (NaNs dropped); None if under
    3 independent samples per coefficient are left. `total`: the drive's grid steps."""
    mask = mask & np.isfinite(y)
    for x in xs:
        mask = mask & np.isfinite(x)
    n = int(np.count_nonzero(mask))
    k = len(xs)
    if n < 3 * k * EFFECTIVE:
        return None
    a = np.column_stack([x[mask] for x in xs])
    b = y[mask]
    coef, *_ = np.linalg.lstsq(a, b, rcond=None)
    resid = b - a @ coef
    dof = max(n / EFFECTIVE - k, 1.0)
    sigma2 = float(resid @ resid) / n * (n / EFFECTIVE) / dof
    try:
        cov = np.linalg.inv(a.T @ a / EFFECTIVE) * sigma2
        se = tuple(float(np.sqrt(max(v, 0.0))) for v in np.diag(cov))
    except np.linalg.LinAlgError:
        se = tuple(float("inf") for _ in xs)
    model = a @ coef
    corr = float(np.corrcoef(b, model)[0, 1]) if np.std(model) > 0 and np.std(b) > 0 else 0.0
    return Fit(
        coef=tuple(float(c) for c in coef),
        se=se,
        corr=corr,
        n=n,
        seconds=n * STEP,
        share=n / max(total, 1),
        spread=float(np.std(a[:, 0])),
        rms_residual=float(np.sqrt(np.mean(resid**2))),
    )
