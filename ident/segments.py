"""Phases of an experiment, from the plan's markers or, for logs without them, from the signals.

dhcvt's own plans log ``phase_index`` (and ``level_index`` for staircases). A log from another
rig or tool does not: this module finds the same segments in what any log records.

================  =====================================================================  ==============
kind              found from the signals as                                              plan marker
================  =====================================================================  ==============
``spin-up``       drive torque on: ``drive_torque_Nm`` > :data:`DRIVE_ON_FRACTION` of    spin-down
                  its largest value (without the column: the flywheel accelerating)      ``phase_index`` 2
``coast``         drive torque off and the flywheel turning above the coast-down fit's   spin-down
                  speed threshold and decelerating (without the column: decelerating)    ``phase_index`` 3
``step``          the motor reference (``ratio_desired`` if logged, else                 staircase
                  ``motor_angle_cmd_rad``) constant for at least ``min_hold_s``          ``phase_index`` 2
``sweep``         the motor reference moving for at least ``min_hold_s``                 sweep plans
``cpa-zero``,     CPA (report table 5.1): the spin-up is the longest drive-on stretch;   cpa
``cpa-spin-up``,  the zero-ratio phase is the constant-reference stretch that holds it   ``phase_index``
``cpa-motion``    (or the spin-up alone without a reference column); the motion phase    1, 2, 3
                  runs from the end of the spin-up to the end of the log
================  =====================================================================  ==============

The thresholds are documented module constants; the flywheel speed for window selection is the
angle's slope over ±:data:`SPEED_HALF_WINDOW_S` (no differentiation of single counts) or, in a
log with a speed channel instead of the encoder, that channel without its single-sample dropouts
(:mod:`dhcvt.ident.speed_channel`). Every window is in time on the actual time stamps, so
irregular sampling (2–100 ms, say) changes nothing. A log split into runs at its time gaps
(``run_index``, written by the import's ``max_gap_s``) has no segment crossing from one run
into the next.
:func:`segments_of_dataset` picks the kinds that fit the dataset's experiment name (the column
map's ``[experiment] name`` for imports) and says, per segment, whether it came from the plan's
markers or from the signals. ``dhcvt datasets show`` lists them; the fit figures shade them.

This module never reads a ``truth_`` column.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dhcvt.ident._fit_support import _contiguous
from dhcvt.ident.errors import DatasetError
from dhcvt.ident.speed_channel import (
    flywheel_speed,
    has_flywheel_encoder,
    window_mean,
    window_slope,
)

__all__ = [
    "DRIVE_ON_FRACTION",
    "Segment",
    "cpa_phases",
    "find_coasts",
    "find_reference_segments",
    "find_spin_ups",
    "segments_of_dataset",
]

#: Drive torque counts as "on" above this fraction of its largest absolute value in the log.
DRIVE_ON_FRACTION = 0.05
#: Half window of the flywheel speed used to select segments, s.
SPEED_HALF_WINDOW_S = 0.01
#: Half window of the flywheel acceleration used without a drive torque column, s.
ACCEL_HALF_WINDOW_S = 0.05
#: The same for a speed channel (tachometer, hall sensor): noisier than an encoder angle, so the
#: acceleration is averaged over a longer window; interruptions of a coast shorter than twice it
#: are closed, s.
SPEED_CHANNEL_ACCEL_HALF_WINDOW_S = 1.0
#: The speed peak that starts a coast found without a drive torque column is searched on the
#: speed smoothed over this fraction of the acceleration window (a sharper start).
PEAK_HALF_WINDOW_FRACTION = 0.2
#: Shortest coast, spin-up, step or sweep reported, s.
MIN_SEGMENT_S = 0.2
#: A reference counts as constant when it moves less than this fraction of its span per sample.
REFERENCE_STILL_FRACTION = 1e-9

#: Plan markers of dhcvt's own plans (``phase_index`` values).
PLAN_PHASES = {
    "spin-down": {"spin-up": 2, "coast": 3},
    "cpa": {"cpa-init": 0, "cpa-zero": 1, "cpa-spin-up": 2, "cpa-motion": 3},
    "staircase": {"step": 2},
}


@dataclass(frozen=True)
class Segment:
    """One segment of a log: samples ``[start, stop)``.

    Attributes
    ----------
    kind : str
        ``'coast'``, ``'spin-up'``, ``'step'``, ``'sweep'``, ``'cpa-zero'``, ``'cpa-spin-up'``,
        ``'cpa-motion'`` (module table).
    start, stop : int
        Sample indices, ``stop`` exclusive.
    t_start_s, t_end_s : float
        Times of the first and last sample, s.
    found_by : str
        ``'plan'`` (the plan's ``phase_index``/``level_index``) or ``'signals'``.
    info : tuple of (str, float)
        Kind-specific values (``level`` of a step, ``direction``, speeds).
    """

    kind: str
    start: int
    stop: int
    t_start_s: float
    t_end_s: float
    found_by: str
    info: tuple[tuple[str, float], ...] = field(default=())

    @property
    def duration_s(self) -> float:
        return self.t_end_s - self.t_start_s

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "start": self.start, "stop": self.stop, "t_start_s": self.t_start_s,
                "t_end_s": self.t_end_s, "found_by": self.found_by, **dict(self.info)}


def _seg(kind: str, t: np.ndarray, a: int, b: int, found_by: str, **info: float) -> Segment:
    return Segment(kind, int(a), int(b), float(t[a]), float(t[b - 1]), found_by,
                   tuple((k, float(v)) for k, v in info.items()))


def _t(ds: Any) -> np.ndarray:
    if "t_s" not in ds.data.columns:
        raise DatasetError(f"{ds.path}: column 't_s' missing")
    return ds.data["t_s"].to_numpy(dtype=float)


def _runs(ds: Any) -> np.ndarray | None:
    """The ``run_index`` of every sample (runs split at time gaps), or None."""
    return ds.data["run_index"].to_numpy() if "run_index" in ds.data.columns else None


def _ranges(ds: Any, mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) ranges where ``mask`` holds, split where ``run_index`` changes."""
    runs = _runs(ds)
    if runs is None:
        return _contiguous(mask)
    same = np.concatenate(([True], runs[1:] == runs[:-1]))
    out = []
    for a, b in _contiguous(mask):
        cuts = [a, *(np.nonzero(~same[a + 1:b])[0] + a + 1).tolist(), b]
        out += [(c0, c1) for c0, c1 in zip(cuts[:-1], cuts[1:], strict=True) if c1 > c0]
    return out


def _long(t: np.ndarray, a: int, b: int, min_duration_s: float) -> bool:
    return b - a >= 2 and float(t[b - 1] - t[a]) >= min_duration_s


def _close_short_gaps(ds: Any, t: np.ndarray, mask: np.ndarray, max_gap_s: float) -> np.ndarray:
    """``mask`` with False stretches shorter than ``max_gap_s`` between True ones set True."""
    out = mask.copy()
    runs = _runs(ds)
    for a, b in _ranges(ds, ~mask):
        if a > 0 and b < mask.size and float(t[b] - t[a - 1]) <= max_gap_s and (
                runs is None or runs[a - 1] == runs[b]):
            out[a:b] = True
    return out


def _plan_segments(ds: Any, kind: str) -> list[Segment] | None:
    """Segments from the plan's ``phase_index`` (None when the dataset has no marker)."""
    phases = PLAN_PHASES.get(ds.experiment, {})
    if "phase_index" not in ds.data.columns or kind not in phases:
        return None
    t = _t(ds)
    phase = ds.data["phase_index"].to_numpy()
    mask = phase == phases[kind]
    if kind == "spin-up" and "drive_torque_Nm" in ds.data.columns:
        mask &= ds.data["drive_torque_Nm"].to_numpy(dtype=float) > 0
    return [_seg(kind, t, a, b, "plan") for a, b in _contiguous(mask)]


def flywheel_speed_rad_per_s(ds: Any) -> np.ndarray:
    """Flywheel speed for segment selection (module docstring), rad/s."""
    t = _t(ds)
    speed, _ = flywheel_speed(ds, half_window_s=SPEED_HALF_WINDOW_S)
    if not has_flywheel_encoder(ds):
        speed = window_mean(t, speed, SPEED_HALF_WINDOW_S)
    return speed


def _accel_half_window_s(ds: Any) -> float:
    return ACCEL_HALF_WINDOW_S if has_flywheel_encoder(ds) else SPEED_CHANNEL_ACCEL_HALF_WINDOW_S


def _drive_on(ds: Any) -> np.ndarray | None:
    if "drive_torque_Nm" not in ds.data.columns:
        return None
    tau = ds.data["drive_torque_Nm"].to_numpy(dtype=float)
    peak = float(np.max(np.abs(tau))) if tau.size else 0.0
    if peak <= 0:
        return np.zeros(tau.size, dtype=bool)
    return np.abs(tau) > DRIVE_ON_FRACTION * peak


def _acceleration_sign(ds: Any, speed: np.ndarray) -> np.ndarray:
    """sign(ω)·ω̇ from the speed's slope over ±:func:`_accel_half_window_s` (in time)."""
    acc = window_slope(_t(ds), speed, _accel_half_window_s(ds))
    return np.sign(speed) * np.nan_to_num(acc)


def _coast_start(t: np.ndarray, speed: np.ndarray, smooth: np.ndarray, a: int, b: int, h: float) -> int:
    """The last sample of [a, b) where the smoothed speed is within its noise of the peak.

    A speed held before the coast (a drive still on, not logged) is no coast: the coast starts
    where the smoothed speed last comes within 3 standard errors of its peak (the spread of the
    speed about its smoothed value, robustly by the median absolute deviation, over the samples
    of one ±h window).
    """
    resid = speed[a:b] - smooth[a:b]
    sigma = 1.4826 * float(np.median(np.abs(resid - np.median(resid))))
    per_window = max(1.0, (b - a) * 2.0 * h / max(float(t[b - 1] - t[a]), 1e-12))
    tol = 3.0 * sigma / np.sqrt(per_window) + 1e-9 * float(np.max(smooth[a:b]))
    peak = float(np.max(smooth[a:b]))
    return a + int(np.nonzero(smooth[a:b] >= peak - tol)[0][-1])


def find_spin_ups(ds: Any, *, min_duration_s: float = MIN_SEGMENT_S) -> list[Segment]:
    """Stretches with the drive torque on (module table), at least ``min_duration_s`` long."""
    plan = _plan_segments(ds, "spin-up")
    if plan is not None:
        return plan
    t = _t(ds)
    on = _drive_on(ds)
    if on is None:
        speed = flywheel_speed_rad_per_s(ds)
        on = _acceleration_sign(ds, speed) > 0
    return [_seg("spin-up", t, a, b, "signals") for a, b in _ranges(ds, on) if _long(t, a, b, min_duration_s)]


def find_coasts(ds: Any, *, min_speed_rad_per_s: float = 2.0, min_duration_s: float = MIN_SEGMENT_S) -> list[Segment]:
    """Coast-downs: drive off, flywheel above ``min_speed_rad_per_s`` and decelerating.

    The coast is cut where the speed first falls below ``min_speed_rad_per_s`` (the fit's own
    threshold, :data:`ident.coast_down.MIN_SPEED_DEFAULT_RAD_PER_S`) and at every time gap
    between runs. With plan markers the plan's coast phase is returned as it is (the fit
    applies its own cuts).
    """
    plan = _plan_segments(ds, "coast")
    if plan is not None:
        return plan
    t = _t(ds)
    speed = flywheel_speed_rad_per_s(ds)
    on = _drive_on(ds)
    fast = np.abs(speed) >= min_speed_rad_per_s
    h = _accel_half_window_s(ds)
    if on is not None:
        coasting = ~on & fast
    else:
        coasting = _close_short_gaps(ds, t, (_acceleration_sign(ds, speed) < 0) & fast, 2.0 * h)
    smooth = np.abs(window_mean(t, speed, PEAK_HALF_WINDOW_FRACTION * h)) if on is None else None
    out = []
    for a, b in _ranges(ds, coasting):
        if smooth is not None:  # from the acceleration alone: the coast starts where the speed last peaks
            a = _coast_start(t, np.abs(speed), smooth, a, b, PEAK_HALF_WINDOW_FRACTION * h)
        if not _long(t, a, b, min_duration_s):
            continue
        w0, w1 = abs(float(speed[a])), abs(float(speed[b - 1]))
        if not w1 < 0.95 * w0:  # not decelerating: held by something else
            continue
        out.append(_seg("coast", t, a, b, "signals", speed_start_rad_per_s=w0, speed_end_rad_per_s=w1))
    return out


def reference_column(ds: Any) -> str | None:
    """The motor reference a log carries: ``ratio_desired``, else ``motor_angle_cmd_rad``."""
    for col in ("ratio_desired", "motor_angle_cmd_rad"):
        if col in ds.data.columns:
            return col
    return None


def find_reference_segments(
    ds: Any, *, column: str | None = None, min_hold_s: float = MIN_SEGMENT_S
) -> list[Segment]:
    """Steps (reference held) and sweeps (reference moving) of the motor reference.

    Parameters
    ----------
    column : str, optional
        Reference column; default :func:`reference_column`.
    min_hold_s : float
        Shortest step or sweep reported, s.

    Returns
    -------
    list of Segment
        ``step`` segments carry ``level`` (the held value) and ``direction`` (+1 after a rise,
        −1 after a fall, 0 for the first); ``sweep`` segments carry the range.

    Raises
    ------
    DatasetError
        The log has no reference column (names both candidates).
    """
    column = column or reference_column(ds)
    if column is None or column not in ds.data.columns:
        raise DatasetError(
            f"{ds.path}: column 'motor_angle_cmd_rad' (or 'ratio_desired') missing; expected the motor "
            "reference to find the steps and sweeps of the experiment (map it under [columns.motor_angle_cmd_rad])"
        )
    t = _t(ds)
    x = ds.data[column].to_numpy(dtype=float)
    span = float(np.ptp(x)) if x.size else 0.0
    moving = np.abs(np.diff(x)) > REFERENCE_STILL_FRACTION * max(span, 1e-300)
    bounds = np.concatenate(([0], np.nonzero(moving)[0] + 1, [x.size]))
    out = []
    prev_level: float | None = None
    in_step = np.zeros(x.size, dtype=bool)
    runs = _runs(ds)
    if runs is not None:  # a time gap ends a step or a sweep
        bounds = np.union1d(bounds, np.nonzero(runs[1:] != runs[:-1])[0] + 1)
    for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
        if b > a and _long(t, a, b, min_hold_s):
            level = float(x[a])
            direction = 0.0 if prev_level is None else float(np.sign(level - prev_level))
            prev_level = level
            in_step[a:b] = True
            out.append(_seg("step", t, a, b, "signals", level=level, direction=direction))
    for a, b in _ranges(ds, ~in_step):
        if _long(t, a, b, min_hold_s):
            out.append(_seg("sweep", t, a, b, "signals", low=float(x[a:b].min()), high=float(x[a:b].max())))
    return sorted(out, key=lambda s: s.start)


def cpa_phases(ds: Any) -> dict[str, Segment]:
    """Zero-ratio, spin-up and motion phases of a CPA run (report table 5.1; module table).

    Raises
    ------
    DatasetError
        No drive-on stretch (names ``drive_torque_Nm``) or nothing after it.
    """
    t = _t(ds)
    if "phase_index" in ds.data.columns and ds.experiment == "cpa":
        phase = ds.data["phase_index"].to_numpy()
        out = {}
        zero = np.nonzero((phase == 1) | (phase == 2))[0]
        for kind, idx in (("cpa-zero", zero), ("cpa-spin-up", np.nonzero(phase == 2)[0]),
                          ("cpa-motion", np.nonzero(phase == 3)[0])):
            if idx.size:
                out[kind] = _seg(kind, t, int(idx[0]), int(idx[-1]) + 1, "plan")
        return out
    on = _drive_on(ds)
    if on is None:
        raise DatasetError(
            f"{ds.path}: column 'drive_torque_Nm' missing; expected the drive torque to find the CPA spin-up "
            "(report table 5.1: the flywheel spun up at zero ratio)"
        )
    runs = _contiguous(on)
    if not runs:
        raise DatasetError(f"{ds.path}: column 'drive_torque_Nm' is never on; expected a CPA spin-up")
    a, b = max(runs, key=lambda r: r[1] - r[0])
    out = {"cpa-spin-up": _seg("cpa-spin-up", t, a, b, "signals")}
    z0 = a
    ref = reference_column(ds)
    if ref is not None:
        x = ds.data[ref].to_numpy(dtype=float)
        span = float(np.ptp(x)) or 1.0
        while z0 > 0 and abs(x[z0 - 1] - x[a]) <= REFERENCE_STILL_FRACTION * span:
            z0 -= 1
    out["cpa-zero"] = _seg("cpa-zero", t, z0, b, "signals")
    if b < t.size - 1:
        out["cpa-motion"] = _seg("cpa-motion", t, b, t.size, "signals")
    return out


def segments_of_dataset(ds: Any, *, min_speed_rad_per_s: float = 2.0) -> list[Segment]:
    """The segments that fit the dataset's experiment (module table), in time order.

    ``spin-down``: spin-ups and coasts; ``staircase``, ``sweep``, ``minor-loops``,
    ``ratio-test``: steps and sweeps of the reference; ``cpa``: the CPA phases; any other
    name: whatever the columns allow. Never raises for a missing column: what cannot be found
    is left out.
    """
    exp = ds.experiment
    out: list[Segment] = []
    wants_drive = exp in ("spin-down", "cpa") or exp not in ("staircase", "sweep", "minor-loops", "ratio-test")
    wants_ref = exp not in ("spin-down", "cpa")
    try:
        if exp == "cpa":
            out += list(cpa_phases(ds).values())
        elif wants_drive:
            out += find_spin_ups(ds) + find_coasts(ds, min_speed_rad_per_s=min_speed_rad_per_s)
    except DatasetError:
        pass
    if wants_ref and reference_column(ds) is not None:
        plan = _plan_segments(ds, "step")
        out += plan if plan is not None else find_reference_segments(ds)
    return sorted(out, key=lambda s: (s.start, s.kind))


def describe_segments(segments: list[Segment]) -> list[str]:
    """One line per segment for ``dhcvt datasets show``."""
    lines = []
    for s in segments:
        extra = ", ".join(f"{k} {v:.4g}" for k, v in s.info)
        lines.append(f"{s.kind:<12} {s.t_start_s:9.3f} – {s.t_end_s:9.3f} s  ({s.found_by})" + (f"  {extra}" if extra else ""))
    return lines
