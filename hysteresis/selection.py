"""Model choice by cross-validation: which family, how many operators, which threshold range.

A model is chosen to predict, and to be inverted, on trajectories it was not fitted on. Every
candidate is therefore scored on held-out parts of the data (:mod:`hysteresis.folds`): each
experiment in turn when there are two or more (leave one experiment out), else each branch
between input reversals of a record with minor loops inside its major loop (the minor loops
decide), blocks of the record between reversals, so that minor loops are held out too, or
blocks of steps for a short staircase. Scores are the RMS error *and* the maximum error over all held-out samples (the
worst case is where an experiment fails; report §6.2), each also as a fraction of the output
span of the experiment it belongs to (so loops of different amplitude count alike).

A held-out experiment decides the choice only when it lies between the experiments fitted:
its input stays inside their range (within :data:`EXTRAPOLATION_TOLERANCE` of it; no family
here extrapolates) and its input span is at least the smallest span fitted divided by
:data:`AMPLITUDE_FACTOR` (a loop much smaller than every loop fitted is an amplitude the fit has
not seen: a law that does not obey the Masing rules changes its loop shape with the
amplitude, which a model fitted on one amplitude cannot know). Other experiments are scored and
shown but do not decide. When none decides (two experiments at two amplitudes: one
extrapolates in range, the other in amplitude), the choice is made on blocks between reversals
of every experiment held out together (:func:`hysteresis.folds.experiment_blocks`): the model
used is fitted on loops of every amplitude, and a family that cannot fit them all at once, or
overfits them, shows it on the blocks. On the laws of the tests this ranks first the family that
predicts the amplitudes between those fitted best, where leaving the larger experiment out
alone (fitted on the largest, predicting the smallest) did not.

The reference is the candidate whose worse relative standing,
:math:`\\max(\\mathrm{RMS}_i/\\min \\mathrm{RMS},\\ \\max_i/\\min \\max)` (errors as % of span), is
smallest; a smaller model is preferred only when both its errors are within tolerance of the
reference's. A candidate the data cannot determine is shown, not ranked: a Preisach density
needs first-order reversal curves, i.e. input reversals at most levels of its grid
(Mayergoyz 1991, ch. 1; Tan, Venkataraman & Krishnaprasad 2001); with reversals at fewer than
half of its levels the KP family is reported as undetermined. A candidate with more free
parameters than the samples a fold fits (a short staircase) is reported so, and not fitted.

What each family can and cannot predict, measured with the laws of the tests
(``tests/independent_laws.py``; fitted on the smallest and the largest of five loop amplitudes,
0.3 to 1.3, noise 0.1 % of span, the three between predicted; worst RMS / max error of the
three, % of each loop's span; default candidates with 8 and 16 operators; each family's cell
is its candidate that predicts best by the same standing as the choice; * the family ranked
first by the cross-validation):

================================  ============  ============  ===========  ===========  ==========
law (C-H: Coleman-Hodgdon)        classical PI  modified PI   generalized  KP (shown,   the choice
                                                              PI           not ranked)
================================  ============  ============  ===========  ===========  ==========
Iwan (Masing)                     0.11 / 0.37   0.67 / 1.7 *  0.12 / 0.39  1.3 / 3.3    1.3 / 2.9
Iwan + exp. part 0.3              5.2 / 8.2     0.48 / 1.3 *  0.83 / 2.0   1.2 / 3.0    0.91 / 2.1
backlash + C-H, alpha 8, no exp.  0.38 / 1.7 *  0.46 / 1.6    0.61 / 2.4   2.4 / 7.0    0.38 / 1.7
backlash + C-H, alpha 8           6.6 / 9.6     0.98 / 2.6 *  1.4 / 3.8    3.3 / 11     0.98 / 2.6
backlash + C-H, alpha 4           7.3 / 12      3.6 / 5.7     2.7 / 4.3 *  4.5 / 12     2.7 / 5.9
backlash 0.1 + tanh               10 / 14       1.5 / 4.2     1.7 / 3.5 *  2.7 / 8.7    1.6 / 4.1
backlash 0.1 + tanh, 1 : 0.3      14 / 24       6.5 / 18      4.4 / 9.6 *  3.1 / 13     4.2 / 10
Bouc-Wen read backwards           4.7 / 8.5     3.9 / 8.1     3.5 / 6.4 *  3.9 / 9.4    3.5 / 6.4
Bouc-Wen backwards + exp. 0.3     5.0 / 10      2.6 / 5.6     2.7 / 5.7 *  2.4 / 4.6    3.0 / 5.7
================================  ============  ============  ===========  ===========  ==========

What follows:

* classical PI: one odd-symmetric loop shape (the Masing rule); every weight follows from the
  branch after one reversal, so loops of other amplitudes follow exactly for a Masing law
  (Iwan's law, a Coleman-Hodgdon law whose branches have settled at every amplitude) and not
  for a static nonlinearity before or after the hysteresis (backlash + tanh: 10 %);
* modified PI: a Masing hysteresis plus an asymmetric static curve (Iwan's law with an
  exponential part: 0.5 / 1.3); with several density knots it needs reversals at the levels of
  each knot (on the simulator's minor loops and sweep, 5 knots: 6.2 % max error on the other
  experiment, against 1.1 % for a PI);
* generalized PI: the envelope bends the input before the plays, the most robust family where
  the loop shape changes with the amplitude (backlash + tanh, Coleman-Hodgdon with slowly
  settling branches, Bouc-Wen read backwards), but there it does not reach 2 % / 4 %: these
  laws do not obey the Masing rules, and two amplitudes do not say how the shape changes
  between them;
* KP Preisach: any law with wiping-out and congruent minor loops, but only where the data hold
  reversal curves from most of its levels; two loops reverse at four levels, so it is shown,
  not ranked;
* a Bouc-Wen law read forwards has a stop-like branch (slope high after a reversal, then
  falling), which plays with non-negative weights cannot make: the PI families fit it with zero
  play weights, a static curve, and win only where its loops are thin.

Known limit of the blocks of every experiment: each held-out block has its amplitude in the
fit too, so they score interpolation within the amplitudes fitted, not between them. A model
with more parameters that fits both amplitudes closely can rank first and predict the
amplitudes between worse: on Iwan's law a modified PI with reversal thresholds (1.3 / 2.9)
ranks above the classical PI (0.11 / 0.37). Letting the smaller experiment decide as well
(fitted on the larger) ranked the PI first there, but took a modified PI on the Bouc-Wen law
read backwards (4.2 / 8.4 against 3.5 / 6.4), so it is not done.

Minor loops of later records, the choice made on one record (a major loop of amplitude 1.2
with reversals inside it; later records: three cycles of amplitude 0.3 about 0.5, -0.4 and 0;
ratio of the choice's max error to the best candidate's, noise draws 5, 6, 7). Each branch
between reversals held out alone, the minor loops' branches deciding (:mod:`hysteresis.folds`):
Iwan's law with an exponential part 1.00, 1.06, 1.08; Bouc-Wen read backwards, asymmetric
1.00 each; symmetric 1.13 each (the 8-operator PI, max error 0.335, against a modified PI with
one knot and reversal thresholds, 0.297: their standings on the held-out minor loops, 1.064 and
1.068, differ by less than the noise draws move them); backlash + Coleman-Hodgdon 1.15, 1.07,
1.07 (the cross-validation ranks the best, a modified PI with 5 knots, first on every draw; a
smaller model within the ``parsimony`` and ``max_error_parsimony`` margins is then taken, an
asymmetric generalized PI or a modified PI with 3 knots; with both margins zero: 1.00 each). Five
blocks of several branches, each minor loop pooled with a full-span branch, gave 1.00, 1.06,
1.08; 1.00, 1.28, 1.00; 1.21 each; 1.15, 1.11, 1.13. Other rules measured on the same records
and not taken: every branch deciding (1.25 and 1.28 on two draws of the asymmetric Bouc-Wen
law), the worst branch instead of the pooled errors (Coleman-Hodgdon 1.15, 1.11, 1.13),
pairs of branches (as the five blocks). A record without reversals inside its
major loop (only a centred smaller loop) holds nothing of off-centre minor loops: ratios 1.44
(Bouc-Wen, asymmetric) and 1.76 (Iwan), with five blocks.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np

from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.hysteresis.metrics import fit_metrics
from dhcvt.hysteresis.models import ModifiedPrandtlIshlinskii, PrandtlIshlinskii
from dhcvt.hysteresis.play import _as_signal

from .experiments import check_start_state, experiment_bounds
from .folds import (
    DEFAULT_N_BLOCKS,
    DEFAULT_N_JOINT_BLOCKS,
    Fold,
    experiment_blocks,
    record_folds,
    reversal_indices,
)
from .generalized import GeneralizedPrandtlIshlinskii
from .preisach import KrasnoselskiiPokrovskii

__all__ = ["Candidate", "CandidateResult", "FoldScore", "ModelSelection", "select_model", "default_candidates"]

#: A held-out experiment's input may leave the fitted range by this fraction of it.
EXTRAPOLATION_TOLERANCE = 0.02
#: A held-out experiment whose input span is smaller than the smallest span fitted divided by
#: this factor is a loop amplitude the fit has not seen (it does not decide).
AMPLITUDE_FACTOR = 2.0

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
class FoldScore:
    """Errors of one candidate on one held-out part (output units, and % of the output span of
    the experiment the part belongs to)."""

    label: str
    n_samples: int
    rmse: float
    max_abs_error: float
    span: float
    decides: bool = True

    @property
    def rmse_percent_of_span(self) -> float:
        return 100.0 * self.rmse / self.span if self.span > 0 else float("nan")

    @property
    def max_abs_error_percent_of_span(self) -> float:
        return 100.0 * self.max_abs_error / self.span if self.span > 0 else float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label, "n_samples": self.n_samples, "rmse": self.rmse, "max_abs_error": self.max_abs_error,
            "rmse_percent_of_span": self.rmse_percent_of_span,
            "max_abs_error_percent_of_span": self.max_abs_error_percent_of_span, "decides": self.decides,
        }


@dataclass(frozen=True)
class CandidateResult:
    """Cross-validated scores of one candidate; errors in output units (``holdout_*``: over the
    held-out samples of the folds that decide; ``*_percent_of_span``: relative to each
    experiment's output span, pooled). ``undetermined`` says why the data cannot determine
    the candidate (then it is not ranked), empty otherwise."""

    candidate: Candidate
    n_parameters: int
    train_rmse: float
    holdout_rmse: float
    holdout_max_abs_error: float
    holdout_fit_percent: float
    holdout_rmse_percent_of_span: float = float("nan")
    holdout_max_abs_error_percent_of_span: float = float("nan")
    fit_time_s: float = float("nan")
    folds: tuple[FoldScore, ...] = ()
    undetermined: str = ""

    def to_dict(self) -> dict[str, Any]:
        """As JSON: scores that were not computed (an undetermined candidate) are None."""
        out = self._dict()
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}

    def _dict(self) -> dict[str, Any]:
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
            "undetermined": self.undetermined,
            "folds": [f.to_dict() for f in self.folds],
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
    folds : tuple of Fold
        The held-out parts (:mod:`hysteresis.folds`).
    scheme : str
        How they were made, in words.
    """

    results: tuple[CandidateResult, ...]
    chosen: int
    reason: str
    model: Any
    folds: tuple[Fold, ...] = ()
    scheme: str = ""

    def to_frame(self):
        import pandas as pd

        return pd.DataFrame([r.to_dict() for r in self.results])

    def to_dict(self) -> dict[str, Any]:
        """The record the compensator document keeps: chosen label, reason, how the data were
        held out, each fold, and every candidate with its per-fold scores."""
        return {
            "chosen": self.results[self.chosen].candidate.label,
            "reason": self.reason,
            "cross_validation": self.scheme,
            "held_out": [f.to_dict() for f in self.folds],
            "candidates": [r.to_dict() for r in self.results],
        }

    def table(self, *, per_fold: bool = False) -> str:
        """The candidates as text, one per line: cross-validated RMS and max error (output
        units and % of span), parameters; the chosen one marked with ``*``; a candidate the
        data cannot determine says so instead of its scores. ``per_fold``: one line more per
        held-out part under each candidate."""
        lines = [f"  {'candidate':58s} {'params':>6s} {'RMS':>11s} {'(%span)':>8s} {'max':>11s} {'(%span)':>8s}"]
        for i, r in enumerate(self.results):
            mark = "*" if i == self.chosen else " "
            if r.undetermined:
                lines.append(f"{mark} {r.candidate.label:58s} {r.n_parameters:6d}  not ranked: {r.undetermined}")
                continue
            lines.append(
                f"{mark} {r.candidate.label:58s} {r.n_parameters:6d} {r.holdout_rmse:11.4g} {r.holdout_rmse_percent_of_span:8.3g} "
                f"{r.holdout_max_abs_error:11.4g} {r.holdout_max_abs_error_percent_of_span:8.3g}"
            )
            if per_fold:
                for f in r.folds:
                    why = "a major branch" if f.label.startswith("branch") else "not between those fitted"
                    note = "" if f.decides else f"  ({why}: shown, does not decide)"
                    lines.append(
                        f"      {'held out: ' + f.label:58s} {'':6s} {f.rmse:11.4g} {f.rmse_percent_of_span:8.3g} "
                        f"{f.max_abs_error:11.4g} {f.max_abs_error_percent_of_span:8.3g}{note}"
                    )
        return "\n".join(lines)


def default_candidates(n_operators: Sequence[int] = (8, 16, 32)) -> tuple[Candidate, ...]:
    """Every family: the classical PI with each ``n_operators`` and a full or narrow threshold
    range (narrow: ``max_threshold`` = span/8, resolving narrow loops), and with the first
    ``n_operators`` and thresholds at the reversal quantiles (``thresholds='reversals'``:
    dense where the data's loops reverse); the modified PI with 8 stops and 1, 3 or 5 density
    knots, each with thresholds spread evenly and at the reversal quantiles; the generalized
    PI with tanh envelopes (symmetric with the first two ``n_operators``, asymmetric with the
    first); the KP Preisach model on a 16 x 16 and a 32 x 32 grid."""
    ops = [int(n) for n in n_operators]
    out = []
    for n in ops:
        out.append(Candidate("pi", (("n_operators", n),)))
    for n in ops:
        out.append(Candidate("pi", (("n_operators", n), ("threshold_fraction", 0.125))))
    out.append(Candidate("pi", (("n_operators", ops[0]), ("thresholds", "reversals"))))
    for knots in (1, 3, 5):
        out.append(Candidate("modified-pi", (("n_operators", 8), ("n_knots", knots), ("n_segments", 8))))
    for knots in (1, 3, 5):
        out.append(Candidate("modified-pi", (("n_operators", 8), ("n_knots", knots), ("n_segments", 8),
                                             ("thresholds", "reversals"))))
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
    """:math:`\\max(\\mathrm{RMS}_i / \\min \\mathrm{RMS},\\ \\max_i / \\min \\max)` of every candidate
    (errors as % of span); an undetermined candidate stands at infinity."""
    tiny = 1e-300
    ranked = [r for r in results if not r.undetermined] or list(results)
    best_rmse = max(min(r.holdout_rmse_percent_of_span for r in ranked), tiny)
    best_max = max(min(r.holdout_max_abs_error_percent_of_span for r in ranked), tiny)
    return [
        math.inf if (r.undetermined and len(ranked) < len(results))
        else max(r.holdout_rmse_percent_of_span / best_rmse, r.holdout_max_abs_error_percent_of_span / best_max)
        for r in results
    ]


def _choose(results: Sequence[CandidateResult], parsimony: float, max_error_parsimony: float) -> tuple[int, int]:
    """(chosen, reference): the reference has the best standing; the chosen one has the fewest
    parameters among those whose RMS error is within ``1 + parsimony`` and whose max error is
    within ``1 + max_error_parsimony`` of the reference's (ties: the better standing)."""
    standing = _standing(results)
    ref = min(range(len(results)), key=lambda i: standing[i])
    rmse_limit = results[ref].holdout_rmse_percent_of_span * (1.0 + parsimony)
    max_limit = results[ref].holdout_max_abs_error_percent_of_span * (1.0 + max_error_parsimony)
    eligible = [
        i for i, r in enumerate(results)
        if math.isfinite(standing[i])
        and r.holdout_rmse_percent_of_span <= rmse_limit and r.holdout_max_abs_error_percent_of_span <= max_limit
    ] or [ref]
    chosen = min(eligible, key=lambda i: (results[i].n_parameters, standing[i]))
    return chosen, ref


def _count_parameters(c: Candidate, u: np.ndarray) -> int:
    """Free parameters of candidate ``c`` on input ``u``, from its structure (no fit)."""
    est = c.build()
    if isinstance(est, GeneralizedPrandtlIshlinskii):
        shape = 0 if est.envelope == "affine" else 2
        return int(est.n_operators) + 1 + shape + ((4 if shape else 2) if est.asymmetric else 0)
    template = est._structure(u)
    return int(getattr(template, "n_free_parameters", template.channels().shape[1] + 1))


def _undetermined(c: Candidate, u: np.ndarray, bounds: Sequence[tuple[int, int]], n_fitted: int) -> str:
    """Why the data cannot determine candidate ``c``, or ``""``: more free parameters than the
    fewest samples a fold fits; or a KP density of N levels without input reversals at most of
    its N levels (first-order reversal curves)."""
    n_par = _count_parameters(c, u)
    if n_par > n_fitted:
        return f"{n_par} parameters, and a fold fits only {n_fitted} samples"
    if c.kind != "preisach":
        return ""
    n_levels = int(dict(c.options).get("n_levels", 24))
    lo, hi = float(u.min()), float(u.max())
    levels: set[int] = set()
    for a, e in bounds:
        rev = reversal_indices(u[a:e]) + a
        idx = np.clip(((u[rev] - lo) / max(hi - lo, 1e-300) * n_levels).astype(int), 0, n_levels - 1)
        levels.update(int(i) for i in idx)
    if 2 * len(levels) >= n_levels:
        return ""
    return (f"the input reverses at {len(levels)} of its {n_levels} levels; a Preisach density needs reversal "
            "curves from most levels")


def _n_parameters(est: Any) -> int:
    params = est.parameters_
    return int(getattr(params, "n_free_parameters", params.channels().shape[1] + 1))


def _span(y: np.ndarray) -> float:
    return float(np.ptp(y)) if y.size else 0.0


def _decides(fold: Fold, u: np.ndarray, bounds: Sequence[tuple[int, int]]) -> bool:
    """Whether a held-out experiment lies between those fitted (module docstring): its input
    inside their range (within :data:`EXTRAPOLATION_TOLERANCE` of it) and its input span at least
    the smallest span fitted divided by :data:`AMPLITUDE_FACTOR`. Blocks and tails decide unless
    their fold says not (a major branch of a record whose minor loops decide)."""
    if fold.kind != "experiment":
        return fold.decides
    keep = [(a, e) for k, (a, e) in enumerate(bounds) if k != fold.experiment]
    lo = min(float(u[a:e].min()) for a, e in keep)
    hi = max(float(u[a:e].max()) for a, e in keep)
    held = u[fold.start:fold.stop]
    excess = max(0.0, lo - float(held.min())) + max(0.0, float(held.max()) - hi)
    smallest = min(float(np.ptp(u[a:e])) for a, e in keep)
    return excess <= EXTRAPOLATION_TOLERANCE * (hi - lo) and float(np.ptp(held)) * AMPLITUDE_FACTOR >= smallest


def _score_unit(
    c: Candidate, unit: Sequence[Fold], u: np.ndarray, y: np.ndarray, bounds: Sequence[tuple[int, int]],
    start_state: str, decides: Sequence[bool],
) -> tuple[list[tuple[FoldScore, np.ndarray]], Any, float]:
    """Fit ``c`` without the folds of ``unit`` (held out together), predict them: ([(score,
    held-out prediction)] per fold, the fitted estimator, fit time).

    An experiment fold is fitted on the other experiments only (their input range builds the
    model's structure) and predicted from the held-out experiment's own initial state; block
    and tail folds run the whole input and leave their outputs out of the fit."""
    est = c.build()
    est.set_check("ignore")
    t0 = time.perf_counter()
    if unit[0].kind == "experiment":
        fold = unit[0]
        keep = [(a, e) for k, (a, e) in enumerate(bounds) if k != fold.experiment]
        u_fit = np.concatenate([u[a:e] for a, e in keep])
        y_fit = np.concatenate([y[a:e] for a, e in keep])
        starts = list(np.cumsum([e - a for a, e in keep])[:-1])
        est.fit(u_fit, y_fit, record_starts=starts, start_state=start_state)
        t_fit = time.perf_counter() - t0
        y_hats = [est.predict(u[fold.start:fold.stop], start_state=start_state)]
    else:
        weight = np.ones(u.size)
        for fold in unit:
            weight[fold.start:fold.stop] = 0.0
        starts = [a for a, _ in bounds[1:]]
        est.fit(u, y, record_starts=starts, start_state=start_state, sample_weight=weight)
        t_fit = time.perf_counter() - t0
        y_all = est.predict(u, record_starts=starts, start_state=start_state)
        y_hats = [y_all[fold.start:fold.stop] for fold in unit]
    out = []
    for fold, y_hat, d in zip(unit, y_hats, decides, strict=True):
        a_k, e_k = bounds[fold.experiment]
        err = y_hat - y[fold.start:fold.stop]
        out.append((FoldScore(fold.label, int(err.size), float(np.sqrt(np.mean(err**2))), float(np.max(np.abs(err))),
                              _span(y[a_k:e_k]), bool(d)), y_hat))
    return out, est, t_fit


def _units(folds: Sequence[Fold]) -> list[list[int]]:
    """Indices of the folds held out together: one list per group, one per ungrouped fold."""
    units: list[list[int]] = []
    by_group: dict[int, list[int]] = {}
    for j, f in enumerate(folds):
        if f.group < 0:
            units.append([j])
        elif f.group in by_group:
            by_group[f.group].append(j)
        else:
            by_group[f.group] = [j]
            units.append(by_group[f.group])
    return units


def _pooled(scores: Sequence[FoldScore]) -> tuple[float, float, float, float]:
    """(RMS, max, RMS % of span, max % of span) over the folds' held-out samples."""
    n = np.array([f.n_samples for f in scores], dtype=float)
    rmse = float(np.sqrt(np.sum(n * np.array([f.rmse for f in scores]) ** 2) / n.sum()))
    rel = np.array([f.rmse_percent_of_span for f in scores])
    rmse_pct = float(np.sqrt(np.sum(n * rel**2) / n.sum()))
    return rmse, max(f.max_abs_error for f in scores), rmse_pct, max(f.max_abs_error_percent_of_span for f in scores)


def select_model(
    u: np.ndarray,
    y: np.ndarray,
    *,
    candidates: Sequence[Candidate] | None = None,
    holdout_fraction: float | None = None,
    parsimony: float = 0.05,
    max_error_parsimony: float = 0.1,
    check: str = "raise",
    record_starts: Sequence[int] | None = None,
    n_holdout: int | None = None,
    start_state: str = "virgin",
    experiment_names: Sequence[str] | None = None,
    n_blocks: int = DEFAULT_N_BLOCKS,
    n_joint_blocks: int = DEFAULT_N_JOINT_BLOCKS,
    executor: Executor | None = None,
) -> ModelSelection:
    """Pick model family, number of operators and threshold range by cross-validation.

    The folds (:func:`hysteresis.folds.record_folds`): leave one experiment out when
    ``record_starts`` makes two or more experiments, else ``n_blocks`` blocks of the record
    between input reversals (or of samples, for a short record); ``holdout_fraction`` or
    ``n_holdout`` hold out the record's tail only, as a single fold. Each candidate is fitted
    without each fold and scored on it (module docstring); the reference candidate minimises
    :math:`\\max(\\mathrm{RMS}_i / \\min_j \\mathrm{RMS}_j,\\ \\max_i / \\min_j \\max_j)`; the
    candidate with the fewest parameters whose cross-validated RMS is within
    ``(1 + parsimony)`` *and* whose max error is within ``(1 + max_error_parsimony)`` of the
    reference's is chosen, then refitted on all samples.

    Parameters
    ----------
    u, y : array_like, shape (n_samples,)
    candidates : sequence of Candidate, optional
        Default :func:`default_candidates`. An option ``threshold_fraction`` is turned into
        ``max_threshold = threshold_fraction * span(u)``.
    holdout_fraction : float, optional
        In (0, 1): hold out that tail fraction instead of cross-validating.
    parsimony : float
        Relative RMS margin within which a smaller model is preferred.
    max_error_parsimony : float
        Relative max-error margin within which a smaller model is preferred (both margins
        must hold).
    check : {'raise', 'warn', 'ignore'}
        Representability check on the whole record (done once).
    record_starts : sequence of int, optional
        Sample indices where experiments 2, 3, ... begin; each starts from ``start_state``
        and none passes memory to the next.
    n_holdout : int, optional
        Number of held-out samples of the tail; overrides ``holdout_fraction``.
    start_state : {'virgin', 'settled'}
        The state each experiment starts from (:mod:`hysteresis.experiments`).
    experiment_names : sequence of str, optional
        Names of the experiments, for the table and the document.
    n_blocks : int
        Blocks of a single record.
    n_joint_blocks : int
        Blocks of every experiment, held out together, when no held-out experiment lies
        between those fitted (module docstring).
    executor : concurrent.futures.Executor, optional
        Fit the candidates' folds in these workers (a process pool); the choice and every score
        are the same as without it, only ``fit_time_s`` is measured in the workers.
    """
    u_arr = _as_signal(u, "u")
    y_arr = _as_signal(y, "y")
    if u_arr.shape != y_arr.shape:
        raise InvalidParameterError(f"u and y: expected equal lengths, got {u_arr.size} and {y_arr.size}")
    if holdout_fraction is not None and not (0.0 < holdout_fraction < 1.0):
        raise InvalidParameterError(f"holdout_fraction: expected a value in (0, 1), got {holdout_fraction!r}")
    if not (math.isfinite(parsimony) and parsimony >= 0):
        raise InvalidParameterError(f"parsimony: expected a finite value >= 0, got {parsimony!r}")
    if not (math.isfinite(max_error_parsimony) and max_error_parsimony >= 0):
        raise InvalidParameterError(f"max_error_parsimony: expected a finite value >= 0, got {max_error_parsimony!r}")
    check_start_state(start_state)
    if n_holdout is None and holdout_fraction is not None:
        n_holdout = u_arr.size - int(round(u_arr.size * (1.0 - holdout_fraction)))
    from dhcvt.hysteresis.checks import check_representable

    if check != "ignore":
        check_representable(u_arr, y_arr).enforce(check)
    starts = [] if record_starts is None else sorted({int(i) for i in record_starts if 0 < int(i) < u_arr.size})
    bounds = experiment_bounds(u_arr.size, starts)
    folds, scheme = record_folds(u_arr, starts, names=experiment_names, n_blocks=n_blocks, n_holdout=n_holdout)
    decides = [_decides(f, u_arr, bounds) for f in folds]
    if folds[0].kind == "experiment" and not any(decides):
        # every held-out experiment is another amplitude or range than those fitted: the choice
        # is made on blocks of every experiment, predicted by a model fitted on all of them
        blocks, how = experiment_blocks(u_arr, starts, names=experiment_names, n_blocks=n_joint_blocks)
        folds = folds + blocks
        decides = decides + [True] * len(blocks)
        scheme = (f"{scheme}, each held out but none lies between those fitted (shown, not deciding); "
                  f"the choice on {how}")
    units = _units(folds)
    span_u = float(np.ptp(u_arr[: folds[0].start] if folds[0].kind == "tail" else u_arr))
    cands = [_materialise(c, span_u) for c in (candidates if candidates is not None else default_candidates())]
    if not cands:
        raise InvalidParameterError("candidates: expected at least one candidate")
    results = []
    n_fitted = min(
        (sum(e - a for k, (a, e) in enumerate(bounds) if k != folds[unit[0]].experiment)
         if folds[unit[0]].kind == "experiment" else u_arr.size - sum(folds[j].stop - folds[j].start for j in unit))
        for unit in units
    )
    nan = float("nan")
    whys = [_undetermined(c, u_arr, bounds, n_fitted) for c in cands]
    # every (candidate, held-out unit) fit is independent: in the executor's workers when given,
    # gathered in order, so the results are those of the loop below run in this process
    fitted = [(i, j) for i, why in enumerate(whys) if not why.endswith(" samples") for j in range(len(units))]

    def unit_args(j: int) -> tuple[list[Fold], list[bool]]:
        return [folds[k] for k in units[j]], [decides[k] for k in units[j]]

    scored: dict[tuple[int, int], Any] = {}
    if executor is not None:
        futures = {ij: executor.submit(_score_unit, cands[ij[0]], unit_args(ij[1])[0], u_arr, y_arr, bounds, start_state,
                                       unit_args(ij[1])[1])
                   for ij in reversed(fitted)}  # the larger models come last in the list: start them first
        scored = {ij: futures[ij].result() for ij in fitted}
    for i, (c, why) in enumerate(zip(cands, whys, strict=True)):
        if why.endswith(" samples"):  # not fitted at all: more unknowns than equations in a fold
            results.append(CandidateResult(c, _count_parameters(c, u_arr), nan, nan, nan, nan, nan, nan, undetermined=why))
            continue
        by_fold: dict[int, tuple[FoldScore, np.ndarray]] = {}
        train_rmse, t_total, n_par = [], 0.0, 0
        for j, unit in enumerate(units):
            unit_folds, unit_decides = unit_args(j)
            parts, est, t_fit = (scored.pop((i, j)) if (i, j) in scored
                                 else _score_unit(c, unit_folds, u_arr, y_arr, bounds, start_state, unit_decides))
            by_fold.update(zip(unit, parts, strict=True))
            train_rmse.append(est.fit_metrics_.rmse)
            n_par = _n_parameters(est)
            t_total += t_fit
        scores = [by_fold[k][0] for k in range(len(folds))]
        preds = [by_fold[k][1] for k in range(len(folds))]
        deciding = [f.decides for f in scores] if any(f.decides for f in scores) else [True] * len(scores)
        used = [f for f, d in zip(scores, deciding, strict=True) if d]
        rmse, max_err, rmse_pct, max_pct = _pooled(used)
        fit_pct = fit_metrics(
            np.concatenate([y_arr[f.start:f.stop] for f, d in zip(folds, deciding, strict=True) if d]),
            np.concatenate([p for p, d in zip(preds, deciding, strict=True) if d]),
        ).fit_percent
        results.append(
            CandidateResult(
                c, n_par, float(np.sqrt(np.mean(np.square(train_rmse)))), rmse, max_err, fit_pct, rmse_pct, max_pct,
                t_total / len(units), tuple(scores), why,
            )
        )
    if all(r.undetermined for r in results):
        raise InvalidParameterError(
            f"record of {u_arr.size} samples ({scheme}): no candidate is determined by the data; "
            + "; ".join(f"{r.candidate.label}: {r.undetermined}" for r in results)
        )
    chosen, ref = _choose(results, parsimony, max_error_parsimony)
    r = results[chosen]
    where = f"({scheme})" if folds[0].kind == "tail" else f"by cross-validation ({scheme})"
    if chosen == ref:
        reason = (
            f"{r.candidate.label} has the best held-out RMS and max error together (RMS {r.holdout_rmse:.6g} = "
            f"{r.holdout_rmse_percent_of_span:.3g}% of span, max error {r.holdout_max_abs_error:.6g} = "
            f"{r.holdout_max_abs_error_percent_of_span:.3g}%, fit {r.holdout_fit_percent:.4g}%) of {len(results)} "
            f"candidates {where}"
        )
    else:
        b = results[ref]
        reason = (
            f"{r.candidate.label} ({r.n_parameters} parameters) has held-out RMS {r.holdout_rmse_percent_of_span:.3g}% "
            f"and max error {r.holdout_max_abs_error_percent_of_span:.3g}% of span, within {100 * parsimony:.3g}% and "
            f"{100 * max_error_parsimony:.3g}% of {b.candidate.label} ({b.n_parameters} parameters, RMS "
            f"{b.holdout_rmse_percent_of_span:.3g}%, max error {b.holdout_max_abs_error_percent_of_span:.3g}%) {where}; "
            "the smaller model is preferred"
        )
    final = r.candidate.build()
    final.set_check("ignore")
    final.fit(u_arr, y_arr, record_starts=starts, start_state=start_state)
    return ModelSelection(tuple(results), chosen, reason, final, folds, scheme)
