"""Figures of the friction fits (the only matplotlib importer of the friction code).

matplotlib is imported lazily with the non-interactive Agg backend, so importing this module
costs nothing and works without a display. Figures are PNG files saved next to the fit's JSON:
``F.json`` → ``F_torque.png``, ``F_friction.png`` (IDIM) or ``F_friction_curves.png``,
``F_spin_downs.png``, ``F_residuals.png``, ``F_segments.png`` (datasets: the coasts and
spin-ups used, :mod:`dhcvt.ident.segment_figures`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["figure_paths", "save_friction_figures", "save_idim_figures"]

#: Resolution of the friction figures, also the figures' own (the layout pass and the
#: saved drawing then share their text measurements).
_DPI = 120


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def figure_paths(out_path: str | Path, names: Sequence[str]) -> list[Path]:
    """``out/F.json`` + ``("torque",)`` → ``[out/F_torque.png]``."""
    out = Path(out_path)
    return [out.with_name(f"{out.stem}_{name}.png") for name in names]


def _friction_band(result: Any, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Friction curve of an IDIMResult and its 95% band from the parameter covariance."""
    names = result.parameter_names
    cov = np.array(result.covariance)
    base = result.friction(v)
    grad = np.zeros((v.size, len(names)))
    for i, name in enumerate(names):
        if name in ("inertia", "offset"):
            continue
        step = max(abs(result.values[i]) * 1e-6, 1e-12)
        vals = list(result.values)
        vals[i] += step
        bumped = type(result).from_dict({**result.to_dict(), "values": vals})
        grad[:, i] = (bumped.friction(v) - base) / step
    sd = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", grad, cov, grad), 0.0, None))
    return base, 1.959963984540054 * sd


def save_idim_figures(
    estimator: Any, t_s: Any, position: Any, torque: Any, out_path: str | Path
) -> list[str]:
    """Measured vs predicted torque, and the friction curve, of a fitted IDIM estimator.

    Parameters
    ----------
    estimator : ident.idim.InverseDynamicsIdentifier
        Fitted.
    t_s, position, torque : array_like
        The log it was fitted on.
    out_path : path-like
        The fit's JSON path; figures are saved next to it.

    Returns
    -------
    list of str
        Paths written.
    """
    plt = _pyplot()
    result = estimator.result_
    frame = estimator.filtered_signals(t_s, position, torque)
    units = result.units
    p_torque, p_fric = figure_paths(out_path, ("torque", "friction"))

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True, dpi=_DPI)
    ax1.plot(frame["t_s"], frame["torque_filtered"], lw=0.8, label="measured (filtered)")
    ax1.plot(frame["t_s"], frame["torque_predicted"], lw=0.8, ls="--", label="IDIM model Φθ")
    ax1.set_ylabel(f"torque [{units['force']}]")
    ax1.set_title(f"IDIM-LS fit, relative error {result.relative_error:.3%}")
    ax1.legend(loc="best")
    resid = frame["torque_filtered"] - frame["torque_predicted"]
    used = frame["used"].to_numpy()
    ax2.plot(frame["t_s"][used], resid[used], ".", ms=2, label="used")
    ax2.plot(frame["t_s"][~used], resid[~used], ".", ms=2, color="0.7", label="left out")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel(f"residual [{units['force']}]")
    ax2.legend(loc="best")
    fig.tight_layout()
    fig.savefig(p_torque, dpi=_DPI)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 5), dpi=_DPI)
    v = frame["velocity"].to_numpy()
    ax.plot(v[used], frame["friction_measured"][used], ".", ms=2, alpha=0.5, label="τ − J·q̈ − τ_off (used)")
    vmax = float(np.max(np.abs(v))) if v.size else 1.0
    grid = np.linspace(-vmax, vmax, 401)
    grid = grid[grid != 0]
    curve, band = _friction_band(result, grid)
    for side in (grid < 0, grid > 0):
        ax.plot(grid[side], curve[side], color="C3", lw=1.5)
        ax.fill_between(grid[side], (curve - band)[side], (curve + band)[side], color="C3", alpha=0.25)
    ax.plot([], [], color="C3", label="fitted friction ± 95%")
    ax.axvspan(-result.velocity_threshold, result.velocity_threshold, color="0.9", label="left out (|q̇| small)")
    ax.set_xlabel(f"velocity [{units['position']}/s]")
    ax.set_ylabel(f"friction [{units['force']}]")
    ax.legend(loc="best")
    fig.tight_layout()
    fig.savefig(p_fric, dpi=_DPI)
    plt.close(fig)
    return [str(p_torque), str(p_fric)]


def _coast_data(datasets: Sequence[Any], coast: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(t, measured |speed|, fit residual) of one coast: the angle residual (rad) of an encoder
    fit, the speed residual (rad/s) of a speed-channel fit (dropouts left out)."""
    from dhcvt.ident.speed_channel import flywheel_speed, has_flywheel_encoder

    for ds in datasets:
        if str(ds.path) != coast.source:
            continue
        t = ds.data["t_s"].to_numpy(dtype=float)
        m = (t >= coast.t_start_s - 1e-12) & (t <= coast.t_end_s + 1e-12)
        speed, valid = flywheel_speed(ds, half_window_s=0.01)
        if has_flywheel_encoder(ds):
            from dhcvt.ident._fit_support import _angle

            th = _angle(ds, "flywheel")
            return t[m], np.abs(speed[m]), th[m] - coast.angle_rad(t[m])
        m &= valid
        return t[m], np.abs(speed[m]), speed[m] - coast.speed_rad_per_s(t[m])
    return None


def save_friction_figures(result: Any, out_path: str | Path, datasets: Sequence[Any] = ()) -> list[str]:
    """Friction curves with confidence bands, spin-downs with the fitted curves, residuals.

    Parameters
    ----------
    result : ident.friction.FrictionResult
    out_path : path-like
        The fit's JSON path; figures are saved next to it.
    datasets : sequence of ident.dataset.Dataset
        The datasets of the fit, to draw the measured coast-downs (optional).

    Returns
    -------
    list of str
        Paths written.
    """
    from dhcvt.ident.plot_decimation import minmax_decimate

    plt = _pyplot()
    written: list[str] = []
    p_curves, p_spin, p_resid = figure_paths(out_path, ("friction_curves", "spin_downs", "residuals"))
    panels = [(name, getattr(result, name)) for name in ("input", "output", "reconfiguration")]
    panels = [(n, e) for n, e in panels if e is not None]
    if panels:
        fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False, dpi=_DPI)
        for ax, (name, est) in zip(axes[0], panels, strict=True):
            if name == "reconfiguration" and result.sweep_levels:
                vmax = 1.2 * max(lv.velocity_rad_per_s for lv in result.sweep_levels)
            else:
                vmax = 1.2 * max([abs(c.speed_start_rad_per_s) for c in result.coast_downs] or [40.0])
                if name == "output":
                    vmax *= max([abs(c.ratio) for c in result.coast_downs] or [1.0])
            v = np.linspace(vmax / 200, vmax, 200)
            curve = est.torque_Nm(v)
            half_c = 0.5 * (est.coulomb_ci95[1] - est.coulomb_ci95[0])
            half_v = 0.5 * (est.viscous_ci95[1] - est.viscous_ci95[0])
            band = np.sqrt(half_c**2 + (half_v * v) ** 2)
            ax.plot(v, curve, color="C3", label="fit")
            ax.fill_between(v, curve - band, curve + band, color="C3", alpha=0.25, label="95% band")
            if name == "reconfiguration":
                lv = result.sweep_levels
                ax.errorbar([x.velocity_rad_per_s for x in lv], [x.friction_torque_Nm for x in lv],
                            yerr=[1.96 * x.std_Nm for x in lv], fmt="o", color="C0", label="sweeps (τ+ − τ−)/2")
            elif name == "input":
                for c in result.coast_downs:
                    if c.coulomb_torque_Nm is not None and abs(c.ratio) < 0.05:
                        w = np.linspace(abs(c.speed_end_rad_per_s), abs(c.speed_start_rad_per_s), 20)
                        ax.plot(w, c.coulomb_torque_Nm + c.viscous_Nm_s_per_rad * w, color="C0", lw=0.8, alpha=0.7)
                ax.plot([], [], color="C0", lw=0.8, label="single coasts at r ≈ 0")
            ax.set_title(f"{name} friction ({est.shaft} shaft)")
            ax.set_xlabel("velocity [rad/s]")
            ax.set_ylabel("torque [N·m]")
            ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        fig.savefig(p_curves, dpi=_DPI)
        plt.close(fig)
        written.append(str(p_curves))
    if result.coast_downs:
        fig, ax = plt.subplots(figsize=(8, 5), dpi=_DPI)
        fig_r, ax_r = plt.subplots(figsize=(8, 4), dpi=_DPI)
        for i, c in enumerate(result.coast_downs):
            color = f"C{i % 10}"
            data = _coast_data(datasets, c)
            t_fit = np.linspace(c.t_start_s, c.t_end_s, 200)
            ax.plot(t_fit - c.t_start_s, np.abs(c.speed_rad_per_s(t_fit)), color="k", lw=1.0, zorder=3,
                    label=f"run {c.run_index}, r = {c.ratio:.2f}")
            if data is not None:
                t, w, resid = data
                ax.plot(t - c.t_start_s, w, ".", ms=1, color=color, alpha=0.4)
                ax_r.plot(*minmax_decimate(t - c.t_start_s, resid), lw=0.6, color=color,
                          label="angle, rad" if c.measured == "angle" else "speed, rad/s")
        ax.set_xlabel("time since coast start [s]")
        ax.set_ylabel("|flywheel speed| [rad/s]")
        ax.set_title("spin-downs: measured speed (dots) and closed-form fits (lines)")
        ax.legend(loc="best", fontsize=7)
        fig.tight_layout()
        fig.savefig(p_spin, dpi=_DPI)
        plt.close(fig)
        written.append(str(p_spin))
        ax_r.set_xlabel("time since coast start [s]")
        ax_r.set_ylabel("residual [rad] or [rad/s]")
        ax_r.set_title("coast-down fit residuals (encoder fits: angle, quantisation step 2π/counts_per_rev; "
                       "speed-channel fits: speed)", fontsize=9)
        ax_r.legend(loc="best", fontsize=7)
        fig_r.tight_layout()
        fig_r.savefig(p_resid, dpi=_DPI)
        plt.close(fig_r)
        written.append(str(p_resid))
    if datasets:
        from dhcvt.ident.segment_figures import plot_segments

        written.append(plot_segments(datasets, figure_paths(out_path, ("segments",))[0]))
    return written
