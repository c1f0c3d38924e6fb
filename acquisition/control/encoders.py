"""Online encoder channel: raw wrapping counter → unwrapped angle → velocity estimate.

Counts follow :mod:`acquisition.rig`: unsigned, wrapping modulo ``2**counter_bits``, angle
``2π·counts/counts_per_rev`` after unwrapping. Unwrapping uses :class:`ident.encoder.EncoderUnwrapper`
(each step is the shortest signed difference modulo the counter range, so a counter that
overflows or underflows between two samples is followed as long as the shaft moves less than half
the counter range per control period). The *first* reading is read as a two's-complement signed
value, so a counter that starts just below zero (a small negative angle) is not taken as a huge
positive one.

Velocity comes from the causal steady-state Kalman filter :class:`ident.velocity.OnlineVelocityEstimator`
(constant-acceleration model, quantisation noise Δ²/12).

Examples
--------
>>> from acquisition.rig import EncoderSpec
>>> ch = EncoderChannel(EncoderSpec(counts_per_rev=2000, counter_bits=16), dt_s=0.001)
>>> round(ch.update(65535)[0], 6)  # first reading: -1 count
-0.003142
>>> round(ch.update(3)[0], 6)      # wrapped past zero: +3 counts
0.009425
"""

from __future__ import annotations

import math

from acquisition.rig import EncoderSpec
from ident.encoder import EncoderUnwrapper
from ident.velocity import OnlineVelocityEstimator


class EncoderChannel:
    """One encoder as the controller sees it: ``update(raw) -> (angle_rad, velocity_rad_per_s)``.

    Parameters
    ----------
    spec : EncoderSpec
        Counts per revolution and counter width.
    dt_s : float
        Control period, s.
    jerk_psd_rad2_per_s5 : float | None
        Tuning of the velocity filter (None: the estimator's default).
    """

    def __init__(self, spec: EncoderSpec, dt_s: float, jerk_psd_rad2_per_s5: float | None = None) -> None:
        self.spec = spec
        self.dt_s = float(dt_s)
        self._unwrapper = EncoderUnwrapper(spec.counter_bits)
        kwargs = {} if jerk_psd_rad2_per_s5 is None else {"jerk_psd_rad2_per_s5": jerk_psd_rad2_per_s5}
        self._velocity = OnlineVelocityEstimator(self.dt_s, spec.counts_per_rev, **kwargs)
        self._rad_per_count = 2.0 * math.pi / spec.counts_per_rev
        self.reset()

    def reset(self) -> None:
        """Forget the counter history; the next reading starts the channel afresh."""
        self._unwrapper.reset()
        self._offset_counts = 0
        self._started = False
        self.angle_rad = 0.0
        self.velocity_rad_per_s = 0.0

    def update(self, raw_counts: int) -> tuple[float, float]:
        """Feed one raw counter reading; return (angle in rad, velocity estimate in rad/s)."""
        count = self._unwrapper.update(int(raw_counts))
        if not self._started:
            modulus = 1 << self.spec.counter_bits
            self._offset_counts = -modulus if count >= modulus // 2 else 0
        angle = (count + self._offset_counts) * self._rad_per_count
        if not self._started:
            self._velocity.reset(angle)
            self._started = True
        self.angle_rad = angle
        self.velocity_rad_per_s = self._velocity.update(angle)
        return self.angle_rad, self.velocity_rad_per_s
