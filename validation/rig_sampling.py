"""Rigs drawn around a nominal rig within tolerances (a fleet of prototypes, a cold morning).

A tolerance ``KEY=±P%`` names a dotted rig key (``input_friction.coulomb_torque_Nm``,
``reconfiguration.gearbox_backlash_rad``) and a relative half-width P. Rig i of a study gets,
for each tolerance, a factor f on the nominal value:

* ``uniform``: f ~ U(1 − P, 1 + P);
* ``normal``: f = 1 + (P/2)·z with z ~ N(0, 1), clipped to [1 − P, 1 + P] (the tolerance read
  as a 2σ band).

The factors of rig i come from their own generator, ``numpy.random.default_rng([seed, i])``, so
they depend only on the seed and the index: a study gives the same rigs whatever the order its
runs finish in, and a resumed study draws the same rigs again. The simulator noise seed of rig i
is drawn from the same generator.

Examples
--------
>>> t = Tolerance.parse("reconfiguration.gearbox_backlash_rad=±20%")
>>> t.key, t.fraction
('reconfiguration.gearbox_backlash_rad', 0.2)
>>> f1, _ = rig_factors([t], 0, seed=7)
>>> f2, _ = rig_factors([t], 0, seed=7)
>>> bool(f1 == f2 and 0.8 <= f1[0] <= 1.2)
True
>>> Tolerance.parse("input_friction.coulomb_torque_Nm=30")
Traceback (most recent call last):
...
dhcvt.hysteresis.errors.InvalidParameterError: --vary 'input_friction.coulomb_torque_Nm=30': expected KEY=±P% (e.g. input_friction.coulomb_torque_Nm=±30%)
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dhcvt.acquisition.errors import InvalidParameterError
from dhcvt.acquisition.rig_params import RigParams
from dhcvt.validation.rig_file import replace_rig_values, rig_value

__all__ = ["DISTRIBUTIONS", "Tolerance", "rig_factors", "sampled_rig"]

DISTRIBUTIONS = ("uniform", "normal")

_PATTERN = re.compile(r"^\s*([A-Za-z0-9_.]+)\s*=\s*(?:±|\+-|\+/-)\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*%\s*$")


@dataclass(frozen=True)
class Tolerance:
    """A relative tolerance on one rig key: the value varies within ±``fraction`` of nominal.

    Parameters
    ----------
    key : str
        Dotted rig key (:func:`dhcvt.validation.rig_file.rig_value`).
    fraction : float
        Half-width P as a fraction (0.3 for ±30 %), 0 < P < 1.
    """

    key: str
    fraction: float

    def __post_init__(self) -> None:
        if not (0.0 < float(self.fraction) < 1.0):
            raise InvalidParameterError(
                f"tolerance of {self.key!r}: expected 0 % < P < 100 %, got {100 * float(self.fraction):g} %"
            )

    @classmethod
    def parse(cls, text: str) -> Tolerance:
        """``KEY=±P%`` (also ``KEY=+-P%``) → Tolerance."""
        m = _PATTERN.match(text)
        if not m:
            raise InvalidParameterError(
                f"--vary {text!r}: expected KEY=±P% (e.g. input_friction.coulomb_torque_Nm=±30%)"
            )
        return cls(m.group(1), float(m.group(2)) / 100.0)

    def label(self) -> str:
        return f"{self.key}=±{100 * self.fraction:g}%"

    def to_dict(self) -> dict[str, object]:
        return {"key": self.key, "fraction": self.fraction}


def rig_factors(tolerances: Sequence[Tolerance], index: int, *, seed: int,
                distribution: str = "uniform") -> tuple[np.ndarray, int]:
    """Factors of rig ``index`` (one per tolerance, module docstring) and its simulator seed."""
    if distribution not in DISTRIBUTIONS:
        raise InvalidParameterError(f"distribution: expected one of {list(DISTRIBUTIONS)}, got {distribution!r}")
    rng = np.random.default_rng([int(seed), int(index)])
    p = np.array([t.fraction for t in tolerances], dtype=float)
    if distribution == "uniform":
        f = 1.0 + p * rng.uniform(-1.0, 1.0, size=p.size)
    else:
        f = np.clip(1.0 + 0.5 * p * rng.standard_normal(p.size), 1.0 - p, 1.0 + p)
    sim_seed = int(rng.integers(0, 2**31 - 1))
    return f, sim_seed


def sampled_rig(nominal: RigParams, tolerances: Sequence[Tolerance], factors: Sequence[float] | np.ndarray,
                *, name: str) -> RigParams:
    """``nominal`` with each tolerance's key multiplied by its factor (validated as a rig file)."""
    if len(factors) != len(tolerances):
        raise InvalidParameterError(f"sampled_rig: {len(factors)} factors for {len(tolerances)} tolerances")
    values = {t.key: rig_value(nominal, t.key) * float(f) for t, f in zip(tolerances, factors, strict=True)}
    desc = "drawn around " + nominal.name + ": " + ", ".join(f"{t.key} x{float(f):.4f}" for t, f in zip(tolerances, factors, strict=True))
    return replace_rig_values(nominal, values, name=name, description=desc)
