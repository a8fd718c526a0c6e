"""The instruction cost of the portable exp (wetlib/physics/portable_math.py) against libm's,
inside numba, counted by callgrind, and how many calls a step of the bench's 1000-grain wet
aggregate makes (a bridge without contact: 0 < delta <= d_rupt). Writes
results/bench/portable_math_instructions.csv.

    /usr/bin/python3 bench/experiments/portable_exp_cost.py      # about 3 minutes

A whole-step A/B under callgrind is not possible here: valgrind's CPU model differs from the
host's, numba's cache misses, and the kernels recompile under valgrind (an hour). So the cost
is counted per call (two loop lengths, the difference: imports and set-up cancel) and scaled
by the calls a step.
"""
import csv
import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
LOOP = r'''
import sys, math
import numpy as np
from numba import njit
sys.path.insert(0, %r)
from wetlib.physics import portable_math as pm
pexp = njit(cache=False)(pm.exp)
@njit(cache=False)
def loop_libm(x):
    s = 0.0
    for v in x:
        s += math.exp(v)
    return s
@njit(cache=False)
def loop_port(x):
    s = 0.0
    for v in x:
        s += pexp(v)
    return s
x = -np.random.default_rng(0).uniform(0, 3, int(sys.argv[2]))   # -delta / lambda's range
f = loop_libm if sys.argv[1] == "libm" else loop_port
f(x[:10])
f(x)
''' % ROOT
CALLS = r'''
from wetlib.drivers.bench import bench_spec
from wetlib.run.runner import make_backend
be = make_backend(bench_spec(1000, True, 1, "scene"), "fast")
be.advance(1000)
p = be.frame().pairs
print(int((p["bridge"] & ~p["contact"]).sum()))
'''
N = 2_000_000


def instructions(variant, n):
    r = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
                        sys.executable, "-c", LOOP, variant, str(n)], capture_output=True, text=True)
    return int(re.search(r"Collected : (\d+)", r.stderr).group(1))


def main():
    per_call = {v: (instructions(v, N) - instructions(v, 10)) / (N - 10) for v in ("libm", "port")}
    env = dict(os.environ, PYTHONPATH=ROOT, OMP_NUM_THREADS="1")
    calls = int(subprocess.run([sys.executable, "-c", CALLS], env=env, capture_output=True,
                               text=True, check=True).stdout.split()[-1])
    extra = per_call["port"] - per_call["libm"]
    out = os.path.join(ROOT, "results", "bench", "portable_math_instructions.csv")
    with open(out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["quantity", "value", "note"])
        w.writerow(["instructions_per_exp_libm", f"{per_call['libm']:.1f}", "numba loop over libm exp, per element (with the array's generation, the same in both)"])
        w.writerow(["instructions_per_exp_portable", f"{per_call['port']:.1f}", "numba loop over portable_math.exp, per element (with the array's generation, the same in both)"])
        w.writerow(["extra_instructions_per_exp", f"{extra:.1f}", "portable - libm"])
        w.writerow(["exp_calls_per_step", calls, "1000-grain wet aggregate of make bench, bridges without contact after 1000 steps"])
        w.writerow(["extra_instructions_per_step", f"{extra * calls:.0f}", "extra per exp x calls a step"])
    print(open(out).read())


if __name__ == "__main__":
    main()
