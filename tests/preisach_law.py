"""An independent Preisach hysteresis law for the tests (not the package's model).

Continuous Preisach model (Mayergoyz 1991, ch. 1) with relays 0/1 and a bivariate Gaussian
density in the centre/half-width coordinates c = (α + β)/2, r = (α - β)/2:

    ν(c, r) dc dr = exp(-(r - R0)² / (2 SR²)) · N(c; C0 + RHO·r, SC) dc dr,   r >= 0,

so the loop width and position change along the input (non-uniform density, correlated: wider
relays sit higher), something a classical PI model (density a function of r only) cannot
represent. The output is evaluated exactly through the Everett function and the memory of
alternating dominant extrema with wiping-out (Mayergoyz's formula):

    y = Σ_{k odd} E(x_k, x_{k-1}) - Σ_{k even >= 2} E(x_{k-1}, x_k),
    E(α, β) = ∫_0^{(α-β)/2} p(r) [Q_r(α - r) - Q_r(β + r)] dr,

with Q_r the normal cdf in c (closed form, erf) and the r-integral by 96-point Gauss-Legendre.
The state starts with every relay down (negative saturation). A test checked this law against
a brute-force grid of 700 x 700 relays: they agree to the grid's first-order error.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_X, _W = np.polynomial.legendre.leggauss(96)
GL_X = 0.5 * (_X + 1.0)
GL_W = 0.5 * _W

#: density parameters, volts (the input is a 0..100 V drive, the output a displacement in um)
C0, SC, RHO, R0, SR = 42.0, 15.0, 0.8, 5.0, 4.0


@njit(cache=True)
def everett(alpha, beta):
    """Mass of the relays with β <= b <= a <= α (um)."""
    if alpha <= beta:
        return 0.0
    R = 0.5 * (alpha - beta)
    Rc = min(R, R0 + 8.0 * SR)
    s = 0.0
    for k in range(GL_X.size):
        r = Rc * GL_X[k]
        p = math.exp(-0.5 * ((r - R0) / SR) ** 2)
        mu = C0 + RHO * r
        hi = 0.5 * (1.0 + math.erf((alpha - r - mu) / (SC * math.sqrt(2.0))))
        lo = 0.5 * (1.0 + math.erf((beta + r - mu) / (SC * math.sqrt(2.0))))
        s += GL_W[k] * p * (hi - lo)
    return Rc * s


@njit(cache=True)
def preisach_hysteresis(u_V):
    """Hysteretic part of the law for an input sequence (all relays down before it)."""
    L = np.empty(u_V.size + 2)
    L[0] = -1e9
    n = 1
    y = np.empty(u_V.size)
    for t in range(u_V.size):
        x = u_V[t]
        if n == 1:
            L[1] = x
            n = 2
        elif x != L[n - 1]:
            rising_last = L[n - 1] > L[n - 2]
            if (x > L[n - 1]) == rising_last:
                L[n - 1] = x
            else:
                L[n] = x
                n += 1
            while n >= 4:  # wiping-out: an excursion past an older extremum erases the loop
                rising = L[n - 1] > L[n - 2]
                if (rising and L[n - 1] >= L[n - 3]) or ((not rising) and L[n - 1] <= L[n - 3]):
                    L[n - 3] = L[n - 1]
                    n -= 2
                else:
                    break
        s = 0.0
        for k in range(1, n):
            if k % 2 == 1:
                s += everett(L[k], L[k - 1])
            else:
                s -= everett(L[k - 1], L[k])
        y[t] = s
    return y


def displacement_um(drive_V: np.ndarray) -> np.ndarray:
    """The whole law: a reversible nonlinear part plus the Preisach hysteresis (um)."""
    u = np.asarray(drive_V, dtype=float)
    return 0.08 * u + 3.0 * np.tanh((u - 50.0) / 40.0) + preisach_hysteresis(u)


def brute_force_relays(drive_V: np.ndarray, n: int = 300) -> np.ndarray:
    """The same hysteresis from an n x n grid of relays (slow; first-order accurate in 1/n)."""
    a = np.linspace(-60.0, 160.0, n)
    da = a[1] - a[0]
    A, B = np.meshgrid(a, a, indexing="ij")
    C, Rr = 0.5 * (A + B), 0.5 * (A - B)
    nu = np.exp(-0.5 * ((Rr - R0) / SR) ** 2) * np.exp(-0.5 * ((C - C0 - RHO * Rr) / SC) ** 2) / (SC * math.sqrt(2 * math.pi))
    mass = (np.where(A >= B, nu / 2.0, 0.0) * da * da).ravel()  # da db = 2 dc dr
    Af, Bf = A.ravel(), B.ravel()
    state = np.zeros_like(mass)
    out = np.empty(len(drive_V))
    for t, x in enumerate(drive_V):
        state[Af <= x] = 1.0
        state[Bf >= x] = 0.0
        out[t] = state @ mass
    return out
