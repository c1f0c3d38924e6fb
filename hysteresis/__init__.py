"""Hysteresis models (Prandtl-Ishlinskii and Preisach families), their inverses and export.

Pure mathematics: this package never opens a rig or a port, and reads or writes only its own
compensator document format (JSON) and the C source generated from it.

Main names::

    model = PrandtlIshlinskii(n_operators=24).fit(motor_angle_rad, sphere_angle_rad)
    model = ModifiedPrandtlIshlinskii(n_operators=8, n_knots=5).fit(u, y)     # asymmetric
    model = GeneralizedPrandtlIshlinskii(n_operators=12).fit(u, y)             # tanh envelopes
    model = KrasnoselskiiPokrovskii(n_levels=24).fit(u, y)                     # discrete Preisach
    inverse = model.inverse()                 # immutable; analytic (PI, symmetric GPI) or bracketing
    comp = inverse.compensator()              # comp.step(target) -> command, comp.clamped
    sel = select_model(u, y, record_starts=[n1, n2])   # cross-validated over the experiments
    save_compensator(path, model, input_name=..., input_unit=..., output_name=..., output_unit=...)
    doc = load_compensator(path); doc.compensator()
"""

from dhcvt.hysteresis.checks import (
    Finding,
    HysteresisDataWarning,
    RepresentabilityReport,
    check_representable,
)
from dhcvt.hysteresis.codegen import generate_c, write_c
from dhcvt.hysteresis.codegen_20sim import FrictionFeedForwardTerms, generate_20sim_dll
from dhcvt.hysteresis.errors import (
    CompensatorFormatError,
    InvalidParameterError,
    NotFittedError,
    NotInvertibleError,
    UnrepresentableDataError,
)
from dhcvt.hysteresis.inverse import (
    BracketingInverse,
    Compensator,
    InverseGeneralizedPI,
    InversePrandtlIshlinskii,
    resting_input,
)
from dhcvt.hysteresis.io import (
    SCHEMA,
    SCHEMA_VERSION,
    CompensatorDocument,
    document_from_dict,
    load_compensator,
    save_compensator,
)
from dhcvt.hysteresis.metrics import FitMetrics, fit_metrics
from dhcvt.hysteresis.model_types import parameters_from_dict
from dhcvt.hysteresis.models import ConvergenceWarning, ModifiedPrandtlIshlinskii, PrandtlIshlinskii
from dhcvt.hysteresis.parameters import ModifiedPIParameters, PIParameters
from dhcvt.hysteresis.play import play_operator
from dhcvt.hysteresis.selection import (
    Candidate,
    CandidateResult,
    FoldScore,
    ModelSelection,
    default_candidates,
    select_model,
)

from .envelope import Envelope
from .generalized import GeneralizedPrandtlIshlinskii
from .generalized_parameters import GeneralizedPIParameters
from .preisach import KrasnoselskiiPokrovskii
from .preisach_parameters import KPParameters

__all__ = [
    "SCHEMA",
    "SCHEMA_VERSION",
    "BracketingInverse",
    "Candidate",
    "CandidateResult",
    "Compensator",
    "CompensatorDocument",
    "CompensatorFormatError",
    "ConvergenceWarning",
    "Envelope",
    "Finding",
    "FitMetrics",
    "FoldScore",
    "GeneralizedPIParameters",
    "GeneralizedPrandtlIshlinskii",
    "HysteresisDataWarning",
    "InvalidParameterError",
    "InverseGeneralizedPI",
    "InversePrandtlIshlinskii",
    "KPParameters",
    "KrasnoselskiiPokrovskii",
    "ModelSelection",
    "ModifiedPIParameters",
    "ModifiedPrandtlIshlinskii",
    "NotFittedError",
    "NotInvertibleError",
    "PIParameters",
    "PrandtlIshlinskii",
    "RepresentabilityReport",
    "UnrepresentableDataError",
    "check_representable",
    "default_candidates",
    "document_from_dict",
    "fit_metrics",
    "generate_c",
    "generate_20sim_dll",
    "FrictionFeedForwardTerms",
    "load_compensator",
    "parameters_from_dict",
    "play_operator",
    "resting_input",
    "save_compensator",
    "select_model",
    "write_c",
]
