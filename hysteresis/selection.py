"""Model choice on held-out data: which family, how many operators, which threshold range.

Every candidate is scored on a held-out tail by its RMS error *and* its maximum error (the
worst case is where an experiment fails; report §6.2). The reference is the candidate whose
worse relative standing, :math:`\\max(\\mathrm{RMSE}_i/\\min \\mathrm{RMSE},\\ \\max_i/\\min \\max)`, is smallest;
a smaller model is preferred only when both its errors are within tolerance of the reference's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.hysteresis.metrics import fit_metrics
from dhcvt.hysteresis.models import ModifiedPrandtlIshlinskii, PrandtlIshlinskii
from dhcvt.hysteresis.play import _as_signal

from .generalized import GeneralizedPrandtlIshlinskii
from .preisach import KrasnoselskiiPokrovskii

__all__ = ["Candidate", "CandidateResult", "ModelSelection", "select_model", "default_candidates"]

_CLASSES = {
    "pi": PrandtlIshlinskii,
    "modified-pi": ModifiedPrandtlIshlinskii,
    "generalized-pi": GeneralizedPrandtlIshlinskii,
    "preisach": KrasnoselskiiPokrovskii,
}


@dataclass(frozen=True)
class Candidate:
    """One model to try: ``kind`` is ``"pi"``, ``"modified-pi"``, ``"generalized-pi"`` or
    ``"preisach"`` (KP kernels); ``options`` are the estimator's keyword arguments (as a tuple
    of (name, value) pairs, immutable)."""

    kind: str
    options: tuple[tuple[str, Any], ...] = ()

    def build(self) -> Any:
        try:
            cls = _CLASSES[self.kind]
        except KeyError:
            raise InvalidParameterError(f"candidate kind {self.kind!r} unknown; expected one of {sorted(_CLASSES)}") from None
        return cls(**dict(self.options))

    @property
    def label(self) -> str:
        return self.kind + "(" + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.options) + ")"


@dataclass(frozen=True)
class CandidateResult:
    """Scores of one candidate; errors in output units."""

    candidate: Candidate
    n_parameters: int
    train_rmse: float
    holdout_rmse: float
    holdout_max_abs_error: float
    holdout_fit_percent: float
    holdout_rmse_percent_of_span: float = float("nan")
    holdout_max_abs_error_percent_of_span: float = float("nan")
    fit_time_s: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.candidate.label,
            "kind": self.candidate.kind,
            "options": dict(self.candidate.options),
            "n_parameters": self.n_parameters,
            "train_rmse": self.train_rmse,
            "holdout_rmse": self.holdout_rmse,
            "holdout_max_abs_error": self.holdout_max_abs_error,
            "holdout_fit_percent": self.holdout_fit_percent,
            "holdout_rmse_percent_of_span": self.holdout_rmse_percent_of_span,
            "holdout_max_abs_error_percent_of_span": self.holdout_max_abs_error_percent_of_span,
            "fit_time_s": self.fit_time_s,
        }


@dataclass(frozen=True)
class ModelSelection:
    """Outcome of :func:`select_model`.

    Attributes
    ----------
    results : tuple of CandidateResult
        Every candidate tried, in the order given.
    chosen : int
        Index of the chosen candidate in ``results``.
    reason : str
        Why it was chosen, with the numbers.
    model : estimator
        The chosen candidate refitted on all the data.
    """

    results: tuple[CandidateResult, ...]
    chosen: int
    reason: str
    model: Any

    def to_frame(self):
        import pandas as pd

        return pd.DataFrame([r.to_dict() for r in self.results])

    def table(self) -> str:
        """The candidates as text, one per line: held-out RMS and max error (output units and
        % of the held-out output span), parameters; the chosen one marked with ``*``."""
        lines = [f"  {'candidate':58s} {'params':>6s} {'RMS':>11s} {'(%span)':>8s} {'max':>11s} {'(%span)':>8s}"]
        for i, r in enumerate(self.results):
            mark = "*" if i == self.chosen else " "
            lines.append(
                f"{mark} {r.candidate.label:58s} {r.n_parameters:6d} {r.holdout_rmse:11.4g} {r.holdout_rmse_percent_of_span:8.3g} "
                f"{r.holdout_max_abs_error:11.4g} {r.holdout_max_abs_error_percent_of_span:8.3g}"
            )
        return "\n".join(lines)


def default_candidates(n_operators: Sequence[int] = (8, 16, 32)) -> tuple[Candidate, ...]:
    """Every family: the classical PI with each ``n_operators`` and a full or narrow threshold
    range (narrow: ``max_threshold`` = span/8, resolving narrow loops); the modified PI with 8
    stops and 1, 3 or 5 density knots; the generalized PI with tanh envelopes (symmetric with
    the first two ``n_operators``, asymmetric with the first); the KP Preisach model on a
    16 x 16 and a 32 x 32 grid."""
    ops = [int(n) for n in n_operators]
    out = []
    for n in ops:
        out.append(Candidate("pi", (("n_operators", n),)))
    for n in ops:
        out.append(Candidate("pi", (("n_operators", n), ("threshold_fraction", 0.125))))
    for knots in (1, 3, 5):
        out.append(Candidate("modified-pi", (("n_operators", 8), ("n_knots", knots), ("n_segments", 8))))
    for n in ops[:2]:
        out.append(Candidate("generalized-pi", (("n_operators", n),)))
    out.append(Candidate("generalized-pi", (("n_operators", ops[0]), ("asymmetric", True))))
    for levels in (16, 32):
        out.append(Candidate("preisach", (("n_levels", levels),)))
    return tuple(out)


def _materialise(c: Candidate, u_span: float) -> Candidate:
    opts = dict(c.options)
    frac = opts.pop("threshold_fraction", None)
    if frac is not None:
        opts["max_threshold"] = float(frac) * u_span
    return Candidate(c.kind, tuple(opts.items()))


def _standing(results: Sequence[CandidateResult]) -> list[float]:
    """:math:`\\max(\\mathrm{RMSE}_i / \\min \\mathrm{RMSE},\\ \\max_i / \\min \\max)` of every candidate."""
    tiny = 1e-300
    best_rmse = max(min(r.holdout_rmse for r in results), tiny)
    best_max = max(min(r.holdout_max_abs_error for r in results), tiny)
    return [max(r.holdout_rmse / best_rmse, r.holdout_max_abs_error / best_max) for r in results]


def _choose(results: Sequence[CandidateResult], parsimony: float, max_error_parsimony: float) -> tuple[int, int]:
    """(chosen, reference): the reference has the best standing; the chosen one has the fewest
    parameters among those whose RMSE is within ``1 + parsimony`` and whose max error is within
    ``1 + max_error_parsimony`` of the reference's (ties: the better standing)."""
    standing = _standing(results)
    ref = min(range(len(results)), key=lambda i: standing[i])
    rmse_limit = results[ref].holdout_rmse * (1.0 + parsimony)
    max_limit = results[ref].holdout_max_abs_error * (1.0 + max_error_parsimony)
    eligible = [i for i, r in enumerate(results) if r.holdout_rmse <= rmse_limit and r.holdout_max_abs_error <= max_limit]
    chosen = min(eligible, key=lambda i: (results[i].n_parameters, standing[i]))
    return chosen, ref


def select_model(
    u: np.ndarray,
    y: np.ndarray,
    *,
    candidates: Sequence[Candidate] | None = None,
    holdout_fraction: float = 0.3,
    parsimony: float = 0.05,
    max_error_parsimony: float = 0.1,
    check: str = "raise",
    record_starts: Sequence[int] | None = None,
    n_holdout: int | None = None,
) -> ModelSelection:
    """Pick model family, number of operators and threshold range on held-out data.

    The last ``holdout_fraction`` of the samples is held out (contiguous, because the model
    has memory). Each candidate is fitted on the first part and run over the whole record
    (so the held-out part starts from the state the fit part leaves), and scored on the held-out
    part by RMS and max error. The reference candidate minimises
    :math:`\\max(\\mathrm{RMSE}_i / \\min_j \\mathrm{RMSE}_j,\\ \\max_i / \\min_j \\max_j)`; the candidate with
    the fewest parameters whose held-out RMSE is within ``(1 + parsimony)`` *and* whose held-out
    max error is within ``(1 + max_error_parsimony)`` of the reference's is chosen, then refitted
    on all samples.

    Parameters
    ----------
    u, y : array_like, shape (n_samples,)
    candidates : sequence of Candidate, optional
        Default :func:`default_candidates`. An option ``threshold_fraction`` is turned into
        ``max_threshold = threshold_fraction * span(u)``.
    holdout_fraction : float
        In (0, 1).
    parsimony : float
        Relative RMSE margin within which a smaller model is preferred.
    max_error_parsimony : float
        Relative max-error margin within which a smaller model is preferred (both margins
        must hold).
    check : {'raise', 'warn', 'ignore'}
        Representability check on the whole record (done once).
    record_starts : sequence of int, optional
        Sample indices where independent records begin (see
        :meth:`PrandtlIshlinskii.fit`); a held-out part that begins at a record start is
        predicted from a virgin state, not from the state the fit part leaves.
    n_holdout : int, optional
        Number of held-out samples (the tail); overrides ``holdout_fraction``.
    """
    u_arr = _as_signal(u, "u")
    y_arr = _as_signal(y, "y")
    if u_arr.shape != y_arr.shape:
        raise InvalidParameterError(f"u and y: expected equal lengths, got {u_arr.size} and {y_arr.size}")
    if not (0.0 < holdout_fraction < 1.0):
        raise InvalidParameterError(f"holdout_fraction: expected a value in (0, 1), got {holdout_fraction!r}")
    if not (math.isfinite(parsimony) and parsimony >= 0):
        raise InvalidParameterError(f"parsimony: expected a finite value >= 0, got {parsimony!r}")
    if not (math.isfinite(max_error_parsimony) and max_error_parsimony >= 0):
        raise InvalidParameterError(f"max_error_parsimony: expected a finite value >= 0, got {max_error_parsimony!r}")
    n_fit = int(round(u_arr.size * (1.0 - holdout_fraction))) if n_holdout is None else u_arr.size - int(n_holdout)
    if n_fit < 10 or u_arr.size - n_fit < 10:
        raise InvalidParameterError(f"holdout_fraction {holdout_fraction}: leaves {n_fit} fit and {u_arr.size - n_fit} held-out samples; need >= 10 each")
    from dhcvt.hysteresis.checks import check_representable

    if check != "ignore":
        check_representable(u_arr, y_arr).enforce(check)
    starts = [] if record_starts is None else sorted({int(i) for i in record_starts if 0 < int(i) < u_arr.size})
    span = float(np.ptp(u_arr[:n_fit]))
    cands = [_materialise(c, span) for c in (candidates if candidates is not None else default_candidates())]
    if not cands:
        raise InvalidParameterError("candidates: expected at least one candidate")
    results = []
    for c in cands:
        est = c.build()
        est.set_check("ignore")
        t0 = time.perf_counter()
        est.fit(u_arr[:n_fit], y_arr[:n_fit], record_starts=[i for i in starts if i < n_fit])
        t_fit = time.perf_counter() - t0
        y_hat = est.predict(u_arr, record_starts=starts)
        m_fit = est.fit_metrics_
        m_hold = fit_metrics(y_arr[n_fit:], y_hat[n_fit:])
        params = est.parameters_
        n_par = int(getattr(params, "n_free_parameters", params.channels().shape[1] + 1))
        results.append(
            CandidateResult(
                c, n_par, m_fit.rmse, m_hold.rmse, m_hold.max_abs_error, m_hold.fit_percent,
                m_hold.rmse_percent_of_span, m_hold.max_abs_error_percent_of_span, t_fit,
            )
        )
    chosen, ref = _choose(results, parsimony, max_error_parsimony)
    r = results[chosen]
    where = f"on the last {100 * (u_arr.size - n_fit) / u_arr.size:.3g}% of the samples"
    if chosen == ref:
        reason = (
            f"{r.candidate.label} has the best held-out RMS and max error together (RMSE {r.holdout_rmse:.6g} = "
            f"{r.holdout_rmse_percent_of_span:.3g}% of span, max error {r.holdout_max_abs_error:.6g} = "
            f"{r.holdout_max_abs_error_percent_of_span:.3g}%, fit {r.holdout_fit_percent:.4g}%) of {len(results)} "
            f"candidates {where}"
        )
    else:
        b = results[ref]
        reason = (
            f"{r.candidate.label} ({r.n_parameters} parameters) has held-out RMSE {r.holdout_rmse:.6g} and max error "
            f"{r.holdout_max_abs_error:.6g}, within {100 * parsimony:.3g}% and {100 * max_error_parsimony:.3g}% of "
            f"{b.candidate.label} ({b.n_parameters} parameters, RMSE {b.holdout_rmse:.6g}, max error "
            f"{b.holdout_max_abs_error:.6g}) {where}; the smaller model is preferred"
        )
    final = r.candidate.build()
    final.set_check("ignore")
    final.fit(u_arr, y_arr, record_starts=starts)
    return ModelSelection(tuple(results), chosen, reason, final)
