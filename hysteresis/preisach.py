"""Estimator of the discrete Preisach model with Krasnosel'skii-Pokrovskii kernels.

Model and limits: :mod:`hysteresis.preisach_parameters`. The output is linear in the kernel
weights, so the fit is non-negative least squares (Tan, Venkataraman & Krishnaprasad, "Control
of hysteresis: theory and experimental results", SPIE 4326, 2001, identify a discrete Preisach
density by constrained least squares): every density cell :math:`\\mu_{ij} \\ge 0` and the linear
weight :math:`w_0 \\ge` ``min_slope`` > 0, solved by Lawson-Hanson NNLS on the normal equations
that the classical PI fit also uses (offset eliminated first). Those bounds make the fitted next-step map strictly increasing
(slope >= ``min_slope``), so the exact bracketing inverse
(:class:`~hysteresis.inverse.BracketingInverse`) is the compensator, and the C export of the
package applies unchanged (the kernels are play channels).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .errors import InvalidParameterError
from .inverse import BracketingInverse
from .models import _nonneg_solve, _PIEstimator
from .preisach_parameters import KPParameters

__all__ = ["KrasnoselskiiPokrovskii"]


class KrasnoselskiiPokrovskii(_PIEstimator):
    """Discrete Preisach model of KP kernels on an N x N grid of the Preisach triangle.

    Parameters
    ----------
    n_levels : int
        N, cells per axis over the fit input range (>= 1): N(N+1)/2 kernels, the state and the
        per-step cost grow as N².
    input_range : (float, float), optional
        Range the triangle covers (input units); default the fit input range.
    min_slope : float, optional
        Lower bound of the linear weight (next-step slope), output units per input unit
        (> 0; default ``1e-3 * span(y) / span(u)``).
    check : {'raise', 'warn', 'ignore'}
        As for :class:`~hysteresis.PrandtlIshlinskii`.
    ridge : float
        Relative Tikhonov term on the normal equations: kernels the data never excite get
        (near) zero weight instead of an arbitrary one.

    Attributes
    ----------
    parameters_ : KPParameters
    density_ : ndarray, shape (N, N)
        Discrete Preisach density (output units per cell), :meth:`KPParameters.density`.
    input_range_, fit_metrics_, final_state_, representability_
        As for :class:`~hysteresis.PrandtlIshlinskii`.

    Examples
    --------
    >>> u = np.concatenate([np.linspace(0, 1, 50), np.linspace(1, 0.3, 40), np.linspace(0.3, 1, 40), np.linspace(1, 0, 50)])
    >>> truth = KPParameters(0.0, 1.0, 4, linear_weight=0.2, weights=tuple(np.linspace(0.1, 1.0, 10)))
    >>> y = truth.evaluate(u, truth.virgin_state(0.0))
    >>> model = KrasnoselskiiPokrovskii(n_levels=4, check="ignore").fit(u, y)
    >>> bool(np.max(np.abs(model.predict(u) - y)) < 1e-6)
    True
    """

    _model_name = KPParameters.model_type
    _param_names = ("n_levels", "input_range", "min_slope", "check", "ridge")

    def __init__(
        self,
        n_levels: int = 24,
        *,
        input_range: tuple[float, float] | None = None,
        min_slope: float | None = None,
        check: str = "raise",
        ridge: float = 1e-10,
    ) -> None:
        self.n_levels = n_levels
        self.input_range = input_range
        self.min_slope = min_slope
        self.check = check
        self.ridge = ridge

    def _structure(self, u: np.ndarray, record_starts: Sequence[int] = ()) -> KPParameters:
        n = self.n_levels
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise InvalidParameterError(f"n_levels: expected an integer >= 1, got {n!r}")
        if self.input_range is None:
            lo, hi = float(u.min()), float(u.max())
        else:
            try:
                lo, hi = (float(v) for v in self.input_range)
            except (TypeError, ValueError) as exc:
                raise InvalidParameterError(f"input_range: expected (low, high), got {self.input_range!r}") from exc
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise InvalidParameterError(f"input_range: expected finite low < high, got {self.input_range!r}")
        n = int(n)
        return KPParameters(lo, hi, n, linear_weight=1.0, weights=tuple(np.zeros(n * (n + 1) // 2)))

    def _solve(self, template: KPParameters, G: np.ndarray, b: np.ndarray, norm: tuple, min_slope: float) -> np.ndarray:
        _, scale, _, y_scale = norm
        lower = np.zeros(template.n_channels)
        lower[0] = min_slope * scale / y_scale  # w_0 >= min_slope > 0; density cells >= 0
        return _nonneg_solve(G, b, lower, float(self.ridge))

    def _build(self, template: KPParameters, w: np.ndarray, offset: float) -> KPParameters:
        return KPParameters(
            template.input_low, template.input_high, template.n_levels,
            linear_weight=float(w[0]), weights=tuple(np.maximum(w[1:], 0.0)), offset=offset,
        )

    @property
    def density_(self) -> np.ndarray:
        return self._fitted().density()

    def inverse(self, valid_input_range: tuple[float, float] | None = None, tolerance: float | None = None) -> BracketingInverse:
        """Exact per-sample bracketing inverse (immutable) on ``valid_input_range`` (default the
        fit input range), to ``tolerance`` output units (default 1e-12 of the output span)."""
        params = self._fitted()
        return BracketingInverse.from_forward(params, valid_input_range or self.input_range_, tolerance)
