"""The parameter class of each hysteresis model type, by its saved name.

A compensator document (:mod:`hysteresis.io`) stores a model as ``model_type`` and the
parameter set's :meth:`to_dict` form. This module maps the four names to their frozen
parameter classes; it sits above the parameter modules so that none of them imports another
one's dependants (the classical PI's module knows nothing of the generalized PI or Preisach
families built on its helpers).
"""

from __future__ import annotations

from typing import Any

from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.hysteresis.generalized_parameters import GeneralizedPIParameters
from dhcvt.hysteresis.parameters import ModifiedPIParameters, PIParameters
from dhcvt.hysteresis.preisach_parameters import KPParameters

__all__ = ["PARAMETER_TYPES", "parameters_from_dict"]

#: Parameter class by ``model_type`` name.
PARAMETER_TYPES: dict[str, type] = {
    cls.model_type: cls
    for cls in (PIParameters, ModifiedPIParameters, GeneralizedPIParameters, KPParameters)
}


def parameters_from_dict(model_type: str, data: dict[str, Any]) -> Any:
    """Build the parameter object of ``model_type`` from its :meth:`to_dict` form.

    Parameters
    ----------
    model_type : str
        ``"prandtl-ishlinskii"``, ``"modified-prandtl-ishlinskii"``,
        ``"generalized-prandtl-ishlinskii"`` or ``"krasnoselskii-pokrovskii"``.
    data : dict
        The parameter set's ``to_dict()`` form.

    Returns
    -------
    PIParameters or ModifiedPIParameters or GeneralizedPIParameters or KPParameters

    Raises
    ------
    InvalidParameterError
        If ``model_type`` is none of the names above.
    """
    try:
        cls: Any = PARAMETER_TYPES[model_type]
    except KeyError:
        raise InvalidParameterError(
            f"model type {model_type!r} unknown; expected one of {sorted(PARAMETER_TYPES)}"
        ) from None
    return cls.from_dict(data)
