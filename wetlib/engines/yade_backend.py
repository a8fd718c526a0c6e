"""YADE backend: YADE's C++ contact law and integrator, our liquid bridges in Python.

The scene is built through YADE's Python API. Contacts: ViscElMat +
Law2_ScGeom_ViscElPhys_Basic. Liquid bridges: `LiquidEngine`, a PyRunner placed
after InteractionLoop and before NewtonIntegrator, that reads positions (and
velocities when eta > 0) in bulk, runs the fast engine's compiled liquid layer
(neighbour cells, bridge life cycle, force law, sums per body: one definition of
the law for every engine) and hands the normal forces to YADE through O.forces.
A dry scene has no PyRunner.

Multi-rate: with numerics.bridge_every = k > 1 the bridge forces are recomputed
every k steps and held in between with O.forces.setPermF; k = 1 is exact.
"""
from __future__ import annotations

import math
import sys
import time
from array import array

import numpy as np

from collections import deque
from itertools import repeat

from . import fast_kernels as K
from .bridges import LiquidBridges
from . import kernel_records as records
from .fast import CellList, law_vectors
from .neighbours import moving_pairs, pair_geometry
from .backends import Frame, walls_of
from ..errors import BlowUp
from ..physics.scene import SceneSpec
from ..physics.timestep import check_timestep, critical_timesteps
from .yade_env import import_yade

yade = import_yade()
from yade import O, Vector3, utils  # noqa: E402
from yade import _utils as _yu  # noqa: E402
from yade import wrapper as yw  # noqa: E402


def yade_material(params):
    """ViscElMat whose *pair* values are those of Table 1.

    YADE combines two materials in series, a1 a2 / (a1 + a2): two equal
    materials give half the material value, so each material gets twice the
    pair value (SPEC section 2, measured, against YADE's own docstring).
    """
    m = params.material
    return yw.ViscElMat(kn=2 * m.kn, ks=2 * m.kt, cn=2 * m.gamma_n, cs=2 * m.gamma_t,
                        frictionAngle=math.atan(m.mu), density=m.rho)


_AXIS = {(1, 0, 0): (0, 1), (-1, 0, 0): (0, -1), (0, 1, 0): (1, 1), (0, -1, 0): (1, -1),
         (0, 0, 1): (2, 1), (0, 0, -1): (2, -1)}


def _gather(vecs, n):
    """(n, 3) array from a list of YADE Vector3 (indexing, not per-vector np.array)."""
    return np.fromiter((c for p in vecs for c in (p[0], p[1], p[2])), float, 3 * n).reshape(n, 3)


class LiquidEngine:
    """Python-side liquid-bridge force engine (see module docstring).

    Each call: one bulk read of the positions (`_read_state`, with the compiled
    fast_kernels.liquid_state for velocities and the skin check), one compiled kernel
    (fast_kernels.liquid_forces: the bridge life cycle, the force law and the sums per body,
    the same code as the fast engine's step), then the forces handed to YADE (`_apply`). The
    neighbour list is the fast engine's compiled cell list with a Verlet skin.
    """

    def __init__(self, spec: SceneSpec, states, delta0):
        self.spec = spec
        self.n = len(spec.pos)
        self.states = states
        self.radii = np.asarray(spec.radii, dtype=float)
        self.fixed = spec.fixed
        self.walls = walls_of(spec)
        self.wall_bodies = []     # (state of one YADE body of the wall, point - body position)
        self.every = int(spec.params.numerics.bridge_every)
        self.need_vel = spec.params.liquid.eta > 0
        self.delta0 = delta0
        self.bridges = LiquidBridges(spec.params.liquid, delta0, self.n, float(self.radii.min()))
        d_mean = 2 * float(self.radii[~self.fixed].mean())
        n = self.n
        reach = self.bridges.d_rupt_max() if self.bridges.V_b0 is not None else 0.0
        self.verlet = CellList(self.radii, reach, spec.params.numerics.skin_rel * d_mean,
                               spec.period_y,
                               pair_filter=moving_pairs(self.fixed))
        self.tot = np.zeros((n + len(self.walls), 3))
        self.wall_force = self.tot[n:]
        # the bodies given a force and those forces (mobile spheres only: YADE moves no fixed body)
        # (held: a body got a force at the last call; stale: those to be zeroed now)
        self.body = np.zeros(n, dtype=np.int64)
        self.body_f = np.zeros((n, 3))
        self.held = np.zeros(n, dtype=bool)
        self.stale = np.zeros(n, dtype=np.int64)
        # the last call's positions and velocities (read by the output rows), and its iteration
        self.pos, self.prev, self.vel = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        self.prev_iter = None
        self.timers = None                        # dict phase -> seconds, when profiling
        self.error = None                         # an exception raised inside YADE's step

    def _read_state(self):
        """Positions (and velocities when eta > 0) of the spheres and the walls now; the
        neighbour list and the bridge table follow them (rebuilt and remapped when something
        moved skin / 2).

        Positions: YADE's C++ coordsAndDisplacements, one call per axis (2.5x faster than
        reading Vector3s; the spheres are bodies 0..n-1), its lists taken as buffers through
        array.array. Velocities: v(t - dt/2) = (x(t) - x(t - tau)) / tau, tau the time since
        the last call: exact for YADE's leapfrog up to round-off (~1e-11 m/s) at k = 1, the mean
        velocity over the k steps at k > 1. The copy, the velocities and the displacement check
        are one compiled loop (fast_kernels.liquid_state): per call, in a running YADE, NumPy's
        half-dozen array operations for them cost 300-400 us at 1000 grains.
        """
        n, v, w = self.n, self.verlet, self.walls
        axes = [np.frombuffer(array("d", _yu.coordsAndDisplacements(ax)[0]), float) for ax in range(3)]
        for k, (st, offset) in enumerate(self.wall_bodies):
            p, u = st.pos, st.vel
            w.points[k] = (p[0] + offset[0], p[1] + offset[1], p[2] + offset[2])
            w.velocities[k] = (u[0], u[1], u[2])
        it = O.iter
        since = it - self.prev_iter if self.prev_iter is not None else 0
        tau = O.dt * since if self.need_vel and since > 0 else 0.0
        fresh = v.ref_pos is None
        moved = K.liquid_state(axes[0], axes[1], axes[2], self.pos, self.prev, self.vel, tau,
                               self.pos if fresh else v.ref_pos, w.points,
                               w.points if fresh else v.ref_walls)
        if self.need_vel and tau == 0.0:      # no earlier positions (the first call): read them
            self.vel[:] = _gather([s.vel for s in self.states], n)
        self.prev_iter = it
        if fresh or moved > 0.5 * v.skin:
            v.build(self.pos, w)
            self._collect_counts()
            self.bridges.on_rebuild(v.keys(n, len(w)))
            npair = len(v.i)
            self.fpair = np.zeros((npair, 3))
            self.fc, self.fv = np.zeros(npair), np.zeros(npair)
            self.formed = np.zeros(npair, dtype=np.int64)
            self.ruptured = np.zeros(npair, dtype=np.int64)
        return self.pos, self.vel

    def _collect_counts(self):
        if getattr(self, "formed", None) is not None:
            self.bridges.add_events(self.formed, self.ruptured)

    def wet(self, V_solid):
        pos, vel = self._read_state()
        self.bridges.wet(self.geometry(pos, vel), V_solid)
        self.verlet.reach = max(self.verlet.reach, self.bridges.d_rupt_max())
        self.verlet.ref_pos = None          # force a rebuild with the bridge reach
        self._read_state()
        self.prm, self.flg = law_vectors(self.spec.params, O.dt, self.delta0, self.bridges,
                                         float(self.spec.period_y or 0.0), 0.5 * self.verlet.skin)

    def geometry(self, pos, vel):
        """The pairs' gap, normal and branch (NumPy; for wetting and the output rows)."""
        return pair_geometry(self.verlet.i, self.verlet.j, pos, vel, None, self.radii,
                             self.walls, self.spec.period_y, need_tangential=False)

    @property
    def last(self):
        """The last call's pair geometry and bridge forces (built on demand at output rows)."""
        if self.prev_iter is None:
            return None
        self._collect_counts()
        return dict(g=self.geometry(self.pos.copy(), self.vel.copy()), fc=self.fc.copy(), fv=self.fv.copy(),
                    alive=self.bridges.table["alive"].copy())

    def _tick(self, phase, t0):
        """Accumulate the time of one phase when profiling (self.timers is a dict)."""
        if self.timers is not None:
            t = time.perf_counter()
            self.timers[phase] = self.timers.get(phase, 0.0) + t - t0
            return t
        return t0

    def __call__(self):
        # YADE's PyRunner prints an exception and carries on without our forces: keep it and
        # stop the run instead, so that advance() raises it (no silent force-free steps)
        try:
            self._forces()
        except BaseException as exc:      # noqa: BLE001 - re-raised by YadeBackend.advance
            self.error = exc
            O.pause()

    def _forces(self):
        # YADE's PyRunner calls this every k-th step (iterPeriod = k)
        t = time.perf_counter() if self.timers is not None else 0.0
        pos, vel = self._read_state()
        t = self._tick("state reads + neighbours", t)
        v, w = self.verlet, self.walls
        hand = records.Handover(self.fpair, self.fc, self.fv, self.tot, self.held, self.body,
                          self.body_f, self.stale)
        m, s = K.liquid_forces(v.i, v.j, pos, vel, self.radii, self.fixed,
                               records.Walls(w.points, w.normals, w.velocities, v.ref_walls,
                                       self.tot[self.n:]),
                               records.bridges(self.bridges, self.formed, self.ruptured), hand,
                               self.prm, self.flg)
        t = self._tick("compiled bridge kernel", t)
        self._apply(self.body[:m].tolist(), self.body_f[:m].tolist(), self.stale[:s].tolist())
        self._tick("O.forces calls", t)

    def _apply(self, body, forces, stale):
        """Hand the forces to YADE: addF at k = 1 (YADE resets forces every step), setPermF
        held over k > 1 steps, and zeroed for the bodies that lost theirs. map() over the
        bound method with lists: the cheapest of the Python API's ways (`make bench` measures
        them all: results/bench/handover.csv)."""
        if self.every == 1:
            deque(map(O.forces.addF, body, forces), 0)
        else:
            setP = O.forces.setPermF
            deque(map(setP, stale, repeat((0.0, 0.0, 0.0), len(stale))), 0)
            deque(map(setP, body, forces), 0)


class YadeBackend:
    name = "yade"

    def __init__(self, spec: SceneSpec):
        self.spec = spec
        p = spec.params
        O.reset()
        n = len(spec.pos)
        self.n = n
        mobile = ~spec.fixed
        d_mean = 2 * float(np.mean(spec.radii[mobile]))
        self.delta0 = p.liquid.delta0_rel * d_mean
        # the liquid engine's forces are computed every k steps and held (setPermF)
        self.dt_report = check_timestep(
            critical_timesteps(spec.radii[mobile], p.material, p.liquid, p.numerics, self.delta0,
                               has_walls=bool(spec.walls) or bool(spec.fixed.any()),
                               liquid_hold=int(p.numerics.bridge_every)),
            allow_unsafe=p.numerics.allow_unsafe_dt)
        mat = O.materials.append(yade_material(p))
        if spec.period_y:
            lo = np.min(spec.pos - spec.radii[:, None], axis=0)
            hi = np.max(spec.pos + spec.radii[:, None], axis=0)
            span = hi - lo
            O.periodic = True
            # periodic along y only in effect: x and z cells far larger than the scene
            # (YADE's collider refuses any body larger than half the cell: the z size must
            # exceed twice the back wall's height, 2 x 2 _wall_half_height, with a margin)
            O.cell.setBox(3 * span[0] + 0.05, spec.period_y,
                          max(4 * span[2] + 0.05, 5 * self._wall_half_height()))
        bodies = []
        for k in range(n):
            b = utils.sphere(tuple(spec.pos[k]), float(spec.radii[k]), material=mat,
                             fixed=bool(spec.fixed[k]))
            b.state.vel = Vector3(*spec.vel[k])
            bodies.append(b)
        O.bodies.append(bodies)
        self.wall_ids = []
        for w in spec.walls:
            self.wall_ids.append(self._add_wall(w, mat))
        self.states = [O.bodies[k].state for k in range(n)]
        wall_bodies = [b for ids in self.wall_ids for b in ids]
        self.wall_states_all = [O.bodies[b].state for b in wall_bodies]
        # YADE body id - n -> our wall index
        self.body_wall = np.array([w for w, ids in enumerate(self.wall_ids) for _ in ids], dtype=np.int64)
        shapes = [yw.Bo1_Sphere_Aabb()]
        igeoms = [yw.Ig2_Sphere_Sphere_ScGeom()]
        if spec.walls:
            shapes.append(yw.Bo1_Box_Aabb() if spec.period_y else yw.Bo1_Wall_Aabb())
            igeoms.append(yw.Ig2_Box_Sphere_ScGeom() if spec.period_y else yw.Ig2_Wall_Sphere_ScGeom())
        self.liquid = None
        engines = [yw.ForceResetter(),
                   yw.InsertionSortCollider(shapes, verletDist=p.numerics.skin_rel * d_mean),
                   yw.InteractionLoop(igeoms, [yw.Ip2_ViscElMat_ViscElMat_ViscElPhys()],
                                      [yw.Law2_ScGeom_ViscElPhys_Basic()])]
        self._sampler = yw.PyRunner(command="_wetlib_yade_sample()", iterPeriod=1, initRun=True)
        main = sys.modules["__main__"]
        main._wetlib_yade_sample = self._sample
        if spec.wet:
            self.liquid = LiquidEngine(spec, self.states, self.delta0)
            for w, ids in zip(spec.walls, self.wall_ids):
                st = O.bodies[ids[0]].state
                self.liquid.wall_bodies.append((st, np.asarray(w.point) - np.array(tuple(st.pos))))
            main._wetlib_liquid_engine = self.liquid
            # every k-th step only: a PyRunner that returned early would still cost ~0.1 ms a step
            engines.append(yw.PyRunner(command="_wetlib_liquid_engine()",
                                       iterPeriod=int(p.numerics.bridge_every), initRun=True))
        self.newton = yw.NewtonIntegrator(damping=0.0, gravity=tuple(spec.gravity))
        self.engines = engines + [self.newton]
        O.engines = self.engines
        O.dt = p.numerics.dt
        if self.liquid is not None:
            V_solid = float(np.sum(4.0 / 3.0 * math.pi * spec.radii[mobile] ** 3))
            self.liquid.wet(V_solid)
        self.sample = None

    def _wall_half_height(self):
        """Half height of a periodic scene's wall boxes (centred on z = 0): twice the highest
        grain, so that the wall covers the column."""
        return 2 * float(np.max(self.spec.pos[:, 2]) + 1e-3)

    def _add_wall(self, w, mat):
        axis, sense = _AXIS[tuple(int(round(c)) for c in w.normal)]
        if not self.spec.period_y:
            b = utils.wall(Vector3(*w.point), axis=axis, sense=sense, material=mat)
            b.state.vel = Vector3(*w.velocity)
            return [O.bodies.append(b)]
        # periodic cells cannot hold an infinite Wall (its bound spans the cell), nor a body
        # spanning half the period: three fixed boxes, each a third of it, face on the plane
        if axis != 0:
            raise ValueError("periodic scenes support walls normal to x only")
        t = 2 * float(self.spec.radii.max())
        Ly = self.spec.period_y
        zc, hz = 0.0, self._wall_half_height()
        ids = []
        for yc in (Ly / 6, Ly / 2, 5 * Ly / 6):
            xc = w.point[0] - sense * t
            b = utils.box(Vector3(xc, yc, zc), Vector3(t, Ly / 6, hz), fixed=True, material=mat)
            b.state.vel = Vector3(*w.velocity)
            ids.append(O.bodies.append(b))
        return ids

    # --- running
    @property
    def time(self):
        return O.time

    @property
    def step_count(self):
        return O.iter

    def advance(self, n_steps):
        """Run n steps; the last one samples the pair forces between the law and Newton.

        O.step() in a Python loop, not O.run(n, True): the latter waits by polling every
        40 ms (measured: 40 ms a call whatever n), and its worker thread costs more per step
        than the loop does (28 against 7 us a step on 60 grains). A loop also stops at once
        when the liquid engine fails."""
        n_steps = int(n_steps)
        step, liquid = O.step, self.liquid
        for _ in range(n_steps - 1):
            step()
            if liquid is not None and liquid.error is not None:
                break
        else:
            self.sample = None
            O.engines = self.engines[:-1] + [self._sampler, self.newton]
            step()
            O.engines = self.engines
        if liquid is not None and liquid.error is not None:
            raise RuntimeError(f"the liquid-bridge engine failed at step {O.iter} "
                               f"(t = {O.time:.4e} s): {liquid.error!r}") from liquid.error
        if self.sample is None:
            raise RuntimeError(f"the force sampler failed at step {O.iter}: see YADE's message above")
        self.check()

    def check(self):
        pos = _gather([s.pos for s in self.states], self.n)
        vel = _gather([s.vel for s in self.states], self.n)
        if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
            rep = self.dt_report
            raise BlowUp(f"non-finite state at step {O.iter} (t = {O.time:.4e} s): {rep.diagnosis()}")

    def _sample(self):
        """Contact forces as the law left them this step (before Newton), as arrays."""
        n = self.n
        rows = []
        for I in O.interactions:
            if not I.isReal:
                continue
            ge = I.geom
            fn, fs, c, nv = I.phys.normalForce, I.phys.shearForce, ge.contactPoint, ge.normal
            rows.append((I.id1, I.id2, fn[0], fn[1], fn[2], fs[0], fs[1], fs[2],
                         c[0], c[1], c[2], nv[0], nv[1], nv[2], -ge.penetrationDepth))
        a = np.array(rows, dtype=float).reshape(-1, 15)
        id1, id2 = a[:, 0].astype(np.int64), a[:, 1].astype(np.int64)
        Fn, Fs, cp, nrm = a[:, 2:5], a[:, 5:8], a[:, 8:11], a[:, 11:14]
        allst = self.states + self.wall_states_all
        nb = len(allst)
        pos = _gather([s.pos for s in allst], nb)
        vel = _gather([s.vel for s in allst], nb)
        angvel = _gather([s.angVel for s in allst], nb)
        # the ViscEl law's tangential dashpot is not stored by YADE: rebuild it for the
        # contacts that stick (|Fs| below the Coulomb cap), as the law computed it
        shift = np.zeros_like(cp)
        if self.spec.period_y:
            d = pos[id2] - pos[id1]
            shift[:, 1] = self.spec.period_y * np.round(d[:, 1] / self.spec.period_y)
        c1x, c2x = cp - pos[id1], cp - pos[id2] + shift
        rel = (vel[id1] + np.cross(angvel[id1], c1x)) - (vel[id2] + np.cross(angvel[id2], c2x))
        vt = rel - np.einsum("ij,ij->i", rel, nrm)[:, None] * nrm
        cap2 = np.einsum("ij,ij->i", Fn, Fn) * self.spec.params.material.mu ** 2
        stick = np.einsum("ij,ij->i", Fs, Fs) < cap2 * (1 - 1e-9)
        f2 = Fn + Fs + np.where(stick[:, None], self.spec.params.material.gamma_t * vt, 0.0)
        # our convention: i a particle, j a particle or wall n + w; force on j
        w1 = id1 >= n
        i = np.where(w1, id2, id1)
        j = id2.copy()
        if len(self.body_wall):
            wall_of = np.concatenate([np.zeros(n, np.int64), n + self.body_wall])
            j = np.where(w1, wall_of[np.minimum(id1, len(wall_of) - 1)],
                         np.where(id2 >= n, wall_of[np.minimum(id2, len(wall_of) - 1)], id2))
        f = np.where(w1[:, None], -f2, f2)
        self.sample = dict(i=i, j=j, f=f, cp=cp, pos=pos[:n], vel=vel[:n], delta=a[:, 14])

    def state(self):
        pos = _gather([s.pos for s in self.states], self.n)
        vel = _gather([s.vel for s in self.states], self.n)
        return pos, vel, self.spec.radii, self.spec.fixed

    @property
    def V_b0(self):
        return None if self.liquid is None else self.liquid.bridges.V_b0

    def interactions(self):
        s = self.sample
        if s is None:
            return None
        n = self.n
        i, j = s["i"], s["j"]
        is_wall = j >= n
        jp = np.where(is_wall, 0, j)
        # branch: centre i -> centre j (minimum image along y), or to the contact point
        d = s["pos"][jp] - s["pos"][i]
        if self.spec.period_y:
            d[:, 1] -= self.spec.period_y * np.round(d[:, 1] / self.spec.period_y)
        branch = np.where(is_wall[:, None], s["cp"] - s["pos"][i], d)
        out = {"i": i, "j": j, "branch": branch, "f_contact": s["f"],
               "contact": np.ones(len(i), dtype=bool), "delta": s["delta"]}
        L = None if self.liquid is None else self.liquid.last
        if L is not None:
            out = self._merge_liquid(out, L)
        return out

    def _merge_liquid(self, yd, L):
        """One row per force carrier (the Frame contract): each YADE contact joins the liquid
        engine's row of the same pair (key i M + j, i < j for spheres), where it takes YADE's
        current branch and gap; contacts without a liquid row (fixed-fixed) are appended."""
        g = L["g"]
        n, M = self.n, self.n + len(self.spec.walls)
        i, j, f, branch = yd["i"].copy(), yd["j"].copy(), yd["f_contact"].copy(), yd["branch"].copy()
        swap = (j < n) & (i > j)                 # YADE's id1 > id2: our pair is (j, i)
        i[swap], j[swap] = j[swap], i[swap]
        f[swap], branch[swap] = -f[swap], -branch[swap]
        keys = g.i * M + g.j                      # sorted: the neighbour list is in key order
        at = np.searchsorted(keys, i * M + j)
        found = at < len(keys)
        found[found] &= keys[at[found]] == (i * M + j)[found]
        q = at[found]
        extra = ~found
        out = {"i": np.concatenate([g.i, i[extra]]), "j": np.concatenate([g.j, j[extra]]),
               "branch": np.concatenate([g.branch, branch[extra]]),
               "delta": np.concatenate([g.delta, yd["delta"][extra]])}
        out["branch"][q], out["delta"][q] = branch[found], yd["delta"][found]
        m = len(out["i"])
        out["f_contact"] = np.zeros((m, 3))
        out["f_contact"][q] = f[found]
        out["f_contact"][len(keys):] = f[extra]
        out["contact"] = np.zeros(m, dtype=bool)
        out["contact"][q] = True
        out["contact"][len(keys):] = True
        z = np.zeros((int(extra.sum()), 3))
        out["f_capillary"] = np.concatenate([L["fc"][:, None] * g.n, z])
        out["f_viscous"] = np.concatenate([L["fv"][:, None] * g.n, z])
        out["bridge"] = np.concatenate([L["alive"], np.zeros(len(z), bool)])
        return out

    def wall_forces(self):
        out = np.zeros((len(self.wall_ids), 3))
        for w, ids in enumerate(self.wall_ids):
            for b in ids:
                f = O.forces.f(b)
                out[w] += (f[0], f[1], f[2])
        if self.liquid is not None:     # bridge forces on walls (wet_walls): not given to YADE
            out += self.liquid.wall_force
        return out

    def set_wall_speed_factor(self, f):
        """Moving walls at f x their nominal velocity (the compression plate's ramp)."""
        for w, ids in zip(self.spec.walls, self.wall_ids):
            for b in ids:
                O.bodies[b].state.vel = Vector3(*(f * np.asarray(w.velocity, dtype=float)))

    def n_bridges(self):
        return 0 if self.liquid is None else self.liquid.bridges.n_alive

    def bridge_pairs(self):
        return None if self.liquid is None else self.liquid.bridges.pairs(self.n + len(self.spec.walls))

    def frame(self) -> Frame:
        pos, vel, radii, fixed = self.state()
        b = None if self.liquid is None else self.liquid.bridges
        return Frame(time=O.time, step=O.iter, pos=pos, vel=vel, radii=radii, fixed=fixed,
                     pairs=self.interactions(), wall_forces=self.wall_forces(),
                     n_bridges=self.n_bridges(), bridge_pairs=self.bridge_pairs(),
                     bridges_formed=0 if b is None else b.n_formed,
                     bridges_ruptured=0 if b is None else b.n_ruptured)

    def close(self):
        O.reset()
