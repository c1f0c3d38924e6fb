"""Experiments as units: where each one starts, and the state it starts from.

A record may hold several experiments one after the other (several datasets concatenated, or a
table with an experiment column). Each experiment is run by the model from its own initial
state; no operator memory passes from one experiment to the next, in fitting, scoring or
application. Two initial states are defined, for any model of this package (they all have play
states, :mod:`hysteresis.play`):

* ``"virgin"`` (default): at rest at the experiment's first input with no memory, the model's
  ``virgin_state(u[0])`` (the mechanism demagnetised, Mayergoyz 1991, ch. 1);
* ``"settled"``: the state after a first cycle over the experiment's own input range, from
  the virgin state at ``u[0]`` up to ``max(u)``, down to ``min(u)`` and back to ``u[0]``
  (:func:`settling_cycle`). That is how a mechanism looks that was exercised before the
  record started: its output at the first input then lies on the ascending branch of the
  experiment's major loop, not on the initial loading curve.

The play operators are rate independent and exact at the ends of monotone input pieces, so the
three turning points of the cycle are enough to compute that state.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .errors import InvalidParameterError

__all__ = ["START_STATES", "experiment_bounds", "experiment_starts", "settling_cycle", "start_state"]

#: Initial states an experiment can start from.
START_STATES = ("virgin", "settled")


def check_start_state(value: str, name: str = "start_state") -> str:
    """``value`` if it is one of :data:`START_STATES`, else a clear error."""
    if value not in START_STATES:
        raise InvalidParameterError(f"{name}: expected one of {list(START_STATES)}, got {value!r}")
    return value


def settling_cycle(u: np.ndarray) -> np.ndarray:
    """Turning points of the first cycle over ``u``'s range: ``[max(u), min(u), u[0]]``."""
    return np.array([float(np.max(u)), float(np.min(u)), float(u[0])])


def start_state(params: Any, u: np.ndarray, state: str = "virgin") -> np.ndarray:
    """State of ``params`` (any parameter class of this package) at the first sample of one
    experiment with input ``u``: virgin at ``u[0]``, or settled (module docstring)."""
    z = np.asarray(params.virgin_state(float(u[0])), dtype=float).copy()
    if check_start_state(state) == "settled":
        params.evaluate(settling_cycle(u), z)
    return z


def experiment_bounds(n_samples: int, starts: Sequence[int] | np.ndarray) -> list[tuple[int, int]]:
    """``[(first, stop), ...]`` of every experiment, from the sorted start indices (> 0)."""
    edges = [0] + [int(i) for i in starts] + [int(n_samples)]
    return [(a, e) for a, e in zip(edges[:-1], edges[1:], strict=True) if e > a]


def experiment_starts(labels: Sequence[Any] | np.ndarray, *, where: str = "experiment column") -> list[int]:
    """Row indices where a new experiment begins (0 excluded), from one label per row.

    Rows of one experiment must be contiguous: a label that comes back after another one is
    refused (the experiments' order would be ambiguous), naming the label and the rows.
    """
    arr = np.asarray(labels)
    if arr.ndim != 1:
        raise InvalidParameterError(f"{where}: expected one label per row")
    if arr.size == 0:
        return []
    change = np.flatnonzero(arr[1:] != arr[:-1]) + 1
    seen: dict[Any, int] = {}
    for first in np.concatenate([[0], change]).tolist():
        label = arr[first].item() if hasattr(arr[first], "item") else arr[first]
        if label in seen:
            raise InvalidParameterError(
                f"{where}: experiment {label!r} appears again at row {first} after other experiments "
                f"(it began at row {seen[label]}); the rows of each experiment must be contiguous"
            )
        seen[label] = first
    return [int(i) for i in change]
