"""`make bench-ab REV=...`: one engine change measured side by side, before against after.

On this noisy two-core machine, runs minutes apart differ by 30 % (the hypervisor's other
guests), more than most single changes win. So the two versions run at once, in two worker
processes (the tree at REV, unpacked by `git archive`, and the working tree), and take turns:
one timed round of each, repeated; the table keeps the median of each and their ratio.

The workers use only the API every revision has (bench.bench_spec, runner.make_backend,
be.advance), so any REV back to the fast engine's first version can be compared.

Beside the times, each 1000-grain row gives the instructions a force-carrying pair of both
versions, counted by callgrind (bench_instr.count, the bench-instr cases): a count does not
move with the machine's load, so it is the A/B a kernel change is judged by; the time ratio
says what it is worth on this CPU (--no-instructions leaves the counts out: they add a few
minutes a row, and the first compiles each version's generic kernels once).
"""
from __future__ import annotations

import argparse
import csv
import io
import os
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile

from .bench import PY, ROOT, timed_steps
from ..run import atomic

# a worker: builds the case once, then answers each line on stdin with one timed round's seconds
WORKER = r"""
import sys, time
sys.path.insert(0, sys.argv[1])
from wetlib.drivers.bench import bench_spec
from wetlib.run.runner import make_backend
n, budget, steps, threads = int(sys.argv[2]), sys.argv[3] == "1", int(sys.argv[4]), int(sys.argv[5])
from wetlib.engines.fast import set_threads
set_threads(threads)
be = make_backend(bench_spec(n, True, 1, "scene" if n == 1000 else "tiled"), "fast")
be.engine.track_energy = budget
be.advance(max(10, steps // 10))
print("ready", flush=True)
for line in sys.stdin:
    t0 = time.perf_counter()
    be.advance(steps)
    print(time.perf_counter() - t0, flush=True)
"""


def _unpack(rev, into):
    """The tree's wetlib at rev, as `git archive` gives it."""
    tar = subprocess.run(["git", "archive", rev, "wetlib"], cwd=ROOT, capture_output=True,
                         check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(tar)) as t:
        t.extractall(into)


# LLVM's fast-math freedoms (reciprocals, reassociation, contraction to FMA, approximate
# functions), NaN and inf kept: what any reordering of the law's arithmetic could win at most
FASTMATH = '{"arcp", "contract", "afn", "reassoc", "nsz"}'


def _fastmath(into):
    """The working tree's wetlib in `into`, its kernels compiled with fast-math."""
    shutil.copytree(os.path.join(ROOT, "wetlib"), os.path.join(into, "wetlib"),
                    ignore=shutil.ignore_patterns("__pycache__"))
    path = os.path.join(into, "wetlib", "engines", "fast_kernels.py")
    with open(path) as f:
        src = f.read()
    flagged = src.replace('error_model="numpy")', f'error_model="numpy", fastmath={FASTMATH})')
    if flagged == src:
        raise RuntimeError("bench-ab --fastmath: no kernel decorator found to flag")
    with open(path, "w") as f:
        f.write(flagged)


def instructions(tree, budget):
    """Instructions a force-carrying pair of the wet aggregate (bench_instr's case) in tree."""
    from . import bench_instr
    per_step, pairs, _ = bench_instr.count("aggregate_wet" if budget else "aggregate_wet_no_budget",
                                           tree)
    return per_step / pairs


def compare(rev, tree, n=1000, budget=True, rounds=9, threads=1):
    """Median seconds per round of rev (unpacked in tree) and of the working tree, taking
    turns."""
    steps = timed_steps(n)
    procs = {}
    for name, root in (("before", tree), ("after", ROOT)):
        procs[name] = subprocess.Popen(
            [PY, "-c", WORKER, root, str(n), "1" if budget else "0", str(steps), str(threads)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
    for p in procs.values():          # both built (and compiled) before any timing
        while p.stdout.readline().strip() != "ready":
            if p.poll() is not None:
                raise RuntimeError("bench-ab: a worker failed (see its error above)")
    times = {name: [] for name in procs}
    for _ in range(rounds):
        for name, p in procs.items():
            p.stdin.write("go\n")
            p.stdin.flush()
            times[name].append(float(p.stdout.readline()))
    for p in procs.values():
        p.stdin.close()
        p.wait()
    ns = {k: statistics.median(v) / (n * steps) * 1e9 for k, v in times.items()}
    from ..run.runner import git_commit
    short = subprocess.run(["git", "rev-parse", "--short", rev], cwd=ROOT, capture_output=True,
                           text=True).stdout.strip()
    return {"before": short or rev, "after": git_commit(), "n_particles": n, "energy_budget": budget, "threads": threads,
            "n_steps": steps, "rounds": rounds, "ns_before": round(ns["before"], 1),
            "ns_after": round(ns["after"], 1), "speedup": round(ns["before"] / ns["after"], 3),
            # other work on the machine slows both sides alike, but says why rates differ
            "load_avg_1min": round(os.getloadavg()[0], 2)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", nargs="?", help="the git revision to compare the working tree against")
    ap.add_argument("--fastmath", action="store_true", help="instead of a revision: the working "
                    "tree compiled with fast-math (its bits differ) as 'before', to bound what a "
                    "reordered arithmetic could win")
    ap.add_argument("--n", type=int, nargs="+", default=[1000, 100000], help="grains (1000: the "
                    "compression aggregate; more: copies of it, as the bench's scaling rows)")
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--no-instructions", action="store_true",
                    help="times only: no callgrind counts beside them")
    ap.add_argument("--out", default=os.path.join(ROOT, "results", "bench", "ab.csv"))
    args = ap.parse_args(argv)
    if (args.rev is None) == (not args.fastmath):
        ap.error("give either a revision (REV=...) or --fastmath, one of the two")
    rows = []
    with tempfile.TemporaryDirectory() as tree:     # unpacked once: its kernels compile once
        if args.fastmath:
            _fastmath(tree)
            args.out = args.out.replace("ab.csv", "ab_fastmath.csv")
        else:
            _unpack(args.rev, tree)
        for n in args.n:
            for budget in (True, False):
                rows.append(compare(args.rev or "fastmath", tree, n, budget, args.rounds))
                if args.fastmath:
                    rows[-1]["before"] = "working tree, fast-math"
                from .bench_instr import GRAINS
                if n == GRAINS and not args.no_instructions:
                    a, b = instructions(tree, budget), instructions(ROOT, budget)
                    rows[-1].update(instr_per_pair_before=round(a, 1),
                                    instr_per_pair_after=round(b, 1),
                                    instr_ratio=round(a / b, 4))
                print(rows[-1], flush=True)
    with atomic.replacing(args.out) as f:
        # (the instruction columns are on the 1000-grain rows only)
        w = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
