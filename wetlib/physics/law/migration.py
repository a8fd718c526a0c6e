"""Liquid migration: a ruptured bridge's liquid goes back to its grains' films, and a new bridge
takes its liquid from them, so that the liquid is conserved (without this part every new
contact gets the wetting volume V_b0 from nowhere, SPEC section 3).

The rule is the one MercuryDPM's LiquidMigrationWillet applies (after Shi and McCarthy 2008,
Powder Technol. 184, 65), without its spreading of a ruptured bridge into the grains' other
bridges:
- rupture: each grain's film gets half the bridge's volume (a wall holds no film: the grain
  gets it all);
- formation, when two surfaces touch: the bridge takes all the liquid of the two films, at most
  V_max = V_b0, each film giving in proportion to what it holds; two dry films form no bridge
  (and so no capillary or lubrication force) until one of them gets liquid.
The cap V_b0 (the wetting volume) is ours: no bridge is longer than a wetting-time one, so the
neighbour list's reach holds; what is over it stays in the films. Per-bridge volumes set
lambda and d_rupt as they do at wetting.

Both engines run the exchange after the step's forces, in pair order: first every rupture of
the step, then every formation. A bridge formed so acts from the next step (the force of a
bridge in contact, -xi R, does not depend on its volume, so this moves no force by more than
one step), and the order makes the films the same bits on any thread count. Energy: moving
liquid does no work (the capillary force's work is W_capillary already); time step: no term.
"""
from __future__ import annotations

import math

from .parameter import Parameter

NAME = "migration"
RULES = ("none", "films")
PARAMETERS = (
    Parameter("migration", "liquid", "-", None, None,
              "liquid migration: 'none' (every bridge holds V_b0, the paper's) or 'films' "
              "(a ruptured bridge's liquid goes to its grains' films, a new bridge takes "
              "theirs: law/migration.py)", choices=RULES),
)


def needed(params):
    liq = params.liquid
    return liq.migration == "films" and not liq.is_dry


def give_back(film, i, j, wall, V):
    """A ruptured bridge of volume V between grain i and j (a wall when `wall`): its liquid
    into the films, half each (0.5 V is exact in binary, so nothing is lost)."""
    if wall:
        film[i] += V
    else:
        h = 0.5 * V
        film[i] += h
        film[j] += h


def draw(film, i, j, wall, V_max):
    """The volume a new bridge between i and j takes from their films (0: they hold none, and
    no bridge forms); the films lose it, in proportion to what each holds."""
    avail = film[i] if wall else film[i] + film[j]
    if avail <= 0.0:
        return 0.0
    if avail <= V_max:
        film[i] = 0.0
        if not wall:
            film[j] = 0.0
        return avail
    if wall:
        film[i] = avail - V_max
        return V_max
    take_i = V_max * (film[i] / avail)
    # (max: a film never goes below zero by a rounding of the last bit)
    film[i] = max(film[i] - take_i, 0.0)
    film[j] = max(film[j] - (V_max - take_i), 0.0)
    return V_max


def critical_dt(pairs, params, delta0):
    """No term: moving liquid adds no stiffness (a bridge's own is the capillary law's)."""
    return math.inf
