"""The host side of a set-point stream: plan → set-point blocks → target → sample blocks.

:func:`stream_plan` is the block-rate loop both the in-memory driver and the run loop use::

    documents = plan.begin(rig_info)          # control, compensator and friction documents
    target.configure(documents)
    repeat:  setpoints = plan.setpoints(next_period, n)     # made ahead, keyed by target period
             samples = target.run_block(setpoints)          # the target runs the control
             plan.observe(samples)                          # reactive plans decide here
             yield setpoints, samples                       # (trimmed to plan.end_period)

Nothing in it runs per period in Python. With an in-process target the look-ahead is one block
(:data:`DEFAULT_BLOCK_PERIODS` periods). A target behind a transport may return, for a block it
is sent, the samples of earlier periods (whatever has come back, in period order): the loop pairs
samples with the set-points of their periods, and once everything is sent it keeps calling
``run_block`` with an empty block to collect the rest.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from dhcvt.acquisition.errors import InterlockTripped
from dhcvt.acquisition.target.blocks import SETPOINT_DTYPE

#: Periods per set-point block of an in-process run of a plan that reacts to measurements
#: (``plan.reactive``; 50 ms at 1 kHz: its reactions lag by at most this) and of one that does not.
DEFAULT_BLOCK_PERIODS = 50
NON_REACTIVE_BLOCK_PERIODS = 1000
#: Periods per set-point block of a plan that does not react, run in memory (``drive_plan``: no
#: dataset to keep crash-safe, so fewer, longer calls into the compiled step).
IN_MEMORY_BLOCK_PERIODS = 10000
#: Periods of set-points a plan that does not react makes in one call (then cut into blocks): what it
#: makes depends on the period alone, so making it ahead changes nothing but the number of calls.
SETPOINT_CHUNK_PERIODS = 10000


class TargetFaultError(InterlockTripped):
    """The target put the rig in its safe state (its reason, e.g. ``interlock end_stop: ...``)."""


def stream_plan(
    target: Any,
    plan: Any,
    rig_info: Any,
    *,
    block_periods: int | None = None,
    max_periods: int | None = None,
    interlock_limits: Any = None,
    lookahead_periods: int = 0,
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Run ``plan`` on ``target`` block by block; yield (set-points, samples) of each block.

    Stops after ``plan.end_period`` (or ``max_periods`` periods). A target fault raises
    :class:`TargetFaultError` after the block holding the tripping period was yielded.

    ``lookahead_periods`` makes the set-points that many periods ahead of the target before
    it runs them, as a remote target's buffer is kept full (DESIGN §4: ≥ 0.5 s); the plan
    then sees the samples of a period only after it has made the set-points of the following
    look-ahead (its reactions lag by that much). 0: one block ahead (in process).
    """
    if not callable(getattr(target, "run_block", None)):
        raise TypeError(
            f"stream_plan: target {type(target).__name__} has no run_block(): this loop runs a target in "
            "process; a target behind a transport runs plans through acquisition.backends.stream_plan"
        )
    if block_periods is None:
        block_periods = DEFAULT_BLOCK_PERIODS if getattr(plan, "reactive", True) else NON_REACTIVE_BLOCK_PERIODS
    if block_periods < 1:
        raise ValueError(f"stream_plan: block_periods must be >= 1, got {block_periods!r}")
    if lookahead_periods < 0:
        raise ValueError(f"stream_plan: lookahead_periods must be >= 0, got {lookahead_periods!r}")
    block_periods = int(block_periods)
    chunk_periods = block_periods if getattr(plan, "reactive", True) else max(block_periods, SETPOINT_CHUNK_PERIODS)
    documents = plan.begin(rig_info, interlock_limits)
    target.configure(documents)
    expected = made = int(target.next_period)  # next sample period; first period not yet made
    queue: list[np.ndarray] = []  # made, not sent
    sent: list[np.ndarray] = []  # sent, samples not all back (to pair the samples with)
    while True:
        last = int(plan.end_period)
        if max_periods is not None:
            last = min(last, int(max_periods) - 1)
        if expected > last:
            return
        # make set-points up to the look-ahead (at least the next block); a plan that does not react
        # has its set-points made SETPOINT_CHUNK_PERIODS at a time (fewer, longer calls), then cut
        # into blocks (views of the chunk)
        while made <= last and (not queue or made - expected < lookahead_periods + block_periods):
            n = min(chunk_periods, last - made + 1)
            chunk = plan.setpoints(made, n)
            queue.extend(chunk[i:i + block_periods] for i in range(0, n, block_periods))
            made += n
        if queue:
            setpoints = queue.pop(0)
            if setpoints.size and int(setpoints["period"][-1]) > last:  # consecutive periods: a prefix
                setpoints = setpoints[: max(0, last - int(setpoints["period"][0]) + 1)]
        else:  # everything is sent: collect what the target still owes
            setpoints = np.empty(0, dtype=SETPOINT_DTYPE)
        if setpoints.size:
            sent.append(setpoints)
        samples = target.run_block(setpoints)
        k = samples.shape[0]
        paired = _take(sent, k)
        if k == 0 and not setpoints.size:
            raise TargetFaultError(f"target returned no samples for periods {expected}…{last} it was sent")
        plan.observe(samples)
        end = int(plan.end_period)
        if k and int(samples["period"][-1]) > end:
            keep = samples["period"] <= end
            samples, paired = samples[keep], paired[keep]
        expected += k
        if k:
            yield paired, samples
        if target.fault is not None:
            raise TargetFaultError(str(target.fault))
        if expected > end:
            return


def _take(sent: list[np.ndarray], k: int) -> np.ndarray:
    """The first ``k`` set-point rows sent and not yet paired with a sample (removed from ``sent``)."""
    parts = []
    while k > 0 and sent:
        head = sent[0]
        if head.shape[0] <= k:
            parts.append(sent.pop(0))
            k -= head.shape[0]
        else:
            parts.append(head[:k])
            sent[0] = head[k:]
            k = 0
    if not parts:
        return np.empty(0, dtype=SETPOINT_DTYPE)
    return parts[0] if len(parts) == 1 else np.concatenate(parts)
