"""Estimator of the generalized Prandtl-Ishlinskii model (envelope functions, analytic inverse).

Model (see :mod:`hysteresis.generalized_parameters`):
:math:`y = o + w_0 \\bar\\gamma(u) + \\sum_{i \\ge 1} w_i S_{r_i}[u]` with generalized plays on the
loading/unloading envelopes :math:`\\gamma_l, \\gamma_r` (Al Janaideh, Rakheja & Su, IEEE/ASME Trans.
Mechatronics 16(4), 2011; tanh envelope :math:`a_0 \\tanh(a_1 u + a_2) + a_3`).

The fit separates the two kinds of unknowns (variable projection, Golub & Pereyra 1973): for
given envelope shapes the output is linear in the weights, which are found by bounded linear
least squares exactly as for the classical PI (every play weight :math:`w_i \\ge 0`, the direct
weight :math:`w_0 \\ge` ``min_slope`` / :math:`\\min \\bar\\gamma'` over the fit range); the few envelope
shape parameters are searched by bounded Nelder-Mead on the residual of that inner fit.
The monotonicity the inverse needs is enforced by the parametrisation and the bounds, not
checked afterwards: the envelopes are strictly increasing by construction (:math:`a_0, a_1 > 0`),
and with :math:`w_0 > 0`, :math:`w_i \\ge 0` the next-step map is strictly increasing with slope at
least ``min_slope`` on the fit range.

Envelope shapes searched, in the input normalised to :math:`x \\in [-1, 1]` over the fit range:

* ``envelope='tanh'``: :math:`\\gamma(x) = (\\tanh(kx + b) - \\tanh b) / (k \\operatorname{sech}^2 b)`
  (the published tanh form, scaled so :math:`\\gamma(0) = 0, \\gamma'(0) = 1`), with
  :math:`k \\in [0.01, 2.5]`, :math:`b \\in [-1.5, 1.5]` (the envelope slope stays above
  :math:`\\operatorname{sech}^2 4 \\approx 1.3 \\cdot 10^{-3}` of its peak on the range, which keeps
  :math:`\\gamma^{-1}` well conditioned);
* ``envelope='affine'``: :math:`\\gamma(x) = x` (then a symmetric model is the classical PI);
* ``asymmetric=True``: the unloading envelope gets its own shape and a scale and shift,
  :math:`\\gamma_r = g\\,\\gamma_{k_2, b_2} + d` (tanh) or :math:`\\gamma_r = g x + d` (affine), searched
  from the symmetric optimum; the inverse is then the bracketing one.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np
from scipy.optimize import minimize

from . import play as _k
from .checks import check_representable
from .envelope import Envelope
from .errors import InvalidParameterError
from .experiments import check_start_state, experiment_bounds
from .experiments import start_state as start_state_of
from .generalized_parameters import GeneralizedPIParameters
from .inverse import BracketingInverse, InverseGeneralizedPI
from .models import (
    ConvergenceWarning,
    _bounded_solve,
    _chunk_for,
    _PIEstimator,
    _record_starts,
    _sample_weight,
)

__all__ = ["GeneralizedPrandtlIshlinskii"]

_K_BOUNDS = (0.01, 2.5)
_B_BOUNDS = (-1.5, 1.5)


def _tanh_shape(k: float, b: float, g: float = 1.0, d: float = 0.0) -> Envelope:
    """:math:`g (\\tanh(kx + b) - \\tanh b) / (k \\operatorname{sech}^2 b) + d` as an Envelope."""
    a0 = g * math.cosh(b) ** 2 / k
    return Envelope("tanh", (a0, k, b, d - a0 * math.tanh(b)))


def _gpi_normal_equations(
    x: np.ndarray,
    yn: np.ndarray,
    params: GeneralizedPIParameters,
    starts: np.ndarray,
    start_state: str = "virgin",
    weight: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """(AᵀWA, AᵀWy, yᵀWy) of ``yn ≈ o + sum_c w_c z_c`` (last unknown: the offset), by chunks;
    every record starts from ``start_state`` at ``starts``; samples of weight 0 are run, not fitted."""
    P = params.channels()
    E = params.envelope_array()
    m = P.shape[1]
    G = np.zeros((m + 1, m + 1))
    b = np.zeros(m + 1)
    yy = 0.0
    chunk = _chunk_for(m)
    for a, e in experiment_bounds(x.size, starts):
        z = start_state_of(params, x[a:e], start_state)
        for start in range(a, e, chunk):
            stop = min(start + chunk, e)
            F = _k._gpi_channel_matrix(x[start:stop], P, E, z)
            ys = yn[start:stop]
            if weight is not None:  # a weighted chunk: rows scaled by sqrt(w) keep AᵀA symmetric (one syrk)
                ws = weight[start:stop]
                F, ys = F * np.sqrt(ws)[:, None], ys * np.sqrt(ws)
                ones = np.sqrt(ws)
            else:
                ones = np.ones(stop - start)
            G[:m, :m] += F.T @ F
            colsum = ones @ F
            G[:m, m] += colsum
            G[m, :m] += colsum
            G[m, m] += float(ones @ ones)
            b[:m] += F.T @ ys
            b[m] += float(ones @ ys)
            yy += float(ys @ ys)
    return G, b, yy


class GeneralizedPrandtlIshlinskii(_PIEstimator):
    """Generalized PI model with tanh (or affine) envelopes; analytic inverse when symmetric.

    Parameters
    ----------
    n_operators : int
        Channels including the direct term (r_0 = 0); >= 1.
    envelope : {'tanh', 'affine'}
        Envelope form (module docstring).
    asymmetric : bool
        Different loading and unloading envelopes (asymmetric loops; bracketing inverse).
    max_threshold : float, optional
        Largest play threshold in play units of the normalised envelope (the envelope maps the
        fit input range to about [-1, 1]); default half the span of the mean envelope over the
        fit data. The thresholds are :math:`r_i = (i - 1/2) r_{max} / (n - 1)`.
    min_slope : float, optional
        Lower bound of the next-step slope on the fit range, output units per input unit
        (default ``1e-3 * span(y) / span(u)``).
    max_search_samples : int
        The envelope search runs on at most this many samples (every k-th); the final weights
        use every sample.
    check, ridge
        As for :class:`~hysteresis.PrandtlIshlinskii`.

    Attributes
    ----------
    parameters_ : GeneralizedPIParameters
    input_range_, fit_metrics_, final_state_, representability_
        As for :class:`~hysteresis.PrandtlIshlinskii`.
    envelope_search_ : dict
        Shape parameters found, the objective and the number of evaluations.

    Examples
    --------
    >>> u = 2.0 * np.sin(np.linspace(0.0, 6 * np.pi, 600)) * np.linspace(1.0, 0.3, 600)
    >>> truth = GeneralizedPIParameters(
    ...     Envelope("tanh", (1.5, 0.6, 0.2, 0.0)), Envelope("tanh", (1.5, 0.6, 0.2, 0.0)),
    ...     thresholds=(0.0, 0.1, 0.3), weights=(1.0, 0.4, 0.3))
    >>> y = truth.evaluate(u, truth.virgin_state(u[0]))
    >>> model = GeneralizedPrandtlIshlinskii(n_operators=6, check="ignore").fit(u, y)
    >>> bool(model.fit_metrics_.rmse_percent_of_span < 0.5)
    True
    >>> bool(np.max(np.abs(model.inverse().predict(model.predict(u)) - u)) < 1e-9)
    True
    """

    _model_name = GeneralizedPIParameters.model_type
    _param_names = ("n_operators", "envelope", "asymmetric", "max_threshold", "min_slope", "max_search_samples", "check", "ridge")

    def __init__(
        self,
        n_operators: int = 12,
        *,
        envelope: str = "tanh",
        asymmetric: bool = False,
        max_threshold: float | None = None,
        min_slope: float | None = None,
        max_search_samples: int = 2500,
        check: str = "raise",
        ridge: float = 1e-12,
    ) -> None:
        self.n_operators = n_operators
        self.envelope = envelope
        self.asymmetric = asymmetric
        self.max_threshold = max_threshold
        self.min_slope = min_slope
        self.max_search_samples = max_search_samples
        self.check = check
        self.ridge = ridge

    # --- structure in normalised units ------------------------------------------------------
    def _envelopes(self, theta: np.ndarray) -> tuple[Envelope, Envelope]:
        """Envelopes of the shape vector: 2 (tanh) or 0 (affine) numbers give symmetric
        envelopes, 6 or 2 asymmetric ones (the symmetric search comes first)."""
        if self.envelope == "tanh":
            gl = _tanh_shape(theta[0], theta[1])
            if theta.size == 2:
                return gl, gl
            return gl, _tanh_shape(theta[2], theta[3], math.exp(theta[4]), theta[5])
        gl = Envelope.identity()
        if theta.size == 0:
            return gl, gl
        return gl, Envelope("affine", (math.exp(theta[0]), theta[1]))

    def _template(self, theta: np.ndarray, x: np.ndarray) -> GeneralizedPIParameters:
        gl, gr = self._envelopes(theta)
        n = int(self.n_operators)
        if self.max_threshold is None:
            ends = 0.5 * (np.asarray(gl(np.array([-1.0, 1.0]))) + np.asarray(gr(np.array([-1.0, 1.0]))))
            r_max = 0.5 * float(ends[1] - ends[0])
        else:
            r_max = float(self.max_threshold)
        r = r_max * (np.arange(1, n) - 0.5) / max(n - 1, 1)
        return GeneralizedPIParameters(gl, gr, tuple(np.concatenate([[0.0], r])), tuple(np.zeros(n)))

    def _lower(self, template: GeneralizedPIParameters, slope_n: float) -> np.ndarray:
        lower = np.zeros(template.n_operators)
        m = 0.5 * (template.loading_envelope.min_slope_on(-1.0, 1.0) + template.unloading_envelope.min_slope_on(-1.0, 1.0))
        lower[0] = slope_n / m
        return lower

    def _inner(
        self, theta: np.ndarray, x: np.ndarray, yn: np.ndarray, starts: np.ndarray, slope_n: float,
        weight: np.ndarray | None = None,
    ) -> tuple[float, np.ndarray, GeneralizedPIParameters]:
        template = self._template(theta, x)
        G, b, yy = _gpi_normal_equations(x, yn, template, starts, self.start_state_, weight)
        full = _bounded_solve(G, b, self._lower(template, slope_n), float(self.ridge))
        sse = max(yy - 2.0 * float(b @ full) + float(full @ G @ full), 0.0)
        return sse, full, template

    def _check_own(self) -> None:
        n = self.n_operators
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise InvalidParameterError(f"n_operators: expected an integer >= 1, got {n!r}")
        if self.envelope not in ("tanh", "affine"):
            raise InvalidParameterError(f"envelope: expected 'tanh' or 'affine', got {self.envelope!r}")
        if not isinstance(self.asymmetric, bool):
            raise InvalidParameterError(f"asymmetric: expected True or False, got {self.asymmetric!r}")
        if self.max_threshold is not None and not (math.isfinite(self.max_threshold) and self.max_threshold > 0):
            raise InvalidParameterError(f"max_threshold: expected a finite value > 0 or None, got {self.max_threshold!r}")
        m = self.max_search_samples
        if isinstance(m, bool) or int(m) != m or m < 10:
            raise InvalidParameterError(f"max_search_samples: expected an integer >= 10, got {m!r}")

    # --- estimator API ----------------------------------------------------------------------
    def fit(
        self,
        u: np.ndarray,
        y: np.ndarray,
        *,
        t_s: np.ndarray | None = None,
        record_starts: Sequence[int] | None = None,
        start_state: str = "virgin",
        sample_weight: np.ndarray | None = None,
    ) -> GeneralizedPrandtlIshlinskii:
        """Fit to input ``u`` and output ``y`` (both shape (n_samples,)); arguments and checks as
        :meth:`PrandtlIshlinskii.fit <hysteresis.PrandtlIshlinskii.fit>`."""
        u_arr, y_arr = self._fit_data(u, y)
        self._check_hyperparameters()
        self._check_own()
        if self.check != "ignore":
            report = check_representable(u_arr, y_arr, t_s=t_s)
            report.enforce(self.check)
            self.representability_ = report
        starts = _record_starts(record_starts, u_arr.size)
        self.start_state_ = check_start_state(start_state)
        weight = _sample_weight(sample_weight, u_arr.size)
        wts = np.ones(u_arr.size) if weight is None else weight
        centre = 0.5 * (float(u_arr.max()) + float(u_arr.min()))
        scale = 0.5 * float(np.ptp(u_arr))
        y_mean = float(np.average(y_arr, weights=wts))
        y_scale = float(np.sqrt(np.average((y_arr - y_mean) ** 2, weights=wts))) or 1.0
        x = (u_arr - centre) / scale
        yn = (y_arr - y_mean) / y_scale
        min_slope = self.min_slope
        if min_slope is None:
            min_slope = 1e-3 * max(float(np.ptp(y_arr)), 1e-300) / float(np.ptp(u_arr))
        slope_n = float(min_slope) * scale / y_scale

        # envelope search on a decimated record (every k-th sample keeps the input sequence)
        stride = max(1, math.ceil(x.size / int(self.max_search_samples)))
        xs, ys = x[::stride], yn[::stride]
        ws = None if weight is None else weight[::stride]
        if ws is not None and np.count_nonzero(ws) == 0:
            ws = None
        starts_s = np.unique((starts + stride - 1) // stride)
        starts_s = starts_s[(starts_s > 0) & (starts_s < xs.size)]
        n_eval = 0

        def objective(theta: np.ndarray) -> float:
            nonlocal n_eval
            n_eval += 1
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                return self._inner(np.asarray(theta, dtype=float), xs, ys, starts_s, slope_n, ws)[0]

        theta = np.zeros(0)
        if self.envelope == "tanh":
            grid = [(k, b) for k in (0.1, 0.6, 1.2, 2.0) for b in (-0.9, 0.0, 0.9)]
            theta = np.array(min(grid, key=lambda t: objective(np.array(t))), dtype=float)
            theta = self._search(objective, theta, [_K_BOUNDS, _B_BOUNDS])
        if self.asymmetric:
            if self.envelope == "tanh":
                start = np.concatenate([theta, theta, [0.0, 0.0]])
                bounds = [_K_BOUNDS, _B_BOUNDS, _K_BOUNDS, _B_BOUNDS, (-1.0, 1.0), (-1.0, 1.0)]
            else:
                start = np.zeros(2)
                bounds = [(-1.0, 1.0), (-1.0, 1.0)]
            theta = self._search(objective, start, bounds)
        search_sse = objective(theta) if theta.size else float("nan")

        sse, full, template = self._inner(theta, x, yn, starts, slope_n, weight)
        m = template.n_operators
        w = full[:m] * y_scale
        offset = y_mean + y_scale * float(full[m])
        w[1:] = np.maximum(w[1:], 0.0)
        gl = template.loading_envelope.in_input_units(centre, scale)
        gr = gl if template.symmetric else template.unloading_envelope.in_input_units(centre, scale)
        self.parameters_ = GeneralizedPIParameters(gl, gr, template.thresholds, tuple(w), offset)
        self.input_range_ = (float(u_arr.min()), float(u_arr.max()))
        self.envelope_search_ = {
            "shape_parameters": [float(v) for v in theta],
            "search_rms_normalised": math.sqrt(search_sse / max(xs.size, 1)) if theta.size else None,
            "n_evaluations": n_eval,
            "search_stride": stride,
        }
        self._fit_summary(u_arr, y_arr, starts, weight)
        return self

    @staticmethod
    def _search(objective, start: np.ndarray, bounds: list[tuple[float, float]]) -> np.ndarray:
        res = minimize(
            objective, start, method="Nelder-Mead", bounds=bounds,
            options={"xatol": 1e-4, "fatol": 1e-12, "maxiter": 60 * len(start), "maxfev": 80 * len(start)},
        )
        best = np.asarray(res.x, dtype=float)
        return best if objective(best) <= objective(start) else np.asarray(start, dtype=float)

    def inverse(
        self, valid_input_range: tuple[float, float] | None = None, *, method: str = "auto", tolerance: float | None = None
    ) -> InverseGeneralizedPI | BracketingInverse:
        """Inverse (immutable) clamped to ``valid_input_range`` (default: the fit input range).

        ``method='auto'``: analytic (:class:`InverseGeneralizedPI`) for symmetric envelopes,
        bracketing otherwise; ``'bracketing'`` forces the exact per-sample bracketing inverse
        (``tolerance`` as for :class:`BracketingInverse`).
        """
        params = self._fitted()
        rng = valid_input_range or self.input_range_
        if method not in ("auto", "analytic", "bracketing"):
            raise InvalidParameterError(f"method: expected 'auto', 'analytic' or 'bracketing', got {method!r}")
        if method == "bracketing" or (method == "auto" and not params.symmetric):
            return BracketingInverse.from_forward(params, rng, tolerance)
        return InverseGeneralizedPI.from_forward(params, rng)
