"""Shared helpers of the friction fits: dataset columns, rig values, speed windows, weighted LS.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dhcvt.ident.encoder import counts_to_angle_rad
from dhcvt.ident.errors import DatasetError


def _column(ds: Any, name: str) -> np.ndarray:
    if name not in ds.data.columns:
        raise DatasetError(
            f"{ds.path}: column {name!r} missing; expected it in a {ds.experiment!r} dataset "
            f"(columns: {list(ds.data.columns)[:12]}...)"
        )
    return ds.data[name].to_numpy()


def _angle(ds: Any, encoder: str) -> np.ndarray:
    return counts_to_angle_rad(_column(ds, f"{encoder}_counts"), ds.counts_per_rev(encoder), ds.counter_bits(encoder))


def _contiguous(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges where mask is True."""
    m = np.concatenate(([False], mask.astype(bool), [False]))
    d = np.diff(m.astype(int))
    return list(zip(np.nonzero(d == 1)[0].tolist(), np.nonzero(d == -1)[0].tolist(), strict=True))


def _wls(X: np.ndarray, y: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, float]:
    """WLS with covariance inflated by the Birge ratio; returns θ, cov, dof, residual RMS."""
    w = 1.0 / np.maximum(sigma, 1e-300)
    Xw, yw = X * w[:, None], y * w
    theta, *_ = np.linalg.lstsq(Xw, yw, rcond=None)
    cov = np.linalg.pinv(Xw.T @ Xw)
    r = y - X @ theta
    dof = X.shape[0] - X.shape[1]
    if dof > 0:
        chi2_red = float(((r * w) ** 2).sum()) / dof
        cov = cov * max(chi2_red, 1.0)
    return theta, cov, dof, float(np.sqrt(np.mean(r * r)))


def _t95(dof: int) -> float:
    from scipy.stats import t as student_t

    return float(student_t.ppf(0.975, dof)) if dof > 0 else 1.959963984540054


