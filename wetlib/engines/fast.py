"""The `fast` engine: the reference engine's model, stepped by compiled kernels (numba).

Set-up, wetting and the measures at output rows (energies, pair forces) are the reference
engine's own code, inherited; what runs every step is compiled (`fast_kernels.py`): the
neighbour cells, the whole force law and the leapfrog. So the two engines share every
decision but the arithmetic of the step, and a test holds them equal to round-off.

Threads: `set_threads(n)`. The result is bitwise the same for every thread count (see the
two-pass scheme in fast_kernels.py); a test checks it.
"""
from __future__ import annotations

import os
import types

import numpy as np

from . import fast_kernels as K
from . import kernel_records as records
from .neighbours import VerletList
from .reference import ReferenceEngine
from ..physics.law import migration, rolling, willett


def _keep_openmp_threads():
    """Start numba's OpenMP thread pool now, then give the process back its OpenMP setting.

    Starting its pool, numba sets libgomp's default thread count to every core; YADE, which
    shares libgomp in the same process, would then run with that many threads (unlike its
    OMP_NUM_THREADS = 1 default, see wetlib/__init__.py): slower on two cores, and its sums
    no longer repeat bit for bit. numba's own loops name their thread count explicitly, so
    they are unaffected (tests/test_fast_engine.py checks both).
    """
    import ctypes
    import ctypes.util
    global _POOL_STARTED
    if _POOL_STARTED:
        return
    import numba
    from numba.np.ufunc import parallel
    parallel._launch_threads()
    _POOL_STARTED = True
    name = ctypes.util.find_library("gomp")
    if parallel.threading_layer() == "omp" and name:
        ctypes.CDLL(name).omp_set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    # one thread unless asked (numba's own default is every core: two runs side by side, as
    # `make -j2` starts them, would then fight for the cores: a 60-grain impact took 64 s, not 1.8)
    numba.set_num_threads(_REQUESTED or 1)


_NO_INTERVAL = np.zeros(0)        # the interval sums' place when the scene keeps none
_POOL_STARTED = False
_REQUESTED = None
_SAID = []


def _cache_dirs():
    """Where numba keeps the compiled kernels: beside the source, or under NUMBA_CACHE_DIR."""
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__")
    return [here] + ([os.environ["NUMBA_CACHE_DIR"]] if os.environ.get("NUMBA_CACHE_DIR") else [])


def _say_if_compiling(stream=None):
    """One line before the first run on a machine compiles the kernels (minutes, silent
    otherwise: the first progress line then read "3 steps/s, ~20576 s left")."""
    import sys
    if _SAID:
        return
    _SAID.append(True)
    for d in _cache_dirs():
        for folder, _, files in os.walk(d):
            if any(f.startswith("fast_kernels.") and f.endswith(".nbi") for f in files):
                return
    print("compiling the fast engine's kernels, once per clone of the repository: about 2 min "
          f"(numba's cache: {_cache_dirs()[-1]})", file=stream or sys.stderr, flush=True)


def set_threads(n):
    """Threads for the compiled loops (1 .. the cores numba sees)."""
    import numba
    from ..errors import ParameterError
    top = numba.config.NUMBA_NUM_THREADS
    if not isinstance(n, int) or not 1 <= n <= top:
        raise ParameterError(f"threads = {n!r} is outside the allowed range [1, {top}]")
    global _REQUESTED
    _REQUESTED = n
    numba.set_num_threads(n)


def max_threads():
    import numba
    return numba.config.NUMBA_NUM_THREADS


def get_threads():
    """The threads the next engine step runs on (1 unless set_threads asked for more)."""
    import numba
    return numba.get_num_threads() if _POOL_STARTED else (_REQUESTED or 1)


class CellList(VerletList):
    """The reference's Verlet list, with its sphere pairs from a compiled cell list (O(N))."""

    def sphere_pairs(self, pos, cut):
        return K.sphere_pairs(np.ascontiguousarray(pos), self.radii, float(cut),
                              float(self.period_y or 0.0))


class FastEngine(ReferenceEngine):
    neighbour_list = CellList

    def __init__(self, *args, **kw):
        _keep_openmp_threads()
        _say_if_compiling()
        super().__init__(*args, **kw)
        self.acc = np.zeros(8)

    # -------------------------------------------------------------- pair arrays
    def _rebuild(self):
        self._collect_counts()
        super()._rebuild()
        v = self.verlet
        n, npair = self.n, len(v.i)
        self.ip = np.searchsorted(v.i, np.arange(n + 1)).astype(np.int64)
        sphere = v.j < n
        jorder = np.nonzero(sphere)[0]
        jorder = jorder[np.argsort(v.j[jorder], kind="stable")]
        self.jorder = jorder.astype(np.int64)
        self.jp = np.searchsorted(v.j[jorder], np.arange(n + 1)).astype(np.int64)
        self.wall_pairs = np.nonzero(~sphere)[0].astype(np.int64)
        self.fj = np.zeros((npair, 3))
        self.ti = np.zeros((npair, 3))
        self.tj = np.zeros((npair, 3))
        # 2 where the pair was a contact last step: a spring carried over by the remap
        held = np.any(self.contacts["u"] != 0, axis=1)
        if self.rolling:
            held |= np.any(self.contacts["m_r"] != 0, axis=1)
        self.cflag = np.where(held, 2, 0).astype(np.int64)
        self.rec = np.zeros((npair, 14))
        self.esc = np.zeros((npair, K.ESC_COLUMNS))
        self.eterm = np.zeros((npair, 8))
        self.formed = np.zeros(npair, dtype=np.int64)
        self.ruptured = np.zeros(npair, dtype=np.int64)

    def _collect_counts(self):
        if getattr(self, "formed", None) is not None and self.bridges is not None:
            self.bridges.add_events(self.formed, self.ruptured)

    def _prm(self):
        return law_vectors(self.p, self.dt, self.delta0, self.bridges, float(self.period_y or 0.0),
                           0.5 * self.verlet.skin, self.track_energy, self.external_force is not None,
                           self.interval_sums is not None)

    # ------------------------------------------------------------------- steps
    def step(self):
        self.run(1)

    @property
    def last(self):
        """The last step's pair geometry and forces (built on demand: a copy of pair arrays)."""
        if self._last_stale:
            self._sync_last()
        return self._last

    @last.setter
    def last(self, value):
        self._last, self._last_stale = value, False

    def _advance(self, n_steps, record=True):
        """n_steps compiled steps, rebuilding the neighbour list whenever it must; record: keep
        the last step's pair geometry and forces (for `last` and the frames)."""
        left = int(n_steps)
        # a writable copy: numba compiles a read-only array (a broadcast view) as another type,
        # a second ~80 s compilation of run_steps that compile_kernels would not have paid
        ext = (np.zeros((0, 3)) if self.external_force is None
               else np.array(np.broadcast_to(self.external_force, (self.n, 3)), dtype=float))
        while left > 0:
            if self.verlet.needs_rebuild(self.pos, self.walls):
                self._rebuild()
            done = K.run_steps(left, *self._records(ext, record), self.acc,
                               _NO_INTERVAL if self.interval_sums is None else self.interval_sums,
                               *self._prm())
            self.step_count += done
            self.time += done * self.dt
            left -= done
            if done == 0:        # cannot happen: the first step of a call is never refused
                raise RuntimeError("fast engine: a compiled call made no step")
        self._collect_counts()
        self._sync_energy()
        if record:
            self._last_stale = True
        else:
            self.last = None       # not recorded: no stale pair arrays under `last`

    def _records(self, ext, record):
        """The state the kernels step, as the named records of kernel_records.py: views of
        this engine's arrays, so that the kernels update them in place."""
        v, w = self.verlet, self.walls
        bodies = records.Bodies(self.pos, self.vel, self.angvel, self.radii, self.inv_m,
                                self.inv_I, self.g_mobile, ext, v.ref_pos)
        walls = records.Walls(w.points, w.normals, w.velocities, v.ref_walls, self.wall_force)
        pairs = records.Pairs(v.i, v.j, self.ip, self.jp, self.jorder, self.wall_pairs,
                              self.cflag, self.fj, self.ti, self.tj,
                              self.rec if record else self.rec[:0], self.esc, self.eterm)
        return (bodies, walls, pairs, records.contacts(self.contacts),
                records.bridges(self.bridges, self.formed, self.ruptured))

    def run(self, n_steps, every=None, callback=None):
        n_steps = int(n_steps)
        if self.body_force is None and not callback:
            self._advance(n_steps)
        else:
            # a Python-side force (packing preparation) or callback: step by step
            base = self.external_force
            for s in range(n_steps):
                if self.body_force is not None:
                    f = self.body_force(self)
                    self.external_force = f if base is None else base + f
                self._advance(1, record=s == n_steps - 1)
                self.external_force = base
                if every and self.step_count % every == 0:
                    self.check_finite()
                    if callback is not None:
                        callback(self)
        self.check_finite()

    def _sync_energy(self):
        e = self.energy
        e["D_normal"], e["D_tangential"] = float(self.acc[K.A_DN]), float(self.acc[K.A_DT])
        e["D_lubrication"], e["W_capillary"] = float(self.acc[K.A_DL]), float(self.acc[K.A_WC])
        e["W_walls"] = float(self.acc[K.A_WW])
        self._E_t_spring = float(self.acc[K.A_ET])
        if self.rolling:
            e["D_rolling"], self._E_r_spring = float(self.acc[K.A_DR]), float(self.acc[K.A_ER])

    def _sync_last(self):
        """The last step's pair geometry and forces, in the reference's `last` layout."""
        v, r = self.verlet, self.rec
        c = np.nonzero(self.cflag == 2)[0]
        g = types.SimpleNamespace(i=v.i, j=v.j, delta=r[:, 0].copy(), n=r[:, 1:4].copy(),
                                  branch=r[:, 4:7].copy(), vn=r[:, 7].copy())
        wet = self.bridges is not None
        self._last = dict(g=g, c=c, fn=r[:, 11].copy(), ft=r[c, 8:11].copy(),
                          fc=r[:, 12].copy() if wet else None, fv=r[:, 13].copy() if wet else None)
        self._last_stale = False


def law_vectors(p, dt, delta0, bridges, period_y, half_skin, energy=False, external=False,
                interval=False):
    """The compiled kernels' parameter vector `prm` and flag vector `flg` (their slots are
    named in fast_kernels.py), from a run's parameters and its bridge state (None when dry)."""
    mat, liq, num = p.material, p.liquid, p.numerics
    b = bridges
    known = b is not None and b.V_b0 is not None
    prm = np.array([dt, mat.kn, mat.kt, mat.gamma_n, mat.gamma_t, mat.mu, liq.xi, liq.eta, delta0,
                    b.V_b0 if known else 0.0, liq.lambda_c, period_y, half_skin, mat.mu_r,
                    mat.eta_r, liq.theta])
    flg = np.array([num.clip_normal, num.coulomb == "elastic", b is not None,
                    b is not None and b.wetted, liq.wet_walls, energy, external,
                    rolling.needed(p), willett.needed(p), interval,
                    migration.needed(p) and b is not None and b.film is not None], dtype=np.int64)
    return prm, flg


def available():
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def compile_kernels():
    """Compile (or load from numba's on-disk cache) every kernel: a tiny wet run with a wall,
    periodic y and a fixed sphere touches each of them. Returns the seconds it took."""
    import time
    from .neighbours import Walls
    from ..physics.params import Liquid, Params
    t0 = time.perf_counter()
    R = 5e-4
    e = FastEngine([[0, 0, R], [0, 2 * R, R], [2 * R, 0, R]], [R, R, R],
                   Params(liquid=Liquid(V_b=1e-12)), period_y=8 * R,
                   walls=Walls.from_list([((0, 0, 0), (0, 0, 1), (0, 0, 0))]),
                   fixed=[False, False, True])
    e.wet()
    e.run(2)
    # the YADE liquid engine's kernels, on the same pairs and bridges (its axes are buffers of
    # array.array, as yade_backend reads them)
    from array import array
    v = e.verlet
    w = e.walls
    x = [np.frombuffer(array("d", e.pos[:, a].tolist()), float) for a in range(3)]
    K.liquid_state(*x, e.pos.copy(), e.pos.copy(), e.vel.copy(), 1e-8, e.pos, w.points, w.points)
    npair = len(v.i)
    cnt = np.zeros(npair, dtype=np.int64)
    hand = records.Handover(np.zeros((npair, 3)), np.zeros(npair), np.zeros(npair),
                            np.zeros((e.n + len(w), 3)), np.zeros(e.n, dtype=np.bool_),
                            np.zeros(e.n, dtype=np.int64), np.zeros((e.n, 3)),
                            np.zeros(e.n, dtype=np.int64))
    K.liquid_forces(v.i, v.j, e.pos, e.vel, e.radii, e.fixed,
                    records.Walls(w.points, w.normals, w.velocities, v.ref_walls, hand.tot[e.n:]),
                    records.bridges(e.bridges, cnt, cnt.copy()), hand, *e._prm())
    return time.perf_counter() - t0


if __name__ == "__main__":      # `python3 -m wetlib.engines.fast`: make setup pays the JIT cost once
    if available():
        print(f"fast engine: kernels compiled or loaded from cache in {compile_kernels():.1f} s")
    else:
        print("fast engine: numba is not installed (make setup installs python3-numba)")
