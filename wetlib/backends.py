"""Backends: one interface, two engines (the NumPy reference and YADE).

A backend runs a SceneSpec. Between `advance` calls it exposes what the
measures need: the pair forces of the last step (contact, capillary and
viscous parts, each the force on j, with the branch vector), wall forces,
positions and velocities, and counts.
"""
from __future__ import annotations

import numpy as np

from .neighbours import Walls
from .reference import ReferenceEngine
from .scenes import SceneSpec


def walls_of(spec: SceneSpec) -> Walls:
    return Walls.from_list([(w.point, w.normal, w.velocity) for w in spec.walls])


class ReferenceBackend:
    name = "reference"

    def __init__(self, spec: SceneSpec):
        self.spec = spec
        self.engine = ReferenceEngine(spec.pos, spec.radii, spec.params, walls=walls_of(spec),
                                      fixed=spec.fixed, gravity=spec.gravity,
                                      period_y=spec.period_y, vel=spec.vel, z_ref=spec.z_ref)
        self.dt_report = self.engine.dt_report
        self.base_wall_velocities = self.engine.walls.velocities.copy()
        self.delta0 = self.engine.delta0
        if spec.wet:
            self.engine.wet()
        self.engine.energies()       # fixes the budget's initial total

    # --- running
    @property
    def time(self):
        return self.engine.time

    @property
    def step_count(self):
        return self.engine.step_count

    def advance(self, n_steps):
        self.engine.run(n_steps)

    # --- state and measures
    def state(self):
        e = self.engine
        return e.pos, e.vel, e.radii, e.fixed

    @property
    def V_b0(self):
        return None if self.engine.bridges is None else self.engine.bridges.V_b0

    def interactions(self):
        """Pair forces of the last step: dict of arrays (force on j, branch i -> j)."""
        last = self.engine.last
        if last is None:
            return None
        g = last["g"]
        f_contact = last["fn"][:, None] * g.n
        f_contact[last["c"]] += last["ft"]
        contact = np.zeros(len(g.i), dtype=bool)
        contact[last["c"]] = True
        out = {"i": g.i, "j": g.j, "branch": g.branch, "f_contact": f_contact, "contact": contact}
        if last["fc"] is not None:
            out["f_capillary"] = last["fc"][:, None] * g.n
            out["f_viscous"] = last["fv"][:, None] * g.n
            out["bridge"] = self.engine.bridges.table["alive"].copy()
        return out

    def wall_forces(self):
        return self.engine.wall_force

    def set_wall_speed_factor(self, f):
        """Moving walls at f x their nominal velocity (the compression plate's ramp)."""
        self.engine.walls.velocities = f * self.base_wall_velocities

    def n_bridges(self):
        b = self.engine.bridges
        return 0 if b is None else b.n_alive

    def bridge_pairs(self):
        b = self.engine.bridges
        return None if b is None else b.pairs(self.engine.n + len(self.engine.walls))

    def energy_budget(self):
        return self.engine.energies()

    def check(self):
        self.engine.check_finite()

    def close(self):
        pass
