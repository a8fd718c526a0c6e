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

from ..run.rundir import write_json
from ..run import atomic

PY = sys.executable
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# (case label, backend, wet, bridge_every k, threads, grains, packing, energy budget)
# packing "scene": the compression scene's relaxed 1000-grain aggregate; "tiled": copies of it
CASES = [
    ("aggregate_dry", "yade", False, 1, 1, 1000, "scene", True),
    ("aggregate_wet_k1", "yade", True, 1, 1, 1000, "scene", True),
    ("aggregate_wet_k10", "yade", True, 10, 1, 1000, "scene", True),
    ("aggregate_dry_j2", "yade", False, 1, 2, 1000, "scene", True),
    ("openmp_20k_wet_k10_j1", "yade", True, 10, 1, 20000, "tiled", True),
    ("openmp_20k_wet_k10_j2", "yade", True, 10, 2, 20000, "tiled", True),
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
    from .. import scenes
    from ..physics.params import Liquid, Numerics, Params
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


def _memory_mark():
    """Resident kB now, with the process's peak reset to it (Linux: /proc/self/clear_refs).

    ru_maxrss is a high-water mark: a transient peak before the mark (an import, a packing
    load) would hide what the engine itself allocates after it."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return _status_kb("VmRSS")
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _peak_kb():
    try:
        return _status_kb("VmHWM")
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _status_kb(field):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise OSError(f"/proc/self/status has no {field}")


def worker(case, profile=None):
    """Run in a fresh process: time the steps of one case; the state's pair counts after."""
    label, backend, wet, k, threads, n, packing_kind, budget = case
    from ..run.runner import make_backend
    spec = bench_spec(n, wet, k, packing_kind)
    from ..engines import backends
    if backends.info(backend).threads == "numba":
        backends.set_threads(backend, threads)
    steps = timed_steps(n)
    rss0 = _memory_mark()
    be = make_backend(spec, backend)
    if backends.info(backend).energy_switch:
        be.engine.track_energy = budget
    be.advance(max(10, steps // 10))            # warm-up: neighbour lists, first contacts
    if profile:
        _start_profile(be)
    t0 = time.perf_counter()
    be.advance(steps)
    wall = time.perf_counter() - t0
    rss1 = _peak_kb()
    phases = _write_profile(profile, be, k, spec, steps, wall) if profile else None
    fr = be.frame()
    pairs = fr.pairs or {}
    contact = pairs.get("contact")
    bridge = pairs.get("bridge")
    n_contacts = int(contact.sum()) if contact is not None else 0
    carriers = contact | bridge if bridge is not None else contact
    n_carriers = 0
    if carriers is not None:
        # a pair with a contact and a bridge is one carrier (YADE's frames list it twice: as
        # YADE's interaction and as our liquid engine's pair)
        import numpy as np
        key = pairs["i"][carriers] * (len(spec.radii) + len(spec.walls)) + pairs["j"][carriers]
        n_carriers = len(np.unique(key))
    n_mob = spec.n_mobile
    return {"wall_s": wall, "n_particles": n_mob, "n_steps": steps,
            "contacts_per_grain": n_contacts / n_mob, "bridges_per_grain": fr.n_bridges / n_mob,
            "carriers_per_grain": n_carriers / n_mob,
            "peak_rss_bytes_per_grain": (rss1 - rss0) * 1024 / n_mob, "phases": phases}


CPP_PHASE = "YADE C++ steps + PyRunner calls"


def _start_profile(be):
    """Time the liquid engine's phases and YADE's engines (O.timingEnabled, execTime in ns)."""
    from yade import O
    if be.liquid is not None:
        be.liquid.timers = {}
    O.timingEnabled = True
    for e in be.engines + [be._sampler]:
        e.execTime = 0


def _write_profile(path, be, k, spec, steps, wall):
    """Where a YADE step's time goes: YADE's engines, and the liquid engine's phases inside its
    PyRunner. Returns {phase: ms per step} (the liquid phases and CPP_PHASE, the rest)."""
    from yade import O
    O.timingEnabled = False
    ms = 1e3 / steps
    threads = os.environ.get("OMP_NUM_THREADS", "1")
    lines = [f"YADE {'wet' if be.liquid else 'dry'}, k = {k}, {spec.n_mobile} grains, {steps} steps, "
             f"{threads} OpenMP thread(s): {wall * ms:.3f} ms/step", "YADE's engines (O.timingEnabled):"]
    engines = [(type(e).__name__ + (" (our liquid engine)" if "liquid" in getattr(e, "command", "") else ""),
                e.execTime * 1e-9) for e in be.engines if e.execTime > 0]
    for name, sec in engines:
        lines.append(f"  {name:44s} {sec * ms:.3f} ms/step ({sec / wall:.0%})")
    out = {}
    if be.liquid is not None:
        tm = dict(be.liquid.timers)
        lines.append("inside the liquid engine:")
        for phase, sec in sorted(tm.items(), key=lambda kv: -kv[1]):
            lines.append(f"  {phase:44s} {sec * ms:.3f} ms/step ({sec / wall:.0%})")
        runner = sum(sec for name, sec in engines if "liquid" in name)
        lines.append(f"liquid engine's share of the step: {sum(tm.values()) / wall:.1%} its own code, "
                     f"{runner / wall:.1%} with its PyRunner's call")
        out = {phase: sec * ms for phase, sec in tm.items()}
        out[CPP_PHASE] = (wall - sum(tm.values())) * ms
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return out


def _spawn(case, profile=None):
    backend, threads = case[1], case[4]
    # YADE's threads are OpenMP's; the fast engine's are numba's (set by the worker), and its
    # process keeps YADE's default of one OpenMP thread
    from ..engines.backends import threads_env
    env = dict(os.environ, OMP_NUM_THREADS=threads_env(backend, threads))
    cmd = [PY, "-m", "wetlib.drivers.bench", json.dumps(case)]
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
        out = subprocess.run([PY, "-c", "from wetlib.engines.fast import compile_kernels; "
                              "print(compile_kernels())"], cwd=ROOT, capture_output=True,
                             text=True, check=True, env=dict(os.environ, NUMBA_CACHE_DIR=cache))
    return float(out.stdout.strip().splitlines()[-1])


def bench(out, repeats=3, cases=None):
    os.makedirs(out, exist_ok=True)
    from ..run.runner import git_commit
    commit = git_commit()        # now: the profiles written below would make the tree dirty
    from ..engines import backends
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
        notes.update(_yade_profiles(out, rows))
        write_handover(out)
    _write(out, rows, notes, commit)
    return 0


def _yade_profiles(out, rows):
    """Phases of a YADE wet step at k = 1 and k = 10 (text tables, profile_yade_wet_k*.txt), in
    runs of their own (the timers cost a little); the C++ part beside the native law's step."""
    notes = {}
    native = _find(rows, "aggregate_wet_native", "yade-ViscElCapMat")
    for case in CASES:
        if case[0] in ("aggregate_wet_k1", "aggregate_wet_k10"):
            k = case[3]
            ph = _collect(_spawn(case, profile=os.path.join(out, f"profile_yade_wet_k{k}.txt")))["phases"]
            total = sum(ph.values())
            notes[f"yade_wet_k{k}_liquid_share"] = 1 - ph[CPP_PHASE] / total
            notes[f"yade_wet_k{k}_cpp_ms_per_step"] = ph[CPP_PHASE]
            notes[f"yade_wet_k{k}_ms_per_step_profiled"] = total
        elif case[0].startswith("openmp_20k"):      # where YADE's OpenMP time goes, per engine
            _collect(_spawn(case, profile=os.path.join(out, f"profile_yade_20k_wet_k10_j{case[4]}.txt")))
    if native:
        notes["yade_native_wet_ms_per_step"] = native["wall_s"] / native["n_steps"] * 1e3
    return notes


def _peer_rows(repeats):
    """LIGGGHTS and YADE's native law on the 1000-grain compression packing (same as ours)."""
    from . import peers
    from ..run.runner import make_backend
    spec = bench_spec(1000, True, 1, "scene")
    V_b = make_backend(spec, "reference").V_b0
    steps = timed_steps(1000)
    skin = spec.params.numerics.skin_rel * 2 * float(spec.radii.mean())
    rows = []
    runs = [("peer_liggghts_wet", "liggghts", peers.liggghts_available(),
             lambda: peers.run_liggghts(spec.pos, spec.radii, steps, steps // 10, skin)),
            ("aggregate_wet_native", "yade-ViscElCapMat", _yade(),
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
                        "bridges_per_grain": r.get("bridges_after", float("nan")) / len(spec.radii),
                        "carriers_before_per_grain": r["pairs_before"] / len(spec.radii)})
        rows.append(_row((label, engine, True, 1, 1, 1000, "scene", False), res))
        _print(rows[-1])
    return rows


def _yade():
    from ..engines.yade_env import yade_available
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
                                      ("aggregate_wet_native", "yade-ViscElCapMat"), 1),
    # like for like: neither peer computes an energy budget, so neither does the fast row here
    "fast_wet_no_budget_over_liggghts_wet": (("aggregate_wet_no_budget", "fast"),
                                             ("peer_liggghts_wet", "liggghts"), 1),
    "fast_wet_no_budget_over_yade_native_wet": (("aggregate_wet_no_budget", "fast"),
                                                ("aggregate_wet_native", "yade-ViscElCapMat"), 1),
    # our law inside YADE against YADE's own wet law (targets: 2/3 at k = 1, 1.3 at k = 10)
    "yade_wet_k1_over_native": (("aggregate_wet_k1", "yade"),
                                ("aggregate_wet_native", "yade-ViscElCapMat"), 1),
    "yade_wet_k10_over_native": (("aggregate_wet_k10", "yade"),
                                 ("aggregate_wet_native", "yade-ViscElCapMat"), 1),
    "fast_wet_over_reference_wet": (("aggregate_wet", "fast"), ("aggregate_wet", "reference"), 1),
    "fast_wet_over_yade_wet_k1": (("aggregate_wet", "fast"), ("aggregate_wet_k1", "yade"), 1),
    "fast_energy_budget_cost": (("aggregate_wet_no_budget", "fast"), ("aggregate_wet", "fast"), 1),
    "fast_20k_speedup_2_threads": (("threads_20k_t2", "fast"), ("threads_20k_t1", "fast"), 1),
    # cost ratios: the rate of the small system over that of the large one
    "fast_cost_100k_over_1k": (("scaling_1k", "fast"), ("scaling_100k", "fast"), 1),
    "fast_cost_10k_over_1k": (("scaling_1k", "fast"), ("scaling_10k", "fast"), 1),
    # parallel efficiency: two threads' (or two runs') rate over twice one's
    "openmp_j2_parallel_efficiency": (("aggregate_dry_j2", "yade"), ("aggregate_dry", "yade"), 2),
    "openmp_20k_wet_j2_parallel_efficiency": (("openmp_20k_wet_k10_j2", "yade"),
                                              ("openmp_20k_wet_k10_j1", "yade"), 2),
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


def _write(out, rows, notes, commit):
    cols = ["case", "backend", "n_particles", "n_steps", "wall_s", "particle_steps_per_s",
            "ns_per_particle_step", "ratio_to_yade_dry", "threads", "bridge_every",
            "energy_budget", "packing", "contacts_per_grain", "bridges_per_grain",
            "carriers_per_grain", "peak_rss_bytes_per_grain", "repeats"]
    with atomic.replacing(os.path.join(out, "bench.csv")) as f:
        f.write(",".join(cols) + "\n")
        for r in rows:
            f.write(",".join(f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c]) for c in cols) + "\n")
    from ..run.runner import versions
    v = versions("yade" if _yade() else "reference")
    try:
        import numba
        v["numba"] = numba.__version__
    except ImportError:
        pass
    write_json(os.path.join(out, "bench.json"), {"rows": rows, "notes": notes, "versions": v,
                                                 "git_commit": commit})
    from .bench_table import write as write_table
    write_table(out)            # bench.md: the table the docs point to
    print(open(os.path.join(out, "bench.csv")).read())
    print(json.dumps(notes, indent=1))


def handover_worker(repeats=51):
    """Every way YADE's Python API offers to hand per-body forces to YADE, timed on the bench
    aggregate's own bridge forces (the mobile grains with a force, after 100 steps): the
    median microseconds of one hand-over. Run in a fresh process (YADE)."""
    from collections import deque
    from itertools import repeat
    import numpy as np
    from ..run.runner import make_backend
    be = make_backend(bench_spec(1000, True, 1, "scene"), "yade")
    be.advance(100)
    from yade import O, Vector3
    L = be.liquid
    mobile = np.nonzero(~L.fixed)[0]
    F_all = L.tot[mobile].copy()
    has = np.any(F_all != 0.0, axis=1)
    body, F = mobile[has], F_all[has]
    ids, fl = body.tolist(), F.tolist()
    be.advance(10)                        # k = 10 steps later: which forces changed?
    F_all2 = L.tot[mobile].copy()
    addF, setP = O.forces.addF, O.forces.setPermF

    def loop_addF():
        for b, f in zip(ids, fl):
            addF(b, f)

    def changed_only():
        # setPermF only where the force differs from the one held
        ch = np.nonzero(np.any(F_all2 != F_all, axis=1))[0]
        deque(map(setP, mobile[ch].tolist(), F_all2[ch].tolist()), 0)
    all_ids, all_f = mobile.tolist(), F_all.tolist()
    ways = [
        ("addF, Python for loop, lists", "", loop_addF),
        ("addF, map, lists", "kept for k = 1", lambda: deque(map(addF, ids, fl), 0)),
        ("addF, map, tuples", "", lambda: deque(map(addF, ids, map(tuple, fl)), 0)),
        ("addF, map, Vector3", "", lambda: deque(map(addF, ids, [Vector3(*f) for f in fl]), 0)),
        ("addF, map, every mobile grain (zeros too)", "", lambda: deque(map(addF, all_ids, all_f), 0)),
        ("setPermF, map, lists", "kept for k > 1", lambda: deque(map(setP, ids, fl), 0)),
        ("setPermF, map, Vector3", "", lambda: deque(map(setP, ids, [Vector3(*f) for f in fl]), 0)),
        ("setPermF, only forces changed over 10 steps", "", changed_only),
        ("setPermF, zeroing (a body that lost its force)", "",
         lambda: deque(map(setP, ids, repeat((0.0, 0.0, 0.0), len(ids))), 0)),
    ]
    rows = []
    for name, note, fn in ways:
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        us = statistics.median(ts) * 1e6
        rows.append({"way": name, "us_per_handover": us, "bodies": len(ids),
                     "ns_per_body": us * 1e3 / len(ids), "note": note})
    changed = int(np.any(F_all2 != F_all, axis=1).sum())
    be.close()
    return {"rows": rows, "changed_over_10_steps": changed, "bodies": len(ids)}


def write_handover(out):
    """results/bench/handover.csv: the hand-over ways, measured in one fresh YADE process."""
    proc = subprocess.Popen([PY, "-m", "wetlib.drivers.bench", "handover"], cwd=ROOT, stdout=subprocess.PIPE,
                            text=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
    res = _collect(proc)
    path = os.path.join(out, "handover.csv")
    with atomic.replacing(path) as f:
        f.write("way,us_per_handover,bodies,ns_per_body,note\n")
        for r in res["rows"]:
            f.write(f"{r['way']},{r['us_per_handover']:.1f},{r['bodies']},{r['ns_per_body']:.0f},"
                    f"{r['note']}\n")
    print(open(path).read() + f"forces changed over 10 steps: {res['changed_over_10_steps']} "
          f"of {res['bodies']} bodies", flush=True)
    return res


if __name__ == "__main__":
    a = sys.argv[1:]
    if a[0] == "handover":
        print(json.dumps(handover_worker()))
    else:
        print(json.dumps(worker(tuple(json.loads(a[0])), profile=a[1] if len(a) > 1 else None)))
