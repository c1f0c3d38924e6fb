"""Figures of a hysteresis fit (the only matplotlib user of the hysteresis identification)."""

from __future__ import annotations

import numpy as np

#: Resolution of the figures, also the figures' own (the layout pass and the saved drawing then
#: share their text measurements).
_DPI = 120


def plot_hysteresis_fit(
    motor_angle_rad: np.ndarray,
    sphere_angle_rad: np.ndarray,
    sphere_angle_pred_rad: np.ndarray,
    n_fit: int,
    loop_path: str,
    residuals_path: str,
) -> None:
    """Save the loop (measured and model, sphere vs motor angle, fig. 5.13 style) and residuals.

    Samples from ``n_fit`` on are the held-out record; they are drawn in their own colour.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    u = np.asarray(motor_angle_rad, float)
    y = np.degrees(np.asarray(sphere_angle_rad, float))
    yh = np.degrees(np.asarray(sphere_angle_pred_rad, float))
    from dhcvt.ident.plot_decimation import minmax_decimate

    fig, ax = plt.subplots(figsize=(7, 5), dpi=_DPI)
    ax.plot(u[:n_fit], y[:n_fit], ".", ms=1.5, color="0.6", label="measured (fit records)")
    ax.plot(u[n_fit:], y[n_fit:], ".", ms=1.5, color="tab:blue", label="measured (held-out record)")
    ax.plot(u[n_fit:], yh[n_fit:], "-", lw=0.8, color="tab:red", label="model (held-out record)")
    ax.set_xlabel("motor angle [rad]")
    ax.set_ylabel("sphere angle [deg]")
    ax.set_title("Static hysteresis: motor angle → sphere angle")
    ax.legend(loc="best", markerscale=6)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(loop_path, dpi=_DPI)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 3.5), dpi=_DPI)
    idx = np.arange(u.size)
    ax.plot(*minmax_decimate(idx[:n_fit], (y - yh)[:n_fit]), lw=0.6, color="0.5", label="fit records")
    ax.plot(*minmax_decimate(idx[n_fit:], (y - yh)[n_fit:]), lw=0.6, color="tab:blue", label="held-out record")
    ax.set_xlabel("pair index")
    ax.set_ylabel("residual [deg]")
    ax.legend(loc="best")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(residuals_path, dpi=_DPI)
    plt.close(fig)
