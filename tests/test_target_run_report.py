"""The target's run report (``meta.json`` ``target_run``) as ``dhcvt datasets show`` and the
validation report print it: period timing and refused datagrams, from a report written for the test."""

from __future__ import annotations

from dhcvt.acquisition.remote.client import describe_target_run
from dhcvt.validation.report_tables import target_run_table

RUN = {
    "stats": {"busy": 1, "foreign": 2, "foreign_address": 2, "auth_failed": 3, "replayed": 4},
    "timing": {"periods": 40001, "overruns": 0, "wake_latency_us": {"p50": 8, "p99": 61, "max": 412.5},
               "execution_us": {"p50": 5, "p99": 14, "max": 90.1}, "sched_fifo": True, "priority": 80,
               "memory_locked": True},
}


def test_show_lines_name_the_timing_and_each_refusal():
    timing, refused = describe_target_run(RUN)
    assert "periods 40001, overruns 0" in timing and "p99 61 µs, max 412.5 µs" in timing
    assert "SCHED_FIFO priority 80, memory locked" in timing
    for text in ("1 HELLO from another host (busy)", "2 with the live session id from another address",
                 "3 failing authentication", "4 replayed"):
        assert text in refused


def test_report_table_one_row_per_run_on_a_target():
    table = target_run_table({"cpa-on": RUN, "sim-run": {}})
    assert table is not None and len(table.rows) == 1
    assert table.rows[0] == ("cpa-on", "40001", "0", "61", "412.5", "90.1", "SCHED_FIFO", "10")
    assert target_run_table({"sim-run": {}}) is None
