"""Pair search and pair kinematics shared by the reference engine and the YADE liquid engine.

Pairs are (i, j) index arrays. Particles are 0..N-1; wall w is index N + w and is
always the "j" of its pair (radius inf). A pair's key i*M + j (M = N + walls)
names it across neighbour-list rebuilds, so that history (tangential spring,
bridge state) follows the pair, not its position in the arrays.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..physics.vectors import cross
from ..physics.portable_math import dot


@dataclass
class Walls:
    """Infinite planes: a point, a unit normal pointing into the domain, a velocity."""
    points: np.ndarray     # (W, 3)
    normals: np.ndarray    # (W, 3)
    velocities: np.ndarray  # (W, 3)

    @classmethod
    def empty(cls):
        z = np.zeros((0, 3))
        return cls(z.copy(), z.copy(), z.copy())

    @classmethod
    def from_list(cls, walls):
        """walls: iterable of (point, normal, velocity)."""
        walls = list(walls)
        if not walls:
            return cls.empty()
        p, n, v = (np.array([w[k] for w in walls], dtype=float) for k in range(3))
        n /= np.linalg.norm(n, axis=1)[:, None]
        return cls(p, n, v)

    def __len__(self):
        return len(self.points)

    def advance(self, dt):
        self.points += self.velocities * dt


def pair_sum(i, j, on_i, on_j, size):
    """(size, 3) sums of on_i[k] at i[k] and on_j[k] at j[k] (forces and torques per body)."""
    idx = np.concatenate([i, j])
    out = np.empty((size, 3))
    for k in range(3):
        out[:, k] = np.bincount(idx, np.concatenate([on_i[:, k], on_j[:, k]]), minlength=size)
    return out


def minimum_image(d, period_y):
    """Shortest periodic image of separation vectors along y (in place)."""
    if period_y:
        d[:, 1] -= period_y * np.round(d[:, 1] / period_y)
    return d


class moving_pairs:
    """The pair filter that keeps the pairs where something can move: it drops a fixed sphere
    against a fixed sphere or a wall (walls move as prescribed: no force on either side moves
    anything). Such a pair would only add a constant, fictitious elastic energy to the budget
    (the column's bed grains sit half inside its back wall) and, with wet walls, bridges that
    take a share of the liquid. A class, not a closure: an engine's checkpoint stores its data."""

    def __init__(self, fixed):
        self.fixed = np.asarray(fixed, dtype=bool)

    def __call__(self, i, j):
        fixed, n = self.fixed, len(self.fixed)
        return ~(fixed[i] & ((j >= n) | fixed[np.minimum(j, n - 1)]))


class VerletList:
    """Candidate pairs within R_i + R_j + reach + skin, rebuilt when something moved skin/2.

    reach covers the longest interaction beyond contact (d_rupt for bridges), so
    that no bridge is missed between rebuilds.
    """

    def __init__(self, radii, reach, skin, period_y=None, pair_filter=None):
        self.radii = np.asarray(radii, dtype=float)
        self.reach = float(reach)
        self.skin = float(skin)
        self.period_y = period_y
        self.pair_filter = pair_filter     # callable(i, j) -> keep mask (e.g. drop fixed-fixed)
        self.ref_pos = None
        self.ref_walls = None
        self.i = self.j = None
        self.n_builds = 0

    def needs_rebuild(self, pos, walls: Walls) -> bool:
        if self.ref_pos is None or len(self.ref_pos) != len(pos):
            return True
        d = pos - self.ref_pos
        moved = np.sqrt(np.max(np.einsum("ij,ij->i", d, d))) if len(d) else 0.0
        if len(walls):
            dw = walls.points - self.ref_walls
            moved_w = np.sqrt(np.max(np.einsum("ij,ij->i", dw, dw)))
            moved = moved + moved_w
        return moved > 0.5 * self.skin

    def build(self, pos, walls: Walls):
        n = len(pos)
        cut = self.reach + self.skin
        if n >= 2:
            i, j = self.sphere_pairs(pos, cut)
            if self.pair_filter is not None:
                keep = self.pair_filter(i, j)
                i, j = i[keep], j[keep]
        else:
            i = j = np.zeros(0, dtype=np.int64)
        wi, wj = [], []
        for w in range(len(walls)):
            gap = dot(pos - walls.points[w], walls.normals[w]) - self.radii
            near = np.nonzero(gap < cut)[0]
            if self.pair_filter is not None:
                near = near[self.pair_filter(near, np.full(len(near), n + w))]
            wi.append(near)
            wj.append(np.full(len(near), n + w, dtype=np.int64))
        self.i = np.concatenate([i] + wi).astype(np.int64)
        self.j = np.concatenate([j] + wj).astype(np.int64)
        order = np.argsort(self.keys(n, len(walls)), kind="stable")
        self.i, self.j = self.i[order], self.j[order]
        self.ref_pos = pos.copy()
        self.ref_walls = walls.points.copy()
        self.n_builds += 1
        return self.i, self.j

    def sphere_pairs(self, pos, cut):
        """Sphere pairs (i < j) with |x_j - x_i| < R_i + R_j + cut (a k-d tree)."""
        rmax = self.radii.max()
        p = pos.copy()
        if self.period_y:
            lo = p.min(axis=0)
            span = p.max(axis=0) - lo
            big = span + 4.0 * (2 * rmax + cut) + 1.0
            p -= lo
            p[:, 1] = np.mod(p[:, 1], self.period_y)
            box = np.array([big[0], self.period_y, big[2]])
            tree = cKDTree(p, boxsize=box)
        else:
            tree = cKDTree(p)
        ij = tree.query_pairs(2 * rmax + cut, output_type="ndarray")
        i, j = ij[:, 0].astype(np.int64), ij[:, 1].astype(np.int64)
        d = minimum_image(pos[j] - pos[i], self.period_y)
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        keep = dist < self.radii[i] + self.radii[j] + cut
        return i[keep], j[keep]

    def keys(self, n, n_walls):
        return self.i * (n + n_walls) + self.j



class PairTable:
    """Per-pair history arrays that survive rebuilds (matched by pair key)."""

    def __init__(self, **defaults):
        # name -> (fill value, trailing shape)
        self.defaults = defaults
        self.keys = np.zeros(0, dtype=np.int64)
        self.data = {k: np.zeros((0,) + tuple(shape), dtype=np.asarray(fill).dtype)
                     for k, (fill, shape) in defaults.items()}

    def remap(self, new_keys):
        """Carry each field from old pairs to the same pairs in the new (sorted) key list."""
        new_keys = np.asarray(new_keys, dtype=np.int64)
        if len(self.keys):
            idx = np.searchsorted(self.keys, new_keys)
            idx_c = np.minimum(idx, len(self.keys) - 1)
            found = self.keys[idx_c] == new_keys
        else:
            idx_c = np.zeros(len(new_keys), dtype=np.int64)
            found = np.zeros(len(new_keys), dtype=bool)
        for name, (fill, shape) in self.defaults.items():
            old = self.data[name]
            new = np.full((len(new_keys),) + tuple(shape), fill, dtype=old.dtype)
            if len(old):
                new[found] = old[idx_c[found]]
            self.data[name] = new
        self.keys = new_keys

    def __getitem__(self, name):
        return self.data[name]

    def __setitem__(self, name, value):
        self.data[name] = value


@dataclass
class PairGeometry:
    """Kinematics of each pair at the current step (i -> j)."""
    i: np.ndarray
    j: np.ndarray
    Ri: np.ndarray
    Rj: np.ndarray        # inf for walls
    delta: np.ndarray     # gap, negative = overlap
    n: np.ndarray         # unit normal from i to j
    branch: np.ndarray    # l: x_j - x_i, or centre-to-contact-point for a wall
    ci: np.ndarray        # centre of i -> contact point (None in the normal-only form)
    cj: np.ndarray        # centre of j -> contact point (zero for walls; None normal-only)
    vn: np.ndarray        # (v_j - v_i).n at the contact point, negative = approaching
    vt: np.ndarray        # tangential relative velocity of j w.r.t. i (None normal-only)


def pair_geometry(i, j, pos, vel, angvel, radii, walls: Walls, period_y=None, need_tangential=True):
    """Gap, normal, branch vectors and contact-point relative velocity of every pair.

    Contact point as in YADE's ScGeom: at R_i + delta/2 from centre i along n
    between spheres, on the wall plane (R_i + delta) for a wall.
    """
    n_part = len(pos)
    is_wall = j >= n_part
    jp = np.where(is_wall, 0, j)
    wj = np.where(is_wall, j - n_part, 0)
    Ri = radii[i]
    d = minimum_image(pos[jp] - pos[i], period_y)
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    n = d / np.where(dist > 0, dist, 1.0)[:, None]
    delta = dist - Ri - radii[jp]
    Rj = radii[jp].copy()
    vj = vel[jp]
    if is_wall.any():
        w = wj[is_wall]
        nw = walls.normals[w]
        n[is_wall] = -nw
        delta[is_wall] = np.einsum("ij,ij->i", pos[i[is_wall]] - walls.points[w], nw) - Ri[is_wall]
        Rj[is_wall] = np.inf
        vj = vj.copy()
        vj[is_wall] = walls.velocities[w]
    # contact point: mid-overlap between spheres, on the plane for a wall (both as YADE's ScGeom)
    vrel = vj - vel[i]
    any_wall = bool(is_wall.any())
    if not need_tangential:
        # normal forces only (the liquid engine): no contact points, no tangential velocity
        branch = d
        if any_wall:
            branch = d.copy()
            branch[is_wall] = (Ri[is_wall] + delta[is_wall])[:, None] * n[is_wall]
        vn = np.einsum("ij,ij->i", vrel, n)
        return PairGeometry(i, j, Ri, Rj, delta, n, branch, None, None, vn, None)
    ci = (Ri + np.where(is_wall, delta, 0.5 * delta))[:, None] * n
    cj = ci - d
    if any_wall:
        cj[is_wall] = 0.0
    branch = np.where(is_wall[:, None], ci, d)
    if angvel is not None:
        wjv = np.where(is_wall[:, None], 0.0, angvel[jp])
        vrel = vrel + cross(wjv, cj) - cross(angvel[i], ci)
    vn = np.einsum("ij,ij->i", vrel, n)
    vt = vrel - vn[:, None] * n
    return PairGeometry(i, j, Ri, Rj, delta, n, branch, ci, cj, vn, vt)


def contact_kinematics(g: PairGeometry, c, vel, angvel, walls: Walls, n_particles):
    """Contact points and tangential relative velocity of the pairs c (indices into g).

    Contact point as in YADE's ScGeom: mid-overlap between spheres, on the plane for a wall.
    """
    i, j = g.i[c], g.j[c]
    n, delta, Ri = g.n[c], g.delta[c], g.Ri[c]
    wall = j >= n_particles
    jp = np.where(wall, 0, j)
    ci = (Ri + np.where(wall, delta, 0.5 * delta))[:, None] * n
    cj = ci - g.branch[c]
    vj = vel[jp]
    wj = angvel[jp]
    if wall.any():
        cj[wall] = 0.0
        vj = vj.copy()
        vj[wall] = walls.velocities[j[wall] - n_particles]
        wj = np.where(wall[:, None], 0.0, wj)
    vrel = vj + cross(wj, cj) - vel[i] - cross(angvel[i], ci)
    vt = vrel - np.einsum("ij,ij->i", vrel, n)[:, None] * n
    return ci, cj, vt
