"""The bridge table every engine keeps its bridges in, wetting, and the life cycle and forces
in NumPy (the reference engine's; the compiled twin is fast_kernels._bridge). SPEC sections 3-4.

Life cycle (hysteresis): a bridge forms only when its two surfaces touch
(delta <= 0), lives while delta <= d_rupt, and is gone once delta > d_rupt
until the next contact. Before `wet()` is called no bridge forms at all.
Each bridge keeps its own volume V_b. Without migration a bridge formed after wetting gets
the wetting-time volume V_b0 (see the README's decisions); with it (physics/law/migration.py)
it takes its grains' films, which ruptures fill (`exchange`, after the step's forces).
"""
from __future__ import annotations

import numpy as np

from ..physics.law import lubrication, migration
from ..physics.law.capillary import CapillaryLaw
from .neighbours import PairGeometry, PairTable
from ..errors import ParameterError
from ..physics.params import Liquid


class LiquidBridges:
    def __init__(self, liquid: Liquid, delta0: float, n_particles: int, r_min: float):
        if liquid.is_dry:
            raise ValueError("a dry liquid (gamma_s = eta = 0) needs no bridge engine")
        self.liquid = liquid
        self.delta0 = float(delta0)
        self.n_particles = n_particles
        self.r_min = float(r_min)      # the smallest grain: where a bridge reaches farthest
        self.law = CapillaryLaw.of(liquid)
        self.wetted = False
        self.V_b0 = liquid.V_b
        self.n_formed = 0
        self.n_ruptured = 0
        # the liquid on each grain outside its bridges (the migration part only)
        self.film = np.zeros(n_particles) if liquid.migration == "films" else None
        # per-bridge constants are fixed when the bridge forms
        self.table = PairTable(alive=(False, ()), V_b=(0.0, ()), R=(0.0, ()),
                               lam=(1.0, ()), d_rupt=(-np.inf, ()))

    def d_rupt_max(self) -> float:
        """Longest reach of a bridge beyond contact (sets the neighbour-list reach)."""
        if self.V_b0 is None:
            raise RuntimeError("V_b0 is known only after wetting")
        return float(self.law.reach(self.V_b0, self.r_min))

    def on_rebuild(self, keys):
        self.table.remap(keys)

    def _allowed(self, g: PairGeometry):
        if self.liquid.wet_walls:
            return np.ones(len(g.j), dtype=bool)
        return g.j < self.n_particles

    def wet(self, g: PairGeometry, V_solid: float):
        """Switch the liquid on: bridges on the pairs in contact now; fix V_b0."""
        touching = (g.delta <= 0) & self._allowed(g)
        if self.V_b0 is None:
            n0 = int(touching.sum())
            if n0 == 0:
                raise ParameterError(
                    f"gamma_s = {self.liquid.gamma_s!r} N/m, w = {self.liquid.w!r}: no pair is in "
                    "contact at wetting, so the liquid content cannot be shared over bridges (a "
                    "capillary force this weak does not hold the packing together); give --V-b, "
                    "or a larger gamma_s")
            self.V_b0 = self.liquid.w * V_solid / n0
        self.wetted = True
        self._form(g, touching)

    def _form(self, g: PairGeometry, new):
        t = self.table
        if not new.any():
            return
        t["alive"][new] = True
        t["V_b"][new] = self.V_b0
        t["R"][new], t["lam"][new], t["d_rupt"][new] = self.law.constants(g.Ri[new], g.Rj[new],
                                                                        t["V_b"][new])
        self.n_formed += int(new.sum())

    def update(self, g: PairGeometry):
        """Advance the life cycle to the current geometry: rupture, then formation."""
        t = self.table
        alive = t["alive"]
        broken = alive & (g.delta > t["d_rupt"])
        if broken.any():
            alive[broken] = False
            self.n_ruptured += int(broken.sum())
        if self.wetted and self.film is None:
            self._form(g, (~alive) & (g.delta <= 0) & self._allowed(g))
        return t["alive"]

    def exchange(self, g: PairGeometry):
        """Liquid migration at the end of a step (law/migration.py), in pair order as the
        compiled engine's serial pass: the step's ruptured bridges (not alive, V_b > 0) give
        their liquid back, then each touching pair without a bridge takes its films'."""
        t = self.table
        alive, V = t["alive"], t["V_b"]
        n = self.n_particles
        for k in np.nonzero(~alive & (V > 0))[0]:
            migration.give_back(self.film, g.i[k], g.j[k], g.j[k] >= n, V[k])
            V[k] = 0.0
        if not self.wetted:
            return
        new = []
        for k in np.nonzero(~alive & (g.delta <= 0) & self._allowed(g))[0]:
            v = migration.draw(self.film, g.i[k], g.j[k], g.j[k] >= n, self.V_b0)
            if v > 0.0:
                V[k] = v
                new.append(k)
        if new:
            new = np.array(new)
            alive[new] = True
            t["R"][new], t["lam"][new], t["d_rupt"][new] = self.law.constants(
                g.Ri[new], g.Rj[new], V[new])
            self.n_formed += len(new)

    def liquid_volumes(self):
        """{V_bridges, V_films}: the liquid in the live bridges and in the films (m^3)."""
        t = self.table
        return {"V_bridges": float(np.sum(t["V_b"][t["alive"]])),
                "V_films": float(np.sum(self.film)) if self.film is not None else 0.0}

    def forces(self, g: PairGeometry):
        """Life-cycle update, then (f_c, f_v): repulsive-positive scalars per pair."""
        alive = self.update(g)
        t = self.table
        zero = np.zeros(len(g.delta))
        fc = (np.where(alive, self.law.force(g.delta, t["R"], t["lam"], t["d_rupt"]), 0.0)
              if self.law.xi > 0 else zero)
        fv = (np.where(alive, lubrication.force_array(g.delta, g.vn, t["R"], self.liquid.eta, self.delta0), 0.0)
              if self.liquid.eta > 0 else zero)
        return fc, fv

    def add_events(self, formed, ruptured):
        """Add bridge events a compiled kernel counted per pair to the totals, and clear those
        counters (before the pairs change at a rebuild, and when a frame reads the totals)."""
        self.n_formed += int(formed.sum())
        self.n_ruptured += int(ruptured.sum())
        formed[:] = 0
        ruptured[:] = 0

    def pairs(self, n_total):
        """(i, j) of the live bridges; n_total = particles + walls (the key base)."""
        k = self.table.keys[self.table["alive"]]
        return k // n_total, k % n_total

    @property
    def n_alive(self) -> int:
        return int(self.table["alive"].sum())
