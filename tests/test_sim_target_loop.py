"""The simulator's compiled software-in-the-loop loop: the C step it calls, the read noise it is given,
the faults it reports (acquisition.sim.physics.run_sil_block through SimTarget)."""

from __future__ import annotations

import numpy as np
import pytest

from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.plan import RigInfo
from dhcvt.acquisition.plans import make_plan
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.sim import SimRig
from dhcvt.acquisition.sim import physics as ph
from dhcvt.acquisition.target import cstep
from dhcvt.acquisition.target.host import stream_plan
from dhcvt.acquisition.target.sim_target import SimTarget

needs_c = pytest.mark.skipif(not cstep.available(), reason="no C compiler for the compiled control step")


def _info(rig: SimRig) -> RigInfo:
    return RigInfo(control_period_s=rig.control_period_s, encoders=rig.encoders, parameters=rig.parameters)


def _own_row(rig: SimRig) -> np.ndarray:
    i = rig._next_noise_row()  # first: it may draw a new block
    return rig._noise_block[i].copy()


def test_block_noise_is_the_rigs_own_stream_across_draws_and_per_period_reads():
    params = load_rig_params("as-built")
    blocks, own = SimRig(params, seed=11), SimRig(params, seed=11)
    target = SimTarget(blocks)
    got = []
    for n in (1, 700, 20000, 3, 1024, 5000, 17000):
        got.append(np.array(target._noise_rows(n)))
        for _ in range(2):  # the rig's own per-period path in between draws from the same stream
            got.append(_own_row(blocks)[None, :])
    want = [_own_row(own) for _ in range(sum(g.shape[0] for g in got))]
    assert np.array_equal(np.concatenate(got), np.array(want))


@needs_c
def test_compiled_loop_rows_equal_the_c_steps_own_replay_of_their_counts():
    """The loop hands the C step the wrapped counters of each observation and its set-point row:
    replaying the logged counters through the C's own loop (dhcvt_run_recorded) gives the same rows."""
    rig = SimRig(load_rig_params("as-built"), seed=3)
    target = SimTarget(rig)
    plan = make_plan("cpa", motion_time_s=2.0)
    pairs = list(stream_plan(target, plan, _info(rig), max_periods=3000, block_periods=700))
    assert target.control_step["runs"] == "C"
    setpoints = np.concatenate([sp for sp, _ in pairs])
    samples = np.concatenate([sa for _, sa in pairs])
    assert samples.shape[0] == 3000 and np.array_equal(samples["period"], np.arange(3000))
    counts = np.stack([samples[k] for k in ("flywheel_counts", "load_counts", "motor_counts")], axis=1)
    step = cstep.CStep(target._cstep.layout)
    replay = step.run_recorded(setpoints, counts)
    # a block to write into: the step's fields start as junk (it must write every one of them), the
    # truth channels as the loop's (they must stay)
    into = samples.copy()
    for name in samples.dtype.names:
        if not name.startswith("truth_"):
            into[name] = -7
    step.reset()
    assert step.run_recorded(setpoints, counts, into) is into
    for name in samples.dtype.names:
        if not name.startswith("truth_"):
            assert np.array_equal(replay[name], samples[name]), name
        else:
            assert np.isnan(replay[name]).all(), name
        assert np.array_equal(into[name], samples[name]), name
    with pytest.raises(cstep.BlockError, match="out must be"):
        step.run_recorded(setpoints, counts, into[:-1])


@needs_c
def test_non_finite_physics_state_ends_the_block_at_its_period():
    rig = SimRig(load_rig_params("as-built"), seed=5, encoder_noise=False)
    target = SimTarget(rig)
    plan = make_plan("cpa", motion_time_s=1.0)
    target.configure(plan.begin(_info(rig)))
    first = target.run_block(plan.setpoints(0, 40))
    assert first.shape[0] == 40 and target.fault is None
    rig._s[ph.S_FLYWHEEL_VEL] = np.nan  # what a numerical blow-up leaves in the state
    with pytest.raises(RigError, match="non-finite"):
        target.run_block(plan.setpoints(40, 40))
    assert target.next_period == 41  # the period in which the state went non-finite was run
    assert target.fault is not None and "blow-up" in target.fault
