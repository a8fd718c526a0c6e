"""Willett's capillary law (Willett, Adams, Johnson and Seville 2000, Langmuir 16, 9396), in
the closed form YADE's ViscElCapMat applies as `Willett_analytic`: another capillary law beside
the paper's exponential one, chosen per run (`capillary = "willett"`).

A bridge of volume V between grains of radii Ri, Rj (Ri alone at a wall) has
  R = 2 Ri Rj / (Ri + Rj), S = (delta / 2) / sqrt(V / R)       (the scaled half-gap)
  f_c = -xi R / (1 + 2.1 S + 10 S^2)  for 0 < delta <= d_rupt,  -xi R in contact,
with xi = 2 pi gamma_s cos(theta), and it ruptures beyond Willett's eq. 15,
  d_rupt = (1 + theta/2) (V*^(1/3) + 0.1 V*^(2/3)) R,  V* = V / R^3,
written here as d0 + c2 / R with d0 = (1 + theta/2) V^(1/3), c2 = 0.1 (1 + theta/2) V^(2/3)
(the same length; R varies per pair, V^(1/3) is the run's). Unlike the exponential law the reach
shrinks as R grows, so the neighbour list's reach is that of the smallest grain.

The bridge's R is the pair's lubrication radius too (the bridge table keeps one R).
YADE applies no capillary force in contact; this law, like the paper's, applies -xi R there so
that the force is continuous at delta = 0 (a like-for-like check compares delta > 0 only).
The table's lambda column holds the gap unit 2 sqrt(V / R), so that S = delta / lambda.
"""
from __future__ import annotations

import math

import numpy as np

from .parameter import Parameter

NAME = "willett"
LAWS = ("exponential", "willett")
PARAMETERS = (
    Parameter("capillary", "liquid", "-", None, None,
              "capillary law: 'exponential' (the paper's, SPEC) or 'willett' (Willett et al. "
              "2000, YADE's Willett_analytic)", choices=LAWS),
)


def needed(params):
    liq = params.liquid
    return liq.capillary == "willett" and not liq.is_dry


# ------------------------------------------------------------- a new bridge's constants
def bridge(Ri, Rj, wall, V_b):
    """(R, lambda) of one new bridge; wall: Rj is not used."""
    R = Ri if wall else 2.0 * Ri * Rj / (Ri + Rj)
    return R, 2.0 * math.sqrt(V_b / R)


def bridge_array(Ri, Rj, V_b):
    """`bridge` over bridges (Rj = inf at a wall), the same operations."""
    Ri = np.asarray(Ri, dtype=float)
    Rj = np.asarray(Rj, dtype=float)
    wall = np.isinf(Rj)
    Rj_ = np.where(wall, 1.0, Rj)
    R = np.where(wall, Ri, 2.0 * Ri * Rj_ / (Ri + Rj_))
    return R, 2.0 * np.sqrt(np.asarray(V_b, dtype=float) / R)


def reach_constants(cbrt_V, theta):
    """(d0, c2) of d_rupt = d0 + c2 / R, from V^(1/3) (portable_math.cbrt)."""
    a = 1.0 + 0.5 * theta
    return a * cbrt_V, 0.1 * a * cbrt_V * cbrt_V


def reach(R, d0, c2):
    """d_rupt of a bridge of radius R (scalar or array: the same operations)."""
    return d0 + c2 / R


# ---------------------------------------------------------------------------- force
def force(delta, R, xi, lam, d_rupt):
    """f_c of one live bridge (negative: attractive)."""
    if delta > d_rupt:
        return 0.0
    if delta <= 0.0:
        return -xi * R
    s = delta / lam
    return -xi * R / (1.0 + 2.1 * s + 10.0 * s * s)


def force_array(delta, R, xi, lam, d_rupt):
    """`force` over bridges, the same operations."""
    delta = np.asarray(delta, dtype=float)
    s = np.maximum(delta, 0.0) / np.asarray(lam, dtype=float)
    f = -xi * np.asarray(R, dtype=float) / (1.0 + 2.1 * s + 10.0 * s * s)
    return np.where(delta <= d_rupt, f, 0.0)


def pulloff_work(xi, R, lam, d_rupt):
    """Work to pull a bridge from contact to rupture, the integral of |f_c| over the gap:
    xi R lambda (2 / q) [atan((20 S + 2.1) / q)] from 0 to S_r, q = sqrt(40 - 2.1^2)."""
    q = math.sqrt(40.0 - 2.1 * 2.1)
    s_r = np.asarray(d_rupt, dtype=float) / lam
    # (a closed form for the tests and docs, not on the dynamics path: atan is libm's)
    return xi * R * lam * (2.0 / q) * (np.arctan((20.0 * s_r + 2.1) / q) - math.atan(2.1 / q))


# ------------------------------------------------------------------ time step
def critical_dt(pairs, params, delta0):
    """No term, as for the paper's law: a bridge's stiffness, at most 2.1 xi R / lambda =
    1.05 xi sqrt(R^3 / V) (at delta = 0+), is 170 N/m for water, d = 1 mm and V = 1e-15 m^3,
    below 2e-4 of the contact spring beside it (kn = 1e6 N/m by default); and the bridge's
    volume is known only at wetting, after the step has been chosen."""
    return math.inf
