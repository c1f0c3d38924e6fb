"""DatasetWriter formats rows a flush block at a time: same text as row by row, and a row it
cannot write leaves a valid dataset (rows before it kept, closed 'aborted' with the reason)."""

from __future__ import annotations

import numpy as np
import pytest

from dhcvt.datasets.dataset import read_dataset, row_template
from dhcvt.datasets.writer import DatasetWriter

ENC = {"flywheel": (2000, 32), "load": (2000, 32), "motor": (2000, 32)}
COLS = ("t_s", "flywheel_counts", "load_counts", "motor_counts", "motor_angle_cmd_rad", "truth_sphere_angle_rad")


def _rows(rng, n):
    return [(k * 0.001, int(a), int(b), int(c), float(x), float(y))
            for k, a, b, c, x, y in zip(range(n), rng.integers(0, 2**32, n), rng.integers(0, 2**32, n),
                                        rng.integers(0, 2**32, n), rng.normal(size=n) * 1e3,
                                        rng.uniform(-1e-7, 1e7, n), strict=True)]


def test_block_text_equals_row_by_row_template(tmp_path, rng):
    # 1234 rows at 1 kHz with a 0.25 s flush interval: several blocks of unequal length
    rows = _rows(rng, 1234)
    with DatasetWriter(tmp_path / "d", COLS, experiment="t", parameters={}, encoders=ENC) as w:
        for row in rows[:600]:
            w.append(row)
        w.flush()  # an explicit flush between blocks
        for row in rows[600:]:
            w.append(list(row))  # a list is taken as its tuple
    template = row_template(COLS)  # the format's own template (ident.dataset)
    expected = ",".join(COLS) + "\n" + "".join(template % row for row in rows)
    assert (tmp_path / "d" / "data.csv").read_text() == expected
    assert read_dataset(tmp_path / "d").meta["n_rows"] == 1234


def test_rows_reach_the_file_at_each_flush_interval(tmp_path, rng):
    rows = _rows(rng, 400)
    w = DatasetWriter(tmp_path / "d", COLS, experiment="t", parameters={}, encoders=ENC).open()
    for row in rows[:251]:  # t_s 0 … 0.25 s: the 251st row reaches 0.25 s after the first
        w.append(row)
    text = (tmp_path / "d" / "data.csv").read_text()
    assert text.count("\n") == 1 + 251
    w.close()


def test_unformattable_row_keeps_the_rows_before_it(tmp_path, rng):
    rows = _rows(rng, 20)
    bad = rows[7][:4] + ("not a number",) + rows[7][5:]
    w = DatasetWriter(tmp_path / "d", COLS, experiment="t", parameters={}, encoders=ENC).open()
    for row in rows[:7] + [bad] + rows[8:]:
        w.append(row)
    with pytest.raises(ValueError, match=r"data row 8 .*'not a number'.* 12 rows after it were dropped"):
        w.close("complete")
    ds = read_dataset(tmp_path / "d")
    assert ds.status == "aborted"
    assert "data row 8" in ds.reason
    assert ds.meta["n_rows"] == 7
    np.testing.assert_array_equal(ds.data["flywheel_counts"].to_numpy(), [r[1] for r in rows[:7]])


def test_blocks_and_rows_in_any_mix_give_the_row_by_row_text(tmp_path, rng):
    # append_block keeps its float array and formats it flat at the flush; the text must be the
    # format's row template applied row by row, whatever the mix of blocks and single rows
    rows = _rows(rng, 3000)
    with DatasetWriter(tmp_path / "d", COLS, experiment="t", parameters={}, encoders=ENC) as w:
        i = 0
        while i < len(rows):
            n = int(rng.integers(1, 400))
            if rng.uniform() < 0.3:
                for row in rows[i:i + n]:
                    w.append(row)
            else:
                w.append_block(np.array(rows[i:i + n], dtype=float))
            i += n
    template = row_template(COLS)
    expected = ",".join(COLS) + "\n" + "".join(template % row for row in rows)
    assert (tmp_path / "d" / "data.csv").read_text() == expected
    assert read_dataset(tmp_path / "d").meta["n_rows"] == 3000


def test_a_non_finite_count_in_a_block_keeps_the_rows_before_it(tmp_path, rng):
    values = np.array(_rows(rng, 100), dtype=float)
    values[42, 2] = np.nan  # load_counts of data row 43
    w = DatasetWriter(tmp_path / "d", COLS, experiment="t", parameters={}, encoders=ENC).open()
    w.append_block(values)
    with pytest.raises(ValueError, match=r"data row 43 .* 57 rows after it were dropped"):
        w.close("complete")
    ds = read_dataset(tmp_path / "d")
    assert ds.status == "aborted" and ds.meta["n_rows"] == 42
    np.testing.assert_array_equal(ds.data["load_counts"].to_numpy(), values[:42, 2])
