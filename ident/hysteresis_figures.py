"""Figures of a hysteresis fit (the only matplotlib user of the hysteresis identification)."""

from __future__ import annotations

import numpy as np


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
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot(u[:n_fit], y[:n_fit], ".", ms=1.5, color="0.6", label="measured (fit records)")
    ax.plot(u[n_fit:], y[n_fit:], ".", ms=1.5, color="tab:blue", label="measured (held-out record)")
    ax.plot(u[n_fit:], yh[n_fit:], "-", lw=0.8, color="tab:red", label="model (held-out record)")
    ax.set_xlabel("motor angle [rad]")
    ax.set_ylabel("sphere angle [deg]")
    ax.set_title("Static hysteresis: motor angle → sphere angle")
    ax.legend(loc="best", markerscale=6)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(loop_path, dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 3.5))
    idx = np.arange(u.size)
    ax.plot(idx[:n_fit], (y - yh)[:n_fit], lw=0.6, color="0.5", label="fit records")
    ax.plot(idx[n_fit:], (y - yh)[n_fit:], lw=0.6, color="tab:blue", label="held-out record")
    ax.set_xlabel("pair index")
    ax.set_ylabel("residual [deg]")
    ax.legend(loc="best")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(residuals_path, dpi=120)
    plt.close(fig)
