"""Viscous lubrication of a bridge (SPEC section 4): a normal force against the normal relative
velocity, regularised at contact by a roughness length delta_0.

f_v = -c vn, c = 1.5 pi R^2 eta / (max(delta, 0) + delta_0), repulsive positive; with
vn = (v_j - v_i).n (negative when approaching) it pushes apart on approach and pulls together
on separation. R is the bridge's (the capillary law's radius); it acts while the bridge lives.

Energy: its work is D_lubrication. Time step: the explicit update of a damper c on m* is
stable below 2 m* / c, c taken at contact.
"""
from __future__ import annotations

import math

import numpy as np

from .parameter import Parameter
from .normal import reduced_mass

NAME = "lubrication"
PARAMETERS = (
    Parameter("eta", "liquid", "Pa s", 0.0, 1e4, "liquid viscosity"),
    Parameter("delta0_rel", "liquid", "-", 0.0, None, "roughness length / mean diameter",
              low_open=True),
)


def needed(params):
    return params.liquid.eta > 0


def force(delta, vn, R, eta, delta0):
    """One live bridge's lubrication force (repulsive positive)."""
    return -(1.5 * math.pi * eta * R ** 2 / (max(delta, 0.0) + delta0)) * vn


def coefficient(R, eta, delta, delta0):
    """c = 1.5 pi R^2 eta / (max(delta, 0) + delta0), N s/m, over bridges."""
    return 1.5 * math.pi * eta * np.asarray(R, dtype=float) ** 2 / (np.maximum(delta, 0.0) + delta0)


def force_array(delta, vn, R, eta, delta0):
    """`force` over bridges."""
    return -coefficient(R, eta, delta, delta0) * np.asarray(vn, dtype=float)


def dissipation(fv, vn_mid, dt):
    """D_lubrication of one step: minus the viscous force's work at the mid-step normal
    velocity (scalars or arrays alike: both engines call this one function)."""
    return -dt * fv * vn_mid


def critical_dt(pairs, params, delta0):
    """2 m* / c at contact over the candidate pairs (R = sqrt(Ri Rj), Ri at a wall)."""
    eta = params.liquid.eta
    return min(2.0 * reduced_mass(mi, mj)
               / float(coefficient(Ri if math.isinf(mj) else math.sqrt(Ri * Rj), eta, 0.0, delta0))
               for mi, Ri, mj, Rj in pairs)
