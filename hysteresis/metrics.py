"""Fit diagnostics of a hysteresis model: RMSE, max error, fit percent."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from dhcvt.hysteresis.errors import InvalidParameterError

__all__ = ["FitMetrics", "fit_metrics"]


@dataclass(frozen=True)
class FitMetrics:
    """Agreement between a measured and a predicted output.

    Attributes
    ----------
    rmse : float
        Root-mean-square error, output units.
    max_abs_error : float
        Largest absolute error, output units.
    fit_percent : float
        ``100 (1 - ||y - y_hat|| / ||y - mean(y)||)``, as MATLAB's ``compare`` (100 is perfect,
        can be negative).
    output_span : float
        ``max(y) - min(y)``, output units.
    rmse_percent_of_span, max_abs_error_percent_of_span : float
        The two errors as percent of the output span.
    n_samples : int
        Number of samples compared.
    """

    rmse: float
    max_abs_error: float
    fit_percent: float
    output_span: float
    rmse_percent_of_span: float
    max_abs_error_percent_of_span: float
    n_samples: int

    def __post_init__(self) -> None:
        for name in ("rmse", "max_abs_error", "output_span", "rmse_percent_of_span", "max_abs_error_percent_of_span"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise InvalidParameterError(f"FitMetrics.{name}: expected a finite value >= 0, got {value!r}")
        if not math.isfinite(self.fit_percent):
            raise InvalidParameterError(f"FitMetrics.fit_percent: expected a finite value, got {self.fit_percent!r}")
        if int(self.n_samples) != self.n_samples or self.n_samples < 1:
            raise InvalidParameterError(f"FitMetrics.n_samples: expected an integer >= 1, got {self.n_samples!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form (JSON-ready)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FitMetrics:
        """Inverse of :meth:`to_dict`; unknown or missing keys raise ``TypeError``."""
        return cls(**data)


def fit_metrics(y: np.ndarray, y_pred: np.ndarray) -> FitMetrics:
    """Compare a measured output ``y`` with a prediction ``y_pred`` (both shape (n_samples,)).

    Examples
    --------
    >>> m = fit_metrics([0.0, 1.0, 2.0], [0.0, 1.0, 2.5])
    >>> round(m.max_abs_error, 12), round(m.max_abs_error_percent_of_span, 9)
    (0.5, 25.0)
    """
    y_arr = np.asarray(y, dtype=float).ravel()
    p_arr = np.asarray(y_pred, dtype=float).ravel()
    if y_arr.shape != p_arr.shape or y_arr.size == 0:
        raise InvalidParameterError(
            f"y and y_pred: expected equal non-empty shapes, got {y_arr.shape} and {p_arr.shape}"
        )
    err = y_arr - p_arr
    rmse = float(np.sqrt(np.mean(err**2)))
    max_abs = float(np.max(np.abs(err)))
    span = float(np.ptp(y_arr))
    denom = float(np.linalg.norm(y_arr - y_arr.mean()))
    fit_pct = 100.0 * (1.0 - float(np.linalg.norm(err)) / denom) if denom > 0 else (100.0 if max_abs == 0 else -math.inf)
    if not math.isfinite(fit_pct):
        fit_pct = -1e300
    scale = 100.0 / span if span > 0 else 0.0
    return FitMetrics(
        rmse=rmse,
        max_abs_error=max_abs,
        fit_percent=fit_pct,
        output_span=span,
        rmse_percent_of_span=rmse * scale,
        max_abs_error_percent_of_span=max_abs * scale,
        n_samples=int(y_arr.size),
    )
