"""Set-point rows written from a phase table in one compiled pass equal the same rows written field
by field with numpy (an independent writer here), for random tables, empty phases and overlaps."""

from __future__ import annotations

import numpy as np
import pytest

from dhcvt.acquisition.plans.setpoint_rows import FLOAT_FIELDS, INT_FIELDS, write_phase_rows
from dhcvt.acquisition.target.blocks import SETPOINT_DTYPE


def _by_fields(n, first, ends, ints, floats, varying):
    block = np.zeros(n, dtype=SETPOINT_DTYPE)
    block["period"] = np.arange(first, first + n)
    start = 0
    for p, end in enumerate(list(ends[:-1]) + [n]):
        end = min(max(int(end), start), n)
        for j, name in enumerate(INT_FIELDS):
            block[name][start:end] = ints[p, j]
        for j, name in enumerate(FLOAT_FIELDS):
            block[name][start:end] = floats[p, j]
        start = end
    for name, row, values in varying:
        block[name][row:row + len(values)] = values
    return block


@pytest.mark.parametrize("seed", range(6))
def test_phase_rows_equal_the_field_by_field_block(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 400))
    n_phases = int(rng.integers(1, 6))
    ends = np.sort(rng.integers(0, n + 1, n_phases))  # empty phases included
    ints = rng.integers(-3, 9, (n_phases, len(INT_FIELDS))).astype(np.int32)
    floats = rng.normal(size=(n_phases, len(FLOAT_FIELDS)))
    varying = []
    for name in rng.choice(FLOAT_FIELDS, size=int(rng.integers(0, 4))):  # repeats: later over earlier
        row = int(rng.integers(0, n))
        varying.append((str(name), row, rng.normal(size=int(rng.integers(0, n - row + 1)))))
    first = int(rng.integers(0, 10**6))
    block = np.full(n, 0, dtype=SETPOINT_DTYPE)
    block.view(np.uint8)[:] = 0xA5  # whatever the block held is overwritten
    write_phase_rows(block, first, ends, ints, floats, varying)
    expected = _by_fields(n, first, ends, ints, floats, varying)
    assert block.tobytes() == expected.tobytes()


def test_bad_blocks_and_values_beyond_the_block_are_refused():
    block = np.zeros(10, dtype=SETPOINT_DTYPE)
    ints, floats = np.zeros((1, 4), dtype=np.int32), np.zeros((1, 7))
    with pytest.raises(ValueError, match="SETPOINT_DTYPE"):
        write_phase_rows(block[::2], 0, np.array([5]), ints, floats, [])
    with pytest.raises(ValueError, match="beyond the block"):
        write_phase_rows(block, 0, np.array([10]), ints, floats, [("ratio_ref", 8, np.ones(3))])
