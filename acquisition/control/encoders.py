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
>>> from dhcvt.acquisition.rig import EncoderSpec
>>> ch = EncoderChannel(EncoderSpec(counts_per_rev=2000, counter_bits=16), dt_s=0.001)
>>> round(ch.update(65535)[0], 6)  # first reading: -1 count
-0.003142
>>> round(ch.update(3)[0], 6)      # wrapped past zero: +3 counts
0.009425
"""

from __future__ import annotations

import math

from dhcvt.acquisition.rig import EncoderSpec
from dhcvt.ident.encoder import EncoderUnwrapper
from dhcvt.ident.velocity import OnlineVelocityEstimator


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


class EncoderTriple:
    """The flywheel, load and motor channels updated in one call (the plans' 1 kHz path).

    Same arithmetic as three :meth:`EncoderChannel.update` calls, operation for operation (so
    the angles and velocities are bit-identical), without the per-call attribute and method
    look-ups: the unwrapping of :class:`ident.encoder.EncoderUnwrapper` and the predict/update
    of :class:`ident.velocity.OnlineVelocityEstimator` (steady-state gain, constant-acceleration
    model) are written out, the state of all three channels held in one tuple.

    Parameters
    ----------
    flywheel, load, motor : EncoderChannel
        The channels whose specification, period and filter gain are used. Their own state is
        not touched: their ``angle_rad``/``velocity_rad_per_s`` do not follow :meth:`update`.

    Examples
    --------
    >>> from dhcvt.acquisition.rig import EncoderSpec
    >>> spec = EncoderSpec(counts_per_rev=2000, counter_bits=16)
    >>> ch = [EncoderChannel(spec, 0.001) for _ in range(3)]
    >>> enc = EncoderTriple(*ch)
    >>> values = enc.update(65535, 0, 1)
    >>> round(values[0], 6), round(values[4], 6)   # (θ_f, ω_f, θ_l, ω_l, θ_m, ω_m)
    (-0.003142, 0.003142)
    >>> values == (ch[0].update(65535) + ch[1].update(0) + ch[2].update(1))
    True
    """

    def __init__(self, flywheel: EncoderChannel, load: EncoderChannel, motor: EncoderChannel) -> None:
        self.channels = (flywheel, load, motor)
        consts = []
        for ch in self.channels:
            est = ch._velocity
            modulus = 1 << ch.spec.counter_bits
            consts.append((modulus, modulus >> 1, ch._rad_per_count, est.dt_s, est._half_dt2) + tuple(est.gain))
        self._consts = tuple(consts)
        self.reset()

    def reset(self) -> None:
        """Forget the counter history; the next reading starts all three channels afresh."""
        self._state: tuple | None = None

    def _first(self, raws: tuple[int, int, int]) -> tuple[float, float, float, float, float, float]:
        """First reading: counters read as two's-complement, filters reset at the angle."""
        state = []
        out = []
        for raw_counts, (modulus, _half, rad_per_count, dt, half_dt2, k0, k1, k2) in zip(raws, self._consts, strict=True):
            raw = int(raw_counts)
            count = raw
            offset = -modulus if count >= modulus // 2 else 0
            angle = (count + offset) * rad_per_count
            theta, omega, alpha = float(angle), 0.0, 0.0
            omega_pred = omega + dt * alpha
            theta_pred = theta + dt * omega + half_dt2 * alpha
            e = angle - theta_pred
            theta = theta_pred + k0 * e
            omega = omega_pred + k1 * e
            alpha = alpha + k2 * e
            state += [raw, count, offset, theta, omega, alpha]
            out += [angle, omega]
        self._state = tuple(state)
        return tuple(out)  # type: ignore[return-value]

    def update(self, flywheel_counts: int, load_counts: int, motor_counts: int) -> tuple[float, float, float, float, float, float]:
        """Feed one raw reading of each counter.

        Returns
        -------
        tuple of float
            (θ_f, ω_f, θ_l, ω_l, θ_m, ω_m): unwrapped angles in rad from the counters' zero and
            velocity estimates in rad/s.
        """
        state = self._state
        if state is None:
            out = self._first((flywheel_counts, load_counts, motor_counts))
        else:
            (lf, cf, of, thf, omf, alf, ll, cl, ol, thl, oml, all_, lm, cm, om, thm, omm, alm) = state
            (mf, hf, rf, dtf, h2f, af, bf, gf), (ml, hl, rl, dtl, h2l, al, bl, gl), (mm, hm, rm, dtm, h2m, am, bm, gm) = self._consts
            # flywheel
            raw = int(flywheel_counts)
            cf += ((raw - lf + hf) % mf) - hf
            lf = raw
            angle_f = (cf + of) * rf
            pred_w = omf + dtf * alf
            pred_th = thf + dtf * omf + h2f * alf
            e = angle_f - pred_th
            thf = pred_th + af * e
            omf = pred_w + bf * e
            alf = alf + gf * e
            # load
            raw = int(load_counts)
            cl += ((raw - ll + hl) % ml) - hl
            ll = raw
            angle_l = (cl + ol) * rl
            pred_w = oml + dtl * all_
            pred_th = thl + dtl * oml + h2l * all_
            e = angle_l - pred_th
            thl = pred_th + al * e
            oml = pred_w + bl * e
            all_ = all_ + gl * e
            # motor
            raw = int(motor_counts)
            cm += ((raw - lm + hm) % mm) - hm
            lm = raw
            angle_m = (cm + om) * rm
            pred_w = omm + dtm * alm
            pred_th = thm + dtm * omm + h2m * alm
            e = angle_m - pred_th
            thm = pred_th + am * e
            omm = pred_w + bm * e
            alm = alm + gm * e
            self._state = (lf, cf, of, thf, omf, alf, ll, cl, ol, thl, oml, all_, lm, cm, om, thm, omm, alm)
            out = (angle_f, omf, angle_l, oml, angle_m, omm)
        return out
