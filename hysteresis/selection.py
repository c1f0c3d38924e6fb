"""Model choice on held-out data: which PI type, how many operators, which threshold range."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.hysteresis.metrics import fit_metrics
from dhcvt.hysteresis.models import ModifiedPrandtlIshlinskii, PrandtlIshlinskii
from dhcvt.hysteresis.play import _as_signal

__all__ = ["Candidate", "CandidateResult", "ModelSelection", "select_model", "default_candidates"]

_CLASSES = {"pi": PrandtlIshlinskii, "modified-pi": ModifiedPrandtlIshlinskii}


@dataclass(frozen=True)
class Candidate:
    """One model to try: ``kind`` is ``"pi"`` or ``"modified-pi"``; ``options`` are the
    estimator's keyword arguments (as a tuple of (name, value) pairs, immutable)."""

    kind: str
    options: tuple[tuple[str, Any], ...] = ()

    def build(self) -> PrandtlIshlinskii | ModifiedPrandtlIshlinskii:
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
    model : PrandtlIshlinskii or ModifiedPrandtlIshlinskii
        The chosen candidate refitted on all the data.
    """

    results: tuple[CandidateResult, ...]
    chosen: int
    reason: str
    model: Any

    def to_frame(self):  # noqa: ANN201 - pandas is optional here
        import pandas as pd

        return pd.DataFrame([r.to_dict() for r in self.results])


def default_candidates(n_operators: Sequence[int] = (8, 16, 32)) -> tuple[Candidate, ...]:
    """Classical PI with each ``n_operators`` and a full or narrow threshold range (narrow:
    ``max_threshold`` = span/8, resolving narrow loops), and the modified PI with 8 stops and
    1, 3 or 5 density knots."""
    out = []
    for n in n_operators:
        out.append(Candidate("pi", (("n_operators", int(n)),)))
    for n in n_operators:
        out.append(Candidate("pi", (("n_operators", int(n)), ("threshold_fraction", 0.125))))
    for knots in (1, 3, 5):
        out.append(Candidate("modified-pi", (("n_operators", 8), ("n_knots", knots), ("n_segments", 8))))
    return tuple(out)


def _materialise(c: Candidate, u_span: float) -> Candidate:
    opts = dict(c.options)
    frac = opts.pop("threshold_fraction", None)
    if frac is not None:
        opts["max_threshold"] = float(frac) * u_span
    return Candidate(c.kind, tuple(opts.items()))


def select_model(
    u: np.ndarray,
    y: np.ndarray,
    *,
    candidates: Sequence[Candidate] | None = None,
    holdout_fraction: float = 0.3,
    parsimony: float = 0.05,
    check: str = "raise",
    record_starts: Sequence[int] | None = None,
    n_holdout: int | None = None,
) -> ModelSelection:
    """Pick model type, number of operators and threshold range on held-out data.

    The last ``holdout_fraction`` of the samples is held out (contiguous, because the model
    has memory). Each candidate is fitted on the first part and run over the whole record
    (so the held-out part starts from the state the fit part leaves), and scored on the held-out
    part. The candidate with the fewest parameters whose held-out RMSE is within
    ``(1 + parsimony)`` of the best is chosen, then refitted on all samples.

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
        est.fit(u_arr[:n_fit], y_arr[:n_fit], record_starts=[i for i in starts if i < n_fit])
        y_hat = est.predict(u_arr, record_starts=starts)
        m_fit = est.fit_metrics_
        m_hold = fit_metrics(y_arr[n_fit:], y_hat[n_fit:])
        results.append(
            CandidateResult(c, est.parameters_.channels().shape[1] + 1, m_fit.rmse, m_hold.rmse, m_hold.max_abs_error, m_hold.fit_percent)
        )
    best = min(range(len(results)), key=lambda i: results[i].holdout_rmse)
    limit = results[best].holdout_rmse * (1.0 + parsimony)
    eligible = [i for i, r in enumerate(results) if r.holdout_rmse <= limit]
    chosen = min(eligible, key=lambda i: (results[i].n_parameters, results[i].holdout_rmse))
    r = results[chosen]
    if chosen == best:
        reason = (
            f"{r.candidate.label} has the lowest held-out RMSE ({r.holdout_rmse:.6g}, max error "
            f"{r.holdout_max_abs_error:.6g}, fit {r.holdout_fit_percent:.4g}%) of {len(results)} candidates "
            f"on the last {100 * holdout_fraction:.3g}% of the samples"
        )
    else:
        b = results[best]
        reason = (
            f"{r.candidate.label} ({r.n_parameters} parameters) has held-out RMSE {r.holdout_rmse:.6g}, within "
            f"{100 * parsimony:.3g}% of the best, {b.candidate.label} ({b.n_parameters} parameters, {b.holdout_rmse:.6g}); "
            "the smaller model is preferred"
        )
    final = r.candidate.build()
    final.set_check("ignore")
    final.fit(u_arr, y_arr, record_starts=starts)
    return ModelSelection(tuple(results), chosen, reason, final)
