"""Inverse dynamic identification model with least squares (IDIM-LS) of a 1-DOF axis.

Model (Gautier & Khalil 1990; Gautier & Janot, "A new closed-loop output error method for
parameter identification of robot dynamics", IEEE TCST 21(2), 2013, §II; Janot, Vandanjon &
Gautier, IEEE TCST 22(1), 2014)::

    τ = J·q̈ + F_v·q̇ + F_c·sign(q̇) + τ_off                                   (symmetric)
    τ = J·q̈ + F_v⁺·q̇·[q̇>0] + F_v⁻·q̇·[q̇<0] + F_c⁺·[q̇>0] − F_c⁻·[q̇<0]      (asymmetric)
    F_c·sign(q̇) → sign(q̇)·(F_c + (F_s − F_c)·exp(−(q̇/v_s)²))                (Stribeck)

linear in θ = (J, F_v, F_c, τ_off) — the Stribeck velocity v_s enters non-linearly and is found
by a bounded 1-D search of the least-squares residual. The asymmetric model has no separate
offset: a constant torque is indistinguishable from a difference F_c⁺ − F_c⁻ once samples near
zero velocity are left out, so it is absorbed by the two Coulomb levels (documented, not a bug).

Pipeline (Gautier 1997, "Dynamic identification of robots with power model", ICRA; the
"parallel filtering" of Gautier & Janot):

1. q is low-passed by a Butterworth filter run forwards and backwards (``filtfilt``, zero
   phase); q̇, q̈ by central differences of the filtered q. The cut-off comes from the data (see
   :func:`choose_cutoff_hz`): well above the motion's bandwidth (×5, Gautier's rule), below where
   the quantisation noise floor takes over.
2. The torque and the Coulomb regressor columns get the same filter (parallel filtering keeps
   τ_f = Φ_f·θ exact for a linear filter), then both sides are decimated to ≈2.5 samples per
   cut-off period.
3. Samples with |q̇| below a threshold are left out of the fit (the Coulomb term is undefined
   there and the axis sticks): the default threshold is the larger of 5% of the 95th
   percentile of |q̇| and 3× the velocity noise left after the filter (from the position noise
   floor). Samples within ``crossing_guard_periods`` cut-off periods of a velocity reversal are
   left out too: the filtered torque there still carries the reversal's sticking friction.
4. Ordinary LS, then (``method="wls"``, the default) weighted LS with each of ``n_blocks``
   contiguous blocks weighted by the inverse of its OLS residual standard deviation (Gautier &
   Janot's WLS); ``method="ols"`` stops after the ordinary LS, the classical IDIM-LS (Butterworth
   low-pass, decimation, OLS). ``offset=VALUE`` fixes τ_off (0 for a rotary axis without gravity):
   its column leaves the regressor and VALUE is subtracted from the torque, so a log that moves
   in one direction only — where sign(q̇) is a constant and F_c cannot be told from τ_off —
   gives F_c directly. Standard deviations
   σ_θ = sqrt(diag(σ²·(ΦᵀΦ)⁻¹)) with σ² = ‖Y − Φθ‖²/(r − p) on the weighted system; 95%
   intervals from Student's t; relative error ‖τ − Φθ‖/‖τ‖.
5. Excitation check: the condition number of Φ with unit-norm columns; above
   ``condition_threshold`` an :class:`IllConditionedWarning` names the parameters that dominate
   the singular vector of the smallest singular value — the ones the data cannot separate —
   and the same warning names any physical parameter whose relative standard deviation exceeds
   ``relative_std_threshold``.

Units follow the input: rotary (rad, N·m → kg·m², N·m·s/rad, N·m) or linear (m, N → kg, N·s/m,
N).

Examples
--------
>>> import numpy as np
>>> t_s = np.arange(0.0, 10.0, 1e-3)
>>> q = np.sin(2 * np.pi * 0.5 * t_s) + 0.3 * np.sin(2 * np.pi * 1.7 * t_s)
>>> qd = np.gradient(q, t_s); qdd = np.gradient(qd, t_s)
>>> tau = 0.02 * qdd + 0.1 * qd + 0.3 * np.tanh(qd / 1e-3) + 0.05
>>> est = InverseDynamicsIdentifier(cutoff_hz=10.0).fit(t_s, q, tau)
>>> [round(v, 3) for v in est.result_.values]
[0.02, 0.1, 0.3, 0.05]
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from dhcvt.hysteresis.errors import NotFittedError
from dhcvt.ident.errors import IdentificationError, InvalidParameterError

__all__ = [
    "IDIMResult",
    "IllConditionedWarning",
    "InverseDynamicsIdentifier",
    "choose_cutoff_hz",
    "UNITS",
]

#: Unit labels per kind of axis.
UNITS: dict[str, dict[str, str]] = {
    "rotary": {
        "position": "rad",
        "velocity": "rad/s",
        "force": "N·m",
        "inertia": "kg·m²",
        "viscous": "N·m·s/rad",
        "coulomb": "N·m",
        "offset": "N·m",
    },
    "linear": {
        "position": "m",
        "velocity": "m/s",
        "force": "N",
        "inertia": "kg",
        "viscous": "N·s/m",
        "coulomb": "N",
        "offset": "N",
    },
}

_T_CRITICAL_MIN_DOF = 1


class IllConditionedWarning(UserWarning):
    """The regressor is ill-conditioned: the excitation cannot separate some parameters."""


def _kind_of(name: str) -> str:
    """Unit kind of a parameter name: 'viscous_positive' → 'viscous'."""
    base = name.split("_")[0]
    return {"static": "coulomb", "stribeck": "velocity"}.get(base, base)


@dataclass(frozen=True)
class IDIMResult:
    """Identified parameters of a 1-DOF axis, with uncertainty and fit quality.

    Parameters
    ----------
    parameter_names : tuple of str
        ``("inertia", "viscous", "coulomb", "offset")``; asymmetric: ``("inertia",
        "viscous_positive", "viscous_negative", "coulomb_positive", "coulomb_negative")``;
        Stribeck adds ``"static"`` (F_s) after the Coulomb term(s).
    values, std : tuple of float
        Estimates and standard deviations, in the order of ``parameter_names``.
    ci95 : tuple of (float, float)
        95% confidence intervals (Student's t, r − p degrees of freedom).
    covariance : tuple of tuple of float
        Covariance matrix of the estimates.
    relative_error : float
        ‖τ − Φθ‖/‖τ‖ on the (filtered, decimated) fit data (dimensionless).
    ols_relative_error : float
        Same for the ordinary least-squares solution.
    condition_number : float
        Condition number of the column-normalised regressor.
    cutoff_hz, dynamics_bandwidth_hz, noise_corner_hz : float
        Butterworth cut-off used, and the bandwidths it was chosen from (NaN if given).
    decimation : int
        Decimation factor after filtering.
    velocity_threshold : float
        Samples with |q̇| below this (position unit/s) were left out.
    n_samples, n_used : int
        Input samples and regression rows used.
    axis : str
        ``"rotary"`` or ``"linear"`` (sets :attr:`units`).
    stribeck_velocity : float or None
        v_s (position unit/s) of the Stribeck model; None without it.
    torque_delay_s : float
        Delay applied to the torque before the fit (s).
    validation_relative_error : float or None
        Relative error on a second log (:meth:`InverseDynamicsIdentifier.relative_error`).
    method : str
        ``"ols"`` or ``"wls"`` (module docstring, step 4).
    offset_fixed : bool
        The offset was given, not fitted (its std and interval are 0).
    """

    parameter_names: tuple[str, ...]
    values: tuple[float, ...]
    std: tuple[float, ...]
    ci95: tuple[tuple[float, float], ...]
    covariance: tuple[tuple[float, ...], ...]
    relative_error: float
    ols_relative_error: float
    condition_number: float
    cutoff_hz: float
    dynamics_bandwidth_hz: float
    noise_corner_hz: float
    decimation: int
    velocity_threshold: float
    n_samples: int
    n_used: int
    axis: str = "rotary"
    stribeck_velocity: float | None = None
    torque_delay_s: float = 0.0
    validation_relative_error: float | None = None
    method: str = "wls"
    offset_fixed: bool = False

    def __post_init__(self) -> None:
        p = len(self.parameter_names)
        for name in ("values", "std", "ci95", "covariance"):
            if len(getattr(self, name)) != p:
                raise InvalidParameterError(
                    f"IDIMResult.{name} must have {p} entries (one per parameter), got "
                    f"{len(getattr(self, name))}"
                )
        if self.axis not in UNITS:
            raise InvalidParameterError(f"IDIMResult.axis must be one of {sorted(UNITS)}, got {self.axis!r}")

    # -- access ---------------------------------------------------------------------------
    def value(self, name: str) -> float:
        """Estimate of parameter ``name``."""
        return self.values[self._index(name)]

    def _index(self, name: str) -> int:
        try:
            return self.parameter_names.index(name)
        except ValueError:
            raise KeyError(f"parameter {name!r} not in {self.parameter_names}") from None

    @property
    def asymmetric(self) -> bool:
        return "coulomb_positive" in self.parameter_names

    @property
    def units(self) -> dict[str, str]:
        """Unit of each parameter and of the position/force signals."""
        table = UNITS[self.axis]
        out = {"position": table["position"], "force": table["force"]}
        for name in self.parameter_names:
            out[name] = table[_kind_of(name)]
        if self.stribeck_velocity is not None:
            out["stribeck_velocity"] = table["velocity"]
        return out

    def friction(self, velocity: ArrayLike) -> np.ndarray:
        """Friction force/torque of the fitted model at ``velocity`` (offset excluded)."""
        v = np.asarray(velocity, dtype=float)
        theta = dict(zip(self.parameter_names, self.values, strict=True))
        if self.asymmetric:
            pos, neg = v > 0, v < 0
            out = theta["viscous_positive"] * v * pos + theta["viscous_negative"] * v * neg
            c_pos, c_neg = theta["coulomb_positive"], theta["coulomb_negative"]
        else:
            out = theta["viscous"] * v
            c_pos = c_neg = theta["coulomb"]
            pos, neg = v > 0, v < 0
        shape = np.ones_like(v)
        if self.stribeck_velocity is not None:
            shape = np.exp(-((v / self.stribeck_velocity) ** 2))
            static = theta["static"]
            return out + pos * (c_pos + (static - c_pos) * shape) - neg * (c_neg + (static - c_neg) * shape)
        return out + pos * c_pos - neg * c_neg

    def _entry(self, name: str) -> dict[str, Any]:
        i = self._index(name)
        return {"value": self.values[i], "std": self.std[i], "ci95": list(self.ci95[i])}

    def _combined(self, a: str, b: str) -> dict[str, Any]:
        """Mean of two parameters with its propagated uncertainty, plus both entries."""
        i, j = self._index(a), self._index(b)
        mean = 0.5 * (self.values[i] + self.values[j])
        var = 0.25 * (self.covariance[i][i] + self.covariance[j][j] + 2 * self.covariance[i][j])
        sd = math.sqrt(max(var, 0.0))
        half = (self.ci95[i][1] - self.ci95[i][0]) / 2 / self.std[i] * sd if self.std[i] > 0 else 0.0
        return {
            "value": mean,
            "std": sd,
            "ci95": [mean - half, mean + half],
            "positive": self._entry(a),
            "negative": self._entry(b),
        }

    def to_json_dict(self) -> dict[str, Any]:
        """The document of ``dhcvt fit friction --csv``: ``inertia``, ``viscous``, ``coulomb``,
        ``offset`` (each with ``ci95``), ``units``, ``relative_error``, ``validation``."""
        doc: dict[str, Any] = {"model": "idim-ls", "axis": self.axis, "inertia": self._entry("inertia")}
        if self.asymmetric:
            doc["viscous"] = self._combined("viscous_positive", "viscous_negative")
            doc["coulomb"] = self._combined("coulomb_positive", "coulomb_negative")
            doc["offset"] = {
                "value": 0.0,
                "std": 0.0,
                "ci95": [0.0, 0.0],
                "fixed": True,
                "note": "not separable from the Coulomb asymmetry; absorbed by coulomb positive/negative",
            }
        else:
            doc["viscous"] = self._entry("viscous")
            doc["coulomb"] = self._entry("coulomb")
            doc["offset"] = self._entry("offset")
            if self.offset_fixed:
                doc["offset"]["fixed"] = True
        if self.stribeck_velocity is not None:
            doc["static"] = self._entry("static")
            doc["stribeck_velocity"] = {"value": self.stribeck_velocity}
        doc["units"] = self.units
        doc["relative_error"] = self.relative_error
        doc["validation"] = {"relative_error": self.validation_relative_error}
        doc["fit"] = {
            "method": self.method,
            "offset_fixed": self.offset_fixed,
            "ols_relative_error": self.ols_relative_error,
            "condition_number": self.condition_number,
            "cutoff_hz": self.cutoff_hz,
            "dynamics_bandwidth_hz": self.dynamics_bandwidth_hz,
            "noise_corner_hz": self.noise_corner_hz,
            "decimation": self.decimation,
            "velocity_threshold": self.velocity_threshold,
            "n_samples": self.n_samples,
            "n_used": self.n_used,
            "torque_delay_s": self.torque_delay_s,
        }
        doc["result"] = self.to_dict()
        return doc

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ci95"] = [list(c) for c in self.ci95]
        d["covariance"] = [list(r) for r in self.covariance]
        for key in ("parameter_names", "values", "std"):
            d[key] = list(d[key])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> IDIMResult:
        d = dict(d)
        d["parameter_names"] = tuple(d["parameter_names"])
        d["values"] = tuple(float(v) for v in d["values"])
        d["std"] = tuple(float(v) for v in d["std"])
        d["ci95"] = tuple((float(a), float(b)) for a, b in d["ci95"])
        d["covariance"] = tuple(tuple(float(v) for v in row) for row in d["covariance"])
        return cls(**d)

    def to_frame(self):
        """Parameters as a pandas DataFrame (index: name; columns value, std, ci95_low, ci95_high, unit)."""
        import pandas as pd

        units = self.units
        return pd.DataFrame(
            {
                "value": self.values,
                "std": self.std,
                "ci95_low": [c[0] for c in self.ci95],
                "ci95_high": [c[1] for c in self.ci95],
                "unit": [units[n] for n in self.parameter_names],
            },
            index=pd.Index(self.parameter_names, name="parameter"),
        )


# --------------------------------------------------------------------------------------------
# Signal preparation
# --------------------------------------------------------------------------------------------


def _validate_log(t_s: ArrayLike, position: ArrayLike, torque: ArrayLike | None) -> tuple[np.ndarray, ...]:
    t = np.asarray(t_s, dtype=float)
    q = np.asarray(position, dtype=float)
    arrays = {"t_s": t, "position": q}
    if torque is not None:
        arrays["torque"] = np.asarray(torque, dtype=float)
    for name, a in arrays.items():
        if a.ndim != 1:
            raise InvalidParameterError(f"{name} must be 1-D, shape (n_samples,), got shape {a.shape}")
        if a.shape != t.shape:
            raise InvalidParameterError(f"{name} has {a.size} samples, t_s has {t.size}; expected equal lengths")
        bad = ~np.isfinite(a)
        if bad.any():
            raise InvalidParameterError(
                f"{name} contains NaN or infinite values (first at sample {int(np.argmax(bad))})"
            )
    if t.size < 64:
        raise IdentificationError(f"the log is too short: {t.size} samples, need at least 64")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise InvalidParameterError(
            f"t_s must be strictly increasing; t_s[{k + 1}] = {float(t[k + 1])!r} <= t_s[{k}] = {float(t[k])!r}"
        )
    med = float(np.median(dt))
    if np.max(np.abs(dt - med)) > 0.01 * med:
        raise InvalidParameterError(
            f"t_s must be uniformly sampled (zero-phase filtering needs it): steps range "
            f"{dt.min():.6g}…{dt.max():.6g} s around {med:.6g} s"
        )
    return tuple(arrays.values())


def _spectral_bands(t: np.ndarray, q: np.ndarray) -> tuple[float, float, float, float]:
    """(cut-off, dynamics bandwidth, noise corner in Hz; position noise floor PSD in unit²/Hz)."""
    from scipy.signal import detrend, welch

    fs = 1.0 / float(np.median(np.diff(t)))
    nperseg = int(min(q.size, 2 ** int(math.ceil(math.log2(max(fs * 4.0, 256))))))
    f, pxx = welch(detrend(q, type="linear"), fs=fs, nperseg=nperseg, detrend="linear")
    upper = f > fs / 4
    floor = float(np.median(pxx[upper])) if upper.any() else 0.0
    # First frequency where the (5-bin running median) PSD has sunk to 10× the floor. Beyond
    # it, closed-loop chatter and structured quantisation error are not motion worth fitting.
    pad = np.pad(pxx, 2, mode="edge")
    smooth = np.median(np.lib.stride_tricks.sliding_window_view(pad, 5), axis=1)
    below = np.nonzero((smooth < 10.0 * floor) & (f > 0))[0]
    noise_corner = float(f[below[0]]) if below.size else float(f[-1])
    noise_corner = max(noise_corner, float(f[min(2, f.size - 1)]))
    band = (f > 0) & (f <= noise_corner)
    acc = (2 * np.pi * f[band]) ** 4 * np.clip(pxx[band] - floor, 0.0, None)
    if acc.sum() <= 0:
        dyn = float(f[1])
    else:
        cum = np.cumsum(acc) / acc.sum()
        dyn = float(f[band][int(np.searchsorted(cum, 0.99))])
    cutoff = min(5.0 * dyn, noise_corner, 0.4 * fs)
    cutoff = max(cutoff, min(2.0 * dyn, 0.4 * fs))
    return float(cutoff), dyn, noise_corner, floor


def choose_cutoff_hz(t_s: ArrayLike, position: ArrayLike) -> tuple[float, float, float]:
    """Butterworth cut-off for IDIM from the position record alone.

    The position spectrum (Welch) has the motion at low frequency and a white floor from
    quantisation/measurement noise above (a uniform quantiser's Δ²/12 spread over the band).

    * noise floor P_n: median power spectral density over the upper half of the band;
    * ``noise_corner_hz``: the lowest frequency where the PSD (5-bin running median) has sunk
      to 10× P_n;
    * ``dynamics_bandwidth_hz``: the frequency below which 99% of the *acceleration* power
      (2πf)⁴·(PSD − P_n) lies, up to the noise corner;
    * cut-off = 5 × dynamics bandwidth (Gautier's ω_c ≥ 5·ω_dyn), limited to the noise corner
      and to 0.4 × the sample rate, and at least 2 × the dynamics bandwidth.

    Parameters
    ----------
    t_s : array_like, shape (n_samples,)
        Uniform sample times, s.
    position : array_like, shape (n_samples,)
        Position (rad or m).

    Returns
    -------
    cutoff_hz, dynamics_bandwidth_hz, noise_corner_hz : float
    """
    t, q = _validate_log(t_s, position, None)
    return _spectral_bands(t, q)[:3]


@dataclass(frozen=True)
class _Prepared:
    tau: np.ndarray  # filtered, delayed, decimated torque (all rows)
    qd: np.ndarray
    qdd: np.ndarray
    sign_filtered: np.ndarray
    block: np.ndarray
    near_crossing: np.ndarray
    n_samples: int
    cutoff_hz: float
    dyn_hz: float
    noise_hz: float
    decimation: int
    velocity_noise: float = 0.0
    t_s: np.ndarray | None = None


# --------------------------------------------------------------------------------------------
# Estimator
# --------------------------------------------------------------------------------------------


class InverseDynamicsIdentifier:
    """IDIM-LS estimator of inertia, viscous and Coulomb friction and offset (module docstring).

    Parameters
    ----------
    asymmetric : bool
        Separate viscous and Coulomb values for positive and negative velocity (no offset).
    stribeck : bool
        Add a Stribeck term with static level F_s and velocity v_s (v_s searched).
    cutoff_hz : float or None
        Butterworth cut-off, Hz; None chooses it from the data (:func:`choose_cutoff_hz`).
    filter_order : int
        Butterworth order (run twice by filtfilt).
    decimation : int or None
        Decimation factor after filtering; None: ``floor(fs / (5·cutoff))`` (≥ 1).
    velocity_threshold : float or None
        |q̇| below which samples are left out (position unit/s); None: the larger of 5% of the
        95th percentile of |q̇| and 3× the filtered velocity noise.
    n_blocks : int
        Contiguous blocks for the WLS weights.
    method : {"wls", "ols"}
        ``"wls"``: the WLS step after OLS (default); ``"ols"``: the OLS solution is the result
        (classical IDIM-LS).
    offset : float or None
        Fix the torque offset τ_off to this value (N·m or N) instead of fitting it (0 for a rotary
        axis without gravity); with ``asymmetric`` it is subtracted from the torque.
    condition_threshold : float
        Condition number of the column-normalised regressor above which
        :class:`IllConditionedWarning` is issued.
    relative_std_threshold : float
        Relative standard deviation σ_θ/|θ| of a physical parameter (all but the offset) above
        which the same warning is issued (default 0.1, the 10% of Gautier's identification
        practice), since column normalisation hides a regressor column made of noise only.
    torque_delay_s : float
        The logged torque sample k acts at t_k + delay (s): dt/2 for a zero-order-hold command
        logged at the instant it is computed. The filtered torque is shifted by interpolation.
    stribeck_velocity : float or None
        Fix v_s instead of searching it (Stribeck model only).
    crossing_guard_periods : float
        Leave out samples within this many cut-off periods (1/cutoff_hz) of a velocity reversal.
    axis : {"rotary", "linear"}
        Units of the output.
    """

    def __init__(
        self,
        *,
        asymmetric: bool = False,
        stribeck: bool = False,
        cutoff_hz: float | None = None,
        filter_order: int = 4,
        decimation: int | None = None,
        velocity_threshold: float | None = None,
        n_blocks: int = 8,
        method: str = "wls",
        offset: float | None = None,
        condition_threshold: float = 100.0,
        relative_std_threshold: float = 0.1,
        torque_delay_s: float = 0.0,
        stribeck_velocity: float | None = None,
        crossing_guard_periods: float = 1.0,
        axis: str = "rotary",
    ) -> None:
        self.asymmetric = asymmetric
        self.stribeck = stribeck
        self.cutoff_hz = cutoff_hz
        self.filter_order = filter_order
        self.decimation = decimation
        self.velocity_threshold = velocity_threshold
        self.n_blocks = n_blocks
        self.method = method
        self.offset = offset
        self.condition_threshold = condition_threshold
        self.relative_std_threshold = relative_std_threshold
        self.torque_delay_s = torque_delay_s
        self.stribeck_velocity = stribeck_velocity
        self.crossing_guard_periods = crossing_guard_periods
        self.axis = axis

    # -- hyperparameter checks (at fit time, scikit-learn style) -----------------------------
    def _check_params(self) -> None:
        if self.method not in ("ols", "wls"):
            raise InvalidParameterError(f"method must be 'ols' or 'wls', got {self.method!r}")
        if self.offset is not None and not (isinstance(self.offset, (int, float)) and math.isfinite(self.offset)):
            raise InvalidParameterError(f"offset must be None or a finite number, got {self.offset!r}")
        if self.axis not in UNITS:
            raise InvalidParameterError(f"axis must be one of {sorted(UNITS)}, got {self.axis!r}")
        for name in ("cutoff_hz", "velocity_threshold", "stribeck_velocity"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise InvalidParameterError(f"{name} must be None or finite and > 0, got {v!r}")
        if self.decimation is not None and (int(self.decimation) != self.decimation or self.decimation < 1):
            raise InvalidParameterError(f"decimation must be None or an int >= 1, got {self.decimation!r}")
        if int(self.filter_order) != self.filter_order or not 1 <= self.filter_order <= 8:
            raise InvalidParameterError(f"filter_order must be an int in [1, 8], got {self.filter_order!r}")
        if int(self.n_blocks) != self.n_blocks or self.n_blocks < 1:
            raise InvalidParameterError(f"n_blocks must be an int >= 1, got {self.n_blocks!r}")
        if not (math.isfinite(self.torque_delay_s) and self.torque_delay_s >= 0):
            raise InvalidParameterError(f"torque_delay_s must be finite and >= 0, got {self.torque_delay_s!r}")
        if not (math.isfinite(self.crossing_guard_periods) and self.crossing_guard_periods >= 0):
            raise InvalidParameterError(
                f"crossing_guard_periods must be finite and >= 0, got {self.crossing_guard_periods!r}"
            )
        if not self.condition_threshold > 1:
            raise InvalidParameterError(f"condition_threshold must be > 1, got {self.condition_threshold!r}")

    @property
    def parameter_names(self) -> tuple[str, ...]:
        if self.asymmetric:
            names = ["inertia", "viscous_positive", "viscous_negative", "coulomb_positive", "coulomb_negative"]
        else:
            names = ["inertia", "viscous", "coulomb"]
        if self.stribeck:
            names.append("static")
        if not self.asymmetric:
            names.append("offset")
        return tuple(names)

    # -- pipeline --------------------------------------------------------------------------
    def _prepare(
        self, t_s: ArrayLike, position: ArrayLike, torque: ArrayLike, cutoff: tuple | None = None
    ) -> _Prepared:
        from scipy.signal import butter, filtfilt

        t, q, tau = _validate_log(t_s, position, torque)
        dt = float(np.median(np.diff(t)))
        fs = 1.0 / dt
        auto_fc, auto_dyn, auto_noise, floor_psd = _spectral_bands(t, q)
        if cutoff is not None:
            fc, dyn, noise = cutoff
        elif self.cutoff_hz is not None:
            fc, dyn, noise = float(self.cutoff_hz), float("nan"), float("nan")
        else:
            fc, dyn, noise = auto_fc, auto_dyn, auto_noise
        # Velocity noise after the filter, from the white position floor P_n (one-sided PSD):
        # σ_v² ≈ ∫₀^fc P_n·(2πf)² df = P_n·(2π)²·fc³/3.
        velocity_noise = math.sqrt(max(floor_psd, 0.0) * (2 * math.pi) ** 2 * fc**3 / 3.0)
        if not fc < 0.5 * fs:
            raise InvalidParameterError(f"cutoff_hz = {fc} must be below the Nyquist frequency {0.5 * fs} Hz")
        b, a = butter(int(self.filter_order), fc / (0.5 * fs))
        padlen = min(q.size - 1, 3 * int(math.ceil(fs / fc)))

        def zero_phase(x: np.ndarray) -> np.ndarray:
            return filtfilt(b, a, x, padlen=padlen, padtype="odd")

        q_f = zero_phase(q)
        qd = np.gradient(q_f, dt)
        qdd = np.gradient(qd, dt)
        sign_f = zero_phase(np.sign(qd))
        # Samples within `guard` of a velocity reversal: the filtered torque there carries the
        # unmodelled sticking/pre-sliding friction of the reversal (filter support ≈ 1/cutoff).
        guard = int(round(self.crossing_guard_periods * fs / fc))
        flips = np.zeros(q.size)
        flips[1:] = np.sign(qd[1:]) != np.sign(qd[:-1])
        if guard > 0:
            near = np.convolve(flips, np.ones(2 * guard + 1), mode="same") > 0
        else:
            near = np.zeros(q.size, dtype=bool)
        tau_f = zero_phase(tau)
        if self.torque_delay_s > 0:
            # sample k acts at t_k + d: the torque acting at t is τ_f evaluated at t − d.
            tau_f = np.interp(t - self.torque_delay_s, t, tau_f)
        nd = int(self.decimation) if self.decimation is not None else max(1, int(fs / (5.0 * fc)))
        # Leave out the filter's edge transients (one cut-off period at each end), then decimate.
        edge = min(int(math.ceil(fs / fc)) + 2, q.size // 4)
        sl = slice(edge, q.size - edge, nd)
        n_rows = len(range(*sl.indices(q.size)))
        block = np.minimum((np.arange(n_rows) * int(self.n_blocks)) // max(n_rows, 1), int(self.n_blocks) - 1)
        return _Prepared(
            tau=tau_f[sl],
            t_s=t[sl],
            qd=qd[sl],
            qdd=qdd[sl],
            sign_filtered=sign_f[sl],
            block=block,
            near_crossing=near[sl],
            n_samples=q.size,
            cutoff_hz=fc,
            dyn_hz=dyn,
            noise_hz=noise,
            decimation=nd,
            velocity_noise=velocity_noise,
        )

    def _regressor(self, prep: _Prepared, v_s: float | None) -> np.ndarray:
        qd, qdd, sgn = prep.qd, prep.qdd, prep.sign_filtered
        cols = [qdd]
        if self.asymmetric:
            pos, neg = (qd > 0).astype(float), (qd < 0).astype(float)
            cols += [qd * pos, qd * neg]
            # Filtered one-sided indicators: (1 ± filtered sign)/2, exact away from zero crossings.
            ind_pos, ind_neg = 0.5 * (1 + sgn), 0.5 * (1 - sgn)
            if v_s is None:
                cols += [ind_pos, -ind_neg]
            else:
                g = 1.0 - np.exp(-((qd / v_s) ** 2))
                cols += [ind_pos * g, -ind_neg * g]
        else:
            cols.append(qd)
            if v_s is None:
                cols.append(sgn)
            else:
                g = np.exp(-((qd / v_s) ** 2))
                cols.append(sgn * (1.0 - g))
        if v_s is not None:
            g = np.exp(-((qd / v_s) ** 2))
            cols.append(sgn * g)
        if not self.asymmetric:
            cols.append(np.ones_like(qd))
        return np.column_stack(cols)

    @staticmethod
    def _solve(phi: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        phi_w, y_w = phi * w[:, None], y * w
        theta, *_ = np.linalg.lstsq(phi_w, y_w, rcond=None)
        resid = y_w - phi_w @ theta
        dof = max(phi.shape[0] - phi.shape[1], _T_CRITICAL_MIN_DOF)
        sigma2 = float(resid @ resid) / dof
        cov = sigma2 * np.linalg.pinv(phi_w.T @ phi_w)
        return theta, cov, sigma2

    def _fixed_offset(self) -> float | None:
        return None if self.offset is None else float(self.offset)

    def _fit_linear(self, prep: _Prepared, rows: np.ndarray, v_s: float | None):
        phi = self._regressor(prep, v_s)[rows]
        y = prep.tau[rows]
        off = self._fixed_offset()
        if off is not None:
            y = y - off
            if not self.asymmetric:
                phi = phi[:, :-1]  # the offset column leaves the regressor
        ones = np.ones(y.size)
        theta_ols, cov, _ = self._solve(phi, y, ones)
        ols_rel = float(np.linalg.norm(y - phi @ theta_ols) / np.linalg.norm(y))
        theta = theta_ols
        w = ones
        if self.method == "wls":
            resid = y - phi @ theta_ols
            blocks = prep.block[rows]
            w = np.ones(y.size)
            for k in np.unique(blocks):
                m = blocks == k
                sd = float(np.std(resid[m])) if m.sum() > 1 else 0.0
                w[m] = 1.0 / sd if sd > 0 else 1.0
            w = w / np.mean(w)
            theta, cov, _ = self._solve(phi, y, w)
        rel = float(np.linalg.norm(y - phi @ theta) / np.linalg.norm(y))
        return theta, cov, rel, ols_rel, phi, w

    def fit(self, t_s: ArrayLike, position: ArrayLike, torque: ArrayLike) -> InverseDynamicsIdentifier:
        """Identify the parameters from one log.

        Parameters
        ----------
        t_s : array_like, shape (n_samples,)
            Uniform sample times, s.
        position : array_like, shape (n_samples,)
            Measured position q (rad or m), e.g. from :func:`ident.encoder.counts_to_angle_rad`.
        torque : array_like, shape (n_samples,)
            Applied torque or force τ (N·m or N).

        Returns
        -------
        self

        Raises
        ------
        InvalidParameterError
            Bad shapes, NaN, non-monotonic or uneven time, bad hyperparameters.
        IdentificationError
            Too short, or too few samples above the velocity threshold.

        Warns
        -----
        IllConditionedWarning
            The excitation does not separate some parameters (named in the message).
        """
        from scipy.optimize import minimize_scalar
        from scipy.stats import t as student_t

        self._check_params()
        prep = self._prepare(t_s, position, torque)
        abs_qd = np.abs(prep.qd)
        threshold = (
            float(self.velocity_threshold)
            if self.velocity_threshold is not None
            else max(0.05 * float(np.percentile(abs_qd, 95)), 3.0 * prep.velocity_noise)
        )
        names = self.parameter_names
        rows = (abs_qd > threshold) & ~prep.near_crossing
        if self.asymmetric:
            enough = min(int((prep.qd[rows] > 0).sum()), int((prep.qd[rows] < 0).sum())) >= 2 * len(names)
        else:
            enough = int(rows.sum()) >= 4 * len(names)
        if threshold <= 0 or not enough:
            raise IdentificationError(
                f"only {int(rows.sum())} of {rows.size} regression rows have |velocity| > "
                f"{threshold:.3g} (velocity_threshold); the log has too little motion"
                + (" in both directions" if self.asymmetric else "")
                + f" to identify {len(names)} parameters"
            )
        v_s: float | None = None
        if self.stribeck:
            if self.stribeck_velocity is not None:
                v_s = float(self.stribeck_velocity)
            else:
                hi = float(np.percentile(abs_qd[rows], 90))
                lo = threshold

                def cost(log_v: float) -> float:
                    return self._fit_linear(prep, rows, math.exp(log_v))[2]

                grid = np.linspace(math.log(lo), math.log(hi), 25)
                costs = [cost(g) for g in grid]
                k = int(np.argmin(costs))
                a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
                res = minimize_scalar(cost, bounds=(a, b), method="bounded", options={"xatol": 1e-4})
                v_s = math.exp(float(res.x)) if res.fun <= costs[k] else math.exp(float(grid[k]))
        theta, cov, rel, ols_rel, phi, _w = self._fit_linear(prep, rows, v_s)
        off = self._fixed_offset()
        fit_names = names[:-1] if (off is not None and not self.asymmetric) else names
        # Column-normalised condition number and the direction the data cannot see.
        norms = np.linalg.norm(phi, axis=0)
        norms[norms == 0] = 1.0
        _, s, vt = np.linalg.svd(phi / norms, full_matrices=False)
        cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        with np.errstate(divide="ignore", invalid="ignore"):
            rel_std = np.where(theta != 0, std / np.abs(theta), np.inf)
        if cond > self.condition_threshold:
            v = np.abs(vt[-1])
            order = np.argsort(v)[::-1]
            weak = [fit_names[i] for i in order if v[i] >= 0.3] or [fit_names[order[0]]]
            warnings.warn(
                f"IDIM regressor is ill-conditioned (condition number {cond:.3g} > "
                f"{self.condition_threshold:g}): the excitation is poor and "
                f"{', '.join(repr(n) for n in weak)} cannot be identified reliably from this log",
                IllConditionedWarning,
                stacklevel=2,
            )
        else:
            # Physical parameters (not the offset, which may well be 0) whose relative standard
            # deviation exceeds the threshold: the data barely see them.
            weak = [
                f"{n!r} (relative std {100 * rel_std[i]:.0f}%)"
                for i, n in enumerate(fit_names)
                if n != "offset" and rel_std[i] > self.relative_std_threshold
            ]
            if weak:
                warnings.warn(
                    f"IDIM excitation is poor: {', '.join(weak)} cannot be identified reliably from "
                    f"this log (relative standard deviation above {100 * self.relative_std_threshold:g}%; "
                    f"condition number {cond:.3g})",
                    IllConditionedWarning,
                    stacklevel=2,
                )
        dof = max(phi.shape[0] - phi.shape[1], _T_CRITICAL_MIN_DOF)
        tq = float(student_t.ppf(0.975, dof))
        if off is not None and not self.asymmetric:
            # the fixed offset rejoins the parameter vector with zero variance
            theta = np.append(theta, off)
            std = np.append(std, 0.0)
            cov = np.pad(cov, ((0, 1), (0, 1)))
        values = theta.copy()
        self.result_ = IDIMResult(
            parameter_names=names,
            values=tuple(float(x) for x in values),
            std=tuple(float(x) for x in std),
            ci95=tuple((float(x - tq * s_), float(x + tq * s_)) for x, s_ in zip(values, std, strict=True)),
            covariance=tuple(tuple(float(c) for c in row) for row in cov),
            relative_error=rel,
            ols_relative_error=ols_rel,
            condition_number=cond,
            cutoff_hz=prep.cutoff_hz,
            dynamics_bandwidth_hz=prep.dyn_hz,
            noise_corner_hz=prep.noise_hz,
            decimation=prep.decimation,
            velocity_threshold=threshold,
            n_samples=prep.n_samples,
            n_used=int(rows.sum()),
            axis=self.axis,
            stribeck_velocity=v_s,
            torque_delay_s=float(self.torque_delay_s),
            method=self.method,
            offset_fixed=off is not None,
        )
        self.theta_ = values
        self._cutoff = (prep.cutoff_hz, prep.dyn_hz, prep.noise_hz)
        return self

    def _check_fitted(self) -> IDIMResult:
        result = getattr(self, "result_", None)
        if result is None:
            raise NotFittedError("InverseDynamicsIdentifier is not fitted yet: call fit(t_s, position, torque)")
        return result

    def _prepared_rows(self, t_s, position, torque):
        result = self._check_fitted()
        prep = self._prepare(t_s, position, torque, cutoff=self._cutoff)
        rows = (np.abs(prep.qd) > result.velocity_threshold) & ~prep.near_crossing
        if rows.sum() < 1:
            raise IdentificationError(
                f"no sample of the log has |velocity| > {result.velocity_threshold:.3g} (velocity_threshold)"
            )
        phi = self._regressor(prep, result.stribeck_velocity)
        return prep, rows, phi

    def predict(self, t_s: ArrayLike, position: ArrayLike) -> np.ndarray:
        """Predicted torque τ̂ = Φ(q)·θ at every input sample (position filtered as in ``fit``).

        Returns
        -------
        numpy.ndarray, shape (n_samples,)
            Torque/force in the unit of the fitted torque.
        """
        from scipy.signal import butter, filtfilt

        result = self._check_fitted()
        t, q = _validate_log(t_s, position, None)
        dt = float(np.median(np.diff(t)))
        fs = 1.0 / dt
        b, a = butter(int(self.filter_order), result.cutoff_hz / (0.5 * fs))
        padlen = min(q.size - 1, 3 * int(math.ceil(fs / result.cutoff_hz)))
        q_f = filtfilt(b, a, q, padlen=padlen, padtype="odd")
        qd = np.gradient(q_f, dt)
        qdd = np.gradient(qd, dt)
        sgn = np.sign(qd)
        prep = _Prepared(
            tau=np.zeros_like(qd),
            qd=qd,
            qdd=qdd,
            sign_filtered=sgn,
            block=np.zeros(qd.size, dtype=int),
            near_crossing=np.zeros(qd.size, dtype=bool),
            n_samples=q.size,
            cutoff_hz=result.cutoff_hz,
            dyn_hz=result.dynamics_bandwidth_hz,
            noise_hz=result.noise_corner_hz,
            decimation=1,
        )
        return self._regressor(prep, result.stribeck_velocity) @ self.theta_ + self._asymmetric_offset()

    def _asymmetric_offset(self) -> float:
        """A fixed offset of the asymmetric model (not in θ: it was subtracted from the torque)."""
        return float(self.offset) if (self.offset is not None and self.asymmetric) else 0.0

    def relative_error(self, t_s: ArrayLike, position: ArrayLike, torque: ArrayLike) -> float:
        """‖τ − Φθ‖/‖τ‖ on another log, prepared exactly like the fit data (cross-validation)."""
        prep, rows, phi = self._prepared_rows(t_s, position, torque)
        y = prep.tau[rows]
        return float(np.linalg.norm(y - phi[rows] @ self.theta_ - self._asymmetric_offset()) / np.linalg.norm(y))

    def validate(self, t_s: ArrayLike, position: ArrayLike, torque: ArrayLike) -> IDIMResult:
        """Cross-validate on a second log; returns (and stores) the result with
        ``validation_relative_error`` set."""
        import dataclasses

        err = self.relative_error(t_s, position, torque)
        self.result_ = dataclasses.replace(self._check_fitted(), validation_relative_error=err)
        return self.result_

    def filtered_signals(self, t_s: ArrayLike, position: ArrayLike, torque: ArrayLike):
        """The regression data of a log, prepared as in ``fit`` (for figures and diagnostics).

        Returns
        -------
        pandas.DataFrame
            One row per decimated sample: ``t_s``, ``velocity``, ``acceleration`` (filtered
            derivatives, position unit/s and /s²), ``torque_filtered``, ``torque_predicted``
            (Φθ), ``friction_measured`` (τ_f − J·q̈ − τ_off: what the friction model must explain),
            ``used`` (row entered the fit: above the velocity threshold, away from reversals).
        """
        import pandas as pd

        result = self._check_fitted()
        prep, rows, phi = self._prepared_rows(t_s, position, torque)
        names = result.parameter_names
        theta = dict(zip(names, self.theta_, strict=True))
        friction = prep.tau - theta["inertia"] * prep.qdd - theta.get("offset", self._asymmetric_offset())
        return pd.DataFrame(
            {
                "t_s": prep.t_s,
                "velocity": prep.qd,
                "acceleration": prep.qdd,
                "torque_filtered": prep.tau,
                "torque_predicted": phi @ self.theta_ + self._asymmetric_offset(),
                "friction_measured": friction,
                "used": rows,
            }
        )

    def score(self, t_s: ArrayLike, position: ArrayLike, torque: ArrayLike) -> float:
        """1 − relative error on the given log (higher is better, 1 is a perfect fit)."""
        return 1.0 - self.relative_error(t_s, position, torque)

    def get_params(self) -> dict[str, Any]:
        keys = (
            "asymmetric stribeck cutoff_hz filter_order decimation velocity_threshold n_blocks method offset "
            "condition_threshold relative_std_threshold torque_delay_s stribeck_velocity crossing_guard_periods axis"
        ).split()
        return {k: getattr(self, k) for k in keys}
