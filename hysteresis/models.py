"""Estimators: classical and modified (asymmetric) Prandtl-Ishlinskii models.

Both follow scikit-learn's conventions without depending on it: ``__init__`` stores the
hyperparameters as given, ``fit(u, y)`` validates, fits and returns ``self``, fitted
attributes end in ``_``, ``predict`` before ``fit`` raises :class:`NotFittedError`, ``score``
is higher-is-better (the coefficient of determination R²).

The fit is linear in the weights: the channel outputs (play operators on the input, see
:mod:`hysteresis.play`) are the regressors, and the weights are found by bounded linear least
squares (``scipy.optimize.lsq_linear``, BVLS) on the normal equations, which are accumulated in
chunks so a 600 000-sample record needs no large design matrix. The bounds carry the model's
guarantees: every play weight is >= 0 and every linear slope >= ``min_slope`` > 0, so the fitted
model's next-step map is strictly increasing and the model has an inverse.

Initial state: ``fit`` and ``predict`` start from the *virgin* state at rest at the first
input (every play output equals the first input, so no memory). To start from a recorded
history instead, pass ``initial_state=model.state_after(u_history)``.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
import scipy.linalg
from scipy.optimize import lsq_linear

from hysteresis import play as _k
from hysteresis.checks import check_representable
from hysteresis.errors import InvalidParameterError, NotFittedError
from hysteresis.inverse import BracketingInverse, Compensator, InversePrandtlIshlinskii
from hysteresis.metrics import FitMetrics, fit_metrics
from hysteresis.parameters import ModifiedPIParameters, PIParameters, as_state
from hysteresis.play import _as_signal

__all__ = ["PrandtlIshlinskii", "ModifiedPrandtlIshlinskii", "ConvergenceWarning"]

_CHUNK = 32768


class ConvergenceWarning(UserWarning):
    """The bounded least-squares solver did not report success."""


def _fit_channels(
    u: np.ndarray, y: np.ndarray, P: np.ndarray, z0: np.ndarray, lower: np.ndarray, ridge: float
) -> tuple[np.ndarray, float]:
    """Bounded LS for ``y ≈ o + sum_c w_c z_c`` with ``w >= lower``; returns (w, o).

    Works in normalised units (input centred and scaled to unit half-span, output
    standardised) for conditioning; the normal equations are accumulated by chunks and
    solved through their Cholesky factor: min ||A θ - y||² = ||Lᵀθ - L⁻¹b||² + const
    with AᵀA = LLᵀ, b = Aᵀy.
    """
    centre = 0.5 * (float(u.max()) + float(u.min()))
    scale = 0.5 * float(np.ptp(u)) or 1.0
    y_mean = float(y.mean())
    y_scale = float(y.std()) or 1.0
    Pn = P.copy()
    Pn[0] = (P[0] - centre) / scale
    Pn[1] = (P[1] - centre) / scale
    Pn[2] = P[2] / scale
    x = (u - centre) / scale
    yn = (y - y_mean) / y_scale
    z = (z0 - centre) / scale
    m = P.shape[1]
    G = np.zeros((m + 1, m + 1))
    b = np.zeros(m + 1)
    for start in range(0, x.size, _CHUNK):
        F = _k._channel_matrix(x[start : start + _CHUNK], Pn, z)
        ys = yn[start : start + _CHUNK]
        G[:m, :m] += F.T @ F
        colsum = F.sum(axis=0)
        G[:m, m] += colsum
        G[m, :m] += colsum
        G[m, m] += F.shape[0]
        b[:m] += F.T @ ys
        b[m] += ys.sum()
    lam = ridge * float(np.mean(np.diag(G)))
    G[np.diag_indices_from(G)] += lam
    L = scipy.linalg.cholesky(G, lower=True)
    rhs = scipy.linalg.solve_triangular(L, b, lower=True)
    lb = np.concatenate([lower * scale / y_scale, [-np.inf]])
    ub = np.full(m + 1, np.inf)
    res = lsq_linear(L.T, rhs, bounds=(lb, ub), method="bvls", tol=1e-12, max_iter=10 * (m + 1) + 100)
    if not res.success:
        warnings.warn(
            f"bounded least squares did not converge (status {res.status}: {res.message})", ConvergenceWarning, stacklevel=3
        )
    theta = np.maximum(res.x, lb)
    w = theta[:m] * y_scale / scale
    offset = y_mean + y_scale * theta[m] - float(np.sum(w * (centre - 0.0)))
    return w, offset


def _threshold_grid(spec: object, n: int, u: np.ndarray, r_max: float, name: str) -> np.ndarray:
    """n thresholds in (0, r_max] (excluding 0) by the rule ``spec``."""
    if isinstance(spec, str):
        if spec == "uniform":
            return r_max * (np.arange(1, n + 1) - 0.5) / n
        if spec == "quantile":
            centre = 0.5 * (float(u.max()) + float(u.min()))
            q = np.quantile(np.abs(u - centre), (np.arange(1, n + 1) - 0.5) / n)
            q = np.minimum(q, r_max)
            # enforce strictly increasing and > 0
            floor = r_max * 1e-6
            out = np.maximum.accumulate(np.maximum(q, floor))
            for i in range(1, n):
                if out[i] <= out[i - 1]:
                    out[i] = out[i - 1] * (1 + 1e-9) + floor
            return out
        raise InvalidParameterError(f"{name}: expected 'uniform', 'quantile' or a sequence of thresholds, got {spec!r}")
    r = np.asarray(spec, dtype=float).ravel()
    if r.size == 0 or not np.all(np.isfinite(r)) or np.any(r <= 0) or np.any(np.diff(r) <= 0):
        raise InvalidParameterError(f"{name}: expected strictly increasing finite values > 0, got {r.tolist()}")
    return r


class _PIEstimator:
    """Shared machinery of the two estimators."""

    _model_name = "model"

    # --- subclass hooks -------------------------------------------------------------------
    def _structure(self, u: np.ndarray) -> tuple[Any, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def _build(self, template: Any, w: np.ndarray, offset: float) -> Any:  # pragma: no cover
        raise NotImplementedError

    # --- estimator API --------------------------------------------------------------------
    def fit(self, u: np.ndarray, y: np.ndarray, *, t_s: np.ndarray | None = None) -> _PIEstimator:
        """Fit to input ``u`` and output ``y`` (both shape (n_samples,)).

        ``t_s`` (s), if given, is used only by the representability check's rate test.
        Raises :class:`UnrepresentableDataError` (``check='raise'``) when the data show a
        non-monotone branch, a butterfly or inverted loop; warns on rate dependence.
        """
        u_arr = _as_signal(u, "u")
        y_arr = _as_signal(y, "y")
        if u_arr.shape != y_arr.shape:
            raise InvalidParameterError(f"u and y: expected equal lengths, got {u_arr.size} and {y_arr.size}")
        if u_arr.size < 10:
            raise InvalidParameterError(f"u: expected at least 10 samples to fit, got {u_arr.size}")
        if np.ptp(u_arr) <= 0:
            raise InvalidParameterError("u: the input is constant; a hysteresis fit needs a moving input")
        self._check_hyperparameters()
        if self.check != "ignore":
            report = check_representable(u_arr, y_arr, t_s=t_s)
            report.enforce(self.check)
            self.representability_ = report
        template, lower = self._structure(u_arr)
        P = template.channels()
        z0 = template.virgin_state(float(u_arr[0]))
        min_slope = self.min_slope
        if min_slope is None:
            min_slope = 1e-3 * max(float(np.ptp(y_arr)), 1e-300) / float(np.ptp(u_arr))
        lower = lower * float(min_slope)
        w, offset = _fit_channels(u_arr, y_arr, P, z0, lower, float(self.ridge))
        self.parameters_ = self._build(template, w, offset)
        self.input_range_ = (float(u_arr.min()), float(u_arr.max()))
        y_hat = self.predict(u_arr)
        self.fit_metrics_ = fit_metrics(y_arr, y_hat)
        self.final_state_ = self.state_after(u_arr)
        return self

    def _check_hyperparameters(self) -> None:
        if self.check not in ("raise", "warn", "ignore"):
            raise InvalidParameterError(f"check: expected 'raise', 'warn' or 'ignore', got {self.check!r}")
        if self.min_slope is not None and not (math.isfinite(self.min_slope) and self.min_slope > 0):
            raise InvalidParameterError(f"min_slope: expected a finite value > 0 or None, got {self.min_slope!r}")
        if not (math.isfinite(self.ridge) and self.ridge >= 0):
            raise InvalidParameterError(f"ridge: expected a finite value >= 0, got {self.ridge!r}")

    def _fitted(self) -> Any:
        try:
            return self.parameters_
        except AttributeError:
            raise NotFittedError(f"this {type(self).__name__} is not fitted yet; call fit(u, y) first") from None

    def _state(self, params: Any, u: np.ndarray, initial_state: object) -> np.ndarray:
        if initial_state is None:
            return params.virgin_state(float(u[0]) if u.size else 0.0)
        return as_state(params, initial_state)

    def predict(self, u: np.ndarray, initial_state: np.ndarray | None = None) -> np.ndarray:
        """Model output for input ``u`` (shape (n_samples,)).

        ``initial_state`` (shape (n_states,), input units): play outputs before the first
        sample; default the virgin state at rest at ``u[0]``.
        """
        params = self._fitted()
        u_arr = _as_signal(u, "u")
        z = self._state(params, u_arr, initial_state)
        return _k._forward(u_arr, params.channels(), params.offset, z)

    def state_after(self, u: np.ndarray, initial_state: np.ndarray | None = None) -> np.ndarray:
        """State after running the model over ``u`` (for warming up from a recorded history)."""
        params = self._fitted()
        u_arr = _as_signal(u, "u")
        z = self._state(params, u_arr, initial_state)
        _k._forward(u_arr, params.channels(), params.offset, z)
        return z

    def score(self, u: np.ndarray, y: np.ndarray, initial_state: np.ndarray | None = None) -> float:
        """Coefficient of determination R² of ``predict(u)`` against ``y`` (1 is perfect)."""
        y_arr = _as_signal(y, "y")
        y_hat = self.predict(u, initial_state=initial_state)
        if y_hat.shape != y_arr.shape:
            raise InvalidParameterError(f"u and y: expected equal lengths, got {y_hat.size} and {y_arr.size}")
        ss_tot = float(np.sum((y_arr - y_arr.mean()) ** 2))
        ss_res = float(np.sum((y_arr - y_hat) ** 2))
        return 1.0 - ss_res / ss_tot if ss_tot > 0 else (1.0 if ss_res == 0 else -math.inf)

    def compensator(self, valid_input_range: tuple[float, float] | None = None, initial_input: float | None = None) -> Compensator:
        """Streaming :class:`Compensator` of the fitted model (see :meth:`inverse`)."""
        return self.inverse(valid_input_range).compensator(initial_input=initial_input)

    def get_params(self) -> dict[str, Any]:
        """Hyperparameters as given to ``__init__``."""
        return {name: getattr(self, name) for name in self._param_names}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"


class PrandtlIshlinskii(_PIEstimator):
    """Classical Prandtl-Ishlinskii model :math:`y = p_0 u + \\sum_{i\\ge1} w_i F_{r_i}[u] + o`.

    Parameters
    ----------
    n_operators : int
        Number of play operators including the linear one (r_0 = 0); >= 1.
    thresholds : {'uniform', 'quantile'} or array_like
        'uniform': :math:`r_i = (i - 1/2)\\, r_{max} / (n - 1)`, i = 1..n-1;
        'quantile': quantiles of :math:`|u - c|` (c the middle of the input range) at levels
        :math:`(i - 1/2)/(n - 1)`, capped at r_max; or the n-1 positive thresholds themselves
        (input units).
    max_threshold : float, optional
        r_max, input units. Default: half the input span of the fit data.
    min_slope : float, optional
        Lower bound of :math:`p_0 = w_0`, output units per input unit (> 0, makes the model
        invertible). Default ``1e-3 * span(y) / span(u)``.
    check : {'raise', 'warn', 'ignore'}
        What ``fit`` does with data a rate-independent monotone model cannot represent
        (:func:`hysteresis.checks.check_representable`).
    ridge : float
        Relative Tikhonov term on the normal equations (conditioning only).

    Attributes
    ----------
    parameters_ : PIParameters
    thresholds_, weights_ : ndarray, shape (n_operators,)
    offset_ : float
    input_range_ : tuple of float
        (min, max) of the fit input, input units.
    fit_metrics_ : FitMetrics
        On the fit data.
    final_state_ : ndarray
        State after the fit data.
    representability_ : RepresentabilityReport
        Only when ``check`` is not 'ignore'.

    Examples
    --------
    >>> u = np.concatenate([np.linspace(0, 3, 31), np.linspace(3, -3, 61), np.linspace(-3, 3, 61)])
    >>> truth = PIParameters(thresholds=(0.0, 1.0), weights=(1.0, 1.0))
    >>> y = truth_output = _k._forward(u, truth.channels(), 0.0, truth.virgin_state(0.0))
    >>> model = PrandtlIshlinskii(n_operators=2, thresholds=[1.0]).fit(u, y)
    >>> np.round(model.weights_, 9).tolist()
    [1.0, 1.0]
    """

    _model_name = PIParameters.model_type
    _param_names = ("n_operators", "thresholds", "max_threshold", "min_slope", "check", "ridge")

    def __init__(
        self,
        n_operators: int = 16,
        *,
        thresholds: str | np.ndarray = "uniform",
        max_threshold: float | None = None,
        min_slope: float | None = None,
        check: str = "raise",
        ridge: float = 1e-12,
    ) -> None:
        self.n_operators = n_operators
        self.thresholds = thresholds
        self.max_threshold = max_threshold
        self.min_slope = min_slope
        self.check = check
        self.ridge = ridge

    def _structure(self, u: np.ndarray) -> tuple[PIParameters, np.ndarray]:
        n = int(self.n_operators)
        if n != self.n_operators or n < 1:
            raise InvalidParameterError(f"n_operators: expected an integer >= 1, got {self.n_operators!r}")
        r_max = 0.5 * float(np.ptp(u)) if self.max_threshold is None else float(self.max_threshold)
        if not (math.isfinite(r_max) and r_max > 0):
            raise InvalidParameterError(f"max_threshold: expected a finite value > 0, got {self.max_threshold!r}")
        if isinstance(self.thresholds, str):
            r = _uniform_or_quantile(self.thresholds, n - 1, u, r_max, "thresholds")
        else:
            r = _threshold_grid(self.thresholds, n - 1, u, r_max, "thresholds")
            if r.size != n - 1:
                raise InvalidParameterError(
                    f"thresholds: expected n_operators - 1 = {n - 1} positive values (r_0 = 0 is implied), got {r.size}"
                )
        thresholds = np.concatenate([[0.0], r])
        template = PIParameters(thresholds=tuple(thresholds), weights=tuple(np.zeros(n)))
        lower = np.zeros(n)
        lower[0] = 1.0
        return template, lower

    def _build(self, template: PIParameters, w: np.ndarray, offset: float) -> PIParameters:
        return PIParameters(thresholds=template.thresholds, weights=tuple(w), offset=offset)

    @property
    def thresholds_(self) -> np.ndarray:
        return np.array(self._fitted().thresholds)

    @property
    def weights_(self) -> np.ndarray:
        return np.array(self._fitted().weights)

    @property
    def offset_(self) -> float:
        return self._fitted().offset

    def inverse(self, valid_input_range: tuple[float, float] | None = None) -> InversePrandtlIshlinskii:
        """Analytic inverse (immutable), clamped to ``valid_input_range`` (default: the fit
        input range). Raises :class:`NotInvertibleError` if a weight sum is not > 0."""
        params = self._fitted()
        return InversePrandtlIshlinskii.from_forward(params, valid_input_range or self.input_range_)


def _uniform_or_quantile(spec: str, n: int, u: np.ndarray, r_max: float, name: str) -> np.ndarray:
    if n == 0:
        return np.zeros(0)
    if spec == "uniform":
        return r_max * (np.arange(1, n + 1) - 0.5) / n
    return _threshold_grid(spec, n, u, r_max, name)


class ModifiedPrandtlIshlinskii(_PIEstimator):
    """Asymmetric modified PI model (monotone input function + windowed plays).

    .. math:: y = o + g(u) + \\sum_k \\sum_i w_{k,i} F_{r_{k,i}}[\\phi_k(u)]

    g is piecewise linear with slopes >= ``min_slope`` on ``n_segments`` equal segments of the
    fit input range (Gu et al. 2012, eq. 5, with a monotone basis instead of a polynomial);
    :math:`\\phi_k` clips the input to window k of ``n_windows`` overlapping windows (centres
    equally spaced over the input range; with one window the plays see the whole input), so
    the loop width can change along the input. Weights >= 0. See
    :class:`hysteresis.parameters.ModifiedPIParameters`.

    Parameters
    ----------
    n_operators : int
        Plays per window (>= 1).
    n_windows : int
        Number of windows (>= 1).
    n_segments : int
        Number of linear pieces of g (>= 1).
    thresholds : {'uniform', 'quantile'} or array_like
        Thresholds within each window, as for :class:`PrandtlIshlinskii` (n_operators
        positive values), capped at r_max.
    max_threshold : float, optional
        r_max, input units. Default: half the window spacing with several windows (window k
        spans two spacings, and a play whose threshold exceeds half its window never
        saturates inside it), a quarter of the input span with one window.
    min_slope, check, ridge
        As for :class:`PrandtlIshlinskii` (``min_slope`` bounds every slope of g).

    Attributes
    ----------
    parameters_ : ModifiedPIParameters
    input_range_, fit_metrics_, final_state_, representability_
        As for :class:`PrandtlIshlinskii`.
    """

    _model_name = ModifiedPIParameters.model_type
    _param_names = ("n_operators", "n_windows", "n_segments", "thresholds", "max_threshold", "min_slope", "check", "ridge")

    def __init__(
        self,
        n_operators: int = 8,
        *,
        n_windows: int = 3,
        n_segments: int = 8,
        thresholds: str | np.ndarray = "uniform",
        max_threshold: float | None = None,
        min_slope: float | None = None,
        check: str = "raise",
        ridge: float = 1e-12,
    ) -> None:
        self.n_operators = n_operators
        self.n_windows = n_windows
        self.n_segments = n_segments
        self.thresholds = thresholds
        self.max_threshold = max_threshold
        self.min_slope = min_slope
        self.check = check
        self.ridge = ridge

    def _structure(self, u: np.ndarray) -> tuple[ModifiedPIParameters, np.ndarray]:
        for name in ("n_operators", "n_windows", "n_segments"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise InvalidParameterError(f"{name}: expected an integer >= 1, got {v!r}")
        n, K, G = int(self.n_operators), int(self.n_windows), int(self.n_segments)
        u_lo, u_hi = float(u.min()), float(u.max())
        span = u_hi - u_lo
        centres = np.linspace(u_lo, u_hi, K) if K > 1 else np.array([0.5 * (u_lo + u_hi)])
        half_width = span / (K - 1) if K > 1 else 0.5 * span
        r_max = 0.5 * half_width if self.max_threshold is None else float(self.max_threshold)
        if not (math.isfinite(r_max) and r_max > 0):
            raise InvalidParameterError(f"max_threshold: expected a finite value > 0, got {self.max_threshold!r}")
        if isinstance(self.thresholds, str):
            r = _uniform_or_quantile(self.thresholds, n, u, r_max, "thresholds")
        else:
            r = _threshold_grid(self.thresholds, n, u, r_max, "thresholds")
            if r.size != n:
                raise InvalidParameterError(f"thresholds: expected n_operators = {n} positive values, got {r.size}")
        breakpoints = np.linspace(u_lo, u_hi, G + 1)[1:-1]
        template = ModifiedPIParameters(
            slope_breakpoints=tuple(breakpoints),
            slopes=tuple(np.ones(G)),
            window_centres=tuple(centres),
            thresholds=tuple(tuple(r) for _ in range(K)),
            weights=tuple(tuple(np.zeros(n)) for _ in range(K)),
        )
        lower = np.concatenate([np.ones(G), np.zeros(K * n)])
        return template, lower

    def _build(self, template: ModifiedPIParameters, w: np.ndarray, offset: float) -> ModifiedPIParameters:
        G = len(template.slopes)
        n = len(template.thresholds[0])
        K = len(template.window_centres)
        play_w = np.maximum(w[G:], 0.0).reshape(K, n)
        return ModifiedPIParameters(
            slope_breakpoints=template.slope_breakpoints,
            slopes=tuple(w[:G]),
            window_centres=template.window_centres,
            thresholds=template.thresholds,
            weights=tuple(tuple(row) for row in play_w),
            offset=offset,
        )

    def inverse(self, valid_input_range: tuple[float, float] | None = None, tolerance: float | None = None) -> BracketingInverse:
        """Exact per-sample bracketing inverse (immutable) on ``valid_input_range`` (default:
        the fit input range), to ``tolerance`` output units (default 1e-12 of the output
        span over the range)."""
        params = self._fitted()
        return BracketingInverse.from_forward(params, valid_input_range or self.input_range_, tolerance)
