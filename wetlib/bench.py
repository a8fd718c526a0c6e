"""`make bench`: throughput of both backends on one dense wet aggregate, side by side.

Each measurement runs in its own process (so that YADE's OpenMP thread count,
OMP_NUM_THREADS, is set before YADE loads), repeated; the table keeps medians.
Throughput is particle-steps per second over `steps` steps after a warm-up.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time

from .rundir import write_json

PY = sys.executable
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# (case label, backend, wet, bridge_every k, OpenMP threads)
CASES = [
    ("aggregate_dry", "yade", False, 1, 1),
    ("aggregate_wet_k1", "yade", True, 1, 1),
    ("aggregate_wet_k10", "yade", True, 10, 1),
    ("aggregate_dry", "reference", False, 1, 1),
    ("aggregate_wet", "reference", True, 1, 1),
    ("aggregate_dry_j2", "yade", False, 1, 2),
]


def worker(n, steps, backend, wet, k, profile=None):
    """Run in a fresh process: time `steps` steps of the compression scene."""
    from . import scenes
    from .params import Liquid, Numerics, Params
    from .runner import make_backend
    liq = Liquid(gamma_s=0.072) if wet else Liquid(gamma_s=0.0, eta=0.0)
    spec = scenes.compression(Params(liquid=liq, numerics=Numerics(bridge_every=k)), n=n)
    be = make_backend(spec, backend)
    be.advance(max(10, steps // 10))            # warm-up: neighbour lists, first contacts
    if profile:
        be.liquid.timers = {}
    t0 = time.perf_counter()
    be.advance(steps)
    wall = time.perf_counter() - t0
    if profile:
        # where a wet step's time goes: the liquid engine's phases, and the rest (YADE's C++)
        tm = be.liquid.timers
        lines = [f"YADE wet, k = {k}, {spec.n_mobile} grains, {steps} steps: {wall / steps * 1e3:.3f} ms/step"]
        for phase, sec in sorted(tm.items(), key=lambda kv: -kv[1]):
            lines.append(f"  {phase:34s} {sec / steps * 1e3:.3f} ms/step ({sec / wall:.0%})")
        rest = wall - sum(tm.values())
        lines.append(f"  {'YADE C++ steps + PyRunner calls':34s} {rest / steps * 1e3:.3f} ms/step ({rest / wall:.0%})")
        with open(profile, "w") as f:
            f.write("\n".join(lines) + "\n")
    return {"wall_s": wall, "n_particles": spec.n_mobile, "n_steps": steps}


def _spawn(n, steps, backend, wet, k, threads, profile=None):
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), OMP_WAIT_POLICY="PASSIVE")
    cmd = [PY, "-m", "wetlib.bench", str(n), str(steps), backend, str(int(wet)), str(k)]
    if profile:
        cmd.append(profile)
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)


def _collect(proc):
    out, _ = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"bench worker failed ({proc.returncode})")
    return json.loads(out.strip().splitlines()[-1])


def bench(out, n=1000, steps=1000, repeats=3):
    os.makedirs(out, exist_ok=True)
    # build (and cache) the packing once, outside the timed runs
    from . import scenes
    from .params import Params
    scenes.aggregate_packing(n, 0, Params())
    rows = []
    for label, backend, wet, k, threads in CASES:
        walls = [_collect(_spawn(n, steps, backend, wet, k, threads))["wall_s"] for _ in range(repeats)]
        rows.append(_row(label, backend, n, steps, walls, threads, k))
        print(f"{label:22s} {backend:9s} median {rows[-1]['wall_s']:.3f} s  "
              f"{rows[-1]['particle_steps_per_s']:.3g} particle-steps/s", flush=True)
    # two independent YADE dry runs at once against one: throughput of the pair
    # each worker times its own stepping; both start together and set up alike, so the timed
    # sections overlap, and the slower of the two is the pair's wall time
    walls = []
    for _ in range(repeats):
        procs = [_spawn(n, steps, "yade", False, 1, 1) for _ in range(2)]
        walls.append(max(_collect(p)["wall_s"] for p in procs))
    r = _row("aggregate_dry_2x_parallel", "yade", n, steps, walls, 1, 1)
    r["particle_steps_per_s"] *= 2      # two runs' worth of work in that wall time
    rows.append(r)
    dry = next(r for r in rows if r["case"] == "aggregate_dry" and r["backend"] == "yade")
    base = dry["particle_steps_per_s"]
    for r in rows:
        r["ratio_to_yade_dry"] = base / r["particle_steps_per_s"]     # cost relative to YADE dry
    j2 = next(r for r in rows if r["case"] == "aggregate_dry_j2")
    par = rows[-1]
    notes = {"openmp_j2_parallel_efficiency": (j2["particle_steps_per_s"] / base) / 2,
             "two_runs_parallel_efficiency": (par["particle_steps_per_s"] / base) / 2}
    # where the Python liquid engine's time goes
    prof = os.path.join(out, "profile_yade_wet_k1.txt")     # a text table, phases of a step
    _collect(_spawn(n, steps, "yade", True, 1, 1, profile=prof))
    _write(out, rows, notes)
    return 0


def _row(label, backend, n, steps, walls, threads, k):
    w = statistics.median(walls)
    return {"case": label, "backend": backend, "n_particles": n, "n_steps": steps, "wall_s": w,
            "particle_steps_per_s": n * steps / w, "threads": threads, "bridge_every": k,
            "repeats": len(walls), "wall_s_all": walls}


def _write(out, rows, notes):
    cols = ["case", "backend", "n_particles", "n_steps", "wall_s", "particle_steps_per_s",
            "ratio_to_yade_dry", "threads", "bridge_every", "repeats"]
    tmp = os.path.join(out, "bench.csv.tmp")
    with open(tmp, "w") as f:
        f.write(",".join(cols) + "\n")
        for r in rows:
            f.write(",".join(f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c]) for c in cols) + "\n")
    os.replace(tmp, os.path.join(out, "bench.csv"))
    from .runner import git_commit, versions
    write_json(os.path.join(out, "bench.json"), {"rows": rows, "notes": notes,
                                                 "versions": versions("yade"),
                                                 "git_commit": git_commit()})
    print(open(os.path.join(out, "bench.csv")).read())
    print(json.dumps(notes, indent=1))


if __name__ == "__main__":
    a = sys.argv[1:]
    res = worker(int(a[0]), int(a[1]), a[2], bool(int(a[3])), int(a[4]),
                 profile=a[5] if len(a) > 5 else None)
    print(json.dumps(res))
