"""SimRig behind the Rig protocol: interface, encoders (quantisation, noise, wrap), determinism."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.rig import ENCODER_NAMES, EncoderSpec, Rig, RigCommand, RigSample
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.sim import TRUTH_KEYS, SimRig

REQUIRED_TRUTH = (
    "sphere_angle_rad", "ratio", "flywheel_angle_rad", "flywheel_velocity_rad_per_s", "load_angle_rad",
    "load_velocity_rad_per_s", "motor_angle_rad", "motor_velocity_rad_per_s", "input_friction_torque_Nm",
    "output_friction_torque_Nm", "kinetic_energy_J",
)


def run(rig: SimRig, n: int, motor_torque_Nm: float = 0.0, drive_torque_Nm: float = 0.0) -> list[RigSample]:
    out = []
    for _ in range(n):
        out.append(rig.read())
        rig.write(RigCommand(motor_torque_Nm=motor_torque_Nm, drive_torque_Nm=drive_torque_Nm))
        rig.advance()
    return out


def test_implements_the_rig_protocol():
    p = load_rig_params("as-built")
    rig = SimRig(p)
    assert isinstance(rig, Rig)
    assert rig.control_period_s == 0.001
    assert set(rig.encoders) == set(ENCODER_NAMES)
    assert rig.parameters is p
    s = rig.read()
    assert s is rig.read()  # same sample until advance
    assert s.t_s == 0.0
    assert set(REQUIRED_TRUTH) <= set(s.truth) == set(TRUTH_KEYS)
    rig.advance()
    assert rig.read().t_s == pytest.approx(0.001)
    d = rig.describe()
    json.dumps(d, allow_nan=False)
    assert d["backend"] == "sim" and d["seed"] == 0
    assert d["parameter_hash"] == p.parameter_hash()
    assert d["physics_rate_Hz"] >= 10_000
    rig.close()
    with pytest.raises(RigError, match="closed"):
        rig.read()
    with pytest.raises(RigError):
        rig.advance()


def test_initial_state_follows_initial_ratio():
    p = load_rig_params("as-built")
    rig = SimRig(p, initial_ratio=1.5, encoder_noise=False)
    tr = rig.read().truth
    assert tr["ratio"] == pytest.approx(1.5, abs=1e-12)
    # the motor starts where the nominal relation puts it (homed), counts agree
    m = float(p.motor_to_sphere.motor_angle_rad(p.ratio_map.sphere_angle_rad(1.5)))
    assert tr["motor_angle_rad"] == pytest.approx(m)
    assert rig.read().motor_counts == math.floor(m * 2000 / (2 * math.pi))
    # at rest the mechanism holds its position with the motor unpowered (friction holds it)
    run(rig, 500)
    assert rig.read().truth["sphere_angle_rad"] == pytest.approx(float(p.ratio_map.sphere_angle_rad(1.5)), abs=1e-4)
    with pytest.raises(ValueError, match="initial_ratio"):
        SimRig(p, initial_ratio=5.0)


def test_write_validates_and_limits_clip():
    p = load_rig_params("as-built")
    rig = SimRig(p)
    with pytest.raises(TypeError):
        rig.write((0.1, 0.0))
    with pytest.raises(ValueError, match="motor_torque_Nm"):
        rig.write(RigCommand(motor_torque_Nm=float("nan")))
    run(rig, 2, motor_torque_Nm=10.0, drive_torque_Nm=-50.0)
    tr = rig.read().truth
    assert tr["motor_torque_applied_Nm"] == p.reconfiguration.motor_torque_limit_Nm
    assert -p.drive_torque_limit_Nm <= tr["drive_torque_applied_Nm"] < 0


def test_enter_safe_state_removes_the_commands():
    rig = SimRig(load_rig_params("as-built"))
    rig.write(RigCommand(motor_torque_Nm=0.2, drive_torque_Nm=1.0))
    rig.enter_safe_state()
    rig.advance()
    tr = rig.read().truth
    assert tr["motor_torque_applied_Nm"] == 0.0 and tr["drive_torque_applied_Nm"] == 0.0


def test_quantisation_without_noise():
    p = load_rig_params("as-built")
    rig = SimRig(p, encoder_noise=False)
    for s in run(rig, 400, drive_torque_Nm=1.0)[1:]:
        a = s.truth["flywheel_angle_rad"]
        assert s.flywheel_counts == math.floor(a * 2000 / (2 * math.pi)) % 2**32
        assert s.load_counts == math.floor(s.truth["load_angle_rad"] * 2000 / (2 * math.pi)) % 2**32


def test_noise_is_bounded_and_changes_counts():
    p = load_rig_params("as-built")
    quiet = run(SimRig(p, encoder_noise=False), 300, drive_torque_Nm=1.0)
    noisy = run(SimRig(p, encoder_noise=True, seed=1), 300, drive_torque_Nm=1.0)
    diff = np.array([(b.flywheel_counts - a.flywheel_counts + 2**31) % 2**32 - 2**31 for a, b in zip(quiet, noisy, strict=True)])
    assert np.any(diff != 0)
    assert np.max(np.abs(diff)) <= 3  # σ = 0.3 counts: a count or two of jitter, no more
    # the truth is the same: noise is in the sensor, not the physics
    assert noisy[-1].truth == quiet[-1].truth


def test_deterministic_for_a_seed():
    p = load_rig_params("as-built")

    def trace(seed):
        rig = SimRig(p, seed=seed, encoder_noise=True)
        return [(s.flywheel_counts, s.load_counts, s.motor_counts, s.truth["sphere_angle_rad"])
                for s in run(rig, 500, motor_torque_Nm=0.25, drive_torque_Nm=1.0)]

    assert trace(7) == trace(7)
    assert trace(7) != trace(8)
    # reset() replays the same run
    rig = SimRig(p, seed=7, encoder_noise=True)
    first = [s.motor_counts for s in run(rig, 100, motor_torque_Nm=0.25)]
    rig.reset()
    assert [s.motor_counts for s in run(rig, 100, motor_torque_Nm=0.25)] == first


def test_counters_wrap_modulo_counter_bits():
    p = load_rig_params("as-built")
    enc = dict(p.encoders)
    enc["flywheel"] = EncoderSpec(counts_per_rev=2000, counter_bits=12)  # wraps every 2.048 rev
    p = dataclasses.replace(p, encoders=enc)
    rig = SimRig(p, encoder_noise=False)
    samples = run(rig, 2000, drive_torque_Nm=1.0)
    raw = np.array([s.flywheel_counts for s in samples])
    assert raw.min() >= 0 and raw.max() < 2**12
    assert np.any(np.diff(raw) < -2**11)  # it did wrap
    # unwrapping the raw counter gives the angle back to one count
    d = (np.diff(raw) + 2**11) % 2**12 - 2**11
    unwrapped = raw[0] + np.concatenate([[0], np.cumsum(d)])
    angle = np.array([s.truth["flywheel_angle_rad"] for s in samples])
    assert np.max(np.abs(unwrapped * 2 * math.pi / 2000 - angle)) < 2 * math.pi / 2000
    assert angle[-1] > 2 * 2 * math.pi * 2.048  # several wraps
    # a negative angle appears as the top of the counter range (two's complement view)
    rig = SimRig(p, encoder_noise=False, initial_ratio=-1.0)
    assert rig.read().motor_counts > 2**31


def test_numerical_blow_up_raises_rig_error():
    """An unstable parameter choice (end stop far too stiff for the 10 kHz step) is an error,
    not a silent NaN in the dataset."""
    p = load_rig_params("as-built")
    p = dataclasses.replace(p, reconfiguration=dataclasses.replace(p.reconfiguration, end_stop_stiffness_Nm_per_rad=1e9))
    rig = SimRig(p, initial_ratio=3.5)
    with pytest.raises(RigError, match="non-finite"):
        run(rig, 3000, motor_torque_Nm=0.6)


def test_end_stop_holds_the_frame():
    p = load_rig_params("as-built")
    rig = SimRig(p, initial_ratio=3.5)
    run(rig, 3000, motor_torque_Nm=p.reconfiguration.motor_torque_limit_Nm)
    phi = rig.read().truth["sphere_angle_rad"]
    assert p.sphere_angle_max_rad < phi < p.sphere_angle_max_rad + math.radians(1.0)
