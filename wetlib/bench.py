"""`make bench`: throughput of every engine on one dense wet aggregate, side by side.

Each measurement runs in its own process (so that YADE's OpenMP thread count, OMP_NUM_THREADS,
is set before YADE loads), repeated; the table keeps medians. Throughput is particle-steps per
second over the timed steps after a warm-up. Every row also says how many contacts, bridges and
force carriers (pairs with a contact, a bridge or both) a grain has at the end, so that rows are
seen to compare the same work.

Rows: the three engines on the 1000-grain compression packing (relaxed, as every run starts);
the outside peers on that same packing (LIGGGHTS wet, YADE's native wet law); the fast engine's
scaling with size (1 k, 10 k, 100 k grains) and with threads (20 k grains); the fast engine's
first-call compile time.

The large systems are that same 1000-grain aggregate repeated on a cubic lattice, the copies
apart by more than the interaction reach: every grain then has exactly the work of a grain of
the 1 k row (same contacts and bridges), so a rise in the cost per particle-step is the
engine's own (neighbour search, memory), which is what "O(N)" promises. (One 100 k-grain
aggregate would take ~30 min to build, and its smaller surface share would change the work per
grain.)
"""
from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

from .rundir import write_json

PY = sys.executable
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# (case label, backend, wet, bridge_every k, threads, grains, packing, energy budget)
# packing "scene": the compression scene's relaxed 1000-grain aggregate; "tiled": copies of it
CASES = [
    ("aggregate_dry", "yade", False, 1, 1, 1000, "scene", True),
    ("aggregate_wet_k1", "yade", True, 1, 1, 1000, "scene", True),
    ("aggregate_wet_k10", "yade", True, 10, 1, 1000, "scene", True),
    ("aggregate_dry_j2", "yade", False, 1, 2, 1000, "scene", True),
    ("aggregate_dry", "reference", False, 1, 1, 1000, "scene", True),
    ("aggregate_wet", "reference", True, 1, 1, 1000, "scene", True),
    ("aggregate_dry", "fast", False, 1, 1, 1000, "scene", True),
    ("aggregate_wet", "fast", True, 1, 1, 1000, "scene", True),
    ("aggregate_wet_no_budget", "fast", True, 1, 1, 1000, "scene", False),
    ("aggregate_wet_t2", "fast", True, 1, 2, 1000, "scene", True),
    ("scaling_1k", "fast", True, 1, 1, 1000, "tiled", True),
    ("scaling_10k", "fast", True, 1, 1, 10000, "tiled", True),
    ("scaling_100k", "fast", True, 1, 1, 100000, "tiled", True),
    ("threads_20k_t1", "fast", True, 1, 1, 20000, "tiled", True),
    ("threads_20k_t2", "fast", True, 1, 2, 20000, "tiled", True),
]


def bench_spec(n, wet, k, packing_kind):
    import numpy as np
    from . import scenes
    from .params import Liquid, Numerics, Params
    liq = Liquid(gamma_s=0.072) if wet else Liquid(gamma_s=0.0, eta=0.0)
    p = Params(liquid=liq, numerics=Numerics(bridge_every=k))
    if packing_kind == "scene":
        return scenes.compression(p, n=n)
    one = scenes.compression(p, n=1000)
    copies = n // len(one.radii)
    side = int(np.ceil(copies ** (1 / 3) - 1e-9))
    # apart by the reach of a bridge, the skin and a diameter more: no pair between two copies
    span = np.ptp(one.pos, axis=0).max() + 4 * one.radii.max()
    grid = np.array([(a, b, c) for a in range(side) for b in range(side)
                     for c in range(side)][:copies], dtype=float) * span
    pos = (one.pos[None, :, :] + grid[:, None, :]).reshape(-1, 3)
    radii = np.tile(one.radii, copies)
    return scenes.SceneSpec("aggregate_tiled", pos, radii, p, duration=0.0, output_dt=1.0)


def timed_steps(n):
    """Steps timed at n grains: ~1e7 particle-steps, at least 100 steps."""
    return max(100, min(1000, 10_000_000 // n))


def worker(case, profile=None):
    """Run in a fresh process: time the steps of one case; the state's pair counts after."""
    label, backend, wet, k, threads, n, packing_kind, budget = case
    from .runner import make_backend
    spec = bench_spec(n, wet, k, packing_kind)
    if backend == "fast":
        from .fast import set_threads
        set_threads(threads)
    steps = timed_steps(n)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    be = make_backend(spec, backend)
    if backend != "yade":
        be.engine.track_energy = budget
    be.advance(max(10, steps // 10))            # warm-up: neighbour lists, first contacts
    if profile:
        be.liquid.timers = {}
    t0 = time.perf_counter()
    be.advance(steps)
    wall = time.perf_counter() - t0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if profile:
        _write_profile(profile, be, k, spec, steps, wall)
    fr = be.frame()
    pairs = fr.pairs or {}
    contact = pairs.get("contact")
    bridge = pairs.get("bridge")
    n_contacts = int(contact.sum()) if contact is not None else 0
    carriers = contact | bridge if bridge is not None else contact
    n_mob = spec.n_mobile
    return {"wall_s": wall, "n_particles": n_mob, "n_steps": steps,
            "contacts_per_grain": n_contacts / n_mob, "bridges_per_grain": fr.n_bridges / n_mob,
            "carriers_per_grain": (int(carriers.sum()) if carriers is not None else 0) / n_mob,
            "peak_rss_bytes_per_grain": (rss1 - rss0) * 1024 / n_mob}


def _write_profile(path, be, k, spec, steps, wall):
    """Where a YADE wet step's time goes: the liquid engine's phases, and the rest (C++)."""
    tm = be.liquid.timers
    lines = [f"YADE wet, k = {k}, {spec.n_mobile} grains, {steps} steps: {wall / steps * 1e3:.3f} ms/step"]
    for phase, sec in sorted(tm.items(), key=lambda kv: -kv[1]):
        lines.append(f"  {phase:34s} {sec / steps * 1e3:.3f} ms/step ({sec / wall:.0%})")
    rest = wall - sum(tm.values())
    lines.append(f"  {'YADE C++ steps + PyRunner calls':34s} {rest / steps * 1e3:.3f} ms/step ({rest / wall:.0%})")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def _spawn(case, profile=None):
    backend, threads = case[1], case[4]
    # YADE's threads are OpenMP's; the fast engine's are numba's (set by the worker), and its
    # process keeps YADE's default of one OpenMP thread
    env = dict(os.environ, OMP_NUM_THREADS=str(threads) if backend == "yade" else "1")
    cmd = [PY, "-m", "wetlib.bench", json.dumps(case)]
    if profile:
        cmd.append(profile)
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)


def _collect(proc):
    out, _ = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"bench worker failed ({proc.returncode})")
    return json.loads(out.strip().splitlines()[-1])


def compile_seconds():
    """The fast engine's first-call JIT cost, measured in a fresh numba cache."""
    with tempfile.TemporaryDirectory() as cache:
        out = subprocess.run([PY, "-c", "from wetlib.fast import compile_kernels; "
                              "print(compile_kernels())"], cwd=ROOT, capture_output=True,
                             text=True, check=True, env=dict(os.environ, NUMBA_CACHE_DIR=cache))
    return float(out.stdout.strip().splitlines()[-1])


def bench(out, repeats=3, cases=None):
    os.makedirs(out, exist_ok=True)
    from . import backends
    have = set(backends.available())
    cases = [c for c in (cases or CASES) if c[1] in have]
    # build (and cache) every packing once, outside the timed runs
    for c in cases:
        bench_spec(c[5], c[2], c[3], c[6])
    rows = []
    for case in cases:
        res = [_collect(_spawn(case)) for _ in range(repeats)]
        rows.append(_row(case, res))
        _print(rows[-1])
    rows += _peer_rows(repeats)
    if "yade" in have:
        rows.append(_parallel_pair_row(repeats))
    base = _find(rows, "aggregate_dry", "yade") or rows[0]
    for r in rows:
        r["ratio_to_yade_dry"] = base["particle_steps_per_s"] / r["particle_steps_per_s"]
    notes = _notes(rows)
    if "fast" in have:
        notes["fast_compile_s_first_call"] = compile_seconds()
    if "yade" in have:
        prof = os.path.join(out, "profile_yade_wet_k1.txt")     # a text table, phases of a step
        _collect(_spawn(CASES[1], profile=prof))
    _write(out, rows, notes)
    return 0


def _peer_rows(repeats):
    """LIGGGHTS and YADE's native law on the 1000-grain compression packing (same as ours)."""
    from . import peers
    from .runner import make_backend
    spec = bench_spec(1000, True, 1, "scene")
    V_b = make_backend(spec, "reference").V_b0
    steps = timed_steps(1000)
    skin = spec.params.numerics.skin_rel * 2 * float(spec.radii.mean())
    rows = []
    runs = [("peer_liggghts_wet", "liggghts", peers.liggghts_available(),
             lambda: peers.run_liggghts(spec.pos, spec.radii, steps, steps // 10, skin)),
            ("peer_yade_native_wet", "yade-ViscElCapMat", _yade(),
             lambda: peers.run_yade_native(spec.pos, spec.radii, V_b, steps, steps // 10))]
    for label, engine, ok, fn in runs:
        if not ok:
            print(f"{label}: {engine} not installed, row skipped", flush=True)
            continue
        res = []
        for _ in range(repeats):
            r = fn()
            res.append({"wall_s": r["wall_s"], "n_particles": len(spec.radii), "n_steps": steps,
                        "carriers_per_grain": r["pairs_after"] / len(spec.radii),
                        "carriers_before_per_grain": r["pairs_before"] / len(spec.radii)})
        rows.append(_row((label, engine, True, 1, 1, 1000, "scene", False), res))
        _print(rows[-1])
    return rows


def _yade():
    from .yade_env import yade_available
    return yade_available()


def _parallel_pair_row(repeats):
    """Two independent YADE dry runs at once: throughput of the pair. Each worker times its own
    stepping; both start together and set up alike, so the timed sections overlap, and the
    slower of the two is the pair's wall time."""
    case = CASES[0]
    res = []
    for _ in range(repeats):
        procs = [_spawn(case) for _ in range(2)]
        got = [_collect(p) for p in procs]
        res.append(max(got, key=lambda r: r["wall_s"]))
    r = _row(("aggregate_dry_2x_parallel",) + tuple(case[1:]), res)
    r["particle_steps_per_s"] *= 2      # two runs' worth of work in that wall time
    _print(r)
    return r


def _row(case, res):
    label, backend, wet, k, threads, n, packing_kind, budget = case
    w = statistics.median(r["wall_s"] for r in res)
    last = res[-1]
    row = {"case": label, "backend": backend, "n_particles": last["n_particles"],
           "n_steps": last["n_steps"], "wall_s": w,
           "particle_steps_per_s": last["n_particles"] * last["n_steps"] / w,
           "ns_per_particle_step": w / (last["n_particles"] * last["n_steps"]) * 1e9,
           "threads": threads, "bridge_every": k, "energy_budget": budget, "packing": packing_kind,
           "repeats": len(res), "wall_s_all": [r["wall_s"] for r in res]}
    for key in ("contacts_per_grain", "bridges_per_grain", "carriers_per_grain",
                "carriers_before_per_grain", "peak_rss_bytes_per_grain"):
        row[key] = statistics.median(r[key] for r in res) if key in last else float("nan")
    return row


def _print(r):
    print(f"{r['case']:26s} {r['backend']:18s} {r['n_particles']:7d} grains  median "
          f"{r['wall_s']:.3f} s  {r['particle_steps_per_s']:.3g} particle-steps/s  "
          f"carriers/grain {r['carriers_per_grain']:.2f}", flush=True)


def _find(rows, case, backend):
    return next((r for r in rows if r["case"] == case and r["backend"] == backend), None)


# notes: name -> (numerator row, denominator row, divisor); a row is (case, backend)
RATIOS = {
    "fast_wet_over_liggghts_wet": (("aggregate_wet", "fast"), ("peer_liggghts_wet", "liggghts"), 1),
    "fast_wet_over_yade_native_wet": (("aggregate_wet", "fast"),
                                      ("peer_yade_native_wet", "yade-ViscElCapMat"), 1),
    "fast_wet_over_reference_wet": (("aggregate_wet", "fast"), ("aggregate_wet", "reference"), 1),
    "fast_wet_over_yade_wet_k1": (("aggregate_wet", "fast"), ("aggregate_wet_k1", "yade"), 1),
    "fast_energy_budget_cost": (("aggregate_wet_no_budget", "fast"), ("aggregate_wet", "fast"), 1),
    "fast_20k_speedup_2_threads": (("threads_20k_t2", "fast"), ("threads_20k_t1", "fast"), 1),
    # cost ratios: the rate of the small system over that of the large one
    "fast_cost_100k_over_1k": (("scaling_1k", "fast"), ("scaling_100k", "fast"), 1),
    "fast_cost_10k_over_1k": (("scaling_1k", "fast"), ("scaling_10k", "fast"), 1),
    # parallel efficiency: two threads' (or two runs') rate over twice one's
    "openmp_j2_parallel_efficiency": (("aggregate_dry_j2", "yade"), ("aggregate_dry", "yade"), 2),
    "two_runs_parallel_efficiency": (("aggregate_dry_2x_parallel", "yade"),
                                     ("aggregate_dry", "yade"), 2),
}


def _notes(rows):
    """Ratios measured side by side in this run (None where a row is missing)."""
    def rate(case_backend):
        r = _find(rows, *case_backend)
        return r["particle_steps_per_s"] if r else None
    notes = {}
    for name, (num, den, divisor) in RATIOS.items():
        a, b = rate(num), rate(den)
        notes[name] = a / b / divisor if a and b else None
    big = _find(rows, "scaling_100k", "fast")
    notes["fast_peak_rss_bytes_per_grain_100k"] = big["peak_rss_bytes_per_grain"] if big else None
    return notes


def _write(out, rows, notes):
    cols = ["case", "backend", "n_particles", "n_steps", "wall_s", "particle_steps_per_s",
            "ns_per_particle_step", "ratio_to_yade_dry", "threads", "bridge_every",
            "energy_budget", "packing", "contacts_per_grain", "bridges_per_grain",
            "carriers_per_grain", "peak_rss_bytes_per_grain", "repeats"]
    tmp = os.path.join(out, "bench.csv.tmp")
    with open(tmp, "w") as f:
        f.write(",".join(cols) + "\n")
        for r in rows:
            f.write(",".join(f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c]) for c in cols) + "\n")
    os.replace(tmp, os.path.join(out, "bench.csv"))
    from .runner import git_commit, versions
    v = versions("yade" if _yade() else "reference")
    try:
        import numba
        v["numba"] = numba.__version__
    except ImportError:
        pass
    write_json(os.path.join(out, "bench.json"), {"rows": rows, "notes": notes, "versions": v,
                                                 "git_commit": git_commit()})
    print(open(os.path.join(out, "bench.csv")).read())
    print(json.dumps(notes, indent=1))


if __name__ == "__main__":
    a = sys.argv[1:]
    print(json.dumps(worker(tuple(json.loads(a[0])), profile=a[1] if len(a) > 1 else None)))
