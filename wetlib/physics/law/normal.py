"""The normal contact: a linear spring-dashpot (SPEC section 2), YADE's ViscEl law.

f_n = kn (-delta) - gamma_n vn in contact (delta <= 0), else 0, repulsive positive. Contact is
delta <= 0, as in YADE's ViscEl law: at delta = 0 exactly only the dashpot acts (a measure-zero
case, but scenes that start with surfaces touching create it). With clip (numerics.clip_normal,
YADE's Law2_ScGeom_ViscElPhys_Basic) the dashpot never pulls: f_n >= 0.

Energy: the spring's kn delta^2 / 2 is in E_el; the dashpot's work is D_normal.
"""
from __future__ import annotations

import math

import numpy as np

from .parameter import Parameter

NAME = "normal"
PARAMETERS = (
    Parameter("kn", "material", "N/m", 0.0, None, "normal stiffness (pair value)", low_open=True),
    Parameter("gamma_n", "material", "N s/m", 0.0, None, "normal damping (pair value)"),
)


def needed(params):
    return True


def force(delta, vn, kn, gamma_n, clip):
    """One pair's normal force (repulsive positive)."""
    if delta > 0.0:
        return 0.0
    f = -kn * delta - gamma_n * vn
    if clip and f < 0.0:
        return 0.0
    return f


def force_array(delta, vn, kn, gamma_n, clip=True):
    """`force` over pairs (the same operations)."""
    delta = np.asarray(delta, dtype=float)
    f = np.where(delta <= 0, -kn * delta - gamma_n * np.asarray(vn, dtype=float), 0.0)
    return np.maximum(f, 0.0) if clip else f


def dissipation(f_dashpot, vn_mid, dt):
    """D_normal of one step: minus the dashpot force's work at the mid-step normal velocity
    (scalars or arrays alike: both engines call this one function)."""
    return -dt * f_dashpot * vn_mid


def reduced_mass(mi, mj):
    """m* of a pair (mj = inf: a wall or a fixed sphere, m* = mi)."""
    return mi if math.isinf(mj) else mi * mj / (mi + mj)


def critical_dt(pairs, params, delta0):
    """The spring-dashpot's critical step over the candidate pairs (m_i, R_i, m_j, R_j)."""
    from ..timestep import damped_oscillator_dt
    mat = params.material
    return min(damped_oscillator_dt(mat.kn, reduced_mass(mi, mj), mat.gamma_n)
               for mi, _, mj, _ in pairs)
