"""Shared machinery of the experiment plans: option objects and the controlled-plan base class.

Every plan is a :class:`acquisition.plan.Plan`. Its parameters are a frozen dataclass
(:class:`PlanOptions` subclass) with documented defaults and units, so the command line can list
and set them (``dhcvt acquire PLAN --option KEY=VALUE``; string values are converted by
:meth:`PlanOptions.from_options`). Options that several plans have (``init_time_s``,
``flywheel_speed_rad_per_s``, ``ratio_min``/``ratio_max``, ``rate_per_s``, ``settle_s``,
``dwell_s``, ``compensator``, ``ratio_feedback``, ``ratio_feedback_crossover_rad_per_s``) are documented once, in :data:`SHARED_OPTIONS`.

:class:`ControlledPlan` makes a plan a set-point stream (:class:`acquisition.plan.StreamPlan`):
the control layers (encoders → velocity estimates, the plan's mode, the
:class:`~acquisition.control.RatioController`, the drive) run on the target every period
(:mod:`acquisition.target`); the plan makes set-point blocks ahead, keyed by target period
(:meth:`ControlledPlan.setpoints`), reacts to the sample blocks at block rate
(:meth:`ControlledPlan.observe`) and names the logged columns (:meth:`ControlledPlan.logged`).

Logged command columns (always, in this order)::

    motor_angle_cmd_rad, ratio_desired, drive_torque_Nm, motor_torque_Nm,
    phase_index, ratio_measured, flywheel_velocity_est_rad_per_s, load_velocity_est_rad_per_s

then the plan's own. ``ratio_measured`` is ω_load/ω_flywheel from the velocity estimates (report
eq. 5.2) where |ω_flywheel| ≥ ``MEASURED_RATIO_MIN_FLYWHEEL_SPEED_RAD_PER_S``, else 0 (columns
must be finite). ``phase_index`` numbers the plan's phases (documented per plan).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import textwrap
from dataclasses import dataclass
from typing import Any, ClassVar, Self

import numpy as np

from dhcvt.acquisition.control import RatioController
from dhcvt.acquisition.plan import RigInfo
from dhcvt.hysteresis.errors import InvalidParameterError

BASE_COLUMNS = (
    "motor_angle_cmd_rad",
    "ratio_desired",
    "drive_torque_Nm",
    "motor_torque_Nm",
    "phase_index",
    "ratio_measured",
    "flywheel_velocity_est_rad_per_s",
    "load_velocity_est_rad_per_s",
)

#: Below this flywheel speed the measured ratio ω_l/ω_f is logged as 0 (rad/s).
MEASURED_RATIO_MIN_FLYWHEEL_SPEED_RAD_PER_S = 2.0

#: Drive torque limit used when the rig parameters do not give ``drive_torque_limit_Nm`` (N·m).
DEFAULT_DRIVE_TORQUE_LIMIT_NM = 0.5


class UnknownPlanError(InvalidParameterError):
    """A plan name that is not in the registry (the message lists the known ones)."""


class UnknownPlanOptionError(InvalidParameterError, TypeError):
    """An option the plan does not have (a TypeError, like an unknown keyword; also a ValueError)."""


def _convert(name: str, text: str, annotation: Any) -> Any:
    """Convert a command-line string to the option's declared type."""
    s = text.strip()
    ann = str(annotation)
    try:
        if ann.startswith("tuple"):
            if not s:
                return ()
            return tuple(float(x) for x in s.replace(";", ",").split(","))
        if ann == "bool":
            low = s.lower()
            if low in ("1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
            raise ValueError(s)
        if ann.startswith("int"):
            if "None" in ann and s.lower() == "none":
                return None
            return int(s)
        if ann.startswith("float"):
            if "None" in ann and s.lower() == "none":
                return None
            return float(s)
    except ValueError:
        raise InvalidParameterError(f"plan option {name!r}: cannot read {text!r} as {ann}") from None
    return text


@dataclass(frozen=True)
class OptionDoc:
    """How one plan option is documented: its numpydoc type and its description (with unit)."""

    type: str
    text: str


#: The options that several plans have, documented here once (name → type and description).
#: A plan's options class documents only its own options; :class:`PlanOptions` appends these
#: entries (with that plan's default) to the ``Parameters`` section of the class docstring, so
#: ``help()`` and the generated documentation show every option of a plan in one place. Names
#: and defaults stay those of the plan's dataclass (``--option KEY=VALUE``).
SHARED_OPTIONS: dict[str, OptionDoc] = {
    "init_time_s": OptionDoc(
        "float",
        "Soft initialisation (report §5.3): a smoothstep from where the rig starts to the plan's "
        "first set-point (a ratio; friction-sweep: a motor angle), s; a driven flywheel spins up "
        "meanwhile.",
    ),
    "flywheel_speed_rad_per_s": OptionDoc(
        "float",
        "Target speed of the flywheel drive (the drill, push only) while the plan runs, rad/s "
        "(0: drive off).",
    ),
    "ratio_min": OptionDoc(
        "float",
        "Lower end of the ratio range the plan covers (dimensionless; report: −3.5).",
    ),
    "ratio_max": OptionDoc(
        "float",
        "Upper end of the ratio range the plan covers (dimensionless; report: 3.5).",
    ),
    "rate_per_s": OptionDoc(
        "float",
        "Ramp rate of the desired ratio, ratio per second (slow: quasi-static).",
    ),
    "settle_s": OptionDoc(
        "float",
        "Hold of the last ratio at the end of the schedule, s.",
    ),
    "dwell_s": OptionDoc(
        "float",
        "Rest at each end of a stroke (a motor sweep, a load stroke), s.",
    ),
    "compensator": OptionDoc(
        "object or str or None",
        "Hysteresis compensator in the ratio controller: an object with "
        "``step(desired_sphere_angle_rad)`` and ``reset()``, or a compensator JSON path "
        "(``dhcvt fit hysteresis``); None: the nominal motor → sphere relation.",
    ),
    "ratio_feedback": OptionDoc(
        "bool",
        "Ratio feedback on top of the feed-forward (report §6.2 rec. 1): a PI on the measured ratio "
        "ω_l/ω_f (encoder velocity estimates) that corrects the desired sphere angle before the "
        "compensator, with clamping anti-windup and a hold below a minimum flywheel speed "
        "(acquisition.control.ratio_feedback). Runs on the target; False keeps the feed-forward alone.",
    ),
    "ratio_feedback_crossover_rad_per_s": OptionDoc(
        "float or None",
        "Crossover of the ratio feedback, rad/s (its integral gain K_i); None: a tenth of the ratio "
        "controller's bandwidth (10 rad/s at the report's 100 rad/s).",
    ),
}


def ratio_feedback_params(options: Any, ratio_bandwidth_rad_per_s: float = 100.0) -> Any:
    """The plan's :class:`~acquisition.control.ratio_feedback.RatioFeedbackParams`, or None (option off).

    Uses the options ``ratio_feedback`` and ``ratio_feedback_crossover_rad_per_s`` (see
    :data:`SHARED_OPTIONS`): K_i = the crossover, or a tenth of the ratio loop's bandwidth.
    """
    from dhcvt.acquisition.control.ratio_feedback import RatioFeedbackParams

    if not getattr(options, "ratio_feedback", False):
        return None
    crossover = getattr(options, "ratio_feedback_crossover_rad_per_s", None)
    design = RatioFeedbackParams.design(ratio_bandwidth_rad_per_s)
    if crossover is None:
        return design
    if not (isinstance(crossover, (int, float)) and math.isfinite(crossover) and 0 < crossover < ratio_bandwidth_rad_per_s):
        raise InvalidParameterError(
            f"plan option 'ratio_feedback_crossover_rad_per_s' must be in (0, {ratio_bandwidth_rad_per_s:g}) rad/s "
            f"(below the ratio controller's bandwidth), got {crossover!r}"
        )
    return dataclasses.replace(design, integral_gain_per_s=float(crossover))


def _format_default(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple):
        return "(" + ", ".join(_format_default(v) for v in value) + ("," if len(value) == 1 else "") + ")"
    return repr(value)


def _with_shared_options(doc: str | None, names: list[str], defaults: dict[str, Any]) -> str:
    """``doc`` with the :data:`SHARED_OPTIONS` entries of ``names`` added to its Parameters section."""
    lines = inspect.cleandoc(doc or "").splitlines()
    entries: list[str] = []
    for name in names:
        entry = SHARED_OPTIONS[name]
        default = f" Default: {_format_default(defaults[name])}." if name in defaults else ""
        entries.append(f"{name} : {entry.type}")
        entries += textwrap.wrap(entry.text + default, width=92, initial_indent="    ", subsequent_indent="    ")
    if not entries:
        return "\n".join(lines)
    try:
        start = next(i for i, line in enumerate(lines[:-1])
                     if line.strip() == "Parameters" and set(lines[i + 1].strip()) == {"-"})
    except StopIteration:
        lines += ["", "Parameters", "----------"]
        start = len(lines) - 2
    # the section ends before the next numpydoc header (a line underlined with dashes) or at the end
    end = len(lines)
    for i in range(start + 2, len(lines) - 1):
        if lines[i].strip() and set(lines[i + 1].strip()) == {"-"}:
            end = i
            break
    while end > start + 2 and not lines[end - 1].strip():
        end -= 1
    return "\n".join(lines[:end] + entries + lines[end:])


@dataclass(frozen=True)
class PlanOptions:
    """Base of the plans' parameter dataclasses (frozen; tuples, not lists).

    Options listed in :data:`SHARED_OPTIONS` are documented there, not in the subclass: their
    entries are appended to the subclass docstring when the class is defined.
    """

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        # Runs before @dataclass: the fields are the annotations, the defaults class attributes.
        names = [n for n in cls.__dict__.get("__annotations__", {}) if n in SHARED_OPTIONS]
        defaults = {n: cls.__dict__[n] for n in names if n in cls.__dict__}
        cls.__doc__ = _with_shared_options(cls.__doc__, names, defaults)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                v = list(v)
            elif not (v is None or isinstance(v, (bool, int, float, str))):
                v = describe_object(v)
            out[f.name] = v
        return out

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Self:
        return cls.from_options(**d)

    @classmethod
    def from_options(cls, **options: Any) -> Self:
        """Build from keyword options; strings are converted to the declared types.

        Raises
        ------
        UnknownPlanOptionError
            For a name the options do not have (the message lists the valid ones).
        """
        names = cls.field_names()
        unknown = sorted(set(options) - set(names))
        if unknown:
            raise UnknownPlanOptionError(
                f"{cls.__name__}: unknown option(s) {unknown}; valid options are {list(names)}"
            )
        # Declared types as written (this module and the plans use postponed annotations, so
        # ``field.type`` is the source text: "float", "tuple[float, ...]", "int | None", ...).
        hints = {f.name: (f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type)))
                 for f in dataclasses.fields(cls)}
        values = {}
        for k, v in options.items():
            if isinstance(v, str):
                v = _convert(k, v, hints.get(k, str))
            elif isinstance(v, list):
                v = tuple(v)
            values[k] = v
        return cls(**values)


def describe_object(obj: Any) -> str:
    """A JSON-friendly description of a plugged-in object (compensator, friction model)."""
    to_dict = getattr(obj, "to_dict", None)
    if callable(to_dict):
        try:
            return f"{type(obj).__name__}({to_dict()!r})"
        except Exception:  # noqa: BLE001 - description only
            pass
    return type(obj).__name__


def check_positive(owner: str, **values: float) -> None:
    for k, v in values.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InvalidParameterError(f"{owner}.{k} must be finite and > 0, got {v!r}")


def check_nonnegative(owner: str, **values: float) -> None:
    for k, v in values.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise InvalidParameterError(f"{owner}.{k} must be finite and >= 0, got {v!r}")


def check_ratio(owner: str, ratio_min: float = -3.5, ratio_max: float = 3.5,
                **values: float | tuple[float, ...]) -> None:
    for k, v in values.items():
        vs = v if isinstance(v, tuple) else (v,)
        for x in vs:
            if not (isinstance(x, (int, float)) and math.isfinite(x) and ratio_min <= x <= ratio_max):
                raise InvalidParameterError(
                    f"{owner}.{k} must lie in the ratio range [{ratio_min}, {ratio_max}], got {v!r}"
                )


def smoothstep(x: float) -> float:
    """0 → 1 on x ∈ [0, 1] with zero slope at both ends (3x² − 2x³)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * (3.0 - 2.0 * x)


def smoothstep_array(x: np.ndarray) -> np.ndarray:
    """:func:`smoothstep` elementwise (same formula)."""
    x = np.asarray(x, dtype=float)
    out = x * x * (3.0 - 2.0 * x)
    out = np.where(x <= 0.0, 0.0, out)
    return np.where(x >= 1.0, 1.0, out)


class ControlledPlan:
    """Base class of the set-point stream plans (module docstring).

    Subclasses set ``name``, ``options_class``, ``extra_columns`` and implement
    :meth:`duration_s`, :meth:`fill_setpoints` and optionally :meth:`on_start`, :meth:`on_begin`,
    :meth:`observe` and :meth:`extra_logged`.
    """

    name: ClassVar[str] = ""
    #: Whether the plan reacts to measurements at block rate (:meth:`observe`); a plan that does
    #: not can be sent in long blocks.
    reactive: ClassVar[bool] = False
    #: Last target period to log (set by :meth:`begin`; a reactive plan may lower it).
    end_period: int = -1
    options_class: ClassVar[type[PlanOptions]] = PlanOptions
    #: An instance of ``options_class``: each plan reads its own option fields by name, so to the
    #: type checker the options are dynamic here.
    options: Any
    extra_columns: ClassVar[tuple[str, ...]] = ()

    def __init__(self, options: PlanOptions | None = None, **kwargs: Any) -> None:
        if options is None:
            options = self.options_class.from_options(**kwargs)
        elif kwargs:
            raise UnknownPlanOptionError(f"{type(self).__name__}: pass either options or keywords, not both")
        if not isinstance(options, self.options_class):
            raise InvalidParameterError(
                f"{type(self).__name__}: options must be {self.options_class.__name__}, got {type(options).__name__}"
            )
        self.options = options
        self.rig_info: RigInfo | None = None

    # -- Plan protocol -------------------------------------------------------------------------
    def parameters(self) -> dict[str, Any]:
        return self.options.to_dict()

    def duration_s(self) -> float:  # pragma: no cover - abstract
        """Planned run time, s; fixed once :meth:`start` has run (the end test uses its value then)."""
        raise NotImplementedError

    def command_columns(self) -> tuple[str, ...]:
        return BASE_COLUMNS + self.extra_columns

    def start(self, rig: RigInfo) -> None:
        self.rig_info = rig
        self.dt_s = float(rig.control_period_s)
        params = rig.parameters
        self.rig_params = params
        self.controller = self.make_ratio_controller(params)
        limit = float(getattr(params, "drive_torque_limit_Nm", DEFAULT_DRIVE_TORQUE_LIMIT_NM))
        self.drive_torque_limit_Nm = limit
        self.ratio_min = float(getattr(params, "ratio_min", -3.5))
        self.ratio_max = float(getattr(params, "ratio_max", 3.5))
        self.on_start()
        # duration_s() depends on the options (and what __init__/on_start built) only: evaluate
        # the end test's bound once (the same expression the test used to evaluate each period).
        self._end_t_s = self.duration_s() - 0.5 * self.dt_s

    # -- for subclasses ------------------------------------------------------------------------
    def on_start(self) -> None:
        """Reset the subclass's state (called at the end of :meth:`start`)."""

    def make_ratio_controller(self, params: Any) -> RatioController:
        """The ratio controller for this rig (subclasses may plug in a compensator)."""
        return RatioController.from_rig(params, self.dt_s)

    # -- set-point stream: the target-side path ------------------------------------------------
    # The control layers run on the target (acquisition.target); the plan says what they should
    # follow, block by block, keyed by target period (t_s = period·dt from the run's first
    # period), and reacts to the sample blocks at block rate. See acquisition.target.executor.

    def begin(self, rig: RigInfo, interlock_limits: Any = None) -> Any:
        """Prepare a set-point stream; returns the :class:`~acquisition.target.executor.TargetDocuments`.

        ``interlock_limits`` (an ``InterlockLimits``; default: the rig's) go into the control
        document: the target trips them itself. Sets :attr:`end_period` (the last period to
        log; a reactive plan may lower it later).
        """
        self.interlock_limits = interlock_limits
        self.start(rig)
        self.end_period = self._last_period(self._end_t_s)
        self.on_begin()
        return self.target_documents()

    def _last_period(self, end_t_s: float) -> int:
        """First period k with k·dt ≥ end_t_s (the end test ``t >= end``)."""
        dt = self.dt_s
        k = max(int(math.ceil(end_t_s / dt)), 0)
        while k > 0 and (k - 1) * dt >= end_t_s:
            k -= 1
        while k * dt < end_t_s:
            k += 1
        return k

    def on_begin(self) -> None:
        """Reset the subclass's stream state (called at the end of :meth:`begin`)."""

    def plan_compensator(self) -> tuple[Any, Any]:
        """(document dict or None, object or None) of the plan's hysteresis compensator."""
        return None, None

    def plan_friction(self) -> tuple[Any, dict[str, Any]]:
        """(friction document or None, objects) for the input-motor feed-forward."""
        return None, {}

    def control_document(self) -> dict[str, Any]:
        """The control parameter document for this plan (default: the plan's ratio controller)."""
        from dhcvt.acquisition.target.documents import control_document

        return control_document(self.rig_params, ratio_controller=self.controller.params,
                                interlock_limits=getattr(self, "interlock_limits", None))

    def target_documents(self) -> Any:
        from dhcvt.acquisition.target.executor import TargetDocuments

        comp_doc, comp_obj = self.plan_compensator()
        friction_doc, objects = self.plan_friction()
        objects = dict(objects)
        if comp_obj is not None:
            objects["compensator"] = comp_obj
        return TargetDocuments(self.control_document(), compensator=comp_doc, friction=friction_doc, objects=objects)

    def setpoints(self, first_period: int, n_periods: int) -> np.ndarray:
        """The set-point block for periods ``first_period … first_period + n_periods − 1``."""
        from dhcvt.acquisition.target.blocks import setpoint_block

        block = setpoint_block(first_period, n_periods)
        self.fill_setpoints(block, block["period"] * self.dt_s)
        return block

    def fill_setpoints(self, block: np.ndarray, t_s: np.ndarray) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def observe(self, samples: np.ndarray) -> None:
        """React to a sample block (block rate; default: nothing)."""

    def logged(self, setpoints: np.ndarray, samples: np.ndarray) -> list[np.ndarray]:
        """The command columns (:meth:`command_columns` order) of a sample block and its set-points."""
        base = [
            samples["motor_angle_cmd_rad"], samples["ratio_desired"], samples["drive_torque_Nm"],
            samples["motor_torque_Nm"], samples["phase_index"].astype(float), samples["ratio_measured"],
            samples["flywheel_velocity_est_rad_per_s"], samples["load_velocity_est_rad_per_s"],
        ]
        return base + list(self.extra_logged(setpoints, samples))

    def extra_logged(self, setpoints: np.ndarray, samples: np.ndarray) -> list[np.ndarray]:
        """The plan's own columns (:attr:`extra_columns`) for a block (default: none)."""
        return []


class RatioSchedule:
    """Piecewise-linear desired ratio through knots (t_s, ratio); constant outside.

    >>> s = RatioSchedule([(0.0, 0.0), (1.0, 1.0), (3.0, -1.0)])
    >>> s(0.5), s(2.0), s(9.0), s.end_s
    (0.5, 0.0, -1.0, 3.0)
    """

    def __init__(self, knots: list[tuple[float, float]]) -> None:
        if not knots:
            raise InvalidParameterError("RatioSchedule: need at least one knot")
        ts = [float(k[0]) for k in knots]
        if any(b < a for a, b in zip(ts, ts[1:], strict=False)):
            raise InvalidParameterError(f"RatioSchedule: knot times must not decrease, got {ts}")
        self.t_s = ts
        self.values = [float(k[1]) for k in knots]
        self._i = 0

    @property
    def end_s(self) -> float:
        return self.t_s[-1]

    def slope_per_s(self, t_s: float) -> float:
        """Slope of the segment that holds t_s (right-continuous: at a knot, the next segment).

        >>> RatioSchedule([(0.0, 0.0), (1.0, 2.0), (2.0, 2.0)]).slope_per_s(1.0)
        0.0
        """
        ts, vs = self.t_s, self.values
        for i in range(len(ts) - 1):
            if ts[i] <= t_s < ts[i + 1]:
                return (vs[i + 1] - vs[i]) / (ts[i + 1] - ts[i])
        return 0.0

    def values_at(self, t_s: np.ndarray) -> np.ndarray:
        """:meth:`__call__` for an array of times (same formula, elementwise)."""
        ts = np.asarray(self.t_s)
        vs = np.asarray(self.values)
        t = np.asarray(t_s, dtype=float)
        out = np.empty(t.shape)
        if ts.size == 1:
            out[:] = vs[0]
            return out
        i = np.clip(np.searchsorted(ts, t, side="left") - 1, 0, ts.size - 2)
        t0, t1, v0, v1 = ts[i], ts[i + 1], vs[i], vs[i + 1]
        with np.errstate(invalid="ignore", divide="ignore"):
            mid = v0 + (v1 - v0) * (t - t0) / (t1 - t0)
        out[:] = np.where(t1 == t0, v1, mid)
        out[t <= ts[0]] = vs[0]
        out[t >= ts[-1]] = vs[-1]
        return out

    def slopes_at(self, t_s: np.ndarray) -> np.ndarray:
        """:meth:`slope_per_s` for an array of times."""
        ts = np.asarray(self.t_s)
        vs = np.asarray(self.values)
        t = np.asarray(t_s, dtype=float)
        out = np.zeros(t.shape)
        if ts.size < 2:
            return out
        j = np.searchsorted(ts, t, side="right") - 1
        ok = (j >= 0) & (j < ts.size - 1)
        jj = np.clip(j, 0, ts.size - 2)
        with np.errstate(invalid="ignore", divide="ignore"):
            slope = (vs[jj + 1] - vs[jj]) / (ts[jj + 1] - ts[jj])
        ok &= ts[jj + 1] > ts[jj]
        out[ok] = slope[ok]
        return out

    def __call__(self, t_s: float) -> float:
        ts, vs = self.t_s, self.values
        if t_s <= ts[0]:
            return vs[0]
        if t_s >= ts[-1]:
            return vs[-1]
        i = self._i if ts[self._i] <= t_s else 0  # calls come in time order: resume the search
        while ts[i + 1] < t_s:
            i += 1
        self._i = i
        t0, t1 = ts[i], ts[i + 1]
        if t1 == t0:
            return vs[i + 1]
        return vs[i] + (vs[i + 1] - vs[i]) * (t_s - t0) / (t1 - t0)


class ScheduleBuilder:
    """Builds knots for :class:`RatioSchedule`: ramps at a rate, holds, from a start point."""

    def __init__(self, t0_s: float, value: float) -> None:
        self.knots: list[tuple[float, float]] = [(t0_s, value)]

    @property
    def t_s(self) -> float:
        return self.knots[-1][0]

    @property
    def value(self) -> float:
        return self.knots[-1][1]

    def ramp_to(self, value: float, rate_per_s: float) -> ScheduleBuilder:
        dt = abs(value - self.value) / rate_per_s
        self.knots.append((self.t_s + dt, float(value)))
        return self

    def step_to(self, value: float) -> ScheduleBuilder:
        self.knots.append((self.t_s, float(value)))
        return self

    def hold(self, duration_s: float) -> ScheduleBuilder:
        if duration_s > 0:
            self.knots.append((self.t_s + duration_s, self.value))
        return self

    def build(self) -> RatioSchedule:
        return RatioSchedule(self.knots)


class ScheduledRatioPlan(ControlledPlan):
    """A plan that follows a precomputed :class:`RatioSchedule` after a soft initialisation.

    Options used from the subclass's options: ``init_time_s`` (soft initialisation from the
    rig's start ratio to the schedule's first value), ``flywheel_speed_rad_per_s`` (drill target
    while the plan runs; 0: drive off), ``settle_s`` (hold at the end).

    Phases: 0 soft initialisation, 1 schedule.
    """

    extra_columns: ClassVar[tuple[str, ...]] = ("flywheel_speed_target_rad_per_s",)

    def __init__(self, options: PlanOptions | None = None, **kwargs: Any) -> None:
        super().__init__(options, **kwargs)
        self.schedule = self.build_schedule(float(self.options.init_time_s))

    def build_schedule(self, t0_s: float) -> RatioSchedule:  # pragma: no cover - abstract
        raise NotImplementedError

    def duration_s(self) -> float:
        return self.schedule.end_s + float(getattr(self.options, "settle_s", 0.0))

    def fill_setpoints(self, block: np.ndarray, t_s: np.ndarray) -> None:
        """Soft initialisation then the schedule, in ratio mode; the drill on the target."""
        from dhcvt.acquisition.target.blocks import DRIVE_SPEED, MODE_RATIO

        o = self.options
        init = float(o.init_time_s)
        block["control_mode"] = MODE_RATIO
        block["drive_mode"] = DRIVE_SPEED
        block["flywheel_speed_ref_rad_per_s"] = float(o.flywheel_speed_rad_per_s)
        in_init = t_s < init
        block["phase_index"] = np.where(in_init, 0, 1)
        ratio = self.schedule.values_at(t_s)
        if init > 0.0:
            ratio[in_init] = self.schedule(init)
            block["ref_blend"] = np.where(in_init, smoothstep_array(t_s / init), 1.0)
        block["ratio_ref"] = ratio

    def extra_logged(self, setpoints: np.ndarray, samples: np.ndarray) -> list[np.ndarray]:
        return [np.full(samples.shape[0], float(self.options.flywheel_speed_rad_per_s))]
