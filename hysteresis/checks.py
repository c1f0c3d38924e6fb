"""Detection of data that a rate-independent, monotone hysteresis model cannot represent.

A PI-type model (classical or modified, with the constraints of this package) has three
properties that data must share for a fit to mean anything:

1. along any stretch where the input only rises (falls), the output only rises (falls): every
   branch is monotone (Brokate & Sprekels 1996, sec. 2.3, the PI operator is monotone for
   non-negative weights). A non-monotone loading curve or a *butterfly* loop (piezo strain
   against field) breaks it;
2. the falling branch lies above the rising one (the play operator's loops are traversed
   counter-clockwise in the (u, y) plane); an inverted loop means the output leads the input;
3. the output depends on the input path, not its speed: if a term proportional to the input
   rate, fitted jointly with a PI model, explains much of what the PI model alone cannot, the
   data are rate dependent (a lag, a viscous term) and need a dynamic model.

:func:`check_representable` tests all three and returns a report; the estimators call it in
``fit`` and, depending on their ``check`` setting, raise :class:`UnrepresentableDataError`,
warn with :class:`HysteresisDataWarning` or ignore.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from dhcvt.hysteresis.errors import InvalidParameterError, UnrepresentableDataError
from dhcvt.hysteresis.play import _as_signal

__all__ = ["Finding", "RepresentabilityReport", "check_representable", "HysteresisDataWarning"]


class HysteresisDataWarning(UserWarning):
    """The data show a feature a rate-independent monotone model cannot represent."""


@dataclass(frozen=True)
class Finding:
    """One problem found in the data.

    Attributes
    ----------
    code : str
        ``"decreasing"``, ``"non-monotone-branch"``, ``"inverted-loop"``,
        ``"crossing-loops"`` or ``"rate-dependent"``.
    severity : str
        ``"error"`` (no monotone rate-independent model can fit) or ``"warning"``.
    message : str
        What was found, with numbers and where.
    """

    code: str
    severity: str
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {"code": self.code, "severity": self.severity, "message": self.message}


@dataclass(frozen=True)
class RepresentabilityReport:
    """Result of :func:`check_representable`.

    Attributes
    ----------
    findings : tuple of Finding
        Empty when nothing was found.
    noise_level : float
        Robust estimate of the output noise standard deviation, output units.
    output_span : float
        Output units.
    """

    findings: tuple[Finding, ...]
    noise_level: float
    output_span: float

    @property
    def ok(self) -> bool:
        """True when there are no findings at all."""
        return not self.findings

    @property
    def errors(self) -> tuple[Finding, ...]:
        return tuple(f for f in self.findings if f.severity == "error")

    def enforce(self, policy: str) -> None:
        """Act on the findings: ``"raise"`` raises on errors and warns on warnings,
        ``"warn"`` warns on everything, ``"ignore"`` does nothing."""
        if policy not in ("raise", "warn", "ignore"):
            raise InvalidParameterError(f"check: expected 'raise', 'warn' or 'ignore', got {policy!r}")
        if policy == "ignore":
            return
        errs = self.errors
        if policy == "raise" and errs:
            raise UnrepresentableDataError(
                "data not representable by a rate-independent monotone hysteresis model: "
                + "; ".join(f"[{f.code}] {f.message}" for f in errs)
                + " (pass check='warn' to fit anyway)"
            )
        for f in self.findings:
            if policy == "warn" or f.severity == "warning":
                warnings.warn(f"[{f.code}] {f.message}", HysteresisDataWarning, stacklevel=4)


def _noise_level(y: np.ndarray) -> float:
    """Noise std from the median absolute second difference (robust to slow signals)."""
    if y.size < 5:
        return 0.0
    d2 = np.diff(y, 2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))


def _runs(u: np.ndarray) -> list[tuple[int, int, int]]:
    """Maximal monotone input runs as (start, stop_inclusive, direction ±1); samples where
    the input does not move continue the current run."""
    du = np.sign(np.diff(u))
    moving = np.flatnonzero(du != 0)
    if moving.size == 0:
        return []
    d = du[moving]
    change = np.flatnonzero(d[1:] != d[:-1]) + 1  # indices into moving where direction flips
    starts = np.concatenate([[0], moving[change]])
    stops = np.concatenate([moving[change], [u.size - 1]])
    dirs = np.concatenate([[d[0]], d[change]]).astype(int)
    return list(zip(starts.tolist(), stops.tolist(), dirs.tolist(), strict=True))


def _rate_gain(u: np.ndarray, y: np.ndarray, rate: np.ndarray, n_operators: int = 12) -> tuple[float, float]:
    """Fraction of a classical PI fit's squared error that a joint fit with an extra
    ``beta * rate`` regressor removes, and the RMS of that rate term (least squares on the
    normal equations, chunked; weights unconstrained: this is a diagnostic, not a model)."""
    from dhcvt.hysteresis import play as _k
    from dhcvt.hysteresis.parameters import PIParameters

    centre = 0.5 * (float(u.max()) + float(u.min()))
    half = 0.5 * float(np.ptp(u))
    x = (u - centre) / half
    r_s = rate / (float(np.std(rate)) or 1.0)
    yn = (y - y.mean()) / (float(y.std()) or 1.0)
    thresholds = np.concatenate([[0.0], (np.arange(1, n_operators) - 0.5) / (n_operators - 1)])
    P = PIParameters(tuple(thresholds), tuple(np.ones(n_operators))).channels()
    z = np.full(n_operators, x[0])
    m = n_operators + 2
    G = np.zeros((m, m))
    b = np.zeros(m)
    yy = 0.0
    for start in range(0, x.size, 32768):
        sl = slice(start, start + 32768)
        F = _k._channel_matrix(x[sl], P, z)
        A = np.column_stack([F, np.ones(F.shape[0]), r_s[sl]])
        G += A.T @ A
        b += A.T @ yn[sl]
        yy += float(yn[sl] @ yn[sl])
    G[np.diag_indices_from(G)] += 1e-10 * float(np.mean(np.diag(G)))

    def sse(idx: np.ndarray) -> tuple[float, np.ndarray]:
        Gi = G[np.ix_(idx, idx)]
        theta = np.linalg.solve(Gi, b[idx])
        return max(yy - float(theta @ b[idx]), 0.0), theta

    sse_pi, _ = sse(np.arange(m - 1))
    sse_joint, theta = sse(np.arange(m))
    gain = 1.0 - sse_joint / sse_pi if sse_pi > 0 else 0.0
    rms = abs(float(theta[-1])) * float(np.std(y))  # r_s has unit std; back to output units
    return gain, rms


def check_representable(
    u: np.ndarray,
    y: np.ndarray,
    *,
    t_s: np.ndarray | None = None,
    branch_tolerance: float = 0.02,
    rate_r2_threshold: float = 0.3,
    rate_rms_threshold: float = 0.02,
) -> RepresentabilityReport:
    """Look for what no rate-independent monotone (increasing) hysteresis model can fit.

    Parameters
    ----------
    u, y : array_like, shape (n_samples,)
        Input and output.
    t_s : array_like, shape (n_samples,), optional
        Sample times, s (strictly increasing). Without it the samples are taken as equally
        spaced, so the input rate is the input change per sample.
    branch_tolerance : float
        A branch counts as non-monotone when the output moves against the input by more than
        ``max(branch_tolerance * span, 6 * noise)``; loop orientation uses the same margin.
    rate_r2_threshold, rate_rms_threshold : float
        Rate dependence is reported when adding a term proportional to the input rate to a
        classical PI fit (jointly fitted) removes more than ``rate_r2_threshold`` of its
        squared error *and* that term has an RMS above ``rate_rms_threshold * span``.

    Returns
    -------
    RepresentabilityReport

    Examples
    --------
    >>> u = np.concatenate([np.linspace(0, 1, 50), np.linspace(1, 0, 50)])
    >>> check_representable(u, u + 0.3 * np.sin(4 * np.pi * u)).errors[0].code
    'non-monotone-branch'
    """
    u_arr = _as_signal(u, "u")
    y_arr = _as_signal(y, "y")
    if u_arr.shape != y_arr.shape:
        raise InvalidParameterError(f"u and y: expected equal lengths, got {u_arr.size} and {y_arr.size}")
    span = float(np.ptp(y_arr)) if y_arr.size else 0.0
    noise = _noise_level(y_arr)
    findings: list[Finding] = []
    if u_arr.size < 3 or np.ptp(u_arr) == 0 or span == 0:
        return RepresentabilityReport((), noise, span)
    margin = max(branch_tolerance * span, 6.0 * noise)

    # 0. overall direction
    du_c = u_arr - u_arr.mean()
    slope = float(du_c @ (y_arr - y_arr.mean()) / (du_c @ du_c))
    if slope <= 0:
        findings.append(
            Finding(
                "decreasing",
                "error",
                f"output decreases with input overall (least-squares slope {slope:.6g} output units per input unit); "
                "the models are increasing: negate the output or the input",
            )
        )

    # 1. monotone branches
    worst = (0.0, -1, 0)
    runs = _runs(u_arr)
    if runs:
        # running extreme along each run, vectorised: cumulative max of direction * y, reset per
        # run (a reversal sample starts the next run)
        starts = np.array([r[0] for r in runs])
        dirs = np.array([r[2] for r in runs], dtype=float)
        seg_id = np.searchsorted(starts, np.arange(u_arr.size), side="right") - 1
        seg_id = np.maximum(seg_id, 0)
        direction_of = dirs[seg_id]
        signed = y_arr * direction_of
        big = (np.abs(signed).max() + 1.0) * 4.0
        shifted = signed + seg_id * big
        against = np.maximum.accumulate(shifted) - shifted
        k = int(np.argmax(against))
        worst = (float(against[k]), k, int(direction_of[k]))
    if worst[0] > margin:
        k = worst[1]
        findings.append(
            Finding(
                "non-monotone-branch",
                "error",
                f"output moves against the input by {worst[0]:.6g} ({100 * worst[0] / span:.3g}% of span) while the "
                f"input {'rises' if worst[2] > 0 else 'falls'} (sample {k}, input {u_arr[k]:.6g}); a monotone model "
                "cannot follow a non-monotone loading curve or butterfly loop",
            )
        )

    # 2. loop orientation: falling branch above rising branch
    du = np.diff(u_arr)
    direction = np.concatenate([[0.0], np.sign(du)])
    # per input bin, the gap between branches at equal input: y = a + b (u - c_bin) + gap * [falling]
    n_bins = 20
    edges = np.linspace(u_arr.min(), u_arr.max(), n_bins + 1)
    idx = np.clip(np.searchsorted(edges, u_arr, side="right") - 1, 0, n_bins - 1)
    moving = direction != 0
    ib = idx[moving]
    x = u_arr[moving] - 0.5 * (edges[ib] + edges[ib + 1])
    d = (direction[moving] < 0).astype(float)
    yy = y_arr[moving]

    def bsum(v: np.ndarray) -> np.ndarray:
        return np.bincount(ib, weights=v, minlength=n_bins)

    n_b, sx, sxx, sd, sxd = bsum(np.ones_like(x)), bsum(x), bsum(x * x), bsum(d), bsum(x * d)
    sy, sxy, sdy = bsum(yy), bsum(x * yy), bsum(d * yy)
    gaps = []
    for k in range(n_bins):
        if sd[k] >= 3 and n_b[k] - sd[k] >= 3:
            A = np.array([[n_b[k], sx[k], sd[k]], [sx[k], sxx[k], sxd[k]], [sd[k], sxd[k], sd[k]]])
            rhs = np.array([sy[k], sxy[k], sdy[k]])
            try:
                gaps.append(float(np.linalg.solve(A, rhs)[2]))
            except np.linalg.LinAlgError:
                continue
    gaps_arr = np.array(gaps)
    if gaps_arr.size >= 3:
        n_neg = int(np.sum(gaps_arr < -margin))
        n_pos = int(np.sum(gaps_arr > margin))
        if n_neg and n_pos:
            findings.append(
                Finding(
                    "crossing-loops",
                    "error",
                    f"rising and falling branches cross: falling above rising in {n_pos} and below in {n_neg} of "
                    f"{gaps_arr.size} input bins (butterfly-shaped loop)",
                )
            )
        elif n_neg and n_neg >= max(1, gaps_arr.size // 4):
            findings.append(
                Finding(
                    "inverted-loop",
                    "error",
                    f"falling branch lies below the rising branch by up to {-gaps_arr.min():.6g} in {n_neg} of "
                    f"{gaps_arr.size} input bins (loop traversed clockwise: the output leads the input)",
                )
            )

    # 3. rate dependence
    if u_arr.size >= 50:
        if t_s is None:
            dt = np.ones(u_arr.size - 1)
        else:
            t = _as_signal(t_s, "t_s")
            if t.shape != u_arr.shape:
                raise InvalidParameterError(f"t_s: expected {u_arr.size} samples, got {t.size}")
            dt = np.diff(t)
            if np.any(dt <= 0):
                raise InvalidParameterError("t_s: expected strictly increasing sample times")
        rate = np.concatenate([[0.0], du / dt])
        if np.ptp(np.abs(rate)) > 0:
            gain, rms = _rate_gain(u_arr, y_arr, rate)
            if gain > rate_r2_threshold and rms > rate_rms_threshold * span:
                findings.append(
                    Finding(
                        "rate-dependent",
                        "warning",
                        f"adding a term proportional to the input rate to a rate-independent PI fit removes "
                        f"{100 * gain:.3g}% of its squared error (rate term RMS {rms:.6g} = {100 * rms / span:.3g}% of span): "
                        "the data look rate dependent",
                    )
                )
    return RepresentabilityReport(tuple(findings), noise, span)
