"""Set-point and sample blocks: what the host and the target exchange, keyed by target period.

The target (the real-time side: :mod:`acquisition.target.executor`) runs the control layers every
control period on its own clock. The host never paces a period: it sends **set-point blocks**
ahead of time and receives **sample blocks** back. Both are numpy structured arrays, one row per
target period, with the dtypes :data:`SETPOINT_DTYPE` and :data:`SAMPLE_DTYPE` below (native
little-endian, packed: ``dtype.itemsize`` bytes per row, so a block is also its own wire layout).

Time base
---------
``period`` is the target's period counter (int64): 0 is the first period after
:meth:`~acquisition.target.executor.TargetExecutor.configure`, and ``t_s = period·dt_s``. It is
the only time base: gaps are rows whose ``period`` does not follow the previous one. A set-point
block must start at the target's next period to be applied (``first_period`` of the executor)
and hold consecutive periods; anything else is refused (:class:`BlockError`), never applied.

Set-point row (what the target should follow in that period)
-------------------------------------------------------------
``control_mode`` (:data:`MODE_*`):

* ``MODE_HOLD`` (0): the motor holds the angle it had when the mode was entered (ratio controller
  tracking that angle; the safe state uses it with the torque bound of the control document).
* ``MODE_MOTOR_ANGLE`` (1): track ``θ_cmd = (1 − b)·θ_start + b·motor_angle_ref_rad`` with the
  ratio controller's PID + feed-forward (``b = ref_blend``; ``θ_start`` is the motor angle the
  target measured at period 0; ``b = 1`` gives the reference itself).
* ``MODE_RATIO`` (2): desired ratio ``r = (1 − b)·r_start + b·ratio_ref`` through the ratio
  controller (inverse eq. 5.1 → compensator or nominal map → PID + feed-forward); ``r_start`` is
  the nominal ratio of the motor angle at period 0 (the plans' soft initialisation, report §5.3).
* ``MODE_LOAD_ANGLE`` (3): the CPA motion chain (report ch. 4): load servo PD on
  ``load_origin + load_angle_ref_rad`` (+ ``I·load_accel_ref_rad_per_s2`` feed-forward) →
  torque abstraction (eq. 4.2) → ratio controller. Entering the mode captures the load origin
  (load angle from period 0) and resets the servo, its integral and the abstraction (r = 0).

``drive_mode`` (:data:`DRIVE_*`): ``DRIVE_OFF`` (0: no drive torque), ``DRIVE_TORQUE`` (1:
``drive_torque_Nm``), ``DRIVE_SPEED`` (2: the hand drill's push-only PI to
``flywheel_speed_ref_rad_per_s``, :mod:`acquisition.control.drive`), ``DRIVE_FRICTION_FF`` (3:
the input motor offsets the identified input friction at ω_f and the load friction reflected to
the flywheel, from the friction document). The drive torque is clamped to the drive limit.

``flags`` (:data:`FLAG_*`): ``FLAG_COMPENSATION`` (bit 0: use the compensator document's H⁻¹ in
the ratio controller's hook; without it, or without a compensator, the nominal map),
``FLAG_MOTION_GAINS`` (bit 1: ratio controller at the control document's motion-phase gains),
``FLAG_RATIO_FEEDBACK`` (bit 2: in the ratio and load-angle modes, the ratio feedback of the control
document's ``ratio_feedback`` section acts on the measured ratio; without the flag, or without the
section, it holds its integral, :mod:`acquisition.control.ratio_feedback`).
``phase_index`` is the plan's phase number, echoed into the samples (logged).

Sample row (what the target did in that period)
-----------------------------------------------
Raw counters at the start of the period (``*_counts``, wrapped as the hardware counts), the
torques the target applied over the period, the inner set-points it used (``motor_angle_cmd_rad``,
``ratio_desired``, ``load_angle_ref_rad`` from period 0, ``servo_torque_Nm``), its estimates
(velocities by the causal Kalman filter, ``ratio_measured`` of eq. 5.2), ``status`` bits
(:data:`STATUS_*`) and the echoed mode/phase. A simulator target also fills the ``truth_*``
channels (NaN on hardware); the names after ``truth_`` are ``acquisition.sim.simrig.TRUTH_KEYS``.

Examples
--------
>>> sp = setpoint_block(0, 3)
>>> sp["period"].tolist(), int(sp["control_mode"][0]) == MODE_HOLD
([0, 1, 2], True)
>>> SAMPLE_DTYPE.names[:4]
('period', 'flywheel_counts', 'load_counts', 'motor_counts')
"""

from __future__ import annotations

import functools

import numpy as np

from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.rig import SIMULATOR_TRUTH_CHANNELS

#: Control modes of a set-point row.
MODE_HOLD, MODE_MOTOR_ANGLE, MODE_RATIO, MODE_LOAD_ANGLE = 0, 1, 2, 3
MODE_NAMES = ("hold", "motor-angle", "ratio", "load-angle")
#: Drive modes of a set-point row.
DRIVE_OFF, DRIVE_TORQUE, DRIVE_SPEED, DRIVE_FRICTION_FF = 0, 1, 2, 3
DRIVE_NAMES = ("off", "torque", "speed", "friction-ff")
#: Set-point flags.
FLAG_COMPENSATION = 1
FLAG_MOTION_GAINS = 2
FLAG_RATIO_FEEDBACK = 4
#: Sample status bits.
STATUS_SAFE = 1            # the target is in its safe state (motor holds, drive off)
STATUS_SATURATED = 2       # the motor torque hit its limit this period
STATUS_COMP_CLAMPED = 4    # the compensator clamped its command to its valid input range
STATUS_ACTUATING = 8       # the torque abstraction actuated (flywheel fast enough)
STATUS_HOLD_FILL = 16      # no set-point for this period: the target held the last one

SETPOINT_FIELDS = (
    ("period", "<i8"),
    ("control_mode", "<i4"),
    ("drive_mode", "<i4"),
    ("flags", "<i4"),
    ("phase_index", "<i4"),
    ("motor_angle_ref_rad", "<f8"),
    ("ratio_ref", "<f8"),
    ("ref_blend", "<f8"),
    ("load_angle_ref_rad", "<f8"),
    ("load_accel_ref_rad_per_s2", "<f8"),
    ("drive_torque_Nm", "<f8"),
    ("flywheel_speed_ref_rad_per_s", "<f8"),
)
SETPOINT_DTYPE = np.dtype(list(SETPOINT_FIELDS))
_SETPOINT_FLOAT_NAMES = tuple(name for name, _ in SETPOINT_FIELDS[5:])

#: Truth channels of a simulator target (``truth_`` + each name; the simulator's own list).
TRUTH_FIELDS = SIMULATOR_TRUTH_CHANNELS

SAMPLE_FIELDS = (
    ("period", "<i8"),
    ("flywheel_counts", "<i8"),
    ("load_counts", "<i8"),
    ("motor_counts", "<i8"),
    ("control_mode", "<i4"),
    ("drive_mode", "<i4"),
    ("phase_index", "<i4"),
    ("status", "<i4"),
    ("motor_torque_Nm", "<f8"),
    ("drive_torque_Nm", "<f8"),
    ("motor_angle_cmd_rad", "<f8"),
    ("ratio_desired", "<f8"),
    ("load_angle_ref_rad", "<f8"),
    ("servo_torque_Nm", "<f8"),
    ("flywheel_velocity_est_rad_per_s", "<f8"),
    ("load_velocity_est_rad_per_s", "<f8"),
    ("motor_velocity_est_rad_per_s", "<f8"),
    ("motor_angle_rad", "<f8"),
    ("load_angle_from_start_rad", "<f8"),
    ("ratio_measured", "<f8"),
) + tuple(("truth_" + name, "<f8") for name in TRUTH_FIELDS)
SAMPLE_DTYPE = np.dtype(list(SAMPLE_FIELDS))


class BlockError(RigError):
    """A block the target refuses (wrong dtype, periods not consecutive, late, invalid values)."""


def setpoint_block(first_period: int, n_periods: int) -> np.ndarray:
    """A set-point block of ``n_periods`` consecutive periods from ``first_period``.

    Every row defaults to ``MODE_HOLD``, drive off, no flags, ``ref_blend = 1``.
    """
    if n_periods < 0:
        raise BlockError(f"setpoint_block: n_periods must be >= 0, got {n_periods!r}")
    block = np.zeros(int(n_periods), dtype=SETPOINT_DTYPE)
    block["period"] = np.arange(int(first_period), int(first_period) + int(n_periods), dtype=np.int64)
    block["ref_blend"] = 1.0
    return block


def sample_block(n_periods: int) -> np.ndarray:
    """An empty sample block (truth channels NaN, as on hardware)."""
    block = np.zeros(int(n_periods), dtype=SAMPLE_DTYPE)
    for name in TRUTH_FIELDS:
        block["truth_" + name] = np.nan
    return block


@functools.lru_cache(maxsize=16)
def _float64_span(dtype: np.dtype, names: tuple[str, ...]) -> tuple[int, int] | None:
    """(byte offset, count) when ``names`` are consecutive little-endian float64 fields of ``dtype``."""
    fields = dtype.fields
    if not names or not np.little_endian or fields is None:
        return None
    offsets = [fields[name][1] for name in names]
    f8 = all(fields[name][0] == np.dtype("<f8") for name in names)
    side_by_side = offsets == list(range(offsets[0], offsets[0] + 8 * len(names), 8))
    return (offsets[0], len(names)) if f8 and side_by_side else None


def first_non_finite(block: np.ndarray, names: tuple[str, ...]) -> tuple[str, int] | None:
    """The first of the float fields ``names`` (in that order) holding a non-finite value, and its row.

    Where the fields lie side by side in the row (the set-point and sample layouts), one check over
    a view of them all (no copy, one reduction per block); the field and row are looked for only
    when something is not finite. None: all finite.
    """
    n = block.shape[0]
    span = _float64_span(block.dtype, names)
    if span is not None and block.flags.c_contiguous and n:
        start, count = span
        raw = block.view(np.uint8).reshape(n, block.dtype.itemsize)[:, start:start + 8 * count]
        if np.isfinite(raw.view(np.float64)).all():
            return None
    for name in names:
        bad = ~np.isfinite(block[name])
        if bad.any():
            return name, int(np.argmax(bad))
    return None


def check_setpoint_block(block: np.ndarray, first_period: int) -> np.ndarray:
    """Validate a set-point block the target is about to apply; returns it (contiguous).

    Raises
    ------
    BlockError
        Wrong dtype, periods not consecutive from ``first_period`` (a late or early block), a
        mode out of range, or a non-finite reference.
    """
    if not isinstance(block, np.ndarray) or block.dtype != SETPOINT_DTYPE or block.ndim != 1:
        got = getattr(block, "dtype", type(block).__name__)
        raise BlockError(f"set-point block: expected a 1-d array of SETPOINT_DTYPE, got {got}")
    if block.size == 0:
        return np.ascontiguousarray(block)
    periods = block["period"]
    if int(periods[0]) != int(first_period):
        kind = "late" if int(periods[0]) < int(first_period) else "early"
        raise BlockError(
            f"set-point block is {kind}: it starts at period {int(periods[0])}, the target's next period is "
            f"{int(first_period)}"
        )
    if block.size > 1 and not np.all(np.diff(periods) == 1):
        raise BlockError("set-point block: periods must be consecutive")
    for name, upper in (("control_mode", MODE_LOAD_ANGLE), ("drive_mode", DRIVE_FRICTION_FF)):
        v = block[name]
        if int(v.min()) < 0 or int(v.max()) > upper:  # two reductions, no temporary arrays
            raise BlockError(f"set-point block: {name} must be in 0..{upper}, got {sorted(set(v.tolist()))}")
    found = first_non_finite(block, _SETPOINT_FLOAT_NAMES)
    if found is not None:
        raise BlockError(f"set-point block: {found[0]} holds a non-finite value")
    return np.ascontiguousarray(block)
