"""Figure of the segments a fit used (coasts, spin-ups, steps, sweeps, CPA phases).

One panel per dataset: the flywheel speed (angle differences over ±10 ms) and, when logged, the
motor reference on a second axis, with every segment of :func:`dhcvt.ident.segments.segments_of_dataset`
shaded and labelled with its kind and whether the plan or the signals gave it. matplotlib is
imported when the figure is drawn (Agg backend). The lines are drawn with the points a pixel
column shows (:func:`dhcvt.ident.plot_decimation.minmax_decimate`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

__all__ = ["plot_segments"]

_COLOURS = {"coast": "tab:blue", "spin-up": "tab:red", "step": "tab:green", "sweep": "tab:orange",
            "cpa-zero": "tab:cyan", "cpa-spin-up": "tab:red", "cpa-motion": "tab:purple"}

#: Resolution of the figure, also the figure's own (the layout pass and the saved drawing then
#: share their text measurements).
_DPI = 110


def plot_segments(datasets: Sequence[Any], path: str | os.PathLike[str]) -> str:
    """Save the segment figure of ``datasets`` to ``path`` (PNG); return the path."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from dhcvt.ident.plot_decimation import minmax_decimate
    from dhcvt.ident.segments import flywheel_speed_rad_per_s, reference_column, segments_of_dataset

    n = max(1, len(datasets))
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.8 * n), squeeze=False, dpi=_DPI)
    for ax, ds in zip(axes[:, 0], datasets, strict=False):
        t = ds.data["t_s"].to_numpy(dtype=float)
        ax.plot(*minmax_decimate(t, flywheel_speed_rad_per_s(ds)), color="k", lw=0.7, label="flywheel speed")
        ax.set_ylabel("flywheel [rad/s]")
        ref = reference_column(ds)
        if ref is not None:
            ax2 = ax.twinx()
            ax2.plot(*minmax_decimate(t, ds.data[ref].to_numpy(dtype=float)), color="0.5", lw=0.7, ls="--")
            ax2.set_ylabel(ref, fontsize=8)
        seen = set()
        for s in segments_of_dataset(ds):
            label = f"{s.kind} ({s.found_by})"
            ax.axvspan(s.t_start_s, s.t_end_s, color=_COLOURS.get(s.kind, "0.8"), alpha=0.18,
                       label=None if label in seen else label)
            seen.add(label)
        ax.set_title(f"{ds.path} — {ds.experiment}: segments", fontsize=9)
        ax.legend(loc="upper right", fontsize=7)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return os.fspath(path)
