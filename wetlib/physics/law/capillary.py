"""The capillary bridge: the paper's exponential law (SPEC sections 3-4), and `CapillaryLaw`,
the one object every engine takes its bridges from (this law or Willett's, law/willett.py).

A bridge of volume V_b between radii Ri, Rj (Rj = inf: a wall) has
  R = sqrt(Ri Rj) (Ri at a wall), r = max(Ri/Rj, Rj/Ri) (1 at a wall),
  lambda = c h(r) sqrt(V_b / R), h(r) = r^-1/2 (Richefeu et al. 2006),
  d_rupt = (1 + theta/2) V_b^(1/3) (Lian, Thornton and Adams 1993),
  f_c = -xi R in contact, -xi R exp(-delta / lambda) for 0 < delta <= d_rupt, else 0,
with xi = 2 pi gamma_s cos(theta); negative is attractive. Whether a bridge exists is the
bridge table's life cycle (engines/bridges.py).

Energy: the force's work is W_capillary (no potential is kept: a bridge's history decides
whether it exists). Time step: no term (as Willett's, see willett.critical_dt).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import portable_math
from . import willett
from .parameter import Parameter

NAME = "capillary"
PARAMETERS = (
    Parameter("lambda_c", "liquid", "-", 0.0, None, "prefactor c of the decay length",
              low_open=True),
)


def needed(params):
    liq = params.liquid
    return liq.gamma_s > 0 and liq.capillary == "exponential"


# -------------------------------------------------------------------- bridge geometry
def bridge_radius(Ri, Rj):
    """Mean radius R = sqrt(Ri Rj); R = Ri against a wall (Rj = inf)."""
    Ri = np.asarray(Ri, dtype=float)
    Rj = np.asarray(Rj, dtype=float)
    wall = np.isinf(Rj)
    return np.where(wall, Ri, np.sqrt(Ri * np.where(wall, 1.0, Rj)))


def size_ratio(Ri, Rj):
    """r = max(Ri/Rj, Rj/Ri) >= 1; r = 1 against a wall."""
    Ri = np.asarray(Ri, dtype=float)
    Rj = np.asarray(Rj, dtype=float)
    wall = np.isinf(Rj)
    Rj_ = np.where(wall, Ri, Rj)
    return np.maximum(Ri / Rj_, Rj_ / Ri)


def decay_length(V_b, R, r, c=0.9):
    """lambda = c h(r) sqrt(V_b / R), h(r) = r**-0.5 (Richefeu et al. 2006)."""
    # 1 / sqrt, not ** -0.5: pow's last bit depends on the CPU, sqrt's and / 's do not
    return c * (1.0 / np.sqrt(np.asarray(r, dtype=float))) * np.sqrt(np.asarray(V_b, dtype=float) / R)


def rupture_distance(V_b, theta=0.0):
    """d_rupt = (1 + theta/2) V_b**(1/3) (Lian, Thornton, Adams 1993), theta in rad.

    The paper's eq. 3 prints "(1 + Theta/2)^(1/2)", which has no volume in it
    and is not a length: it is a garbling of Lian's (1 + theta/2) V_b^(1/3).
    """
    return (1.0 + 0.5 * theta) * portable_math.cbrt_array(V_b)


def bridge(Ri, Rj, is_wall, V_b, lambda_c):
    """(R, lambda) of one new bridge: bridge_radius, size_ratio and decay_length for one pair."""
    if is_wall:
        R, r = Ri, 1.0
    else:
        R = math.sqrt(Ri * Rj)
        r = max(Ri / Rj, Rj / Ri)
    return R, lambda_c * (1.0 / math.sqrt(r)) * math.sqrt(V_b / R)


def bridge_volume_from_content(w, V_solid, n_bridges):
    """V_b = w V_solid / N_bridges0: the liquid shared equally at wetting."""
    if n_bridges <= 0:
        raise ValueError("no bridges at wetting: cannot share the liquid content")
    return w * V_solid / n_bridges


def pulloff_work(xi, R, lam, d_rupt):
    """Work to pull a bridge from contact to rupture: xi R lambda (1 - exp(-d_rupt/lambda))."""
    return xi * R * lam * (1.0 - portable_math.exp_array(-d_rupt / lam))


# --------------------------------------------------------------------------- force
def force_with(exp):
    """The force of one live bridge, with `exp` the portable exponential: the plain one
    (`force`, below) or its compiled twin (fast_kernels), so that the law is written once."""
    def force(delta, R, xi, lam, d_rupt):
        if delta > d_rupt:
            return 0.0
        if delta <= 0.0:
            return -xi * R * 1.0       # exp(-0/lambda) = 1 exactly: the same bits, no exp
        return -xi * R * exp(-delta / lam)
    return force


force = force_with(portable_math.exp)


def force_array(delta, R, xi, lam, d_rupt):
    """`force` over bridges (negative: attractive)."""
    delta = np.asarray(delta, dtype=float)
    lam = np.asarray(lam, dtype=float)
    f = -xi * np.asarray(R, dtype=float) * portable_math.exp_array(-np.maximum(delta, 0.0) / lam)
    return np.where(delta <= d_rupt, f, 0.0)


def work(fc, vn_mid, dt):
    """W_capillary of one step: the capillary force's work at the mid-step normal velocity
    (scalars or arrays alike: both engines call this one function)."""
    return dt * fc * vn_mid


def critical_dt(pairs, params, delta0):
    """No term: a bridge's stiffness, at most xi R / lambda at delta = 0+, is far below the
    contact spring beside it (as for Willett's law: willett.critical_dt gives the numbers)."""
    return math.inf


# ---------------------------------------------------------------- the law as one object
@dataclass(frozen=True)
class CapillaryLaw:
    """The capillary bridge law as one object: its constants, a new bridge's constants (R,
    lambda, d_rupt) from its liquid volume, its force, its reach and the bound on the energy
    one bridge can give (what the energy guard counts). Every engine takes its bridges from
    this (the compiled twins in fast_kernels are held equal to it by the tests), so that a
    change of the law is a change here.

    Volumes are per bridge: `constants` takes each bridge's V_b, which the bridge table keeps.
    `kind` names the law: the paper's exponential one, or Willett's (law/willett.py), whose
    lambda column is its gap unit and whose reach depends on R.
    """
    xi: float          # N/m, 2 pi gamma_s cos(theta)
    lambda_c: float    # prefactor c of lambda = c h(r) sqrt(V_b / R)
    theta: float       # rad, contact angle
    kind: str = "exponential"

    @classmethod
    def of(cls, liquid):
        return cls(liquid.xi, liquid.lambda_c, liquid.theta, liquid.capillary)

    def reach(self, V_b, R):
        """d_rupt: how far beyond contact a bridge of volume V_b and radius R holds (the
        exponential law's does not depend on R; Willett's is longest for the smallest R)."""
        if self.kind == "willett":
            return willett.reach(R, *willett.reach_constants(portable_math.cbrt_array(V_b),
                                                             self.theta))
        return rupture_distance(V_b, self.theta)

    def constants(self, Ri, Rj, V_b):
        """(R, lambda, d_rupt) of bridges of volume V_b between radii Ri and Rj (inf: a wall)."""
        if self.kind == "willett":
            R, lam = willett.bridge_array(Ri, Rj, V_b)
            return R, lam, self.reach(V_b, R)
        R = bridge_radius(Ri, Rj)
        return R, decay_length(V_b, R, size_ratio(Ri, Rj), self.lambda_c), self.reach(V_b, R)

    def force(self, delta, R, lam, d_rupt):
        """Capillary force at gap delta (negative: attractive)."""
        if self.kind == "willett":
            return willett.force_array(delta, R, self.xi, lam, d_rupt)
        return force_array(delta, R, self.xi, lam, d_rupt)

    def pulloff_work(self, R, lam, d_rupt):
        if self.kind == "willett":
            return willett.pulloff_work(self.xi, R, lam, d_rupt)
        return pulloff_work(self.xi, R, lam, d_rupt)

    def energy_bound(self, R_max, V_b, R_min=None):
        """More than any one bridge of volume V_b on grains of radii R_min to R_max can give:
        xi R_max (d_rupt + R_max), its largest force over its contact and stretch range (d_rupt
        at R_min, where Willett's is longest)."""
        d_rupt = 0.0 if V_b is None else float(self.reach(V_b, R_max if R_min is None else R_min))
        return self.xi * R_max * (d_rupt + R_max)
