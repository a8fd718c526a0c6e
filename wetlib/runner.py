"""Run a scene on a backend and write a complete, self-describing run directory.

The run is written into a temporary sibling directory and renamed into place
only when it has finished: a failed or interrupted run leaves nothing that
looks complete, and an existing result is replaced only by a finished one.
Contents: params.json (parameters, derived quantities, critical dt, versions,
git commit, backend), timeseries.csv, summary.json, snapshots.npz, vtk/ (ParaView).
"""
from __future__ import annotations

import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time

import numpy as np

from . import __version__, measures
from .forces import bridge_radius, decay_length, rupture_distance
from .scenes import SceneSpec

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def git_commit():
    try:
        out = subprocess.run(["git", "-C", ROOT, "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=10)
        dirty = subprocess.run(["git", "-C", ROOT, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return out.stdout.strip() + ("+dirty" if dirty else "") if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def versions(backend_name):
    import matplotlib
    import scipy
    v = {"wetlib": __version__, "python": platform.python_version(), "numpy": np.__version__,
         "scipy": scipy.__version__, "matplotlib": matplotlib.__version__}
    if backend_name == "yade":
        from .yade_env import yade_version
        v["yade"] = yade_version()
    return v


def make_backend(spec: SceneSpec, backend: str):
    if backend == "reference":
        from .backends import ReferenceBackend
        return ReferenceBackend(spec)
    if backend == "yade":
        from .yade_backend import YadeBackend
        return YadeBackend(spec)
    raise ValueError(f"backend = {backend!r}: allowed values are 'reference', 'yade'")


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
        out["d_rupt"] = float(rupture_distance(V_b0, p.liquid.theta))
        out["lambda_equal_mean_pair"] = float(decay_length(V_b0, float(bridge_radius(R_mean, R_mean)),
                                                           1.0, p.liquid.lambda_c))
    return out


def write_json(path, data):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(data, f, indent=2, sort_keys=True, default=_jsonable)
    os.replace(tmp, path)


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x))


class Progress:
    """Steps, simulated time, rate and time left on stderr, every few seconds."""

    def __init__(self, total_steps, label, every_s=5.0, stream=sys.stderr):
        self.total, self.label, self.every, self.stream = total_steps, label, every_s, stream
        self.t0 = self.last = time.perf_counter()

    def update(self, step, sim_time, force=False):
        now = time.perf_counter()
        if not force and now - self.last < self.every:
            return
        self.last = now
        rate = step / max(now - self.t0, 1e-9)
        left = (self.total - step) / rate if rate > 0 else math.inf
        print(f"[{self.label}] step {step}/{self.total}  t = {sim_time:.4e} s  "
              f"{rate:.0f} steps/s  ~{left:.0f} s left", file=self.stream, flush=True)


def row_measures(spec: SceneSpec, be, volume_fixed=None):
    pos, vel, radii, fixed = be.state()
    inter = be.interactions()
    row = {"time": be.time, "step": be.step_count}
    if spec.stress_volume == "hull":
        V = volume_fixed or measures.aggregate_volume(pos, radii, fixed)
        row["volume"] = V
        if inter is not None:
            st = measures.stress_tensor(inter, V)
            for part in ("total",) + measures.PARTS:
                row["sigma_zz" if part == "total" else f"sigma_zz_{part}"] = st[part][2, 2]
            row["sigma_mean"] = float(np.trace(st["total"]) / 3.0)
    wf = be.wall_forces()
    for w, ws in enumerate(spec.walls):
        row[f"F_{ws.name}_z"] = float(wf[w][2]) if len(wf) else 0.0
        row[f"F_{ws.name}_x"] = float(wf[w][0]) if len(wf) else 0.0
    row.update(measures.counts(inter, len(pos), be.n_bridges()))
    g_norm = float(np.linalg.norm(spec.gravity))
    row.update(measures.kinetic_potential(pos, vel, radii, fixed, spec.params.material.rho,
                                          g_norm, spec.z_ref))
    budget = be.energy_budget()
    if budget is not None:
        row["energy_budget_error"] = budget["budget_error"]
    if spec.name == "column":
        row.update(measures.column_shape(pos, radii, fixed, spec.info["L0"]))
    if spec.name == "impact":
        row.update(measures.fragments(be.bridge_pairs(), len(pos), fixed))
    return row


class EnergyGuard:
    """Stop a run whose kinetic energy outgrows every source of it by blowup_factor.

    Sources: the initial kinetic energy, the potential energy released so far, the work
    the moving walls can have done (|F . v| dt summed over rows) and the capillary energy
    stored in the initial bridges (xi R_max d_rupt each, an upper bound on their pull).
    A stable run stays far below; an unstable one grows exponentially past it within a
    few rows.
    """

    def __init__(self, spec: SceneSpec, be, first_row):
        self.factor = spec.params.numerics.blowup_factor
        self.spec, self.be = spec, be
        self.E_k0, self.E_p0 = first_row["E_k"], first_row["E_p"]
        R = float(np.max(spec.radii))
        d_rupt = 0.0 if be.V_b0 is None else float(rupture_distance(be.V_b0, spec.params.liquid.theta))
        self.E_cap = be.n_bridges() * spec.params.liquid.xi * R * (d_rupt + R)
        self.W_walls = 0.0
        # a floor for scenes that start at rest: 1e-3 of the kinetic energy at 1 cm/s
        self.scale_floor = 1e-3 * float(np.sum(spec.params.material.rho * 4 / 3 * math.pi
                                              * spec.radii[~spec.fixed] ** 3)) * 1e-2 ** 2

    def check(self, row, dt_row):
        wf = self.be.wall_forces()
        for w, ws in enumerate(self.spec.walls):
            if len(wf):
                self.W_walls += abs(float(np.dot(wf[w], ws.velocity))) * dt_row
        bound = (self.E_k0 + max(0.0, self.E_p0 - row["E_p"]) + self.W_walls + self.E_cap
                 + self.scale_floor)
        if not math.isfinite(row["E_k"]) or row["E_k"] > self.factor * bound:
            from .reference import BlowUp
            rep = self.be.dt_report
            raise BlowUp(f"kinetic energy {row['E_k']:.3e} J exceeds {self.factor:g} x its sources "
                         f"({bound:.3e} J) at step {row['step']:.0f} (t = {row['time']:.4e} s): "
                         f"dt = {rep.dt:.3e} s is {rep.dt / rep.critical:.2f} x the critical step of "
                         f"the '{rep.limiting}' term ({rep.critical:.3e} s); reduce dt")


def output_grid(spec: SceneSpec):
    """Steps per output row and the number of rows that cover the scene's duration."""
    dt = spec.params.numerics.dt
    k_out = max(1, int(round(spec.output_dt / dt)))
    return k_out, max(1, int(math.ceil(spec.duration / (k_out * dt))))


def simulate(spec: SceneSpec, be, on_row=None, label=None):
    """Advance the scene row by row: wall ramp, measures, energy guard, progress.

    on_row(r, be) is called after each row (snapshots). Returns (rows, wall seconds of the
    loop, of which seconds spent stepping). Shared by run_scene and the work-precision study,
    so both time the same work.
    """
    dt = spec.params.numerics.dt
    k_out, n_rows = output_grid(spec)
    rows = [row_measures(spec, be)]
    guard = EnergyGuard(spec, be, rows[0])
    prog = Progress(n_rows * k_out, label) if label else None
    t0 = time.perf_counter()
    stepping = 0.0
    for r in range(1, n_rows + 1):
        if spec.wall_ramp_time > 0:
            # piecewise-constant ramp, one value per output interval (the same on both
            # backends): the interval's mid-time over the ramp time
            t_mid = (r - 0.5) * k_out * dt
            be.set_wall_speed_factor(min(1.0, t_mid / spec.wall_ramp_time))
        t_a = time.perf_counter()
        be.advance(k_out)
        stepping += time.perf_counter() - t_a
        rows.append(row_measures(spec, be))
        guard.check(rows[-1], k_out * dt)
        if on_row:
            on_row(r, be)
        if prog:
            prog.update(be.step_count, be.time)
    return rows, time.perf_counter() - t0, stepping


def run_scene(spec: SceneSpec, backend: str, out_dir: str, progress=True, argv=None,
              n_snapshots=6, extra_meta=None):
    """Run the scene; return the summary dict. Writes out_dir atomically."""
    be = make_backend(spec, backend)      # validates dt before anything is written
    dt = spec.params.numerics.dt
    k_out, n_rows = output_grid(spec)
    total = n_rows * k_out
    parent = os.path.dirname(os.path.abspath(out_dir)) or "."
    os.makedirs(parent, exist_ok=True)
    tmp = os.path.join(parent, f".{os.path.basename(out_dir)}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    try:
        meta = {"scene": spec.name, "backend": backend, "params": spec.params.to_dict(),
                "derived": derived_quantities(spec, be), "versions": versions(backend),
                "git_commit": git_commit(), "command": argv or sys.argv,
                "steps_per_output": k_out, "n_steps": total, "host": platform.node()}
        if extra_meta:
            meta.update(extra_meta)
        write_json(os.path.join(tmp, "params.json"), meta)
        snap_at = set(np.linspace(0, n_rows, n_snapshots).round().astype(int).tolist())
        focus = None
        if spec.focus_time is not None:
            focus = min(n_rows, max(1, int(round(spec.focus_time / (k_out * dt)))))
            snap_at.add(focus)
        snaps = {}
        _snapshot(snaps, 0, be)

        def on_row(r, be):
            if r in snap_at:
                _snapshot(snaps, r, be)
        rows, wall, _ = simulate(spec, be, on_row, f"{spec.name}/{backend}" if progress else None)
        _write_csv(os.path.join(tmp, "timeseries.csv"), rows)
        if focus is not None:
            snaps["focus_row"] = np.array(focus)
        np.savez(os.path.join(tmp, "snapshots.npz"), **snaps)
        _write_vtk(os.path.join(tmp, "vtk"), snaps)
        summary = summarize(spec, rows)
        summary.update({"wall_s": wall, "n_steps": total, "backend": backend,
                        "particle_steps_per_s": spec.n_mobile * total / wall})
        write_json(os.path.join(tmp, "summary.json"), summary)
        be.close()
        if os.path.exists(out_dir):
            old = tmp + ".old"
            os.replace(out_dir, old)
            os.replace(tmp, out_dir)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out_dir)
        return summary
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _snapshot(snaps, r, be):
    pos, vel, radii, fixed = be.state()
    snaps[f"pos_{r:05d}"] = pos.copy()
    snaps[f"vel_{r:05d}"] = vel.copy()
    snaps[f"time_{r:05d}"] = np.array(be.time)
    inter = be.interactions()
    if inter is not None:
        snaps[f"pair_i_{r:05d}"] = inter["i"]
        snaps[f"pair_j_{r:05d}"] = inter["j"]
        snaps[f"pair_fn_{r:05d}"] = np.linalg.norm(inter["f_contact"], axis=1)
    if "radii" not in snaps:
        snaps["radii"] = radii
        snaps["fixed"] = fixed


def _write_vtk(folder, snaps):
    from .vtk import write_points
    os.makedirs(folder)
    for key in sorted(k for k in snaps if k.startswith("pos_")):
        tag = key[len("pos_"):]
        write_points(os.path.join(folder, f"snap_{tag}.vtk"), snaps[key], snaps["radii"],
                     snaps[f"vel_{tag}"], snaps["fixed"], float(snaps[f"time_{tag}"]))


def _write_csv(path, rows):
    keys = []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(",".join(keys) + "\n")
        for r in rows:
            f.write(",".join(repr(float(r[k])) if k in r else "" for k in keys) + "\n")
    os.replace(tmp, path)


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
    out.update({"bridges_initial": int(nb[0]), "bridges_final": int(nb[-1]),
                "bridges_lost": int(nb[0] - nb[-1])})
    for k in ("runout", "height", "n_fragments", "largest_fragment", "energy_budget_error"):
        if k in rows[-1]:
            out["final_" + k if not k.startswith("final") else k] = rows[-1][k]
    if "energy_budget_error" in rows[-1]:
        out["max_energy_budget_error"] = float(max(r["energy_budget_error"] for r in rows))
    if spec.name == "column":
        Ep0 = rows[0]["E_p"] - 0.0
        out["E_p0"] = Ep0
        out["peak_E_cx_over_Ep0"] = float(max(r["E_cx"] for r in rows) / Ep0)
        out["peak_E_cz_over_Ep0"] = float(max(r["E_cz"] for r in rows) / Ep0)
        out["final_height_over_H0"] = rows[-1]["height"] / spec.info["H0"]
        # has the deposit come to rest? (runouts are final only when this is small)
        out["final_E_k_over_Ep0"] = rows[-1]["E_k"] / Ep0
    return out
