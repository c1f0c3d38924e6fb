"""Figures of a robustness study: metric distributions over the rigs, and failures against each factor.

matplotlib is imported when a figure is drawn (Agg backend).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_study"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_study(table: Any, tolerances: Sequence[Any], metrics: Sequence[tuple[str, str, str, str]],
               out_dir: str | Path) -> list[str]:
    """Draw ``distributions.png`` (one histogram per metric) and ``failures.png``; return the paths.

    Parameters
    ----------
    table : pandas.DataFrame
        One row per rig: ``factor:KEY`` columns, the metric columns and ``passed``.
    tolerances : sequence of Tolerance
        The varied keys.
    metrics : sequence of (run label, metric key, column, description)
        What to draw (:data:`dhcvt.validation.robustness.METRICS`).
    """
    plt = _pyplot()
    out = Path(out_dir)
    paths = []
    cols = [m for m in metrics if m[2] in table.columns]
    n_cols = 4
    n_rows = int(np.ceil(len(cols) / n_cols))
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(4 * n_cols, 3 * n_rows), squeeze=False)
    passed = table["passed"].to_numpy(dtype=bool)
    for ax, (_, _, col, desc) in zip(axes.flat, cols, strict=False):
        v = table[col].to_numpy(dtype=float)
        fin = np.isfinite(v)
        if fin.any():
            bins = np.histogram_bin_edges(v[fin], bins=min(20, max(5, int(fin.sum() // 2))))
            ax.hist([v[fin & passed], v[fin & ~passed]], bins=bins, stacked=True,
                    color=["tab:green", "tab:red"], label=["passed", "failed"])
        ax.set_title(desc, fontsize=9)
        ax.set_ylabel("rigs")
    for ax in list(axes.flat)[len(cols):]:
        ax.axis("off")
    for ax in axes.flat:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
            break
    fig.suptitle(f"metric distributions over {len(table)} rigs")
    fig.tight_layout()
    path = out / "distributions.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    paths.append(str(path))

    k = len(tolerances)
    fig, axes = plt.subplots(1, k, figsize=(4 * k, 3.2), squeeze=False)
    y = table["cpa_hyst_zero_phase_ratio"].to_numpy(dtype=float) if "cpa_hyst_zero_phase_ratio" in table else np.zeros(len(table))
    for ax, t in zip(axes.flat, tolerances, strict=True):
        f = table[f"factor:{t.key}"].to_numpy(dtype=float)
        ax.scatter(f[passed], y[passed], c="tab:green", s=16, label="passed")
        ax.scatter(f[~passed], y[~passed], c="tab:red", marker="x", s=24, label="failed")
        ax.set_xlabel(f"factor on {t.key}", fontsize=8)
        ax.set_ylabel("compensated zero-phase ratio")
    axes.flat[0].legend(fontsize=8)
    fig.suptitle("failures against each varied parameter")
    fig.tight_layout()
    path = out / "failures.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    paths.append(str(path))
    return paths
