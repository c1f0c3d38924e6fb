"""Ratio map of report eq. 5.1 with the appendix-A defaults (DESIGN §3)."""

import numpy as np
import pytest

from dhcvt.hysteresis.errors import InvalidParameterError
from dhcvt.ident.kinematics import MotorToSphere, RatioMap


def test_range_matches_report():
    # Report §3.2 / fig. 3.7: ratio range −3.5…3.5 for sphere angles ≈15°…65°.
    r = RatioMap().ratio(np.deg2rad([15.0, 65.0]))
    assert r[0] == pytest.approx(-3.5, abs=0.1)
    assert r[1] == pytest.approx(3.6, abs=0.1)


def test_slope_near_zero_ratio():
    # DESIGN §3: dr/dφ ≈ 9.2 per rad near r = 0, so 0.3 in ratio ≈ 1.86° of sphere angle.
    m = RatioMap()
    assert m.ratio_slope_per_rad(m.sphere_angle_rad(0.0)) == pytest.approx(9.24, abs=0.01)


def test_inverse_round_trip():
    m = RatioMap()
    r = np.linspace(-3.5, 3.5, 71)
    np.testing.assert_allclose(m.ratio(m.sphere_angle_rad(r)), r, atol=1e-12)


def test_motor_reduction_round_trip():
    k = MotorToSphere()
    assert k.reduction == pytest.approx(201.57, abs=0.01)
    phi = np.linspace(0.3, 1.1, 9)
    np.testing.assert_allclose(k.sphere_angle_rad(k.motor_angle_rad(phi)), phi, atol=1e-12)


def test_bad_parameter_named():
    with pytest.raises(InvalidParameterError, match="planetary_constant"):
        RatioMap(planetary_constant=-1.0)
