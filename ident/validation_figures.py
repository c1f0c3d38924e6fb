"""Figures of the validation runs, before and after compensation (report figs. 5.5–5.8, 5.12–5.13).

Everything drawn comes from what a real rig records: encoder counts, the plans' logged commands
and estimates. matplotlib is imported when a figure is drawn (Agg backend).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from dhcvt.ident.plot_decimation import minmax_decimate
from dhcvt.ident.ratio import staircase_steady_states
from dhcvt.ident.validation_metrics import encoder_angle_from_start_rad

__all__ = ["plot_validation"]

_COLOURS = {
    "cpa-off": "tab:red",
    "cpa-hysteresis": "tab:orange",
    "cpa-friction": "tab:purple",
    "cpa-both": "tab:green",
    "staircase-off": "tab:red",
    "staircase-hysteresis": "tab:green",
    "staircase-feedback": "tab:blue",
    "cpa-feedback": "tab:blue",
}

#: Resolution of the figures, also the figures' own (so that the layout pass and the saved
#: drawing share their text measurements).
_DPI = 110


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _line(ax: Any, t: np.ndarray, y: Any, **style: Any) -> None:
    """``ax.plot(t, y)`` with the points a pixel column shows (:func:`minmax_decimate`)."""
    ax.plot(*minmax_decimate(t, np.asarray(y, dtype=float)), **style)


def _cpa_figure(runs: Mapping[str, Any], out: Path) -> str:
    plt = _pyplot()
    fig, axes = plt.subplots(5, 1, figsize=(9, 13), sharex=True, dpi=_DPI)
    from dhcvt.ident.ratio import experimental_ratio
    from dhcvt.ident.segments import cpa_phases, flywheel_speed_rad_per_s

    boundaries: set[float] = set()
    for label, ds in runs.items():
        d = ds.data
        t = d["t_s"].to_numpy()
        c = _COLOURS.get(label)
        load = encoder_angle_from_start_rad(ds, "load")
        fly = encoder_angle_from_start_rad(ds, "flywheel")
        phases = cpa_phases(ds)
        for seg in phases.values():
            boundaries.update((seg.t_start_s, seg.t_end_s))
        w_f = d["flywheel_velocity_est_rad_per_s"] if "flywheel_velocity_est_rad_per_s" in d else flywheel_speed_rad_per_s(ds)
        ratio = d["ratio_measured"] if "ratio_measured" in d else experimental_ratio(t, fly, load)
        _line(axes[0], t, w_f, color=c, lw=0.8, label=label)
        _line(axes[1], t, ratio, color=c, lw=0.6, label=f"{label} measured")
        if "ratio_desired" in d:
            _line(axes[1], t, d["ratio_desired"], color=c, lw=0.6, ls="--")
        _line(axes[2], t, load, color=c, lw=0.8, label=label)
        if "load_angle_ref_rad" in d:
            _line(axes[2], t, d["load_angle_ref_rad"], color=c, lw=0.6, ls=":")
        if "load_velocity_est_rad_per_s" in d:
            _line(axes[3], t, d["load_velocity_est_rad_per_s"], color=c, lw=0.6, label=label)
        else:
            _line(axes[3], t, np.asarray(ratio) * np.asarray(w_f), color=c, lw=0.6, label=label)
        cpa_motion = phases.get("cpa-motion")
        if "load_angle_ref_rad" in d and cpa_motion is not None:
            motion = np.zeros(t.size, dtype=bool)
            motion[cpa_motion.start:cpa_motion.stop] = True
            err = np.where(motion, d["load_angle_ref_rad"].to_numpy() - load, np.nan)
            _line(axes[4], t, 1e3 * err, color=c, lw=0.6, label=label)
    axes[0].set_ylabel("flywheel velocity\n[rad/s] (fig. 5.5)")
    axes[1].set_ylabel("ratio: measured (solid)\ndesired (dashed) (fig. 5.6)")
    axes[2].set_ylabel("load position (solid)\nreference (dotted) [rad]\n(fig. 5.7)")
    axes[3].set_ylabel("load velocity\n[rad/s] (fig. 5.8)")
    axes[4].set_ylabel("tracking error\n[mrad]")
    axes[4].set_ylim(-25, 25)
    axes[4].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        # one collection of vertical lines per panel instead of one Line2D per boundary (the
        # boundaries are in data x, axes y: matplotlib >= 3.8 leaves the y limits to the data)
        ax.vlines(sorted(boundaries), 0.0, 1.0, transform=ax.get_xaxis_transform(), colors="0.7", lw=0.5)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[2].legend(loc="upper left", fontsize=8)
    axes[1].set_ylim(-1.0, 1.5)
    fig.suptitle("Inertia-driven CPA (table 5.1): zero ratio, spin-up, motion (phase boundaries: grey lines)")
    fig.tight_layout()
    path = out / "cpa.png"
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return str(path)


def _staircase_figures(runs: Mapping[str, Any], out: Path) -> list[str]:
    plt = _pyplot()
    fig1, ax1 = plt.subplots(figsize=(6.5, 6), dpi=_DPI)
    fig2, ax2 = plt.subplots(figsize=(6.5, 5), dpi=_DPI)
    for label, ds in runs.items():
        c = _COLOURS.get(label)
        steady = staircase_steady_states(ds.without_truth())
        if steady["ratio_desired"].notna().any():
            ax1.plot(steady["ratio_desired"], steady["ratio_measured"], "o-", ms=3, lw=0.8, color=c, label=label)
        ax2.plot(steady["motor_angle_rad"], np.degrees(steady["sphere_angle_rad"]), "o-", ms=3, lw=0.8, color=c,
                 label=label)
    lim = [-3.7, 3.7]
    ax1.plot(lim, lim, color="k", lw=0.5, ls=":", label="ideal")
    ax1.set_xlabel("desired ratio")
    ax1.set_ylabel("experimental ratio ω_load/ω_flywheel")
    ax1.set_title("Static staircase (exp. 3, fig. 5.12)")
    ax2.set_xlabel("motor angle [rad]")
    ax2.set_ylabel("measured sphere angle [deg]")
    ax2.set_title("Motor angle → sphere angle at steady states (fig. 5.13)")
    paths = []
    for fig, ax, name in ((fig1, ax1, "staircase-ratio.png"), (fig2, ax2, "staircase-hysteresis.png")):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        fig.savefig(out / name, dpi=_DPI)
        plt.close(fig)
        paths.append(str(out / name))
    return paths


def plot_validation(datasets: Mapping[str, Any], out_dir: str | Path) -> list[str]:
    """Draw the CPA and staircase comparison figures into ``out_dir``; return their paths.

    Parameters
    ----------
    datasets : mapping of label → ident.dataset.Dataset
        The validation runs (labels as in :mod:`acquisition.validation`).
    """
    out = Path(out_dir)
    cpa = {k: v for k, v in datasets.items() if v.experiment == "cpa"}
    stair = {k: v for k, v in datasets.items() if v.experiment == "staircase"}
    paths: list[str] = []
    if cpa:
        paths.append(_cpa_figure(cpa, out))
    if stair:
        paths.extend(_staircase_figures(stair, out))
    return paths
