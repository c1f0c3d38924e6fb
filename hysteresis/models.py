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
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike
from scipy.optimize import lsq_linear, minimize, nnls

from dhcvt.hysteresis import play as _k
from dhcvt.hysteresis.checks import check_representable
from dhcvt.hysteresis.errors import InvalidParameterError, NotFittedError
from dhcvt.hysteresis.experiments import check_start_state, experiment_bounds
from dhcvt.hysteresis.experiments import start_state as start_state_of
from dhcvt.hysteresis.folds import reversal_indices
from dhcvt.hysteresis.inverse import BracketingInverse, Compensator, InversePrandtlIshlinskii
from dhcvt.hysteresis.metrics import fit_metrics
from dhcvt.hysteresis.parameters import ModifiedPIParameters, PIParameters, as_state
from dhcvt.hysteresis.play import _as_signal

__all__ = ["PrandtlIshlinskii", "ModifiedPrandtlIshlinskii", "ConvergenceWarning"]

_CHUNK = 32768


def _chunk_for(n_channels: int) -> int:
    """Samples per chunk of the normal equations: at most ~4 M matrix entries per chunk (wide
    models such as a fine Preisach grid get shorter chunks)."""
    return max(1024, min(_CHUNK, (1 << 22) // max(n_channels, 1)))


class ConvergenceWarning(UserWarning):
    """The bounded least-squares solver did not report success."""


def _normal_equations(
    u: np.ndarray,
    y: np.ndarray,
    P: np.ndarray,
    z_starts: Sequence[np.ndarray],
    starts: np.ndarray | None = None,
    weight: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float]]:
    """Normal equations (AᵀWA, AᵀWy) of ``y ≈ o + sum_c w_c v_c`` in normalised units.

    The input is centred and scaled to unit half-span, the output standardised (for
    conditioning); the last unknown is the offset. Accumulated by chunks of samples, so a
    600 000-sample record needs no large design matrix. ``starts`` (sorted sample indices
    > 0): an independent record begins there, from the state ``z_starts[k]`` (physical units,
    one per record, :func:`hysteresis.experiments.start_state`). ``weight`` (>= 0 per sample,
    default 1): a sample of weight 0 is run (its input moves the state) but not fitted.
    """
    centre = 0.5 * (float(u.max()) + float(u.min()))
    scale = 0.5 * float(np.ptp(u)) or 1.0
    wts = np.ones(u.size) if weight is None else weight
    y_mean = float(np.average(y, weights=wts))
    y_scale = float(np.sqrt(np.average((y - y_mean) ** 2, weights=wts))) or 1.0
    Pn = P.copy()
    for row in (0, 1, 5, 6, 7):
        Pn[row] = (P[row] - centre) / scale
    Pn[2] = P[2] / scale
    x = (u - centre) / scale
    yn = (y - y_mean) / y_scale
    plain = bool(np.all(P[4] == 0) and np.all(np.isneginf(P[5])) and np.all(np.isposinf(P[7])))
    m = P.shape[1]
    G = np.zeros((m + 1, m + 1))
    b = np.zeros(m + 1)
    edges = [0] + ([] if starts is None else [int(i) for i in starts]) + [x.size]
    chunk = _chunk_for(m)
    for k, (a, e) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        z = (np.asarray(z_starts[k], dtype=float) - centre) / scale
        for start in range(a, e, chunk):
            stop = min(start + chunk, e)
            xs = x[start:stop]
            F = _k._channel_matrix(xs, Pn, z) if plain else _k._gchannel_matrix(xs, Pn, z)
            ys = yn[start:stop]
            if weight is not None:  # rows scaled by sqrt(w): AᵀWA stays one symmetric product
                sw = np.sqrt(wts[start:stop])
                F, ys = F * sw[:, None], ys * sw
            else:
                sw = np.ones(stop - start)
            G[:m, :m] += F.T @ F
            colsum = sw @ F
            G[:m, m] += colsum
            G[m, :m] += colsum
            G[m, m] += float(sw @ sw)
            b[:m] += F.T @ ys
            b[m] += float(sw @ ys)
    return G, b, (centre, scale, y_mean, y_scale)


def _to_physical(full: np.ndarray, P: np.ndarray, norm: tuple[float, float, float, float]) -> tuple[np.ndarray, float]:
    """Normalised [w; o] → physical (w, o). Channels with kappa = 0 carry the centre shift
    (their hat is 1); a kappa = 1 channel (hat times play minus input) is shift-free."""
    centre, scale, y_mean, y_scale = norm
    m = P.shape[1]
    w = full[:m] * y_scale / scale
    shift = np.where(P[4] == 0, centre, 0.0)
    return w, float(y_mean + y_scale * full[m] - float(np.sum(w * shift)))


def _bounded_solve(
    G: np.ndarray,
    b: np.ndarray,
    lower: np.ndarray,
    ridge: float,
    T: np.ndarray | None = None,
    e: np.ndarray | None = None,
) -> np.ndarray:
    """min θ'ᵀGθ' - 2bᵀθ' with θ' = Tθ + e and θ >= lower (offset free, last entry).

    Solved through the Cholesky factor of the reduced normal equations,
    min ||Lᵀθ - L⁻¹b_r||², by BVLS (``scipy.optimize.lsq_linear``).
    """
    n = G.shape[0]
    T = np.eye(n) if T is None else T
    e = np.zeros(n) if e is None else e
    Gr = T.T @ G @ T
    br = T.T @ (b - G @ e)
    lam = ridge * float(np.mean(np.diag(Gr)))
    Gr[np.diag_indices_from(Gr)] += lam
    L = scipy.linalg.cholesky(Gr, lower=True)
    rhs = scipy.linalg.solve_triangular(L, br, lower=True)
    lb = np.concatenate([lower, [-np.inf]])
    ub = np.full(lb.size, np.inf)
    res = lsq_linear(L.T, rhs, bounds=(lb, ub), method="bvls", tol=1e-12, max_iter=10 * lb.size + 100)
    if not res.success:
        warnings.warn(
            f"bounded least squares did not converge (status {res.status}: {res.message})", ConvergenceWarning, stacklevel=4
        )
    theta = np.maximum(res.x, lb)
    return T @ theta + e


def _nonneg_solve(G: np.ndarray, b: np.ndarray, lower: np.ndarray, ridge: float) -> np.ndarray:
    """min θᵀGθ - 2bᵀθ with θ[:-1] >= lower and the offset θ[-1] free, for wide models.

    The offset is eliminated exactly (Schur complement of the normal equations), the bounds
    shifted to zero (θ = lower + φ, φ >= 0), and the non-negative least-squares problem
    min ||Lᵀφ - L⁻¹b'||² solved by Lawson & Hanson's active-set NNLS
    (``scipy.optimize.nnls``), whose passive-set solves are far cheaper than BVLS's for
    hundreds of unknowns (a fine Preisach grid).
    """
    m = G.shape[0] - 1
    goo = float(G[m, m])
    gfo = G[:m, m]
    Gr = G[:m, :m] - np.outer(gfo, gfo) / goo
    br = b[:m] - gfo * float(b[m]) / goo
    br = br - Gr @ lower
    lam = max(ridge * float(np.mean(np.diag(Gr))), 1e-300)
    for _ in range(8):
        try:
            L = scipy.linalg.cholesky(Gr + lam * np.eye(m), lower=True)
            break
        except np.linalg.LinAlgError:
            lam *= 100.0
    else:  # pragma: no cover - a Gram matrix plus a growing ridge is positive definite
        raise np.linalg.LinAlgError("normal equations not positive definite")
    rhs = scipy.linalg.solve_triangular(L, br, lower=True)
    phi, _ = nnls(L.T, rhs, maxiter=50 * m)
    theta = lower + phi
    return np.concatenate([theta, [(float(b[m]) - float(gfo @ theta)) / goo]])


def _record_starts(record_starts: Sequence[int] | np.ndarray | None, n: int) -> np.ndarray:
    """Validated record start indices (sorted, unique, in 1..n-1; 0 is implied)."""
    if record_starts is None:
        return np.zeros(0, dtype=np.int64)
    arr = np.asarray(record_starts)
    if arr.ndim != 1 or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
        raise InvalidParameterError(f"record_starts: expected a sequence of sample indices, got {record_starts!r}")
    arr = np.unique(arr.astype(np.int64))
    arr = arr[arr != 0]
    if arr.size and (arr[0] < 1 or arr[-1] >= n):
        raise InvalidParameterError(f"record_starts: expected indices in 0..{n - 1}, got {arr.tolist()}")
    return arr


def _sample_weight(sample_weight: np.ndarray | None, n: int) -> np.ndarray | None:
    """Validated per-sample weights (>= 0, some > 0), or None for all ones."""
    if sample_weight is None:
        return None
    w = np.asarray(sample_weight, dtype=float)
    if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise InvalidParameterError(f"sample_weight: expected {n} finite values >= 0, got shape {w.shape}")
    if np.count_nonzero(w) < 10:
        raise InvalidParameterError(f"sample_weight: expected at least 10 samples of weight > 0, got {np.count_nonzero(w)}")
    return w


def _probed_radii(u: np.ndarray, record_starts: Sequence[int] = ()) -> np.ndarray:
    """The play threshold each sample of ``u`` reaches: half the input's travel since the last
    reversal (a play of threshold r starts to follow the input after it has travelled 2r from
    a reversal), the whole travel on the first branch of each record (from the virgin state,
    centred on the first input, after r). Zeros dropped.

    A loop of input span s reaches thresholds up to s/2 and every branch reaches the small
    ones, so thresholds at quantiles of these radii are dense where the data's loops reverse
    and resolve its small loops, which thresholds spread evenly to half the input span leave
    to one or two plays (the play's response to a reversal: Brokate & Sprekels, "Hysteresis
    and Phase Transitions", Springer 1996, ch. 2).
    """
    out = []
    for a, e in experiment_bounds(int(u.size), [int(i) for i in record_starts]):
        x = u[a:e]
        edges = [0] + [int(i) for i in reversal_indices(x)] + [x.size]
        for j, (s, t) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
            travel = np.abs(x[s:t] - x[s])
            out.append(travel if j == 0 else 0.5 * travel)
    r = np.concatenate(out) if out else np.zeros(0)
    return r[r > 0]


def _threshold_grid(
    spec: object, n: int, u: np.ndarray, r_max: float, name: str, record_starts: Sequence[int] = ()
) -> np.ndarray:
    """n thresholds in (0, r_max] (excluding 0) by the rule ``spec``."""
    if isinstance(spec, str):
        if spec == "uniform":
            return r_max * (np.arange(1, n + 1) - 0.5) / n
        if spec in ("quantile", "reversals"):
            levels = (np.arange(1, n + 1) - 0.5) / n
            if spec == "quantile":
                centre = 0.5 * (float(u.max()) + float(u.min()))
                q = np.quantile(np.abs(u - centre), levels)
            else:
                radii = _probed_radii(u, record_starts)
                q = np.quantile(radii, levels) if radii.size else r_max * levels
            q = np.minimum(q, r_max)
            # enforce strictly increasing and > 0
            floor = r_max * 1e-6
            out = np.maximum.accumulate(np.maximum(q, floor))
            for i in range(1, n):
                if out[i] <= out[i - 1]:
                    out[i] = out[i - 1] * (1 + 1e-9) + floor
            return out
        raise InvalidParameterError(
            f"{name}: expected 'uniform', 'quantile', 'reversals' or a sequence of thresholds, got {spec!r}"
        )
    r = np.asarray(spec, dtype=float).ravel()
    if r.size == 0 or not np.all(np.isfinite(r)) or np.any(r <= 0) or np.any(np.diff(r) <= 0):
        raise InvalidParameterError(f"{name}: expected strictly increasing finite values > 0, got {r.tolist()}")
    return r


class _PIEstimator:
    """Shared machinery of the two estimators."""

    _model_name = "model"
    # Hyperparameters and hooks every estimator defines (its ``__init__`` stores them as given).
    _param_names: tuple[str, ...]
    min_slope: float | None
    ridge: float
    check: str

    def inverse(self, valid_input_range: tuple[float, float] | None = None) -> Any:  # pragma: no cover
        raise NotImplementedError

    # --- subclass hooks -------------------------------------------------------------------

    @staticmethod
    def _fit_data(u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``u`` and ``y`` as float signals of equal length (≥ 10 samples, a moving input)."""
        u_arr = _as_signal(u, "u")
        y_arr = _as_signal(y, "y")
        if u_arr.shape != y_arr.shape:
            raise InvalidParameterError(f"u and y: expected equal lengths, got {u_arr.size} and {y_arr.size}")
        if u_arr.size < 10:
            raise InvalidParameterError(f"u: expected at least 10 samples to fit, got {u_arr.size}")
        if np.ptp(u_arr) <= 0:
            raise InvalidParameterError("u: the input is constant; a hysteresis fit needs a moving input")
        return u_arr, y_arr

    def _structure(self, u: np.ndarray, record_starts: Sequence[int] = ()) -> Any:  # pragma: no cover
        raise NotImplementedError

    def _solve(self, template: Any, G: np.ndarray, b: np.ndarray, norm: tuple, min_slope: float) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _build(self, template: Any, w: np.ndarray, offset: float) -> Any:  # pragma: no cover
        raise NotImplementedError

    # --- estimator API --------------------------------------------------------------------
    def fit(
        self,
        u: np.ndarray,
        y: np.ndarray,
        *,
        t_s: np.ndarray | None = None,
        record_starts: Sequence[int] | None = None,
        start_state: str = "virgin",
        sample_weight: np.ndarray | None = None,
    ) -> _PIEstimator:
        """Fit to input ``u`` and output ``y`` (both shape (n_samples,)).

        ``t_s`` (s), if given, is used only by the representability check's rate test.
        ``record_starts``: sample indices where an independent record begins (several
        experiments concatenated); the model state restarts virgin at rest there instead of
        treating the jump between records as an input move. ``start_state``: the state every
        record starts from, ``'virgin'`` or ``'settled'`` (after a first cycle over the record's
        input range, :mod:`hysteresis.experiments`); predictions use it too unless told
        otherwise. ``sample_weight`` (shape (n_samples,), >= 0): samples of weight 0 move the
        model state but are not fitted (held-out stretches of a record in cross-validation).
        Raises :class:`UnrepresentableDataError` (``check='raise'``) when the data show a
        non-monotone branch, a butterfly or inverted loop; warns on rate dependence.
        """
        u_arr, y_arr = self._fit_data(u, y)
        self._check_hyperparameters()
        if self.check != "ignore":
            report = check_representable(u_arr, y_arr, t_s=t_s)
            report.enforce(self.check)
            self.representability_ = report
        self.start_state_ = check_start_state(start_state)
        weight = _sample_weight(sample_weight, u_arr.size)
        starts = _record_starts(record_starts, u_arr.size)
        template = self._structure(u_arr, [int(i) for i in starts])
        P = template.channels()
        min_slope = self.min_slope
        if min_slope is None:
            min_slope = 1e-3 * max(float(np.ptp(y_arr)), 1e-300) / float(np.ptp(u_arr))
        z_starts = [start_state_of(template, u_arr[a:e], start_state) for a, e in experiment_bounds(u_arr.size, starts)]
        G, b, norm = _normal_equations(u_arr, y_arr, P, z_starts, starts, weight)
        full = self._solve(template, G, b, norm, float(min_slope))
        w, offset = _to_physical(full, P, norm)
        self.parameters_ = self._build(template, w, offset)
        self.input_range_ = (float(u_arr.min()), float(u_arr.max()))
        self._fit_summary(u_arr, y_arr, starts, weight)
        return self

    def _fit_summary(self, u: np.ndarray, y: np.ndarray, starts: np.ndarray, weight: np.ndarray | None) -> None:
        """``fit_metrics_`` (on the fitted samples) and ``final_state_``."""
        y_hat, self.final_state_ = self._run(u, None, starts)
        fitted = slice(None) if weight is None else weight > 0
        self.fit_metrics_ = fit_metrics(y[fitted], y_hat[fitted])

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

    def _state(self, params: Any, u: np.ndarray, initial_state: ArrayLike | None) -> np.ndarray:
        if initial_state is None:
            return params.virgin_state(float(u[0]) if u.size else 0.0)
        return as_state(params, initial_state)

    def _run(
        self,
        u: np.ndarray,
        initial_state: ArrayLike | None,
        record_starts: Sequence[int] | np.ndarray | None,
        start_state: str | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        params = self._fitted()
        u_arr = _as_signal(u, "u")
        how = check_start_state(getattr(self, "start_state_", "virgin") if start_state is None else start_state)
        starts = _record_starts(record_starts, u_arr.size)
        z = self._state(params, u_arr, initial_state)
        parts = []
        for a, e in experiment_bounds(u_arr.size, starts):
            if a > 0 or (initial_state is None and how != "virgin"):
                z = start_state_of(params, u_arr[a:e], how)
            parts.append(params.evaluate(u_arr[a:e], z))
        return (np.concatenate(parts) if parts else np.zeros(0)), z

    def predict(
        self,
        u: np.ndarray,
        initial_state: np.ndarray | None = None,
        *,
        record_starts: Sequence[int] | np.ndarray | None = None,
        start_state: str | None = None,
    ) -> np.ndarray:
        """Model output for input ``u`` (shape (n_samples,)).

        ``initial_state`` (shape (n_states,), input units): play outputs before the first
        sample; default the start state of the fit (virgin at rest at ``u[0]`` unless fitted
        with ``start_state='settled'``). ``record_starts``: see :meth:`fit` (every later record
        starts from ``start_state``, default the fit's).
        """
        return self._run(u, initial_state, record_starts, start_state)[0]

    def state_after(
        self, u: np.ndarray, initial_state: np.ndarray | None = None, *, record_starts: Sequence[int] | np.ndarray | None = None
    ) -> np.ndarray:
        """State after running the model over ``u`` (for warming up from a recorded history)."""
        return self._run(u, initial_state, record_starts)[1]

    def score(
        self, u: np.ndarray, y: np.ndarray, initial_state: np.ndarray | None = None, *, record_starts: Sequence[int] | np.ndarray | None = None
    ) -> float:
        """Coefficient of determination R² of ``predict(u)`` against ``y`` (1 is perfect)."""
        y_arr = _as_signal(y, "y")
        y_hat = self.predict(u, initial_state=initial_state, record_starts=record_starts)
        if y_hat.shape != y_arr.shape:
            raise InvalidParameterError(f"u and y: expected equal lengths, got {y_hat.size} and {y_arr.size}")
        ss_tot = float(np.sum((y_arr - y_arr.mean()) ** 2))
        ss_res = float(np.sum((y_arr - y_hat) ** 2))
        return 1.0 - ss_res / ss_tot if ss_tot > 0 else (1.0 if ss_res == 0 else -math.inf)

    def compensator(self, valid_input_range: tuple[float, float] | None = None, initial_input: float | None = None) -> Compensator:
        """Streaming :class:`Compensator` of the fitted model (see :meth:`inverse`)."""
        return self.inverse(valid_input_range).compensator(initial_input=initial_input)

    def set_check(self, check: str) -> _PIEstimator:
        """Set the ``check`` hyperparameter (returns self)."""
        self.check = check
        return self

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
    thresholds : {'uniform', 'quantile', 'reversals'} or array_like
        'uniform': :math:`r_i = (i - 1/2)\\, r_{max} / (n - 1)`, i = 1..n-1;
        'quantile': quantiles of :math:`|u - c|` (c the middle of the input range) at levels
        :math:`(i - 1/2)/(n - 1)`, capped at r_max; 'reversals': quantiles at the same levels
        of the threshold each sample reaches, half the travel since the last reversal
        (``_probed_radii``), capped at r_max; or the n-1 positive thresholds themselves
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
    >>> y = truth.evaluate(u, truth.virgin_state(0.0))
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

    def _structure(self, u: np.ndarray, record_starts: Sequence[int] = ()) -> PIParameters:
        n = int(self.n_operators)
        if n != self.n_operators or n < 1:
            raise InvalidParameterError(f"n_operators: expected an integer >= 1, got {self.n_operators!r}")
        r_max = 0.5 * float(np.ptp(u)) if self.max_threshold is None else float(self.max_threshold)
        if not (math.isfinite(r_max) and r_max > 0):
            raise InvalidParameterError(f"max_threshold: expected a finite value > 0, got {self.max_threshold!r}")
        if isinstance(self.thresholds, str):
            r = _uniform_or_quantile(self.thresholds, n - 1, u, r_max, "thresholds", record_starts)
        else:
            r = _threshold_grid(self.thresholds, n - 1, u, r_max, "thresholds")
            if r.size != n - 1:
                raise InvalidParameterError(
                    f"thresholds: expected n_operators - 1 = {n - 1} positive values (r_0 = 0 is implied), got {r.size}"
                )
        thresholds = np.concatenate([[0.0], r])
        return PIParameters(thresholds=tuple(thresholds), weights=tuple(np.zeros(n)))

    def _solve(self, template: PIParameters, G: np.ndarray, b: np.ndarray, norm: tuple, min_slope: float) -> np.ndarray:
        _, scale, _, y_scale = norm
        lower = np.zeros(template.n_operators)
        lower[0] = min_slope * scale / y_scale  # p0 = w_0 >= min_slope > 0; w_i >= 0
        return _bounded_solve(G, b, lower, float(self.ridge))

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


def _uniform_or_quantile(
    spec: str, n: int, u: np.ndarray, r_max: float, name: str, record_starts: Sequence[int] = ()
) -> np.ndarray:
    if n == 0:
        return np.zeros(0)
    if spec == "uniform":
        return r_max * (np.arange(1, n + 1) - 0.5) / n
    return _threshold_grid(spec, n, u, r_max, name, record_starts)


class ModifiedPrandtlIshlinskii(_PIEstimator):
    """Asymmetric modified PI: monotone input function plus an input-dependent stop density.

    .. math:: y = o + g(u) - \\sum_k B_k(u) \\sum_i w_{k,i} E_{r_i}[u]

    (see :class:`hysteresis.parameters.ModifiedPIParameters`). g is piecewise linear on
    ``n_segments`` equal segments of the fit input range (Gu et al., report ref. "Guo-Ying Gu, 2012", with a
    monotone basis instead of a polynomial); the hats :math:`B_k` sit on ``n_knots`` equally
    spaced knots over the input range, so the loop width can change along the input; the
    curvature of g and the different densities give an asymmetric up/down shape.

    The fit is linear least squares with bounds: weights :math:`w_{k,i} \\ge 0`, and on each
    segment j of g the slope is written :math:`s_j = \\varepsilon + \\sum_{k,i} w_{k,i} M_{j,k,i} + t_j`
    with :math:`t_j \\ge 0` and :math:`M_{j,k,i} = \\max_{u \\in j} (|B_k'(u)| r_i + B_k(u))`, so the
    next-step slope bound m(u) is at least :math:`\\varepsilon` = ``min_slope`` everywhere:
    the fitted model is strictly increasing by construction of the constraints.

    Parameters
    ----------
    n_operators : int
        Number of stop thresholds (shared by all knots), >= 1.
    n_knots : int
        Number of density knots (>= 1; 1 gives Gu's modified PI with a uniform density).
    n_segments : int
        Number of linear pieces of g (>= 1). A multiple of ``n_knots - 1`` puts the knots on
        breakpoints, which makes the slope constraint less conservative.
    thresholds : {'uniform', 'quantile', 'reversals'} or array_like
        As for :class:`PrandtlIshlinskii` (here n_operators positive values).
    max_threshold : float, optional
        Largest threshold, input units; default a quarter of the input span (the
        input-dependent density already shapes the major loop, so the stops only need to
        cover the transition after a reversal), half of it with ``thresholds='reversals'``
        (the quantiles place the thresholds themselves).
    min_slope, check, ridge
        As for :class:`PrandtlIshlinskii` (``min_slope`` bounds the next-step slope).

    Attributes
    ----------
    parameters_ : ModifiedPIParameters
    input_range_, fit_metrics_, final_state_, representability_
        As for :class:`PrandtlIshlinskii`.
    """

    _model_name = ModifiedPIParameters.model_type
    _param_names = ("n_operators", "n_knots", "n_segments", "thresholds", "max_threshold", "min_slope", "check", "ridge")

    def __init__(
        self,
        n_operators: int = 8,
        *,
        n_knots: int = 5,
        n_segments: int = 8,
        thresholds: str | np.ndarray = "uniform",
        max_threshold: float | None = None,
        min_slope: float | None = None,
        check: str = "raise",
        ridge: float = 1e-12,
    ) -> None:
        self.n_operators = n_operators
        self.n_knots = n_knots
        self.n_segments = n_segments
        self.thresholds = thresholds
        self.max_threshold = max_threshold
        self.min_slope = min_slope
        self.check = check
        self.ridge = ridge

    def _structure(self, u: np.ndarray, record_starts: Sequence[int] = ()) -> ModifiedPIParameters:
        for name in ("n_operators", "n_knots", "n_segments"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise InvalidParameterError(f"{name}: expected an integer >= 1, got {v!r}")
        n, K, G = int(self.n_operators), int(self.n_knots), int(self.n_segments)
        u_lo, u_hi = float(u.min()), float(u.max())
        knots = np.linspace(u_lo, u_hi, K) if K > 1 else np.array([0.5 * (u_lo + u_hi)])
        quarter = 0.25 if self.thresholds != "reversals" else 0.5
        r_max = quarter * (u_hi - u_lo) if self.max_threshold is None else float(self.max_threshold)
        if not (math.isfinite(r_max) and r_max > 0):
            raise InvalidParameterError(f"max_threshold: expected a finite value > 0, got {self.max_threshold!r}")
        if isinstance(self.thresholds, str):
            r = _uniform_or_quantile(self.thresholds, n, u, r_max, "thresholds", record_starts)
        else:
            r = _threshold_grid(self.thresholds, n, u, r_max, "thresholds")
            if r.size != n:
                raise InvalidParameterError(f"thresholds: expected n_operators = {n} positive values, got {r.size}")
        breakpoints = np.linspace(u_lo, u_hi, G + 1)[1:-1]
        return ModifiedPIParameters(
            slope_breakpoints=tuple(breakpoints),
            slopes=tuple(np.ones(G)),
            density_knots=tuple(knots),
            thresholds=tuple(r),
            weights=tuple(tuple(np.zeros(n)) for _ in range(K)),
        )

    def _solve(self, template: ModifiedPIParameters, G: np.ndarray, b: np.ndarray, norm: tuple, min_slope: float) -> np.ndarray:
        _, scale, _, y_scale = norm
        eps = min_slope * scale / y_scale
        Gs = len(template.slopes)
        K = len(template.density_knots)
        n = len(template.thresholds)
        m = Gs + K * n
        # 1) conservative start, bounds only: s = eps + M w + t, t >= 0, w >= 0
        M = _slope_coupling(template)
        T = np.zeros((m + 1, m + 1))
        T[:Gs, :Gs] = np.eye(Gs)
        T[:Gs, Gs:m] = M
        T[Gs:m, Gs:m] = np.eye(K * n)
        T[m, m] = 1.0
        e = np.concatenate([np.full(Gs, eps), np.zeros(K * n + 1)])
        start = _bounded_solve(G, b, np.zeros(m), float(self.ridge), T, e)
        if K == 1:
            return start  # then the bound is exact: s_j >= eps + sum_i w_i
        # 2) exact constraint m(u) >= eps as a QP (SLSQP), from the feasible start
        A, c, n_aux = _slope_constraints(template, eps)
        # whiten: with G + lam I = L Lᵀ and θ = L⁻ᵀ x the objective is ||x - L⁻¹b||² + const,
        # which SLSQP handles far better than the ill-conditioned θᵀGθ
        lam = float(self.ridge) * float(np.mean(np.diag(G)))
        L = scipy.linalg.cholesky(G + lam * np.eye(m + 1), lower=True)
        target = scipy.linalg.solve_triangular(L, b, lower=True)
        LinvT = scipy.linalg.solve_triangular(L, np.eye(m + 1), lower=True).T  # θ = LinvT @ x
        A_x = np.hstack([A[:, : m + 1] @ LinvT, A[:, m + 1 :]])
        W_rows = np.hstack([LinvT[Gs:m], np.zeros((K * n, n_aux))])  # w = rows of θ >= 0
        A_all = np.vstack([A_x, W_rows])
        c_all = np.concatenate([c, np.zeros(K * n)])
        x0 = np.concatenate([L.T @ start, np.abs(np.diff(start[Gs:m].reshape(K, n), axis=0)).ravel()])

        def fun(v: np.ndarray) -> tuple[float, np.ndarray]:
            d = v[: m + 1] - target
            return float(d @ d), np.concatenate([2.0 * d, np.zeros(n_aux)])

        bounds = [(None, None)] * (m + 1) + [(0.0, None)] * n_aux
        res = minimize(
            fun, x0, jac=True, method="SLSQP", bounds=bounds,
            constraints=[{"type": "ineq", "fun": lambda v: A_all @ v - c_all, "jac": lambda v: A_all}],
            options={"maxiter": 300, "ftol": 1e-12},
        )
        v = res.x
        theta = LinvT @ v[: m + 1]
        if not (np.all(np.isfinite(theta)) and fun(v)[0] <= fun(x0)[0]):
            if not res.success:
                warnings.warn(f"SLSQP did not converge ({res.message}); using the conservative fit", ConvergenceWarning, stacklevel=4)
            return start
        theta[Gs:m] = np.maximum(theta[Gs:m], 0.0)
        # restore strict feasibility lost to rounding: raise the slopes by the worst violation
        aux = np.maximum(v[m + 1 :], np.abs(np.diff(theta[Gs:m].reshape(K, n), axis=0)).ravel())
        viol = np.minimum(A @ np.concatenate([theta, aux]) - c, 0.0)
        if np.any(viol < 0):
            theta[:Gs] += float(-viol.min()) * (1 + 1e-9)
        return theta

    def _build(self, template: ModifiedPIParameters, w: np.ndarray, offset: float) -> ModifiedPIParameters:
        G = len(template.slopes)
        n = len(template.thresholds)
        K = len(template.density_knots)
        play_w = np.maximum(w[G:], 0.0).reshape(K, n)
        return ModifiedPIParameters(
            slope_breakpoints=template.slope_breakpoints,
            slopes=tuple(w[:G]),
            density_knots=template.density_knots,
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


def _slope_coupling(p: ModifiedPIParameters) -> np.ndarray:
    """M[j, k*n + i] = max over segment j of g of (|B_k'(u)| r_i + B_k(u))."""
    from dhcvt.hysteresis.parameters import _hat_np, _hat_slope_np

    b = np.array(p.slope_breakpoints)
    knots = np.array(p.density_knots)
    r = np.array(p.thresholds)
    K, n, G = knots.size, r.size, len(p.slopes)
    finite = np.concatenate([b, knots])
    far_lo = float(finite.min()) - 1.0
    far_hi = float(finite.max()) + 1.0
    seg_lo = np.concatenate([[far_lo], b])
    seg_hi = np.concatenate([b, [far_hi]])
    h_lo, h_pk, h_hi = p._hats()
    M = np.zeros((G, K * n))
    for j in range(G):
        pts = np.unique(np.concatenate([[seg_lo[j], seg_hi[j]], knots[(knots > seg_lo[j]) & (knots < seg_hi[j])]]))
        for k in range(K):
            best = np.zeros(n)
            for a, e in zip(pts[:-1], pts[1:], strict=True):
                mid = 0.5 * (a + e)
                dB = abs(_hat_slope_np(mid, h_lo[k], h_pk[k], h_hi[k]))
                Bmax = max(_hat_np(a, h_lo[k], h_pk[k], h_hi[k]), _hat_np(e, h_lo[k], h_pk[k], h_hi[k]))
                best = np.maximum(best, dB * r + Bmax)
            M[j, k * n : (k + 1) * n] = best
    return M


def _slope_constraints(p: ModifiedPIParameters, eps: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Linear constraints A x >= c for the exact slope bound, x = [s; w; o; a].

    a_{k,i} >= |w_{k+1,i} - w_{k,i}| (two rows each), and on every piece between consecutive
    points of (breakpoints ∪ knots), at both ends u_e:
    s_j - sum_i a_{k,i} r_i / Δ_k - sum_{k,i} w_{k,i} B_k(u_e) >= eps, where k is the knot interval
    holding the piece (no a-term outside the knots, where the hats are flat).
    Works in any consistent units (here the fit's normalised ones: r/Δ is scale free).
    """
    from dhcvt.hysteresis.parameters import _hat_np

    b = np.array(p.slope_breakpoints)
    knots = np.array(p.density_knots)
    r = np.array(p.thresholds)
    K, n, Gs = knots.size, r.size, len(p.slopes)
    m = Gs + K * n
    n_aux = (K - 1) * n
    width = m + 1 + n_aux
    rows, rhs = [], []
    for k in range(K - 1):
        for i in range(n):
            for sign in (1.0, -1.0):
                row = np.zeros(width)
                row[m + 1 + k * n + i] = 1.0
                row[Gs + (k + 1) * n + i] -= sign
                row[Gs + k * n + i] += sign
                rows.append(row)
                rhs.append(0.0)
    pts = np.unique(np.concatenate([b, knots]))
    far = [float(pts.min()) - 1.0, float(pts.max()) + 1.0]
    edges = np.concatenate([[far[0]], pts, [far[1]]])
    h_lo, h_pk, h_hi = p._hats()
    for a, e in zip(edges[:-1], edges[1:], strict=True):
        mid = 0.5 * (a + e)
        j = int(np.searchsorted(b, mid))
        kint = int(np.searchsorted(knots, mid)) - 1  # knot interval index, -1 / K-1 outside
        for u_e in (a, e):
            row = np.zeros(width)
            row[j] = 1.0
            for k in range(K):
                row[Gs + k * n : Gs + (k + 1) * n] -= _hat_np(u_e, h_lo[k], h_pk[k], h_hi[k])
            if 0 <= kint < K - 1:
                row[m + 1 + kint * n : m + 1 + (kint + 1) * n] -= r / (knots[kint + 1] - knots[kint])
            rows.append(row)
            rhs.append(eps)
    return np.array(rows), np.array(rhs), n_aux
