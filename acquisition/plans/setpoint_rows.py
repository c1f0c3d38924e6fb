"""Set-point rows of a phase table written in one compiled pass (plans whose rows are known ahead).

A set-point block is an array of 80-byte rows (:data:`acquisition.target.blocks.SETPOINT_DTYPE`);
writing it field by field with numpy is one strided pass over the whole block per field and
phase. :func:`write_phase_rows` writes each row once, from a table of phases (each a run of
consecutive rows with the same modes, flags and constant references) and the per-row values that
vary (computed by the plan with numpy, so the values are the plan's own, bit for bit). The plan
states what each phase holds (:meth:`acquisition.plans.cpa.CPAPlan.fill_setpoints`); this module
only places the values.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dhcvt.acquisition.target.blocks import SETPOINT_DTYPE

#: Per-phase integer fields of a phase table row (the columns of ``phase_ints``).
INT_FIELDS = ("control_mode", "drive_mode", "flags", "phase_index")
#: Float fields of a set-point row after ``period`` (the columns of ``phase_floats``), in row order.
FLOAT_FIELDS = ("motor_angle_ref_rad", "ratio_ref", "ref_blend", "load_angle_ref_rad", "load_accel_ref_rad_per_s2",
                "drive_torque_Nm", "flywheel_speed_ref_rad_per_s")


def _slot(name: str) -> int:
    """The 8-byte word of a set-point row that holds the float (or the period) ``name``."""
    fields = SETPOINT_DTYPE.fields
    assert fields is not None  # a structured dtype
    offset = int(fields[name][1])
    assert offset % 8 == 0
    return offset // 8


@njit(cache=True)
def _write_rows(words, floats, first_period, period_word, ends, templates, varying_word, varying_start, varying_offset,
                varying_length, varying_values):  # pragma: no cover - compiled
    """Each phase's template row into its rows (with the period), then the varying values."""
    start = 0
    for phase in range(ends.shape[0]):
        end = ends[phase]
        for i in range(start, end):
            for w in range(words.shape[1]):
                words[i, w] = templates[phase, w]
            words[i, period_word] = first_period + i
        start = end
    for v in range(varying_word.shape[0]):
        word, row, offset = varying_word[v], varying_start[v], varying_offset[v]
        for k in range(varying_length[v]):
            floats[row + k, word] = varying_values[offset + k]


def write_phase_rows(block: np.ndarray, first_period: int, ends: np.ndarray, phase_ints: np.ndarray,
                     phase_floats: np.ndarray, varying: list[tuple[str, int, np.ndarray]]) -> None:
    """Write every field of every row of ``block`` from a phase table (one pass, compiled).

    Parameters
    ----------
    block : ndarray of SETPOINT_DTYPE, C-contiguous
        Written in full (``period`` from ``first_period`` on), whatever it held.
    first_period : int
    ends : ndarray of int64, shape (n_phases,)
        Row index after the last row of each phase, ascending; the last phase runs to the end.
    phase_ints : ndarray of int32, shape (n_phases, 4)
        :data:`INT_FIELDS` of each phase.
    phase_floats : ndarray of float64, shape (n_phases, 7)
        :data:`FLOAT_FIELDS` of each phase (constants).
    varying : list of (field, first row, values)
        A float field that varies row by row: ``values[k]`` goes to row ``first row + k``, over
        the phase constant (later entries over earlier ones).
    """
    if block.dtype != SETPOINT_DTYPE or block.ndim != 1 or not block.flags.c_contiguous:
        raise ValueError(f"write_phase_rows: expected a C-contiguous 1-d SETPOINT_DTYPE block, got {block.dtype}")
    n = block.shape[0]
    if n == 0:
        return
    if SETPOINT_DTYPE.itemsize % 8:
        raise ValueError("write_phase_rows: the set-point row is not a whole number of 8-byte words")
    words = block.view(np.int64).reshape(n, SETPOINT_DTYPE.itemsize // 8)
    n_phases = len(ends)
    templates = np.zeros(n_phases, dtype=SETPOINT_DTYPE)
    for j, name in enumerate(INT_FIELDS):
        templates[name] = np.asarray(phase_ints)[:, j]
    for j, name in enumerate(FLOAT_FIELDS):
        templates[name] = np.asarray(phase_floats, dtype=np.float64)[:, j]
    ends = np.minimum(np.maximum.accumulate(np.asarray(ends, dtype=np.int64)), n)
    ends[-1] = n
    columns = np.array([_slot(name) for name, _, _ in varying], dtype=np.int64)
    starts = np.array([int(start) for _, start, _ in varying], dtype=np.int64)
    lengths = np.array([np.shape(v)[0] for _, _, v in varying], dtype=np.int64)
    if np.any(starts < 0) or np.any(starts + lengths > n):
        raise ValueError(f"write_phase_rows: varying values beyond the block's {n} rows")
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64) if varying else lengths
    flat = np.concatenate([np.asarray(v, dtype=np.float64) for _, _, v in varying]) if varying else np.zeros(0)
    _write_rows(words, block.view(np.float64).reshape(words.shape), int(first_period), _slot("period"), ends,
                templates.view(np.int64).reshape(n_phases, words.shape[1]), columns, starts, offsets, lengths, flat)
