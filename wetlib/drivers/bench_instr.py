"""`make bench-instr`: instructions a particle-step and a force-carrying pair of the fast engine,
counted by callgrind (results/bench/instructions.csv).

callgrind counts instructions, the same on a busy machine as on a quiet one, so a kernel A/B
needs no medians (`make bench-instr` before and after a change). The kernels are compiled for a
generic x86-64 (NUMBA_CPU_NAME=generic) into a numba cache of their own: valgrind's CPU model
is not the host's, so with the host's CPU numba's cache would miss and the kernels would
compile under valgrind (an hour). Generic code counts the same on every x86-64 machine, too;
it is not the code a normal run executes (that one uses the host's vector units), so compare
counts with counts, not with `make bench`'s times. `--cpu haswell` counts the code for another
CPU (AVX2 and FMA; valgrind runs no AVX-512) into a cache and a file of its own.

Each case runs twice under callgrind from the same set-up, WARM steps and then WARM + STEPS;
the difference over STEPS is the count of the steps alone (imports, the packing, compilation
and set-up cancel). The force-carrying pairs (a contact or a bridge) are counted on every one
of those steps, in a run of its own outside valgrind (the same bits: the same generic code).
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys

from .study import ROOT

CASES = {   # name: (wet, energy budget, interval means: the impact's sums, SceneSpec.interval_stress)
    "aggregate_wet": (True, True, False),
    "aggregate_wet_no_budget": (True, False, False),
    "aggregate_dry": (False, True, False),
    "aggregate_dry_no_budget": (False, False, False),
    "aggregate_wet_interval_means": (True, True, True),
}
WARM, STEPS, GRAINS = 100, 200, 1000
OUT = os.path.join(ROOT, "results", "bench", "instructions.csv")

# one case, in a fresh process: the set-up, WARM steps, then `steps` more (and with --pairs,
# the force-carrying pairs of each of those steps, printed)
SCRIPT = r'''
import sys
sys.path.insert(0, {root!r})
from wetlib.drivers.bench import bench_spec
from wetlib.run.runner import make_backend
wet, budget, warm, steps, pairs, interval = map(int, sys.argv[1:7])
be = make_backend(bench_spec({grains}, bool(wet), 1, "scene"), "fast")
be.engine.track_energy = bool(budget)
if interval:
    be.engine.keep_interval_means()
be.advance(warm)
if pairs:
    total = 0
    for _ in range(steps):
        be.advance(1)
        total += int((be.engine.cflag > 0).sum())
    print("PAIRS", total / steps, be.engine.n)
else:
    be.advance(steps)
'''


def _env(tree, cpu="generic"):
    # one thread in the pool, no spinning (a waiting worker's spin loop would be counted for as
    # long as the scheduler lets it run) and one hash seed for the Python around the kernels;
    # the CPU name's own features (""), never the host's: valgrind's CPU model lacks some of
    # the host's (AVX-512), and numba's cache key holds them, so the host's would miss under it
    return dict(os.environ, NUMBA_CPU_NAME=cpu, NUMBA_CPU_FEATURES="", OMP_NUM_THREADS="1",
                PYTHONPATH=tree, NUMBA_NUM_THREADS="1", OMP_WAIT_POLICY="PASSIVE",
                PYTHONHASHSEED="0",
                NUMBA_CACHE_DIR=os.path.join(tree, "cache", f"numba-{cpu}-cpu"))


def _run(case, steps, pairs=False, valgrind=True, tree=ROOT, cpu="generic"):
    wet, budget, interval = CASES[case]
    script = SCRIPT.format(root=tree, grains=GRAINS)
    cmd = [sys.executable, "-c", script, str(int(wet)), str(int(budget)), str(WARM), str(steps),
           str(int(pairs)), str(int(interval))]
    if valgrind:
        cmd = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null"] + cmd
    r = subprocess.run(cmd, env=_env(tree, cpu), capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"bench-instr: case {case} failed: {r.stderr.strip().splitlines()[-1:]}")
    return r


def _commit(tree):
    """The tree's commit, +dirty where its wetlib/ differs from it (results do not count)."""
    git = ["git", "-C", tree]
    head = subprocess.run(git + ["rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip() or "unknown"
    clean = subprocess.run(git + ["diff", "--quiet", "HEAD", "--", "wetlib"]).returncode == 0
    return head if clean else head + "+dirty"


def count(case, tree=ROOT, cpu="generic"):
    """(instructions a step, force-carrying pairs a step, grains) of one case, its kernels
    compiled for `cpu` (an LLVM CPU name)."""
    # this case's kernels in the cache first (outside valgrind: a compile under it would be
    # counted, and it can happen whenever numba finds its cache stale)
    out = _run(case, STEPS, pairs=True, valgrind=False, tree=tree, cpu=cpu).stdout.split()
    collected = []
    for steps in (0, STEPS):
        err = _run(case, steps, tree=tree, cpu=cpu).stderr
        collected.append(int(re.search(r"Collected : (\d+)", err).group(1)))
    if collected[1] <= collected[0]:
        raise SystemExit(f"bench-instr: case {case}: the run without the steps counted more "
                         f"({collected[0]} against {collected[1]}): numba compiled under valgrind")
    k = out.index("PAIRS")
    return (collected[1] - collected[0]) / STEPS, float(out[k + 1]), int(out[k + 2])


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python3 -m wetlib.drivers.bench_instr", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--case", action="append", choices=sorted(CASES),
                    help="one case (repeatable; default: all)")
    ap.add_argument("--tree", default=ROOT,
                    help="the source tree to count (a worktree of another commit: an A/B)")
    ap.add_argument("--cpu", default="generic",
                    help="the LLVM CPU the kernels are compiled for (default generic x86-64; "
                    "haswell: AVX2 and FMA, which valgrind runs; not AVX-512, which it cannot)")
    ap.add_argument("--out", help="default: results/bench/instructions.csv for this tree, "
                    "instructions_<commit>.csv for another, instructions_<cpu>.csv for "
                    "another CPU")
    a = ap.parse_args(argv)
    from ..run.rundir import write_table
    import pandas as pd
    tree = os.path.abspath(a.tree)
    commit = _commit(tree)
    name = "instructions.csv" if tree == os.path.abspath(ROOT) else f"instructions_{commit}.csv"
    if a.cpu != "generic":
        name = name.replace(".csv", f"_{a.cpu}.csv")
    out = a.out or os.path.join(os.path.dirname(OUT), name)
    rows = []
    for case in a.case or list(CASES):
        per_step, pairs, n = count(case, tree, a.cpu)
        rows.append({"case": case, "grains": n, "energy_budget": CASES[case][1],
                     "interval_means": CASES[case][2],
                     "instructions_per_step": round(per_step),
                     "instructions_per_particle_step": round(per_step / n, 1),
                     "force_pairs_per_step": round(pairs, 1),
                     "instructions_per_force_pair": round(per_step / pairs, 1),
                     "steps_counted": f"{WARM}-{WARM + STEPS}",
                     "cpu": ("generic x86-64" if a.cpu == "generic" else a.cpu) + " (numba)",
                     "commit": commit})
        print(f"{case}: {per_step / pairs:.0f} instructions a force-carrying pair "
              f"({per_step / 1e6:.2f} M a step, {pairs:.0f} pairs)", flush=True)
        # after every case: an interrupted run keeps what it measured
        os.makedirs(os.path.dirname(out), exist_ok=True)
        write_table(pd.DataFrame(rows), out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
