"""Held-out parts of a record for cross-validated model choice.

A hysteresis model is chosen to predict trajectories it was not fitted on: other experiments,
other amplitudes, minor loops. The folds say what is held out:

* **experiments** (two or more in the record): leave one experiment out. The model is fitted
  on the others, with the thresholds, envelopes and grid they determine, and predicts the
  held-out one from that experiment's own initial state;
* **blocks between reversals** (a single record with at least as many monotone branches as
  blocks): consecutive branches between input reversals grouped into contiguous blocks of about
  equal length, so that every part of the record is held out once, its minor loops included,
  not only its tail. The whole input is known when predicting, so a held-out block is run
  through the model (it moves the state) but its outputs are not fitted;
* **branches of a record with minor loops** (a single record with at most
  :data:`MAX_BRANCH_FOLDS` monotone branches, some of them shorter than its longest: reversals
  inside the major loop): each branch between reversals held out alone; the branches whose
  input travel is less than :data:`MINOR_LOOP_SHARE` of the longest (minor loops, and the
  first branch from rest, which later records start with too) decide the choice, the others
  are shown (a record with no shorter branch between two reversals is cut into blocks). A
  model is chosen to predict minor loops it was not fitted on, and blocks of several branches
  mix each minor loop with a major branch whose error is of another kind (the branch after a
  reversal at the extreme of the input). It costs one fit per branch: on the benchmark's major
  loop (``benchmarks/bench_model_choice.py``, 10 branches, candidates with 8 and 16 operators)
  15.9 s CPU against 6.8 s with five blocks;
* **blocks of samples** (a single record with few reversals, e.g. a 20–30 step staircase of
  one settled point per step): contiguous blocks of steps, held out the same way;
* **blocks between reversals in every experiment** (two or more experiments, none of which
  the others predict without extrapolating, :func:`experiment_blocks`): the branches of each
  experiment grouped into :data:`DEFAULT_N_JOINT_BLOCKS` blocks, block *i* of every experiment
  held out together (one fit on all experiments without them), so that a model fitted on loops
  of every amplitude is scored on parts of each;
* **tail** (on request): the last part of the record, as a single fold.

Reversals are turning points of the input that it leaves by more than a small fraction of its
span (encoder quantisation and noise make no reversal).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InvalidParameterError
from .experiments import experiment_bounds

__all__ = ["Fold", "reversal_indices", "record_folds", "experiment_blocks"]

#: Fraction of the input span the input must retreat from an extreme to make it a reversal.
REVERSAL_TOLERANCE = 0.01
#: Blocks of a single record (cross-validation over blocks).
DEFAULT_N_BLOCKS = 5
#: Blocks of every experiment held out together (:func:`experiment_blocks`).
DEFAULT_N_JOINT_BLOCKS = 3
#: A single record with at most this many monotone branches, some of them minor loops, has one
#: fold per branch.
MAX_BRANCH_FOLDS = 12
#: A branch whose input travel is less than this share of the record's longest is a minor loop.
MINOR_LOOP_SHARE = 0.9
#: Fewest fitted samples a fold must leave.
MIN_FIT_SAMPLES = 10


@dataclass(frozen=True)
class Fold:
    """One held-out part: samples ``[start, stop)`` of the record.

    Attributes
    ----------
    label : str
        What is held out, for tables and the document (an experiment's name, or
        ``"block 2 of 5"``).
    start, stop : int
        Sample range held out.
    kind : {'experiment', 'block', 'tail'}
        Experiment folds are fitted without the held-out experiment; block and tail folds
        run the whole input with the held-out samples left out of the fit.
    experiment : int
        Index of the experiment the fold lies in.
    group : int
        Folds of one group >= 0 are held out together (one fit without all of them, blocks of
        every experiment); -1: held out alone.
    decides : bool
        Whether the fold's errors decide the choice (False: a major branch of a record whose
        minor loops decide; shown only). Experiment folds are judged by the model choice.
    """

    label: str
    start: int
    stop: int
    kind: str
    experiment: int = 0
    group: int = -1
    decides: bool = True

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"label": self.label, "kind": self.kind, "first_sample": self.start,
                               "stop_sample": self.stop, "n_samples": self.stop - self.start}
        if self.group >= 0:
            out["held_out_with_group"] = self.group
        if not self.decides:
            out["decides"] = False
        return out


def reversal_indices(u: np.ndarray, tolerance: float = REVERSAL_TOLERANCE) -> np.ndarray:
    """Indices of the input's turning points (local extremes it then leaves by more than
    ``tolerance`` × its span), in order; the first and last samples are not included."""
    u = np.asarray(u, dtype=float)
    span = float(np.ptp(u)) if u.size else 0.0
    if u.size < 3 or span <= 0:
        return np.zeros(0, dtype=np.int64)
    tol = tolerance * span
    out: list[int] = []
    direction = 0  # +1 rising, -1 falling, 0 not yet moved by more than tol
    hi_i = lo_i = 0
    for i in range(1, u.size):
        v = float(u[i])
        if v > u[hi_i]:
            hi_i = i
        if v < u[lo_i]:
            lo_i = i
        if direction >= 0 and u[hi_i] - v > tol and (direction == 1 or u[hi_i] - u[0] > tol):
            out.append(hi_i)
            direction, lo_i = -1, i
        elif direction <= 0 and v - u[lo_i] > tol and (direction == -1 or u[0] - u[lo_i] > tol):
            out.append(lo_i)
            direction, hi_i = 1, i
    return np.array([i for i in out if 0 < i < u.size - 1], dtype=np.int64)


def _equal_groups(weights: Sequence[int], n_groups: int) -> list[int]:
    """Group boundaries (indices into ``weights``) splitting it into ``n_groups`` contiguous
    groups of about equal total weight, each with at least one item."""
    cum = np.cumsum(weights)
    total = float(cum[-1])
    cuts = []
    prev = 0
    for g in range(1, n_groups):
        j = int(np.searchsorted(cum, total * g / n_groups)) + 1
        j = min(max(j, prev + 1), len(weights) - (n_groups - g))
        cuts.append(j)
        prev = j
    return cuts


def _blocks(u: np.ndarray, a: int, e: int, n_blocks: int) -> tuple[list[tuple[int, int]], str]:
    """Blocks of samples [a, e) between reversals, or of samples when there are too few."""
    rev = reversal_indices(u[a:e]) + a
    edges = [a] + [int(i) for i in rev] + [e]
    branches = list(zip(edges[:-1], edges[1:], strict=True))
    if len(branches) >= n_blocks:
        cuts = _equal_groups([s - f for f, s in branches], n_blocks)
        starts = [branches[0][0]] + [branches[c][0] for c in cuts]
        how = f"blocks between reversals ({len(branches)} monotone branches in {n_blocks} blocks)"
    else:
        starts = [a + int(round(k * (e - a) / n_blocks)) for k in range(n_blocks)]
        how = f"blocks of samples ({len(branches)} monotone branches, too few for {n_blocks} blocks)"
    stops = starts[1:] + [e]
    return [(s, t) for s, t in zip(starts, stops, strict=True) if t > s], how


def _minor_loop_branches(u: np.ndarray, n_blocks: int) -> tuple[Fold, ...]:
    """One fold per monotone branch of ``u`` when it has between ``n_blocks`` and
    :data:`MAX_BRANCH_FOLDS` branches, some minor and some not (module docstring); else ()."""
    n = int(u.size)
    rev = reversal_indices(u)
    edges = [0] + [int(i) for i in rev] + [n]
    branches = list(zip(edges[:-1], edges[1:], strict=True))
    if not (n_blocks <= len(branches) <= MAX_BRANCH_FOLDS) or any(n - (t - s) < MIN_FIT_SAMPLES for s, t in branches):
        return ()
    travel = [abs(float(u[t - 1]) - float(u[s])) for s, t in branches]
    # the last branch ends where the record stops, not at a reversal: it is no minor loop
    minor = [d < MINOR_LOOP_SHARE * max(travel) and i < len(branches) - 1 for i, d in enumerate(travel)]
    if not any(minor[1:]):  # no minor loop between two reversals (a cycled record)
        return ()
    return tuple(Fold(f"branch {i + 1} of {len(branches)} (samples {s}-{t - 1}{', minor loop' if m else ''})", s, t,
                      "block", decides=m) for i, ((s, t), m) in enumerate(zip(branches, minor, strict=True)))


def record_folds(
    u: np.ndarray,
    record_starts: Sequence[int] = (),
    *,
    names: Sequence[str] | None = None,
    n_blocks: int = DEFAULT_N_BLOCKS,
    n_holdout: int | None = None,
) -> tuple[tuple[Fold, ...], str]:
    """The folds of a record and a sentence saying how they were made (module docstring).

    Parameters
    ----------
    u : ndarray, shape (n_samples,)
        The input.
    record_starts : sequence of int
        Sample indices where experiments 2, 3, ... begin.
    names : sequence of str, optional
        One name per experiment (default ``"experiment 1"``, ...).
    n_blocks : int
        Blocks of a single record (>= 2); fewer when the record is short.
    n_holdout : int, optional
        Hold out the last ``n_holdout`` samples only (one tail fold) instead.
    """
    n = int(np.asarray(u).size)
    bounds = experiment_bounds(n, sorted(int(i) for i in record_starts))
    labels = list(names) if names is not None else [f"experiment {k + 1}" for k in range(len(bounds))]
    if len(labels) != len(bounds):
        raise InvalidParameterError(f"names: expected {len(bounds)} experiment names, got {len(labels)}")
    if n_holdout is not None:
        n_fit = n - int(n_holdout)
        if n_fit < MIN_FIT_SAMPLES or int(n_holdout) < MIN_FIT_SAMPLES:
            raise InvalidParameterError(
                f"held-out tail: leaves {n_fit} fit and {int(n_holdout)} held-out samples; need >= {MIN_FIT_SAMPLES} each"
            )
        k = max(i for i, (a, _) in enumerate(bounds) if a <= n_fit) if bounds else 0
        share = 100.0 * int(n_holdout) / n
        return (Fold(f"last {share:.3g}% of the samples", n_fit, n, "tail", k),), f"the last {share:.3g}% of the samples held out"
    if len(bounds) >= 2:
        folds = tuple(Fold(labels[k], a, e, "experiment", k) for k, (a, e) in enumerate(bounds))
        return folds, f"leave one experiment out ({len(bounds)} experiments)"
    if int(n_blocks) != n_blocks or n_blocks < 2:
        raise InvalidParameterError(f"n_blocks: expected an integer >= 2, got {n_blocks!r}")
    k_blocks = min(int(n_blocks), (n - MIN_FIT_SAMPLES) // 2)
    if k_blocks < 2:
        raise InvalidParameterError(
            f"record of {n} samples: cross-validation needs at least {MIN_FIT_SAMPLES + 4} (two held-out blocks of 2 "
            f"and {MIN_FIT_SAMPLES} fitted samples)"
        )
    branch_folds = _minor_loop_branches(np.asarray(u, dtype=float), k_blocks)
    if branch_folds:
        n_minor = sum(f.decides for f in branch_folds)
        return branch_folds, (f"{labels[0]}: {len(branch_folds)} monotone branches between reversals, each held out once; "
                              f"the {n_minor} of minor loops (input travel < {MINOR_LOOP_SHARE:g} x the longest) decide")
    blocks, how = _blocks(np.asarray(u, dtype=float), 0, n, k_blocks)
    if any(n - (t - s) < MIN_FIT_SAMPLES for s, t in blocks):
        blocks = [(int(round(k * n / k_blocks)), int(round((k + 1) * n / k_blocks))) for k in range(k_blocks)]
        how = f"blocks of samples ({k_blocks} equal blocks; the reversal blocks left fewer than {MIN_FIT_SAMPLES} to fit)"
    folds = tuple(Fold(f"block {i + 1} of {len(blocks)} (samples {s}-{t - 1})", s, t, "block") for i, (s, t) in enumerate(blocks))
    return folds, f"{labels[0]}: {how}, each held out once"


def experiment_blocks(
    u: np.ndarray, record_starts: Sequence[int], *, names: Sequence[str] | None = None,
    n_blocks: int = DEFAULT_N_JOINT_BLOCKS,
) -> tuple[tuple[Fold, ...], str]:
    """Blocks between reversals in every experiment, block *i* of all experiments in group *i*
    (held out together), and a sentence saying how they were made (module docstring).

    Parameters
    ----------
    u : ndarray, shape (n_samples,)
        The input of all experiments, one after the other.
    record_starts : sequence of int
        Sample indices where experiments 2, 3, ... begin.
    names : sequence of str, optional
        One name per experiment.
    n_blocks : int
        Blocks per experiment (>= 2); an experiment too short for them gets blocks of samples.
    """
    u = np.asarray(u, dtype=float)
    bounds = experiment_bounds(int(u.size), sorted(int(i) for i in record_starts))
    labels = list(names) if names is not None else [f"experiment {k + 1}" for k in range(len(bounds))]
    if len(labels) != len(bounds):
        raise InvalidParameterError(f"names: expected {len(bounds)} experiment names, got {len(labels)}")
    if int(n_blocks) != n_blocks or n_blocks < 2:
        raise InvalidParameterError(f"n_blocks: expected an integer >= 2, got {n_blocks!r}")
    folds = []
    for k, (a, e) in enumerate(bounds):
        blocks, _ = _blocks(u, a, e, min(int(n_blocks), max((e - a) // 2, 1)))
        for i, (s, t) in enumerate(blocks):
            folds.append(Fold(f"{labels[k]}: block {i + 1} of {len(blocks)} (samples {s}-{t - 1})", s, t, "block", k, i))
    how = (f"blocks between reversals, {int(n_blocks)} in every experiment, block i of every experiment held out "
           "together")
    return tuple(folds), how
