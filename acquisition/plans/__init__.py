"""Experiment plans (report §5.2–5.4), each an :class:`acquisition.plan.Plan`.

=================  ==========================================================================
name               experiment
=================  ==========================================================================
``ratio-test``     ratio controller test: soft init, ratio steps and ramps (§5.3, fig. 5.4)
``sweep``          full-range slow ratio sweep with the flywheel driven (exp. 2, figs. 5.9–5.10)
``staircase``      static hysteresis: levels every 0.5, held until settled (exp. 3, fig. 5.12)
``minor-loops``    triangles of decreasing amplitude and FORCs for PI identification
``spin-down``      flywheel coast-downs from several speeds at zero (or fixed) ratio
``friction-sweep`` constant motor velocities both ways across the range (mechanism friction)
``cpa``            inertia-driven CPA run of table 5.1 (optional compensator, friction FF)
=================  ==========================================================================

``make_plan(name, **options)`` builds one; options are the fields of the plan's options
dataclass (``plan_options(name)`` lists them with defaults). String values, as the command line
passes them, are converted to the declared types (tuples from ``"1,2,3"``).

Examples
--------
>>> plan = make_plan("spin-down", speeds_rad_per_s="30,20", ratios="0,0.5")
>>> plan.options.speeds_rad_per_s, plan.options.ratios
((30.0, 20.0), (0.0, 0.5))
>>> make_plan("nope")
Traceback (most recent call last):
...
dhcvt.acquisition.plans.base.UnknownPlanError: unknown plan 'nope'; known plans are ['ratio-test', 'sweep', 'staircase', 'minor-loops', 'spin-down', 'friction-sweep', 'cpa']
"""

from __future__ import annotations

from typing import Any

from dhcvt.acquisition.plans.base import (
    BASE_COLUMNS,
    ControlledPlan,
    PlanOptions,
    UnknownPlanError,
    UnknownPlanOptionError,
)
from dhcvt.acquisition.plans.cpa import CPAOptions, CPAPlan, CPASummary, run_cpa, summarize_cpa
from dhcvt.acquisition.plans.driver import drive_plan
from dhcvt.acquisition.plans.friction_sweep import FrictionSweepOptions, FrictionSweepPlan
from dhcvt.acquisition.plans.minor_loops import MinorLoopsOptions, MinorLoopsPlan
from dhcvt.acquisition.plans.ratio_test import RatioTestOptions, RatioTestPlan
from dhcvt.acquisition.plans.spin_down import SpinDownOptions, SpinDownPlan
from dhcvt.acquisition.plans.staircase import StaircaseOptions, StaircasePlan
from dhcvt.acquisition.plans.sweep import SweepOptions, SweepPlan

PLAN_CLASSES: dict[str, type[ControlledPlan]] = {
    cls.name: cls
    for cls in (
        RatioTestPlan,
        SweepPlan,
        StaircasePlan,
        MinorLoopsPlan,
        SpinDownPlan,
        FrictionSweepPlan,
        CPAPlan,
    )
}

#: Plan names: identification runs first, then the report's closed-loop experiment.
PLAN_NAMES: tuple[str, ...] = tuple(PLAN_CLASSES)


def _plan_class(name: str) -> type[ControlledPlan]:
    try:
        return PLAN_CLASSES[name]
    except KeyError:
        raise UnknownPlanError(f"unknown plan {name!r}; known plans are {list(PLAN_NAMES)}") from None


def make_plan(name: str, **options: Any) -> ControlledPlan:
    """Build the plan called ``name`` with the given options.

    Raises
    ------
    UnknownPlanError
        Unknown name (the message lists :data:`PLAN_NAMES`).
    UnknownPlanOptionError
        An option the plan does not have (the message lists the valid ones); a ``TypeError``.
    InvalidParameterError
        A value out of range or not convertible (names the option).
    """
    cls = _plan_class(name)
    return cls(cls.options_class.from_options(**options))


def plan_options(name: str) -> dict[str, Any]:
    """The plan's options and their defaults, ``{option: default}`` (tuples as lists)."""
    cls = _plan_class(name)
    return cls.options_class().to_dict()


def plan_summary(name: str) -> str:
    """First line of the plan module's docstring (for ``--help``)."""
    import sys

    doc = sys.modules[_plan_class(name).__module__].__doc__ or ""
    return doc.strip().splitlines()[0] if doc.strip() else name


__all__ = [
    "BASE_COLUMNS",
    "CPAOptions",
    "CPAPlan",
    "CPASummary",
    "ControlledPlan",
    "FrictionSweepOptions",
    "FrictionSweepPlan",
    "MinorLoopsOptions",
    "MinorLoopsPlan",
    "PLAN_CLASSES",
    "PLAN_NAMES",
    "PlanOptions",
    "RatioTestOptions",
    "RatioTestPlan",
    "SpinDownOptions",
    "SpinDownPlan",
    "StaircaseOptions",
    "StaircasePlan",
    "SweepOptions",
    "SweepPlan",
    "UnknownPlanError",
    "UnknownPlanOptionError",
    "drive_plan",
    "make_plan",
    "plan_options",
    "plan_summary",
    "run_cpa",
    "summarize_cpa",
]
