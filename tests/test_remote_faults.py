"""Link faults between RemoteRig and the target, injected by FaultProxy on loopback.

Lock-step: drops, duplicates, delays and reorders are detected by sequence number and handled
(retransmission; duplicates and stale packets ignored and counted), so the dataset is the
in-process one, byte for byte. Real time: reordered samples are counted late (not lost), a burst
of lost samples beyond ``max_gap_periods`` is a RigError naming the gap.
"""

from __future__ import annotations

import pytest

from dhcvt.acquisition.backends import make_rig
from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.plans import make_plan
from dhcvt.acquisition.remote import RemoteRig
from dhcvt.acquisition.remote import protocol as P
from dhcvt.acquisition.remote.faults import FaultProxy, FaultRule
from dhcvt.acquisition.remote.server import SimTargetServer
from dhcvt.acquisition.rig import RigCommand
from dhcvt.acquisition.run_loop import run_plan
from dhcvt.acquisition.sim.testing import HostPaced

SPIN_DOWN_SHORT = {"speeds_rad_per_s": "10", "init_time_s": "0.2", "ratio_settle_s": "0.1",
                   "coast_timeout_s": "1.0", "rest_s": "0.1", "spin_up_timeout_s": "2"}
SEED = 3
SAMPLES = (P.MSG_SAMPLE,)
COMMANDS = (P.MSG_COMMAND,)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = tmp_path_factory.mktemp("inproc") / "ds"
    rig = HostPaced(make_rig("sim", seed=SEED))
    try:
        assert run_plan(rig, make_plan("spin-down", **SPIN_DOWN_SHORT), path, progress=False).complete
    finally:
        rig.close()
    return path


CASES = {
    "drop": (FaultRule(msg_types=COMMANDS, drop_every=89), FaultRule(msg_types=SAMPLES, drop_every=97)),
    "duplicate": (FaultRule(msg_types=COMMANDS, duplicate_every=13), FaultRule(msg_types=SAMPLES, duplicate_every=11)),
    "delay": (FaultRule(msg_types=COMMANDS), FaultRule(msg_types=SAMPLES, delay_every=300, delay_s=0.06)),
    "reorder": (FaultRule(msg_types=COMMANDS, reorder_every=250, hold_max_s=0.03),
                FaultRule(msg_types=SAMPLES, reorder_every=270, hold_max_s=0.03)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_lockstep_link_faults_are_handled_and_the_dataset_is_unchanged(case, reference, tmp_path):
    up, down = CASES[case]
    server = SimTargetServer(seed=SEED, watchdog_s=5.0).start()
    proxy = FaultProxy(server.address, up=up, down=down).start()
    try:
        with RemoteRig(proxy.address_text, timeout_s=2.0, retransmit_s=0.02) as rig:
            result = run_plan(rig, make_plan("spin-down", **SPIN_DOWN_SHORT), tmp_path / case, progress=False)
            client = dict(rig.link_stats)
    finally:
        proxy.stop()
        server.stop()
    target = server.status()["stats"]
    injected = proxy.stats
    assert result.status == "complete", result.reason
    assert (tmp_path / case / "data.csv").read_bytes() == (reference / "data.csv").read_bytes()
    if case == "drop":
        assert injected["up"]["dropped"] > 0 and injected["down"]["dropped"] > 0
        # every lost COMMAND or SAMPLE costs at least one retransmission of the COMMAND
        assert client["retransmits"] >= injected["up"]["dropped"] + injected["down"]["dropped"]
        # a lost SAMPLE makes the target see its COMMAND twice and answer from its cache
        assert target["duplicate_commands"] >= injected["down"]["dropped"]
    elif case == "duplicate":
        assert client["duplicate_samples"] >= injected["down"]["duplicated"] > 0
        assert target["duplicate_commands"] >= injected["up"]["duplicated"] > 0
    elif case == "delay":
        assert injected["down"]["delayed"] > 0
        assert client["retransmits"] >= injected["down"]["delayed"]
        # the delayed original arrives after its retransmitted copy: ignored as a duplicate, or as
        # late once it is older than the client's window of recent periods (the last one may still
        # be on its way when the run ends)
        assert client["duplicate_samples"] + client["late_samples"] >= injected["down"]["delayed"] - 1 > 0
    else:
        assert injected["up"]["reordered"] > 0 and injected["down"]["reordered"] > 0
        assert client["duplicate_samples"] + client["late_samples"] >= injected["down"]["reordered"]
    assert client["dropped_samples"] == 0  # lock-step never skips a period


def _realtime_periods(rig: RemoteRig, n: int) -> None:
    for _ in range(n):
        rig.read()
        rig.write(RigCommand())
        rig.advance()


def test_realtime_reordered_samples_are_late_not_lost():
    server = SimTargetServer(seed=SEED, realtime=True, watchdog_s=1.0).start()
    proxy = FaultProxy(server.address, down=FaultRule(msg_types=SAMPLES, start_after=5, reorder_every=7)).start()
    try:
        with RemoteRig(proxy.address_text, timeout_s=1.0) as rig:
            _realtime_periods(rig, 150)
            client = dict(rig.link_stats)
    finally:
        proxy.stop()
        server.stop()
    assert proxy.stats["down"]["reordered"] >= 15
    # each held sample arrives right after its successor: older than the newest, never seen -> late
    assert client["late_samples"] >= proxy.stats["down"]["reordered"] - 1
    assert client["dropped_samples"] <= 1  # at most the one still held when the client stopped


def test_realtime_duplicates_are_ignored_and_counted():
    server = SimTargetServer(seed=SEED, realtime=True, watchdog_s=1.0).start()
    proxy = FaultProxy(server.address, down=FaultRule(msg_types=SAMPLES, duplicate_every=4),
                       up=FaultRule(msg_types=COMMANDS, duplicate_every=3)).start()
    try:
        with RemoteRig(proxy.address_text, timeout_s=1.0) as rig:
            _realtime_periods(rig, 120)
            client = dict(rig.link_stats)
    finally:
        proxy.stop()
        server.stop()
    assert client["duplicate_samples"] >= proxy.stats["down"]["duplicated"] - 1 > 0
    assert server.status()["stats"]["duplicate_commands"] >= proxy.stats["up"]["duplicated"] - 1 > 0


def test_realtime_sample_gap_beyond_max_is_a_fault():
    server = SimTargetServer(seed=SEED, realtime=True, watchdog_s=1.0).start()
    proxy = FaultProxy(server.address, down=FaultRule(msg_types=SAMPLES, drop_burst=(40, 30))).start()
    try:
        with RemoteRig(proxy.address_text, timeout_s=1.0, max_gap_periods=10) as rig:
            with pytest.raises(RigError, match=r"sample sequence gap: 30 periods missing .*max_gap_periods=10"):
                _realtime_periods(rig, 2000)
            assert rig.link_stats["dropped_samples"] == 30
    finally:
        proxy.stop()
        server.stop()


def test_realtime_gap_within_max_is_counted_not_fatal():
    server = SimTargetServer(seed=SEED, realtime=True, watchdog_s=1.0).start()
    proxy = FaultProxy(server.address, down=FaultRule(msg_types=SAMPLES, drop_burst=(40, 5))).start()
    try:
        with RemoteRig(proxy.address_text, timeout_s=1.0, max_gap_periods=10) as rig:
            _realtime_periods(rig, 120)
            assert rig.link_stats["dropped_samples"] == 5
    finally:
        proxy.stop()
        server.stop()


def test_lockstep_silent_link_is_a_client_watchdog_error(tmp_path):
    """Every SAMPLE lost from period 300 on: the client gives up after timeout_s, the dataset is aborted."""
    from dhcvt.datasets.dataset import read_dataset

    server = SimTargetServer(seed=SEED, watchdog_s=5.0).start()
    proxy = FaultProxy(server.address, down=FaultRule(msg_types=SAMPLES, drop_burst=(300, 10**9))).start()
    try:
        with RemoteRig(proxy.address_text, timeout_s=0.3) as rig:
            with pytest.raises(RigError, match="no sample from target .* for 0.3 s"):
                run_plan(rig, make_plan("spin-down", **SPIN_DOWN_SHORT), tmp_path / "silent", progress=False)
    finally:
        proxy.stop()
        server.stop()
    ds = read_dataset(tmp_path / "silent", allow_incomplete=True)
    assert ds.status == "aborted" and "no sample from target" in ds.reason
    assert len(ds.data) == 300
