"""Experiment (issue 43): the floor under the fast engine's pair pass, in instructions.

Issue 43 measured a minimal fused numba kernel on the bench's 1000-grain wet aggregate (contact,
spring history, capillary, lubrication, leapfrog; no rebuilds, no budget, no recording): 404
instructions a force-carrying pair, before the engine left its idle pairs out. This script
writes that kernel again on today's law functions (fast_kernels' compiled parts) and counts it
the way `make bench-instr` counts the engine (callgrind, steps 100 to 300, generic x86-64, one
thread), twice: visiting every pair of the neighbour list, and visiting only the pairs the
engine's own sub-list keeps (`fast_kernels._near_pairs`). What it leaves out: bridge formation
(a bridge forms at contact: a handful a step here), the flags of the other parts, the wall
sums, the rebuild and sub-list checks, recording. It checks itself against the engine: one
step from the same state gives the same velocities and spins (printed; it stops beyond 1e-9
relative; they have been bit for bit).

It is a measurement, not an engine: no run uses it.
The engine's own two wet cases are counted in the same run (as `make bench-instr` counts them),
so the table holds the floor and the engine side by side.
Run: /usr/bin/python3 bench/experiments/minimal_kernel.py [--cpu haswell]   (writes
results/bench/experiments/minimal_kernel[_CPU].csv; 10-20 minutes, most of it valgrind)
"""
import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
OUT = os.path.join(ROOT, "results", "bench", "experiments", "minimal_kernel.csv")
WARM, STEPS = 100, 200

from numba import njit, prange  # noqa: E402

sys.path.insert(0, ROOT)
from wetlib.drivers import bench_instr  # noqa: E402
from wetlib.engines import fast_kernels as K  # noqa: E402


@njit(cache=True, parallel=True, error_model="numpy")
def minimal_steps(n_steps, I, J, act, ip, jp, jorder, pos, vel, angvel, radii, inv_m, inv_I,
                  g, wpts, wnrm, wvel, u, n_prev, alive, Rb, lam, d_rupt, fj, ti, tj, cflag, prm):
    n = pos.shape[0]
    dt, kn, kt = prm[K.P_DT], prm[K.P_KN], prm[K.P_KT]
    gn, gt, mu = prm[K.P_GN], prm[K.P_GT], prm[K.P_MU]
    xi, eta, d0 = prm[K.P_XI], prm[K.P_ETA], prm[K.P_DELTA0]
    for step in range(n_steps):
        for q in prange(act.shape[0]):
            k = act[q]
            i, j = I[k], J[k]
            Ri = radii[i]
            wall = j >= n
            if wall:
                delta, n0, n1, n2 = K._wall_gap(i, j - n, pos, Ri, wpts, wnrm)
                vj0, vj1, vj2 = wvel[j - n, 0], wvel[j - n, 1], wvel[j - n, 2]
                wj0 = wj1 = wj2 = 0.0
                b0, b1, b2 = (Ri + delta) * n0, (Ri + delta) * n1, (Ri + delta) * n2
            else:
                b0, b1, b2 = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2]
                delta, n0, n1, n2 = K._sphere_gap(b0, b1, b2, b0 * b0 + b1 * b1 + b2 * b2,
                                                  Ri, radii[j])
                vj0, vj1, vj2 = vel[j, 0], vel[j, 1], vel[j, 2]
                wj0, wj1, wj2 = angvel[j, 0], angvel[j, 1], angvel[j, 2]
            vn = (vj0 - vel[i, 0]) * n0 + (vj1 - vel[i, 1]) * n1 + (vj2 - vel[i, 2]) * n2
            F = 0.0
            ft0 = ft1 = ft2 = 0.0
            contact = delta <= 0.0
            if contact:
                F = K.normal_contact_force(delta, vn, kn, gn, True)
                a = Ri + (delta if wall else 0.5 * delta)
                ci0, ci1, ci2 = a * n0, a * n1, a * n2
                if wall:
                    cj0 = cj1 = cj2 = 0.0
                else:
                    cj0, cj1, cj2 = ci0 - b0, ci1 - b1, ci2 - b2
                wi0, wi1, wi2 = angvel[i, 0], angvel[i, 1], angvel[i, 2]
                v0, v1, v2 = K._slip_velocity(vel[i, 0], vel[i, 1], vel[i, 2], wi0, wi1, wi2,
                                              vj0, vj1, vj2, wj0, wj1, wj2, ci0, ci1, ci2,
                                              cj0, cj1, cj2, n0, n1, n2)
                spin = 0.5 * dt * (n0 * (wi0 + wj0) + n1 * (wi1 + wj1) + n2 * (wi2 + wj2))
                u0, u1, u2 = K.rotate_spring(u[k, 0], u[k, 1], u[k, 2], n_prev[k, 0],
                                             n_prev[k, 1], n_prev[k, 2], n0, n1, n2, spin)
                ft0, ft1, ft2, u0, u1, u2 = K.tangential_force(u0, u1, u2, v0, v1, v2, F, kt,
                                                               gt, mu, dt, False)
                u[k, 0], u[k, 1], u[k, 2] = u0, u1, u2
                n_prev[k, 0], n_prev[k, 1], n_prev[k, 2] = n0, n1, n2
                ti[k, 0] = ci1 * -ft2 - ci2 * -ft1
                ti[k, 1] = ci2 * -ft0 - ci0 * -ft2
                ti[k, 2] = ci0 * -ft1 - ci1 * -ft0
                tj[k, 0] = cj1 * ft2 - cj2 * ft1
                tj[k, 1] = cj2 * ft0 - cj0 * ft2
                tj[k, 2] = cj0 * ft1 - cj1 * ft0
            elif cflag[k] == 2:
                u[k, 0] = u[k, 1] = u[k, 2] = 0.0
            if alive[k] and delta > d_rupt[k]:
                alive[k] = False
            if alive[k]:
                F += K.capillary_force(delta, Rb[k], xi, lam[k], d_rupt[k])
                F += K.viscous_force(delta, vn, Rb[k], eta, d0)
            cflag[k] = 2 if contact else (1 if alive[k] else 0)
            fj[k, 0] = F * n0 + ft0
            fj[k, 1] = F * n1 + ft1
            fj[k, 2] = F * n2 + ft2
        # the per-grain sums and leapfrog of fast_kernels._steps, copied on purpose: inline in
        # the engine's step, not a function this floor could call
        for p in prange(n):
            f0 = f1 = f2 = t0 = t1 = t2 = 0.0
            for k in range(ip[p], ip[p + 1]):
                a = cflag[k]
                if a:
                    f0 -= fj[k, 0]
                    f1 -= fj[k, 1]
                    f2 -= fj[k, 2]
                    if a == 2:
                        t0 += ti[k, 0]
                        t1 += ti[k, 1]
                        t2 += ti[k, 2]
            for q in range(jp[p], jp[p + 1]):
                k = jorder[q]
                a = cflag[k]
                if a:
                    f0 += fj[k, 0]
                    f1 += fj[k, 1]
                    f2 += fj[k, 2]
                    if a == 2:
                        t0 += tj[k, 0]
                        t1 += tj[k, 1]
                        t2 += tj[k, 2]
            vel[p, 0] += (f0 * inv_m[p] + g[p, 0]) * dt
            vel[p, 1] += (f1 * inv_m[p] + g[p, 1]) * dt
            vel[p, 2] += (f2 * inv_m[p] + g[p, 2]) * dt
            angvel[p, 0] += t0 * inv_I[p] * dt
            angvel[p, 1] += t1 * inv_I[p] * dt
            angvel[p, 2] += t2 * inv_I[p] * dt
            pos[p, 0] += vel[p, 0] * dt
            pos[p, 1] += vel[p, 1] * dt
            pos[p, 2] += vel[p, 2] * dt


CHILD = r'''
import sys
sys.path.insert(0, {root!r})
sys.path.insert(0, {here!r})
import numpy as np
from wetlib.drivers.bench import bench_spec
from wetlib.run.runner import make_backend
from wetlib.engines import fast_kernels as K
from minimal_kernel import minimal_steps

near_only, steps, check, count_pairs = map(int, sys.argv[1:5])
be = make_backend(bench_spec(1000, True, 1, "scene"), "fast")
e = be.engine
e.track_energy = False
be.advance({warm})
v, L, C = e.verlet, e.bridges.table, e.contacts
prm, flg = e._prm()
if near_only:
    act = np.empty(len(v.i), dtype=np.uint64)
    eflag = np.zeros(len(v.i), dtype=np.int64)
    na = K._near_pairs(v.i, v.j, e.pos, e.radii, e.walls.points, e.walls.normals, e.cflag,
                       L["alive"], e.fj, eflag, act, prm[K.P_HALF_SKIN], prm, flg)
    act = act[:na].copy()
else:
    act = np.arange(len(v.i), dtype=np.uint64)
state = [x.copy() for x in (e.pos, e.vel, e.angvel, C["u"], C["n_prev"], L["alive"], e.fj,
                            e.ti, e.tj, e.cflag)]
pos, vel, angvel, u, n_prev, alive, fj, ti, tj, cflag = state
args = (v.i, v.j, act, e.ip, e.jp, e.jorder, pos, vel, angvel, e.radii, e.inv_m, e.inv_I,
        e.g_mobile, e.walls.points, e.walls.normals, e.walls.velocities, u, n_prev, alive,
        L["R"], L["lam"], L["d_rupt"], fj, ti, tj, cflag, prm)
if check:       # one step of each from the same state: the same velocities, bit for bit
    minimal_steps(1, *args)
    be.advance(1)
    scale = np.abs(e.vel).max()
    print("CHECK", np.abs(vel - e.vel).max() / scale, np.abs(angvel - e.angvel).max()
          / np.abs(e.angvel).max())
elif count_pairs:     # the force-carrying pairs of each counted step, outside valgrind
    pairs = 0
    for _ in range(steps):
        minimal_steps(1, *args)
        pairs += int((cflag > 0).sum())
    print("PAIRS", pairs / steps, len(act), len(v.i))
elif steps:
    minimal_steps(steps, *args)
'''


def _child(near_only, steps, check=False, valgrind=False, count_pairs=False, cpu="generic"):
    child = CHILD.format(root=ROOT, here=os.path.dirname(os.path.abspath(__file__)), warm=WARM)
    cmd = [sys.executable, "-c", child, str(int(near_only)),
           str(steps), str(int(check)), str(int(count_pairs))]
    if valgrind:
        cmd = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null"] + cmd
    # as make bench-instr: one thread that does not spin, the CPU's own numba cache
    r = subprocess.run(cmd, env=bench_instr._env(ROOT, cpu), capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"minimal_kernel: {r.stderr.strip().splitlines()[-3:]}")
    return r


def _minimal(near_only, cpu):
    """The minimal kernel's row, checked against the engine first (which compiles it)."""
    out = _child(near_only, 0, check=True, cpu=cpu).stdout.split()
    dv, dw = float(out[out.index("CHECK") + 1]), float(out[out.index("CHECK") + 2])
    if max(dv, dw) > 1e-9:
        raise SystemExit(f"minimal_kernel: one step differs from the engine's by {dv:.1e}, "
                         f"{dw:.1e}")
    counts = [int(re.search(r"Collected : (\d+)", _child(near_only, steps, valgrind=True,
                                                         cpu=cpu).stderr).group(1))
              for steps in (0, STEPS)]
    out = _child(near_only, STEPS, count_pairs=True, cpu=cpu).stdout.split()
    k = out.index("PAIRS")
    pairs, visited = float(out[k + 1]), int(out[k + 2])
    per_step = (counts[1] - counts[0]) / STEPS
    kernel = "minimal, " + ("the engine's near pairs" if near_only else "every listed pair")
    return {"kernel": kernel,
            "pairs_visited": visited, "force_pairs_per_step": round(pairs, 1),
            "instructions_per_step": round(per_step),
            "instructions_per_force_pair": round(per_step / pairs, 1),
            "same_step_as_engine": f"velocities {dv:.1e}, spins {dw:.1e} (relative)"}


def main():
    import argparse
    import pandas as pd
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cpu", default="generic", help="LLVM CPU name, as make bench-instr --cpu")
    cpu = ap.parse_args().cpu
    rows = [_minimal(False, cpu), _minimal(True, cpu)]
    for case in ("aggregate_wet_no_budget", "aggregate_wet"):    # the engine, counted alike
        per_step, pairs, n = bench_instr.count(case, ROOT, cpu)
        rows.append({"kernel": "engine, " + case, "pairs_visited": None,
                     "force_pairs_per_step": round(pairs, 1),
                     "instructions_per_step": round(per_step),
                     "instructions_per_force_pair": round(per_step / pairs, 1),
                     "same_step_as_engine": ""})
    for r in rows:
        print(r, flush=True)
    d = pd.DataFrame(rows)
    d.insert(1, "cpu", cpu)
    out = OUT if cpu == "generic" else OUT.replace(".csv", f"_{cpu}.csv")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    d.to_csv(out, index=False)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
