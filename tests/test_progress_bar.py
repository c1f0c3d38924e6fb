"""The run's progress bar (tqdm): in place on a terminal, a few plain lines in a log, never fatal."""

from __future__ import annotations

import io
import re

from dhcvt.acquisition.progress import ProgressBar


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_terminal_bar_redraws_in_place_with_run_time_remaining_time_and_live_values():
    out = Terminal()
    bar = ProgressBar(10.0, stream=out, min_interval_s=0.0, label="sweep")
    for t in (1.0, 2.5, 4.0):
        bar.update(t, {"ratio_est": 0.5 * t, "flywheel_rad_per_s": 20.0})
    bar.close("sweep: complete", finished=True)
    text = out.getvalue()
    frames = text.split("\r")
    assert len(frames) >= 4 and "\n" not in "".join(frames[:-1])  # one line, redrawn
    assert re.search(r"sweep:\s+25%\|.*\| 2\.5/10\.0 s \[\d\d:\d\d<[\d:?]+, ", text)
    assert "ratio_est 2.000, flywheel_rad_per_s 20.000" in text
    # finished early: 100 % at the run time reached, then the message on its own line
    assert "100%" in frames[-1] and "4.0/4.0 s" in frames[-1]
    assert text.endswith("\nsweep: complete\n")


def test_log_stream_gets_plain_lines_at_the_log_interval_only():
    out = io.StringIO()
    bar = ProgressBar(100.0, stream=out, log_interval_s=3600.0, label="cpa")
    for k in range(1000):
        if bar.due():
            bar.update(0.1 * k, {"ratio_est": 0.0})
        else:
            bar.record(0.1 * k, {"ratio_est": 0.0})
    bar.close("cpa: aborted: interrupted")
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert len(lines) == 3  # the first update, the final state, the message
    assert lines[0].startswith("cpa:   0%") and "99.9/100.0 s" in lines[1]
    assert lines[2] == "cpa: aborted: interrupted"


def test_a_closed_stream_never_stops_a_run():
    for stream in (Terminal(), io.StringIO()):
        stream.close()
        bar = ProgressBar(5.0, stream=stream, min_interval_s=0.0, log_interval_s=0.0, label="x")
        bar.update(1.0, {"ratio_est": 0.1})
        bar.close("x: complete", finished=True)
