"""A small independent target for the transport tests: one damped axis under a target-side PD.

Its own equations, foreign names and narrow types (float32 set-points, a 16-bit wrapping counter,
no ``period`` field), so the protocol-v2 transport is tested generic over the block dtypes and
the executor interface, not against the rig's control layers.

Axis (semi-implicit Euler, dt = 1 ms): J·ω̇ = u − b·ω, θ̇ = ω; encoder 4096 counts/rad, 16 bits.
Control: u = kp·(θ_ref − θ_enc) − kd·ω_enc, ω_enc by backward difference of the unwrapped counts,
|u| ≤ u_max. Safe state: hold the angle at entry with |u| ≤ u_safe.
"""

from __future__ import annotations

import math

import numpy as np

SETPOINTS = np.dtype([("pos_ref_mrad", "<f4"), ("enable", "u1")])
SAMPLES = np.dtype([("enc", "<u2"), ("u_mNm", "<f4"), ("held", "u1")])
COUNTS_PER_RAD = 4096.0


class ToyAxis:
    setpoint_dtype = SETPOINTS
    sample_dtype = SAMPLES

    def __init__(self, *, J=1e-3, b=2e-3, kp=0.5, kd=0.02, u_max=0.3, u_safe=0.05, trip_at_rad=None):
        self.J, self.b, self.kp, self.kd, self.u_max, self.u_safe = J, b, kp, kd, u_max, u_safe
        self.trip_at_rad = trip_at_rad
        self._k = 0
        self._theta = self._omega = 0.0
        self._last_counts = 0
        self._unwrapped = 0
        self._prev_angle = 0.0
        self._fault = None
        self._hold = None
        self.configured_with = None

    period_s = 0.001

    @property
    def next_period(self):
        return self._k

    @property
    def fault(self):
        return self._fault

    def configure(self, documents):
        if "control" in documents and not isinstance(documents["control"].get("gain_scale", 1.0), (int, float)):
            raise ValueError("document 'control': gain_scale must be a number")
        self.configured_with = dict(documents)
        self._k = 0

    def _counts(self):
        return int(math.floor(self._theta * COUNTS_PER_RAD)) & 0xFFFF

    def _measured(self):
        c = self._counts()
        d = (c - self._last_counts) & 0xFFFF
        if d >= 0x8000:
            d -= 0x10000
        self._unwrapped += d
        self._last_counts = c
        return c, self._unwrapped / COUNTS_PER_RAD

    def _period(self, ref_rad, hold):
        dt = self.period_s
        c, angle = self._measured()
        omega = (angle - self._prev_angle) / dt
        self._prev_angle = angle
        if hold:
            if self._hold is None:
                self._hold = angle
            ref_rad, lim = self._hold, self.u_safe
        else:
            lim = self.u_max
        u = max(-lim, min(lim, self.kp * (ref_rad - angle) - self.kd * omega))
        self._omega += dt * (u - self.b * self._omega) / self.J
        self._theta += dt * self._omega
        self._k += 1
        return c, u

    def run_block(self, setpoints):
        ref = setpoints["pos_ref_mrad"]
        if not np.all(np.isfinite(ref)):
            raise ValueError("pos_ref_mrad holds a non-finite value")
        out = np.zeros(len(setpoints), SAMPLES)
        for i in range(len(setpoints)):
            hold = self._fault is not None or not setpoints["enable"][i]
            c, u = self._period(float(ref[i]) * 1e-3, hold)
            out[i] = (c, u * 1e3, hold)
            if self.trip_at_rad is not None and self._fault is None and self._theta > self.trip_at_rad:
                self.enter_safe_state(f"interlock end_stop: axis at {self._theta:.3f} rad > {self.trip_at_rad} rad")
                return out[:i + 1]
        return out

    def run_hold(self, n_periods):
        out = np.zeros(n_periods, SAMPLES)
        for i in range(n_periods):
            c, u = self._period(0.0, True)
            out[i] = (c, u * 1e3, 1)
        return out

    def enter_safe_state(self, reason):
        if self._fault is None:
            self._fault = reason

    def describe(self):
        return {"identity": "ToyAxis (test target)", "backend": "toy", "seed": None}


def ramp_setpoints(n, *, slope_mrad_per_period=2.0):
    """Ramp up and back down, enabled (a trajectory whose every period matters)."""
    sp = np.zeros(n, SETPOINTS)
    k = np.arange(n)
    sp["pos_ref_mrad"] = slope_mrad_per_period * np.minimum(k, n - k)
    sp["enable"] = 1
    return sp


def run_in_process(setpoints, **kwargs):
    """The toy's samples for a set-point stream, executed in process in uneven blocks."""
    axis = ToyAxis(**kwargs)
    axis.configure({})
    chunks, i = [], 0
    for size in [7, 50, 1, 333] * (len(setpoints) // 391 + 2):
        if i >= len(setpoints) or axis.fault is not None:  # a target stops at its fault
            break
        chunks.append(axis.run_block(setpoints[i:i + size]))
        i += size
    return np.concatenate(chunks)
