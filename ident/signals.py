"""The physical signals of a dataset as one table: what a user plots first.

From the raw counters only (never a ``truth_`` column), one row per sample:

==================================  ==================================================================
column                              how
==================================  ==================================================================
``t_s``                             as logged
``<enc>_angle_rad``                 unwrapped counts, 2π·counts/counts_per_rev, from the first sample
                                    (:func:`dhcvt.ident.encoder.counts_to_angle_rad`)
``<enc>_velocity_rad_per_s``        Kalman filter + RTS smoother on the angle
                                    (:func:`dhcvt.ident.velocity.smooth_velocity`)
``ratio_measured``                  Δθ_load/Δθ_flywheel over a centred window (report eq. 5.2;
                                    :func:`dhcvt.ident.ratio.experimental_ratio`); empty where the
                                    flywheel turns slower than 2 rad/s
``sphere_angle_rad``, ``_deg``      inverse of report eq. 5.1 with the rig's ratio map; empty where
                                    the ratio is
==================================  ==================================================================

for the encoders flywheel, load and motor that the log has (a logged speed channel
``<enc>_velocity_rad_per_s`` passes through for an encoder it lacks; a logged ``ratio_measured``
or ``sphere_angle_rad`` is used as measured when the two encoders are not both there; a column
nothing gives is left out). The ratio map comes from the dataset's rig parameters
or a ``--rig`` file (:func:`dhcvt.datasets.rig_description.apply_rig_description`); an imported
log without it gets an error naming the missing key.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pandas as pd

from dhcvt.ident.encoder import counts_to_angle_rad
from dhcvt.ident.ratio import experimental_ratio, ratio_map_of_dataset
from dhcvt.ident.velocity import smooth_velocity

__all__ = ["SIGNAL_COLUMNS", "dataset_signals", "write_signals"]

#: Columns of :func:`dataset_signals`, in order.
SIGNAL_COLUMNS = (
    "t_s",
    "flywheel_angle_rad", "load_angle_rad", "motor_angle_rad",
    "flywheel_velocity_rad_per_s", "load_velocity_rad_per_s", "motor_velocity_rad_per_s",
    "ratio_measured", "sphere_angle_rad", "sphere_angle_deg",
)


def dataset_signals(ds: Any, *, ratio_window_s: float = 0.1, velocities: bool = True) -> pd.DataFrame:
    """The table of the module docstring for one dataset.

    Parameters
    ----------
    ds : dhcvt.datasets.dataset.Dataset
        Any dataset (its ``truth_`` columns are ignored).
    ratio_window_s : float
        Window of the measured ratio, s (0.1 s: at 30 rad/s and 2500 counts/rev one count is
        6e-4 in ratio, ≈0.005° of sphere angle).
    velocities : bool
        Include the Kalman/RTS velocities (the slow part on long logs).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`SIGNAL_COLUMNS` that the log allows (without the velocities when
        ``velocities`` is False); NaN where a value is not measurable.
    """
    ds = ds.without_truth()
    data = ds.data
    t = data["t_s"].to_numpy(dtype=float)
    out: dict[str, np.ndarray] = {"t_s": t}
    angles = {}
    for name in ("flywheel", "load", "motor"):
        if f"{name}_counts" not in data.columns:
            continue  # a log without this encoder: a logged speed passes through below
        a = counts_to_angle_rad(data[f"{name}_counts"].to_numpy(), ds.counts_per_rev(name), ds.counter_bits(name))
        angles[name] = a - a[0]
        out[f"{name}_angle_rad"] = angles[name]
    if velocities:
        for name in ("flywheel", "load", "motor"):
            if name in angles:
                out[f"{name}_velocity_rad_per_s"] = smooth_velocity(t, angles[name], ds.counts_per_rev(name))[1]
            elif f"{name}_velocity_rad_per_s" in data.columns:  # a speed channel, as logged
                out[f"{name}_velocity_rad_per_s"] = data[f"{name}_velocity_rad_per_s"].to_numpy(dtype=float)
    if "flywheel" in angles and "load" in angles:
        ratio = experimental_ratio(t, angles["flywheel"], angles["load"], window_s=ratio_window_s)
    elif "ratio_measured" in data.columns:  # measured directly
        ratio = data["ratio_measured"].to_numpy(dtype=float)
    else:
        ratio = None
    if ratio is not None:
        out["ratio_measured"] = ratio
    if "sphere_angle_rad" in data.columns:  # a potentiometer on the sphere
        phi = data["sphere_angle_rad"].to_numpy(dtype=float)
    elif ratio is not None:
        phi = ratio_map_of_dataset(ds).sphere_angle_rad(ratio)
    else:
        phi = None
    if phi is not None:
        out["sphere_angle_rad"] = phi
        out["sphere_angle_deg"] = np.degrees(phi)
    return pd.DataFrame({c: out[c] for c in SIGNAL_COLUMNS if c in out})


def write_signals(ds: Any, out: str | os.PathLike[str], **options: Any) -> pd.DataFrame:
    """Write :func:`dataset_signals` as CSV (empty cells where not measurable); return it."""
    frame = dataset_signals(ds, **options)
    tmp = f"{os.fspath(out)}.tmp"
    frame.to_csv(tmp, index=False, na_rep="", float_format="%.12g")
    os.replace(tmp, out)
    return frame
