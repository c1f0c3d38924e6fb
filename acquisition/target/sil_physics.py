"""The simulator's physics as a C callback: what the compiled control step calls once per period.

Software in the loop (:mod:`acquisition.target.cstep`): the C function ``dhcvt_run_sim`` runs a
whole set-point block, and after each period's control step calls :data:`physics_period` (a numba
``cfunc``, compiled once and cached) to integrate the simulator's sub-steps under the commanded
torques (:func:`acquisition.sim.physics.advance_control_period`) and observe the next encoder
counts and truth channels (:func:`acquisition.sim.physics.observe`). No Python runs per period.

The callback's context is one float64 array (:func:`context`): a header of sizes, then the physics
state ``s``, parameters ``p``, observation parameters ``q`` and the block's read noise (n, 3).
"""

from __future__ import annotations

import numpy as np
from numba import carray, cfunc, types

from dhcvt.acquisition.sim import physics as ph

_HEADER = 8  # n_s, n_p, n_q, n_sub, h, n_noise_rows, 0, 0

_SIGNATURE = types.int32(types.CPointer(types.float64), types.float64, types.float64, types.int64,
                         types.CPointer(types.float64))


@cfunc(_SIGNATURE, cache=True, error_model="numpy")
def physics_period(context, motor_torque_Nm, drive_torque_Nm, row, obs_ptr):  # pragma: no cover - compiled
    """One control period of physics; writes the next observation (3 counts, 20 truth values)."""
    head = carray(context, _HEADER)
    n_s = int(head[0])
    n_p = int(head[1])
    n_q = int(head[2])
    n_sub = int(head[3])
    h = head[4]
    n_rows = int(head[5])
    buf = carray(context, _HEADER + n_s + n_p + n_q + 3 * n_rows)
    o = _HEADER
    s = buf[o: o + n_s]
    o += n_s
    p = buf[o: o + n_p]
    o += n_p
    q = buf[o: o + n_q]
    o += n_q
    noise = buf[o: o + 3 * n_rows].reshape((n_rows, 3))
    ok = ph.advance_control_period(s, p, motor_torque_Nm, drive_torque_Nm, n_sub, h)
    counts, truth = ph.observe(s, q, noise, row)
    obs = carray(obs_ptr, 23)
    obs[0] = counts[0]
    obs[1] = counts[1]
    obs[2] = counts[2]
    for j in range(20):
        obs[3 + j] = truth[j]
    return 1 if ok else 0


def context(s: np.ndarray, p: np.ndarray, q: np.ndarray, n_sub: int, h: float, noise: np.ndarray) -> np.ndarray:
    """The callback's context array for one block (module docstring); copy ``s`` back after the block."""
    n_rows = noise.shape[0]
    head = np.array([s.size, p.size, q.size, n_sub, h, n_rows, 0.0, 0.0])
    return np.concatenate([head, s, p, q, np.ascontiguousarray(noise, dtype=float).ravel()])


def state_view(ctx: np.ndarray) -> np.ndarray:
    """The physics state ``s`` inside a context array."""
    return ctx[_HEADER: _HEADER + int(ctx[0])]


__all__ = ["context", "physics_period", "state_view"]
