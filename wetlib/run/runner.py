"""Run a scene on a backend and write a complete, self-describing run directory.

The run is written into a temporary sibling directory and renamed into place
only when it has finished: a failed or interrupted run leaves nothing that
looks complete, and an existing result is replaced only by a finished one.
Contents: params.json (parameters, derived quantities, critical dt, versions,
git commit, backend), timeseries.csv.gz, summary.json, snapshots.npz, vtk/ (ParaView).
"""
from __future__ import annotations

import math
import os
import platform
import shutil
import subprocess
import sys
import time

import numpy as np

from .. import __version__
from ..scenes import measures
from ..physics.law.capillary import CapillaryLaw
from ..physics import portable_math
from . import atomic, checkpoint, rundir
from ..errors import BlowUp
from .progress import Progress
from .rundir import write_json
from ..physics.scene import SceneSpec

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def git_commit():
    try:
        out = subprocess.run(["git", "-C", ROOT, "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=10)
        # dirty: the code differs from the commit (results written meanwhile do not count)
        dirty = subprocess.run(["git", "-C", ROOT, "status", "--porcelain", "--untracked-files=no",
                                "--", "wetlib"], capture_output=True, text=True, timeout=10).stdout.strip()
        return out.stdout.strip() + ("+dirty" if dirty else "") if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def float_platform():
    """What fixes a run's last bits besides our code and the versions: the CPU's SIMD set, by
    which numpy and OpenBLAS choose their kernels (and so the order of their sums, and their
    exp and log), and a digest of such results. The fast engine's runs no longer depend on it
    (versions.portable_math names the arithmetic they use instead); YADE's still do."""
    import hashlib
    from numpy.core._multiarray_umath import __cpu_features__
    x = np.random.default_rng(0).random(4099) + 0.5
    m = x[:64].reshape(8, 8)
    probe = np.array([x.sum(), x @ x, np.exp(x).sum(), np.log(x).sum(), (m @ m).sum()])
    return {"simd": " ".join(sorted(k for k, on in __cpu_features__.items() if on)),
            "digest": hashlib.sha1(probe.tobytes()).hexdigest()[:16]}


def versions(backend_name):
    import matplotlib
    import scipy
    v = {"wetlib": __version__, "python": platform.python_version(), "numpy": np.__version__,
         "scipy": scipy.__version__, "matplotlib": matplotlib.__version__,
         "float_platform": float_platform(), "portable_math": portable_math.source_digest()}
    from ..engines.backends import info
    v.update(info(backend_name).versions())     # the engine's own (YADE's, numba's and threads)
    return v


def make_backend(spec: SceneSpec, backend: str):
    from ..engines.backends import make_backend as make
    return make(spec, backend)


def derived_quantities(spec: SceneSpec, be):
    p = spec.params
    mob = ~spec.fixed
    R_mean = float(np.mean(spec.radii[mob]))
    out = {"n_particles": int(mob.sum()), "n_fixed": int(spec.fixed.sum()),
           "d_mean": 2 * R_mean, "delta0": be.delta0, "critical_dt": be.dt_report.to_dict(),
           "xi": p.liquid.xi, "scene": spec.info, "duration": spec.duration}
    V_b0 = be.V_b0
    if V_b0 is not None:
        out["V_b"] = V_b0
        _, lam, d_rupt = CapillaryLaw.of(p.liquid).constants(R_mean, R_mean, V_b0)
        out["d_rupt"] = float(d_rupt)
        out["lambda_equal_mean_pair"] = float(lam)
    return out


def row_measures(spec: SceneSpec, be, volume_fixed=None):
    """One output row from the backend's current frame (and the interval that ends here)."""
    return frame_measures(spec, be.frame(), volume_fixed, interval_means(spec, be))


def keeps_interval_means(spec: SceneSpec, be) -> bool:
    """Whether this run's rows carry interval means: the scene asks, and the engine keeps them
    (EngineInfo.interval_means); YADE's rows carry the snapshot alone."""
    from ..engines.backends import info
    return spec.interval_stress and info(be.name).interval_means


def interval_means(spec: SceneSpec, be):
    """The means over the steps since the last row ({} before any step), or None where the
    run keeps none. Call once a row: it starts the next interval."""
    if not keeps_interval_means(spec, be):
        return None
    return be.interval_means() or {}


def frame_measures(spec: SceneSpec, fr, volume_fixed=None, interval=None):
    """One output row from one frame (the scene adds its own measures); interval: the means
    over the interval that ends at this frame (interval_means)."""
    pos, vel, radii, fixed, inter = fr.pos, fr.vel, fr.radii, fr.fixed, fr.pairs
    row = {"time": fr.time, "step": fr.step}
    if spec.stress_volume == "hull":
        V = volume_fixed or measures.aggregate_volume(pos, radii, fixed)
        row["volume"] = V
        if inter is not None:
            st = measures.stress_tensor(inter, V)
            for part in ("total",) + measures.PARTS:
                row["sigma_zz" if part == "total" else f"sigma_zz_{part}"] = st[part][2, 2]
            row["sigma_mean"] = float(np.trace(st["total"]) / 3.0)
    wf = fr.wall_forces
    for w, ws in enumerate(spec.walls):
        row[f"F_{ws.name}_z"] = float(wf[w][2]) if len(wf) else 0.0
        row[f"F_{ws.name}_x"] = float(wf[w][0]) if len(wf) else 0.0
    if interval is not None:
        row.update(_interval_columns(spec, interval, row.get("volume")))
    row.update(measures.counts(inter, len(pos), fr.n_bridges))
    row["bridges_formed"], row["bridges_ruptured"] = fr.bridges_formed, fr.bridges_ruptured
    if fr.liquid is not None:
        row["V_liquid_bridges"], row["V_liquid_films"] = fr.liquid["V_bridges"], fr.liquid["V_films"]
    g_norm = float(np.linalg.norm(spec.gravity))
    row.update(measures.kinetic_potential(pos, vel, radii, fixed, spec.params.material.rho,
                                          g_norm, spec.z_ref))
    if fr.energy_budget is not None:
        row["energy_budget_error"] = fr.energy_budget["budget_error"]
    for measure in spec.row_measures:
        row.update(measure(spec, fr))
    return row


def _interval_columns(spec, interval, V):
    """sigma_zz and the walls' z forces as means over the row's interval (NaN for the first
    row, which closes no interval)."""
    nan = float("nan")
    out = {}
    if V is not None:
        out["sigma_zz_interval"] = interval["sigma_V"] / V if interval else nan
    for w, ws in enumerate(spec.walls):
        out[f"F_{ws.name}_z_interval"] = float(interval["walls"][w]) if interval else nan
    return out


class EnergyGuard:
    """Stop a run whose kinetic energy outgrows the energy put into it by blowup_factor.

    Energy put in: the initial kinetic energy, the potential energy released so far, the
    capillary energy of every bridge formed (xi R_max (d_rupt + R_max) each, an upper bound
    on its pull), and the work of the moving walls. That work is bounded two ways, and the
    larger is used: a free grain hit by a wall at speed V leaves at 2V at most (0.5 M (2V)^2
    for all mobile mass M), and a jammed packing takes at most the largest wall power
    seen so far times the time elapsed. Output rows sample the wall force only at their
    end, so a wall that bounces grains between rows is seen by the first bound, one that
    squeezes them by the second. A stable run stays far below; an unstable one grows
    exponentially past it within a few rows.
    """

    def _check_overlap(self, row, fr):
        """A centre inside another body (overlap beyond the smaller radius): the simulation has
        broken down, whatever the energies say (a grain is passing through a plate)."""
        p = fr.pairs
        if p is None or "delta" not in p or not len(p["delta"]):
            return
        n = len(fr.pos)
        i, j = p["i"], p["j"]
        r_i = fr.radii[i]
        jp = np.minimum(j, n - 1)
        r_j = np.where(j < n, fr.radii[jp], np.inf)
        # a fixed grain against a wall or another fixed grain exerts nothing on anything mobile
        moving = ~(fr.fixed[i] & ((j >= n) | fr.fixed[jp]))
        if not moving.any():
            return
        depth = np.where(moving, -p["delta"] / np.minimum(r_i, r_j), -np.inf)
        k = int(np.argmax(depth))
        if depth[k] >= 1.0:
            what = "a wall" if p["j"][k] >= n else f"grain {p['j'][k]}"
            raise BlowUp(f"grain {p['i'][k]} overlaps {what} by {depth[k]:.3g} x the smaller radius at "
                         f"step {row['step']:.0f} (t = {row['time']:.4e} s), a centre inside another "
                         f"body: {self.be.dt_report.diagnosis()}")

    def __init__(self, spec: SceneSpec, be, first_row):
        self.factor = spec.params.numerics.blowup_factor
        self.spec, self.be = spec, be
        self.E_k0, self.E_p0 = first_row["E_k"], first_row["E_p"]
        R = float(np.max(spec.radii))
        self.E_cap_each = CapillaryLaw.of(spec.params.liquid).energy_bound(
            R, be.V_b0, float(np.min(spec.radii)))
        self.n_bridges0 = first_row.get("n_bridges", 0)
        mass = float(np.sum(spec.params.material.rho * 4 / 3 * math.pi * spec.radii[~spec.fixed] ** 3))
        v_wall = max([float(np.linalg.norm(w.velocity)) for w in spec.walls] + [0.0])
        self.E_wall_kinematic = 0.5 * mass * (2.0 * v_wall) ** 2
        self.P_wall_max = 0.0
        mob = ~spec.fixed
        self.lo = np.min(spec.pos[mob] - spec.radii[mob, None], axis=0)
        self.hi = np.max(spec.pos[mob] + spec.radii[mob, None], axis=0)
        self.size = max(float(np.max(self.hi - self.lo)), 4 * R)
        self.g = float(np.linalg.norm(spec.gravity))
        v0 = float(np.max(np.linalg.norm(spec.vel[mob], axis=1))) if mob.any() else 0.0
        self.v_scale = v0 + 2.0 * v_wall + 1e-2
        # a floor for scenes that start at rest: 1e-3 of the kinetic energy at 1 cm/s
        self.scale_floor = 1e-3 * mass * 1e-2 ** 2

    def _check_escape(self, row, fr):
        """A grain far outside the scene: further from the starting box than 100 box sizes plus
        ten times the free-fall and flight distance its sources allow (a blown-up grain leaves
        at hundreds of m/s; a physical one, even one fallen off the bed, stays far inside)."""
        t = row["time"]
        mob = ~fr.fixed
        if not mob.any():
            return
        reach = (100.0 * self.size + 5.0 * self.g * t * t + 10.0 * self.v_scale * t)
        d = np.max(np.maximum(self.lo - fr.pos[mob], fr.pos[mob] - self.hi), axis=1)
        k = int(np.argmax(d))
        if d[k] > reach:
            raise BlowUp(f"a grain is {d[k]:.3g} m outside the scene's starting box (allowed "
                         f"{reach:.3g} m) at step {row['step']:.0f} (t = {t:.4e} s): "
                         f"{self.be.dt_report.diagnosis()}")

    def check(self, row, fr):
        self._check_overlap(row, fr)
        self._check_escape(row, fr)
        wall_forces = fr.wall_forces
        for w, ws in enumerate(self.spec.walls):
            if len(wall_forces):
                power = portable_math.dot(wall_forces[w], ws.velocity)
                self.P_wall_max = max(self.P_wall_max, abs(power))
        W_walls = max(self.E_wall_kinematic, self.P_wall_max * row["time"])
        E_cap = (self.n_bridges0 + row.get("bridges_formed", 0)) * self.E_cap_each
        bound = (self.E_k0 + max(0.0, self.E_p0 - row["E_p"]) + W_walls + E_cap + self.scale_floor)
        if not math.isfinite(row["E_k"]) or row["E_k"] > self.factor * bound:
            raise BlowUp(f"kinetic energy {row['E_k']:.3e} J exceeds {self.factor:g} x the energy "
                         f"put in ({bound:.3e} J: initial kinetic, released potential, wall work, "
                         f"capillary) at step {row['step']:.0f} (t = {row['time']:.4e} s): "
                         f"{self.be.dt_report.diagnosis()}")


def output_grid(spec: SceneSpec):
    """Steps per output row and the number of rows that cover the scene's duration."""
    dt = spec.params.numerics.dt
    k_out = max(1, int(round(spec.output_dt / dt)))
    return k_out, max(1, int(math.ceil(spec.duration / (k_out * dt))))


def simulate(spec: SceneSpec, be, on_row=None, label=None, keeper=None, extra=None):
    """Advance the scene row by row: wall ramp, measures, energy guard, progress; stop
    early where the scene says it has come to rest (spec.at_rest).

    on_row(r, frame) is called after each row (snapshots). Returns (rows, wall seconds of the
    loop, of which seconds spent stepping). Shared by run_scene and the work-precision study,
    so both time the same work.

    keeper (checkpoint.Keeper): resume from this run's checkpoint where there is one, and save
    one between rows every keeper.every_s and when SIGTERM has arrived. `extra` (a dict of the
    caller's state, run_scene's snapshots) is saved with it and, on resume, refilled in place.
    The seconds returned include those of the runs before the resume.
    """
    dt = spec.params.numerics.dt
    k_out, n_rows = output_grid(spec)
    saved = keeper.load(be.state_classes) if keeper else None
    if saved:
        be.restore(saved["engine"])
        rows, first, before, stepping = (saved["rows"], saved["next_row"], saved["loop_s"],
                                         saved["stepping_s"])
        if extra is not None:
            extra.update(saved["extra"])
        keeper.segments = saved["segments"] + [{"step": be.step_count, "git_commit": keeper.commit}]
    else:
        rows, first, before, stepping = [row_measures(spec, be)], 1, 0.0, 0.0
        if keeper:
            keeper.segments = [{"step": 0, "git_commit": keeper.commit}]
    guard = EnergyGuard(spec, be, rows[0])
    if saved:
        guard.P_wall_max = saved["P_wall_max"]
    prog = Progress(n_rows * k_out, label, start_step=be.step_count,
                    may_stop_early=spec.at_rest is not None) if label else None
    t0 = time.perf_counter()
    for r in range(first, n_rows + 1):
        if spec.wall_ramp_time > 0:
            # piecewise-constant ramp, one value per output interval (the same on both
            # backends): the interval's mid-time over the ramp time
            t_mid = (r - 0.5) * k_out * dt
            be.set_wall_speed_factor(min(1.0, t_mid / spec.wall_ramp_time))
        t_a = time.perf_counter()
        be.advance(k_out)
        stepping += time.perf_counter() - t_a
        fr = be.frame()
        rows.append(frame_measures(spec, fr, interval=interval_means(spec, be)))
        guard.check(rows[-1], fr)
        if on_row:
            on_row(r, fr)
        if prog and r == first:
            prog.restart(be.step_count)      # the first row may hold minutes of compiling
        elif prog:
            prog.update(be.step_count, be.time)
        at_rest = spec.at_rest is not None and spec.at_rest(spec, rows)
        if keeper and not at_rest and r < n_rows and (keeper.due() or rundir.terminating()):
            keeper.save(dict(engine=be.state(), rows=rows, next_row=r + 1, stepping_s=stepping,
                             loop_s=before + time.perf_counter() - t0, P_wall_max=guard.P_wall_max,
                             extra=extra, segments=keeper.segments), be.state_classes)
            if rundir.terminating():
                print(f"stopping at row {r}: checkpoint saved in {keeper.path}; the same command "
                      "resumes from it", file=sys.stderr, flush=True)
        rundir.check_terminated()
        if at_rest:
            break                       # come to rest: the rest of the duration is wasted
    return rows, before + time.perf_counter() - t0, stepping


N_SNAPSHOTS = 6         # grain snapshots a run keeps unless told (pictures; a movie wants more)


def run_scene(spec: SceneSpec, backend: str, out_dir: str, progress=True, argv=None,
              n_snapshots=N_SNAPSHOTS, extra_meta=None, extra_summary=None,
              checkpoint_every_s=checkpoint.EVERY_S, extra_files=None):
    """Run the scene; return the summary dict. Writes out_dir atomically.

    On a resumable engine the run saves a checkpoint every checkpoint_every_s wall seconds
    (None: never) and on SIGTERM, and a run of the same scene into the same out_dir resumes
    from it (see checkpoint.py)."""
    out_dir = rundir.check_out_dir(out_dir)   # refuse a path we may not replace, first
    with rundir.exclusive(out_dir):
        return _run_locked(spec, backend, out_dir, progress, argv, n_snapshots, extra_meta,
                           extra_summary, checkpoint_every_s, extra_files or {})


def _run_locked(spec, backend, out_dir, progress, argv, n_snapshots, extra_meta, extra_summary,
                checkpoint_every_s, extra_files):
    """run_scene's transaction, its --out locked: build, run, write, commit."""
    from ..engines.backends import info
    be = make_backend(spec, backend)      # validates dt before anything is written
    dt = spec.params.numerics.dt
    k_out, n_rows = output_grid(spec)
    total = n_rows * k_out
    tmp = rundir.make_tmp(out_dir)
    keeper = None
    try:
        meta = {"scene": spec.name, "backend": backend, "params": spec.params.to_dict(),
                "scene_arguments": spec.arguments,
                "derived": derived_quantities(spec, be), "versions": versions(backend),
                "git_commit": git_commit(), "command": portable_command(argv or sys.argv),
                "steps_per_output": k_out, "n_steps": total}
        if os.environ.get("WETLIB_RECORD_HOST"):
            meta["host"] = platform.node()
        if extra_meta:
            meta.update(extra_meta)
        write_json(os.path.join(tmp, "params.json"), meta)
        for name, text in extra_files.items():       # a study row's source.diff
            atomic.write_text(os.path.join(tmp, name), text)
        if checkpoint_every_s is not None and info(backend).resumable:
            keeper = checkpoint.Keeper(out_dir, meta, checkpoint_every_s)
        snap_at = set(np.linspace(0, n_rows, n_snapshots).round().astype(int).tolist())
        focus = None
        if spec.focus_time is not None:
            focus = min(n_rows, max(1, int(round(spec.focus_time / (k_out * dt)))))
            snap_at.add(focus)
        snaps = {}
        _snapshot(spec, snaps, 0, be.frame())

        def on_row(r, fr):
            if r in snap_at:
                _snapshot(spec, snaps, r, fr)
        rows, wall, _ = simulate(spec, be, on_row, f"{spec.name}/{backend}" if progress else None,
                                 keeper, snaps)
        if keeper and len(keeper.segments) > 1:     # resumed: say from where, on which code
            meta["segments"] = keeper.segments
            write_json(os.path.join(tmp, "params.json"), meta)
        if len(rows) - 1 < n_rows:     # stopped at rest: its last row is a snapshot too
            _snapshot(spec, snaps, len(rows) - 1, be.frame())
        total = (len(rows) - 1) * k_out
        _write_csv(os.path.join(tmp, rundir.TIMESERIES), rows)
        if focus is not None:
            snaps["focus_row"] = np.array(focus)
        with atomic.replacing(os.path.join(tmp, "snapshots.npz"), binary=True) as f:
            np.savez(f, **snaps)
        _write_vtk(os.path.join(tmp, "vtk"), snaps, spec)
        summary = summarize(spec, rows)
        summary.update({"wall_s": wall, "n_steps": total, "backend": backend,
                        "particle_steps_per_s": spec.n_mobile * total / wall})
        summary.update(extra_summary or {})
        write_json(os.path.join(tmp, "summary.json"), summary)
        be.close()
        rundir.check_terminated()         # the last point at which nothing has been replaced
        rundir.commit(tmp, out_dir)
    except BlowUp:
        if keeper:      # a blow-up repeats from any checkpoint of the run: start over
            keeper.remove()
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if keeper:
        keeper.remove()
    return summary


def portable_command(argv):
    """The command line with paths inside the repository made relative to it (no machine's
    absolute paths in a committed params.json), as one pastes it back: `./wetdem run ...`
    where wetlib's command line ran (its argv[0] is wetlib/__main__.py)."""
    out = []
    argv = list(argv)
    if argv and os.path.basename(str(argv[0])) == "__main__.py" and \
            os.path.basename(os.path.dirname(os.path.abspath(str(argv[0])))) == "wetlib":
        argv[0] = "./wetdem"
    for a in argv:
        a = str(a)
        if os.path.isabs(a) and (a == ROOT or a.startswith(ROOT + os.sep)):
            a = os.path.relpath(a, ROOT)
        out.append(a)
    return out


def _snapshot(spec, snaps, r, fr):
    pos, vel, radii, fixed = fr.pos, fr.vel, fr.radii, fr.fixed
    snaps[f"pos_{r:05d}"] = pos.copy()
    snaps[f"vel_{r:05d}"] = vel.copy()
    snaps[f"time_{r:05d}"] = np.array(fr.time)
    inter = fr.pairs
    if inter is not None:
        snaps[f"pair_i_{r:05d}"] = inter["i"]
        snaps[f"pair_j_{r:05d}"] = inter["j"]
        snaps[f"pair_fn_{r:05d}"] = np.linalg.norm(inter["f_contact"], axis=1)
        if "f_capillary" in inter:
            snaps[f"pair_fcap_{r:05d}"] = np.linalg.norm(inter["f_capillary"], axis=1)
            snaps[f"pair_bridge_{r:05d}"] = np.asarray(inter["bridge"], dtype=np.int8)
    if spec.walls:      # an engine that does not say where its walls are: where they started
        snaps[f"walls_{r:05d}"] = (np.asarray(fr.wall_points, float) if fr.wall_points is not None
                                   else np.array([w.point for w in spec.walls], float))
    if "radii" not in snaps:
        snaps["radii"] = radii
        snaps["fixed"] = fixed


def _write_vtk(folder, snaps, spec):
    """The snapshots for ParaView (vtk.py); without python3-vtk9, one line and none."""
    try:
        from . import vtk
        vtk._vtk()
    except ImportError:
        print("no VTK snapshots: python3-vtk9 is not installed (make setup installs it)",
              file=sys.stderr)
        return
    vtk.write_run(folder, snaps, np.array([w.normal for w in spec.walls], float).reshape(-1, 3))


def _write_csv(path, rows):
    """The time series, gzip-compressed (a 3000-grain row's CSV is tens of MB): pandas and
    load_run read it as they read CSV. mtime 0 in the gzip header: the same rows give the same
    bytes (a resumed run equals a straight one byte for byte)."""
    import gzip
    keys = []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    with atomic.replacing(path, binary=True) as f:
        with gzip.GzipFile(filename="", mode="wb", fileobj=f, mtime=0) as z:
            z.write((",".join(keys) + "\n").encode())
            for r in rows:
                z.write((",".join(repr(float(r[k])) if k in r else "" for k in keys) + "\n").encode())


def summarize(spec: SceneSpec, rows):
    t = np.array([r["time"] for r in rows])
    out = {"scene": spec.name, "final_time": float(t[-1])}
    if "sigma_zz" in rows[-1]:
        # from the running mean over 1/25 of the run (as plotted): single-sample spikes of the
        # inertial regime would otherwise set the peak
        raw = np.array([r.get("sigma_zz", 0.0) for r in rows])
        s = measures.running_mean(raw)
        out["peak_sigma_zz_raw"] = float(raw.max())
        k = int(np.argmax(s))
        out.update({"peak_sigma_zz": float(s[k]), "time_of_peak": float(t[k]),
                    "final_sigma_zz": float(s[-1])})
        # plateau: mean stress while it stays above 80 % of the peak
        hi = s >= 0.8 * s[k]
        out["plateau_sigma_zz"] = float(s[hi].mean()) if s[k] > 0 else 0.0
        # failure: first time after the peak that the stress falls below half the peak
        after = np.nonzero((np.arange(len(s)) > k) & (s < 0.5 * s[k]))[0]
        out["time_to_failure"] = float(t[after[0]]) if len(after) and s[k] > 0 else None
    nb = [r.get("n_bridges", 0) for r in rows]
    # formed and ruptured separately: a net change (initial - final) would hide both, and
    # read as a negative loss where bridges were gained
    out.update({"bridges_initial": int(nb[0]), "bridges_final": int(nb[-1]),
                "bridges_formed": int(rows[-1].get("bridges_formed", 0) - rows[0].get("bridges_formed", 0)),
                "bridges_ruptured": int(rows[-1].get("bridges_ruptured", 0)
                                        - rows[0].get("bridges_ruptured", 0))})
    for k in ("runout", "height", "n_off_bed", "n_clusters", "n_singles", "largest_fragment",
              "largest_fragment_grains", "energy_budget_error"):
        if k in rows[-1]:
            out["final_" + k if not k.startswith("final") else k] = rows[-1][k]
    if "energy_budget_error" in rows[-1]:
        from .. import ENERGY_BUDGET_VERSION
        out["max_energy_budget_error"] = float(max(r["energy_budget_error"] for r in rows))
        out["energy_budget_version"] = ENERGY_BUDGET_VERSION
    if spec.summarize is not None:
        out.update(spec.summarize(spec, rows))
    return out
