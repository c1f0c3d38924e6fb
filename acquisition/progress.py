"""A small text progress bar for runs (stderr by default; no dependencies).

On a terminal it redraws one line in place (carriage return) at most ``min_interval_s`` apart;
on a pipe or file it prints a plain line every ``log_interval_s`` so logs stay readable.

Examples
--------
>>> import io
>>> out = io.StringIO()
>>> bar = ProgressBar(total_s=10.0, stream=out, min_interval_s=0.0, log_interval_s=0.0)
>>> bar.update(5.0, {"ratio": 0.25})
>>> bar.close()
>>> "50%" in out.getvalue() and "ratio 0.250" in out.getvalue()
True
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping
from typing import TextIO


def format_duration(seconds: float) -> str:
    """``m:ss`` (or ``h:mm:ss``) for a duration in s; ``--:--`` if unknown.

    >>> format_duration(75.2), format_duration(3725), format_duration(float('nan'))
    ('1:15', '1:02:05', '--:--')
    """
    if not math.isfinite(seconds) or seconds < 0:
        return "--:--"
    total = int(round(seconds))
    hours, rest = divmod(total, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


class ProgressBar:
    """Progress of a run in run time, with elapsed and remaining wall time and live values.

    Parameters
    ----------
    total_s : float
        Planned run time, s (the plan's duration).
    stream : text stream, optional
        Where to draw; ``sys.stderr`` by default.
    width : int
        Bar width in characters.
    min_interval_s : float
        Least wall time between redraws on a terminal, s.
    log_interval_s : float
        Least wall time between lines when ``stream`` is not a terminal, s.
    label : str
        Text in front of the bar (the plan name).
    """

    def __init__(
        self,
        total_s: float,
        *,
        stream: TextIO | None = None,
        width: int = 24,
        min_interval_s: float = 0.1,
        log_interval_s: float = 5.0,
        label: str = "",
    ) -> None:
        self.total_s = float(total_s)
        self.stream = stream if stream is not None else sys.stderr
        self.width = int(width)
        self.min_interval_s = float(min_interval_s)
        self.log_interval_s = float(log_interval_s)
        self.label = label
        try:
            self._tty = bool(self.stream.isatty())
        except (AttributeError, ValueError):
            self._tty = False
        self._start_wall_s = time.monotonic()
        self._last_draw_wall_s = -math.inf
        self._last_text = ""
        self._t_s = 0.0
        self._values: Mapping[str, float] = {}

    def render(self, t_s: float, values: Mapping[str, float] | None = None) -> str:
        """The progress line for run time ``t_s`` and live ``values`` (no drawing)."""
        values = values or {}
        elapsed = time.monotonic() - self._start_wall_s
        frac = min(max(t_s / self.total_s, 0.0), 1.0) if self.total_s > 0 else 0.0
        remaining = elapsed * (1.0 - frac) / frac if frac > 0 else math.nan
        filled = int(round(frac * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        live = "  ".join(f"{k} {v:.3f}" for k, v in values.items())
        prefix = f"{self.label} " if self.label else ""
        return (
            f"{prefix}[{bar}] {frac * 100:3.0f}%  t {t_s:.1f}/{self.total_s:.1f} s  "
            f"elapsed {format_duration(elapsed)}  remaining {format_duration(remaining)}"
            + (f"  {live}" if live else "")
        )

    def record(self, t_s: float, values: Mapping[str, float] | None = None) -> None:
        """Remember the run time and live values for the final line, without drawing."""
        self._t_s, self._values = float(t_s), dict(values or {})

    def due(self) -> bool:
        """True when an :meth:`update` now would redraw (enough wall time since the last draw)."""
        interval = self.min_interval_s if self._tty else self.log_interval_s
        return time.monotonic() - self._last_draw_wall_s >= interval

    def update(self, t_s: float, values: Mapping[str, float] | None = None) -> None:
        """Redraw if enough wall time has passed since the last draw."""
        self._t_s, self._values = float(t_s), dict(values or {})
        now = time.monotonic()
        interval = self.min_interval_s if self._tty else self.log_interval_s
        if now - self._last_draw_wall_s < interval:
            return
        self._last_draw_wall_s = now
        self._draw(self.render(t_s, values))

    def _draw(self, text: str) -> None:
        try:
            if self._tty:
                pad = max(len(self._last_text) - len(text), 0)
                self.stream.write("\r" + text + " " * pad)
            else:
                self.stream.write(text + "\n")
            self.stream.flush()
        except (OSError, ValueError):
            pass  # a closed or broken stream never stops a run
        self._last_text = text

    def close(self, message: str | None = None, *, finished: bool = False) -> None:
        """Draw the final state (and an optional message) and end the line.

        ``finished=True`` says the run ended normally, possibly before its planned time: the
        bar then shows 100 % at the run time reached.
        """
        if finished and self._t_s > 0:
            self.total_s = self._t_s
        self._draw(self.render(self._t_s, self._values))
        try:
            if self._tty:
                self.stream.write("\n")
            if message:
                self.stream.write(message + "\n")
            self.stream.flush()
        except (OSError, ValueError):
            pass


__all__ = ["ProgressBar", "format_duration"]
