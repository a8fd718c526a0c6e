"""Experiment (issue 43, locality at scale): does the energy budget's cost grow with the system?

The fast engine costs more per particle-step at 100 000 grains than at 1 000 (the bench's
tiled aggregate: each grain has the same work at every size). The energy budget keeps 29
doubles a force pair (the scratch `esc`, the terms `eterm`) that a run without it never
touches; if memory, not arithmetic, made the large system dearer, the budget's share would grow
with size. This times both sizes with the budget on and off, in fresh processes that take turns
(the bench's own worker), medians of 3, and writes ns a particle-step.
Run on a quiet machine: /usr/bin/python3 bench/experiments/budget_scale.py (it writes
results/bench/experiments/budget_scale.csv)
"""
import os
import statistics
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
from wetlib.drivers import bench  # noqa: E402
from wetlib.drivers.speedup import busy_cores  # noqa: E402
from wetlib.run import atomic  # noqa: E402
from wetlib.run.runner import git_commit  # noqa: E402

SIZES = (1000, 100000)
REPEATS = 3


def main():
    cases = [(f"budget_{n}_{'on' if b else 'off'}", "fast", True, 1, 1, n, "tiled", b)
             for n in SIZES for b in (True, False)]
    for n in SIZES:
        bench.bench_spec(n, True, 1, "tiled")
    ns = {c: [] for c in cases}
    load = []
    for _ in range(REPEATS):
        for c in cases:
            load.append(busy_cores())
            r = bench._collect(bench._spawn(c))
            ns[c].append(r["wall_s"] / (r["n_particles"] * r["n_steps"]) * 1e9)
    med = {c: statistics.median(v) for c, v in ns.items()}
    out = os.path.join(ROOT, "results", "bench", "experiments", "budget_scale.csv")
    with atomic.replacing(out) as f:
        f.write("grains,energy_budget,ns_per_particle_step,ns_min,ns_max,budget_cost,"
                "cost_over_1k,repeats,others_load_max,commit\n")
        for c in cases:
            n, b = c[5], c[7]
            on, off = med[cases[2 * SIZES.index(n)]], med[cases[2 * SIZES.index(n) + 1]]
            first = med[cases[0] if b else cases[1]]
            f.write(f"{n},{b},{med[c]:.1f},{min(ns[c]):.1f},{max(ns[c]):.1f},{on / off:.3f},"
                    f"{med[c] / first:.3f},{REPEATS},{max(x or 0.0 for x in load):.2f},"
                    f"{git_commit()}\n")
    print(open(out).read())


if __name__ == "__main__":
    main()
