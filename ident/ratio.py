"""Experimental ratio, measured sphere angle and steady states of staircase runs.

The ratio the rig actually runs at is r_exp = ω_load/ω_flywheel (report eq. 5.2). From the two
encoders it is best taken as a ratio of angle *increments* over a window, r = Δθ_load/Δθ_flywheel,
which needs no differentiation; it is only meaningful where the flywheel turns fast enough:
|ω_f| ≥ :data:`MIN_FLYWHEEL_SPEED_RAD_PER_S` = 2 rad/s (the threshold the plans use for their
logged ``ratio_measured``). At 2 rad/s and 2000 counts/rev a 50 ms window spans 32 flywheel
counts, so one count of quantisation is ≈3% of a single-window ratio; over a 1 s steady state
at 20 rad/s it is below 2e-4. The sphere angle follows from the inverse of eq. 5.1,
φ = arctan((r·r_fr² + r_fr²·(1 + X))/X) (:class:`ident.kinematics.RatioMap`).

Staircase runs (report exp. 3): the ratio is held at a sequence of levels; a level's static point
is where the measured ratio has stopped moving. :func:`detect_steady` marks samples whose ratio
spread over the preceding window is below a tolerance; :func:`staircase_steady_states` applies it
per level of a dataset and returns one row per level.

Examples
--------
>>> import numpy as np
>>> t = np.arange(0.0, 1.0, 1e-3)
>>> r = experimental_ratio(t, 20.0 * t, 0.5 * 20.0 * t)
>>> float(np.nanmax(np.abs(r - 0.5))) < 1e-12
True
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from dhcvt.ident.encoder import counts_to_angle_rad
from dhcvt.ident.errors import DatasetError, IdentificationError, InvalidParameterError
from dhcvt.ident.kinematics import RatioMap

__all__ = [
    "MIN_FLYWHEEL_SPEED_RAD_PER_S",
    "detect_steady",
    "experimental_ratio",
    "measured_sphere_angle_rad",
    "ratio_map_of_dataset",
    "staircase_steady_states",
]

#: Flywheel speed below which no ratio is computed, rad/s (module docstring).
MIN_FLYWHEEL_SPEED_RAD_PER_S = 2.0


def _check_pair(t: np.ndarray, *arrays: np.ndarray) -> None:
    for a in arrays:
        if a.shape != t.shape or t.ndim != 1:
            raise InvalidParameterError(f"signals must be 1-D of the length of t_s ({t.shape}), got {a.shape}")
    if t.size and np.any(np.diff(t) <= 0):
        raise InvalidParameterError("t_s must be strictly increasing")


def experimental_ratio(
    t_s: ArrayLike,
    flywheel_angle_rad: ArrayLike,
    load_angle_rad: ArrayLike,
    *,
    window_s: float = 0.05,
    min_flywheel_speed_rad_per_s: float = MIN_FLYWHEEL_SPEED_RAD_PER_S,
) -> np.ndarray:
    """r = Δθ_load/Δθ_flywheel over a centred window, NaN where the flywheel is slow.

    Parameters
    ----------
    t_s : array_like, shape (n_samples,)
        Sample times, s.
    flywheel_angle_rad, load_angle_rad : array_like, shape (n_samples,)
        Unwrapped angles, rad.
    window_s : float
        Window length, s (centred; shortened at the ends).
    min_flywheel_speed_rad_per_s : float
        |Δθ_f/Δt| below which the result is NaN, rad/s.

    Returns
    -------
    numpy.ndarray, shape (n_samples,)
        Ratio (dimensionless).
    """
    t = np.asarray(t_s, dtype=float)
    f = np.asarray(flywheel_angle_rad, dtype=float)
    lo = np.asarray(load_angle_rad, dtype=float)
    _check_pair(t, f, lo)
    if not window_s > 0:
        raise InvalidParameterError(f"window_s must be > 0, got {window_s!r}")
    n = t.size
    if n < 2:
        return np.full(n, np.nan)
    dt = float(np.median(np.diff(t)))
    half = max(1, int(round(0.5 * window_s / dt)))
    i0 = np.clip(np.arange(n) - half, 0, n - 1)
    i1 = np.clip(np.arange(n) + half, 0, n - 1)
    df = f[i1] - f[i0]
    dl = lo[i1] - lo[i0]
    speed = np.abs(df) / np.maximum(t[i1] - t[i0], 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = dl / df
    r[speed < min_flywheel_speed_rad_per_s] = np.nan
    return r


def measured_sphere_angle_rad(ratio: ArrayLike, ratio_map: RatioMap | None = None) -> np.ndarray:
    """Sphere angle φ (rad) from the measured ratio by the inverse of eq. 5.1 (NaN stays NaN)."""
    return (ratio_map or RatioMap()).sphere_angle_rad(ratio)


def detect_steady(
    t_s: ArrayLike, signal: ArrayLike, *, window_s: float = 0.5, tolerance: float = 0.01
) -> np.ndarray:
    """Samples where ``signal`` has been steady: spread (max − min) over the preceding
    ``window_s`` below ``tolerance``, with no NaN in the window.

    Parameters
    ----------
    t_s : array_like, shape (n_samples,)
        Sample times, s.
    signal : array_like, shape (n_samples,)
        E.g. the experimental ratio.
    window_s : float
        Look-back window, s.
    tolerance : float
        Largest spread counted as steady, in the signal's unit.

    Returns
    -------
    numpy.ndarray of bool, shape (n_samples,)

    Examples
    --------
    >>> t = np.arange(0, 2, 0.1)
    >>> detect_steady(t, np.minimum(t, 1.0), window_s=0.3, tolerance=1e-9).nonzero()[0].tolist()
    [13, 14, 15, 16, 17, 18, 19]
    """
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    t = np.asarray(t_s, dtype=float)
    x = np.asarray(signal, dtype=float)
    _check_pair(t, x)
    if x.size == 0:
        return np.zeros(0, dtype=bool)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    w = max(1, int(round(window_s / dt)) + 1)
    bad = ~np.isfinite(x)
    filled = np.where(bad, 0.0, x)
    # trailing window [k − w + 1, k]: shift the size-w filter by origin = (w − 1)//2
    origin = (w - 1) // 2
    hi = maximum_filter1d(filled, w, origin=origin, mode="nearest")
    lo = minimum_filter1d(filled, w, origin=origin, mode="nearest")
    nan_in = maximum_filter1d(bad.astype(np.uint8), w, origin=origin, mode="nearest") > 0
    steady = (hi - lo <= tolerance) & ~nan_in
    steady[: w - 1] = False
    return steady


def ratio_map_of_dataset(ds: Any) -> RatioMap:
    """The eq. 5.1 map of a dataset's rig parameters (``ratio_map`` keys of ``meta.json``).

    A dataset from dhcvt's own plans carries the map; a test table without any rig parameters
    falls back to the report's defaults (:class:`RatioMap`). An *imported* log (``meta.json`` key
    ``import``) never falls back: its ratio map must come from the import's or the fit's
    ``--rig`` file, and a missing key is named.
    """
    from dhcvt.datasets.rig_description import require_rig_value

    params = ds.meta.get("rig", {}).get("parameters")
    section = params.get("ratio_map") if isinstance(params, Mapping) else None
    if section is None and "import" not in ds.meta:
        return RatioMap()
    if section is not None and not isinstance(section, Mapping):
        raise DatasetError(f"{ds.path}/meta.json: key 'rig.parameters.ratio_map' is malformed; expected a table")
    need = "measured ratio → sphere angle (report eq. 5.1)"
    return RatioMap(planetary_constant=require_rig_value(ds, "ratio_map.planetary_constant", need),
                    fixed_ratio=require_rig_value(ds, "ratio_map.fixed_ratio", need))


def staircase_steady_states(
    ds: Any,
    *,
    window_s: float = 0.5,
    tolerance: float = 0.02,
    min_steady_s: float = 0.3,
    ratio_window_s: float = 0.2,
    hold_phase: int = 2,
):
    """One static point per level of a staircase dataset (report exp. 3).

    Levels are the runs of ``level_index`` (or, without it, of constant ``ratio_desired``) in the
    hold phase (``phase_index`` = ``hold_phase``); in a log without plan markers, the steps of
    the motor reference found from the signal (:func:`dhcvt.ident.segments.find_reference_segments`;
    ``ratio_desired`` is NaN when not logged). Within a level the steady samples are those of
    :func:`detect_steady` on the experimental ratio; the static point uses the longest steady
    stretch (at least ``min_steady_s``) and takes r = Δθ_load/Δθ_flywheel over the whole stretch.

    Parameters
    ----------
    ds : ident.dataset.Dataset
        Columns ``t_s``, the counters, and ``phase_index`` + ``ratio_desired`` (plan markers) or
        ``ratio_desired`` / ``motor_angle_cmd_rad`` alone; ``level_index`` and
        ``motor_angle_cmd_rad`` if present.
    window_s, tolerance : float
        Steadiness test of :func:`detect_steady` (s, ratio); the defaults are those of the
        staircase plan's own settling test.
    min_steady_s : float
        Shortest steady stretch accepted, s; levels without one are left out.
    ratio_window_s : float
        Window of the experimental ratio the steadiness test looks at, s (longer: less
        quantisation spread; 0.2 s at 20 rad/s spans 1270 flywheel counts).
    hold_phase : int
        ``phase_index`` of the hold phase.

    Returns
    -------
    pandas.DataFrame
        Columns ``level``, ``t_start_s``, ``t_end_s``, ``ratio_desired``, ``direction`` (+1 after
        a rise of the desired ratio, −1 after a fall, 0 first), ``motor_angle_rad`` (mean, from
        the motor encoder), ``motor_angle_cmd_rad`` (mean, if logged), ``ratio_measured``,
        ``sphere_angle_rad`` (inverse eq. 5.1 with the dataset's rig parameters).
    """
    import pandas as pd

    from dhcvt.ident.segments import find_reference_segments

    data = ds.data
    if "t_s" not in data.columns:
        raise DatasetError(f"{ds.path}: column 't_s' missing")
    t = data["t_s"].to_numpy(dtype=float)
    th = {
        name: counts_to_angle_rad(data[f"{name}_counts"].to_numpy(), ds.counts_per_rev(name), ds.counter_bits(name))
        for name in ("flywheel", "load", "motor")
    }
    r_inst = experimental_ratio(t, th["flywheel"], th["load"], window_s=ratio_window_s)
    steady = detect_steady(t, r_inst, window_s=window_s, tolerance=tolerance)
    desired = data["ratio_desired"].to_numpy(dtype=float) if "ratio_desired" in data.columns else np.full(t.size, np.nan)
    if "phase_index" in data.columns and "ratio_desired" in data.columns:
        hold = data["phase_index"].to_numpy() == hold_phase
        if "level_index" in data.columns:
            level = data["level_index"].to_numpy()
        else:
            level = np.concatenate(([0], np.cumsum(np.abs(np.diff(desired)) > 1e-12)))
        reference = desired
    else:
        # No plan markers: the levels are the steps of the motor reference (ratio_desired if
        # logged, else motor_angle_cmd_rad), found from the signal itself.
        steps = [s for s in find_reference_segments(ds, min_hold_s=min_steady_s) if s.kind == "step"]
        hold = np.zeros(t.size, dtype=bool)
        level = np.full(t.size, -1)
        for k, s in enumerate(steps):
            hold[s.start:s.stop] = True
            level[s.start:s.stop] = k
        col = "ratio_desired" if "ratio_desired" in data.columns else "motor_angle_cmd_rad"
        reference = data[col].to_numpy(dtype=float)
    rmap = ratio_map_of_dataset(ds)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    rows = []
    prev_desired = None
    for lv in pd.unique(level[hold]):
        m = hold & (level == lv)
        idx = np.nonzero(m & steady)[0]
        target = float(np.median(desired[m]))
        ref_level = float(np.median(reference[m]))
        direction = 0 if prev_desired is None else int(np.sign(ref_level - prev_desired))
        prev_desired = ref_level
        if idx.size == 0:
            continue
        # longest contiguous steady stretch
        breaks = np.nonzero(np.diff(idx) > 1)[0]
        starts = np.concatenate(([0], breaks + 1))
        stops = np.concatenate((breaks + 1, [idx.size]))
        k = int(np.argmax(stops - starts))
        a, b = int(idx[starts[k]]), int(idx[stops[k] - 1])
        if (b - a) * dt < min_steady_s:
            continue
        d_f = th["flywheel"][b] - th["flywheel"][a]
        if abs(d_f) / max(t[b] - t[a], 1e-12) < MIN_FLYWHEEL_SPEED_RAD_PER_S:
            continue
        ratio = float((th["load"][b] - th["load"][a]) / d_f)
        row = {
            "level": int(lv),
            "t_start_s": float(t[a]),
            "t_end_s": float(t[b]),
            "ratio_desired": target,
            "direction": direction,
            "motor_angle_rad": float(np.mean(th["motor"][a : b + 1])),
            "ratio_measured": ratio,
            "sphere_angle_rad": float(rmap.sphere_angle_rad(ratio)),
        }
        if "motor_angle_cmd_rad" in data.columns:
            row["motor_angle_cmd_rad"] = float(np.mean(data["motor_angle_cmd_rad"].to_numpy()[a : b + 1]))
        rows.append(row)
    if not rows:
        raise IdentificationError(
            f"{ds.path}: no steady level found (ratio spread < {tolerance} over {window_s} s for "
            f"{min_steady_s} s, flywheel ≥ {MIN_FLYWHEEL_SPEED_RAD_PER_S} rad/s)"
        )
    return pd.DataFrame(rows)

