"""Control layers of the DH-CVT rig (report ch. 4, DESIGN §4).

Three layers, outermost first, each a small stateful runner with ``step`` and ``reset``:

* :mod:`~acquisition.control.servo` — load position servo, PD with derivative filter
  (eq. 2.5–2.8, 4.6–4.14), its design rules and loop margins, Tustin discretisation;
* :mod:`~acquisition.control.torque_abstraction` — desired load torque → ratio set-point
  (eq. 4.2), rate-limited, bounded, idle when the flywheel is (nearly) stopped;
* :mod:`~acquisition.control.ratio_controller` — desired ratio → motor torque (Bonilla 2016):
  inverse eq. 5.1, the hysteresis-compensator hook, gravity/friction feed-forward, PID at
  ≈100 rad/s;
* :mod:`~acquisition.control.ratio_feedback` — optional PI on the measured ratio that corrects the
  desired sphere angle before the compensator hook (report §6.2 rec. 1).

Helpers: :mod:`~acquisition.control.profile` (second-order stroke profile, fig. 4.5),
:mod:`~acquisition.control.encoders` (raw counts → unwrapped angle → velocity estimate),
:mod:`~acquisition.control.drive` (the hand drill as a push-only speed controller).
"""

from dhcvt.acquisition.control.drive import (
    CPA_FLYWHEEL_SPEED_RAD_PER_S,
    FlywheelDrive,
    FlywheelDriveParams,
)
from dhcvt.acquisition.control.encoders import EncoderChannel
from dhcvt.acquisition.control.profile import StrokeProfile
from dhcvt.acquisition.control.ratio_controller import (
    CoulombViscousFeedForward,
    HysteresisCompensator,
    InputFrictionFeedForward,
    RatioController,
    RatioControllerParams,
    RatioControlOutput,
)
from dhcvt.acquisition.control.ratio_feedback import RatioFeedback, RatioFeedbackParams
from dhcvt.acquisition.control.servo import (
    LoopMargins,
    ServoPD,
    ServoPDParams,
    design_servo_pd,
    loop_margins,
    modified_servo_pd,
    rule_of_thumb_phase_margin_deg,
)
from dhcvt.acquisition.control.torque_abstraction import (
    TorqueAbstraction,
    TorqueAbstractionParams,
    ratio_rate_per_s,
)

__all__ = [
    "CPA_FLYWHEEL_SPEED_RAD_PER_S",
    "CoulombViscousFeedForward",
    "EncoderChannel",
    "FlywheelDrive",
    "FlywheelDriveParams",
    "HysteresisCompensator",
    "InputFrictionFeedForward",
    "LoopMargins",
    "RatioControlOutput",
    "RatioController",
    "RatioControllerParams",
    "RatioFeedback",
    "RatioFeedbackParams",
    "ServoPD",
    "ServoPDParams",
    "StrokeProfile",
    "TorqueAbstraction",
    "TorqueAbstractionParams",
    "design_servo_pd",
    "loop_margins",
    "modified_servo_pd",
    "ratio_rate_per_s",
    "rule_of_thumb_phase_margin_deg",
]
