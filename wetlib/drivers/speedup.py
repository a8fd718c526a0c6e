"""`make bench-speedup`: the paper's speed-up figure (its section 4: "the speed ... increased
proportional to the number of processors"), measured on the fast engine.

Speed-up S(p) = rate(p threads) / rate(1 thread) and efficiency S(p) / p at 20 000 and
100 000 grains, p from 1 to every core the machine has, each point the median of `repeats`
fresh processes (the thread counts take turns, so a change of load hits them alike); the
serial fraction f of Amdahl's law, S(p) = 1 / (f + (1 - f) / p), fitted by least squares in
1 / S, where the law is linear in f. One more case measures what `--threads` costs when other
work holds the cores: every core but one kept busy by a spinning process, all cores' threads
against one thread. That row is what `cli` quotes in its warning when a run asks for more
threads than the machine has free cores (free_cores below).

The systems are the bench's tiled 1000-grain wet aggregate (bench.bench_spec), energy budget
on, as runs have it. Before each point the cores' use by other processes is sampled
(/proc/stat) and written beside it: a point taken on a busy machine says so.
Writes results/bench/speedup.csv, speedup.json, speedup.png and speedup.md (the table the
docs link to, written from the csv alone: a test writes it again and requires it unchanged).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

from . import bench
from ..run import atomic
from ..run.rundir import write_json

SIZES = (20000, 100000)
COLUMNS = ["grains", "threads", "busy_cores", "others_load", "wall_s", "n_steps",
           "particle_steps_per_s", "speedup", "speedup_min", "speedup_max", "efficiency",
           "repeats"]
SPIN = "while True: pass"


def _jiffies():
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    idle = v[3] + (v[4] if len(v) > 4 else 0)           # idle + iowait
    return sum(v[:8]) - idle, sum(v[:8])


def busy_cores(sample_s=0.25):
    """How many cores other processes keep busy now: the non-idle share of every core over
    sample_s seconds (this process sleeps meanwhile), times the cores. Linux; None elsewhere."""
    try:
        b0, t0 = _jiffies()
        time.sleep(sample_s)
        b1, t1 = _jiffies()
    except (OSError, ValueError, IndexError):
        return None
    if t1 <= t0:
        return None
    return (b1 - b0) / (t1 - t0) * (os.cpu_count() or 1)


def free_cores(sample_s=0.25):
    """Cores no other process is using now (at least 0), or None where it cannot be read."""
    b = busy_cores(sample_s)
    return None if b is None else max(0.0, (os.cpu_count() or 1) - b)


def amdahl_fraction(points):
    """Serial fraction f from (threads, speed-up) points with threads > 1: least squares of
    1/S = 1/p + f (1 - 1/p), linear in f. None without such a point."""
    pts = [(p, s) for p, s in points if p > 1 and s > 0]
    if not pts:
        return None
    num = sum((1.0 / s - 1.0 / p) * (1.0 - 1.0 / p) for p, s in pts)
    den = sum((1.0 - 1.0 / p) ** 2 for p, _ in pts)
    return num / den


def _case(n, threads):
    return (f"speedup_{n // 1000}k_t{threads}", "fast", True, 1, threads, n, "tiled", True)


def _measure(cases, repeats, spinners):
    """{case: ([wall_s], n_steps, [others' busy cores])}: the cases in turn, repeats rounds."""
    spin = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(spinners)]
    try:
        if spin:
            time.sleep(1.0)                    # the spinners running before the first sample
        got = {c: ([], 0, []) for c in cases}
        for _ in range(repeats):
            for c in cases:
                walls, _, load = got[c]
                load.append(busy_cores())
                res = bench._collect(bench._spawn(c))
                walls.append(res["wall_s"])
                got[c] = (walls, res["n_steps"], load)
        return got
    finally:
        for p in spin:
            p.kill()
            p.wait()


def _rows(n, got, threads, spinners):
    base = got[_case(n, 1)]
    t1_all = base[0]
    t1 = statistics.median(t1_all)
    rows = []
    for p in threads:
        walls, steps, load = got[_case(n, p)]
        w = statistics.median(walls)
        rows.append({"grains": n, "threads": p, "busy_cores": spinners,
                     "others_load": statistics.median(x for x in load if x is not None)
                     if any(x is not None for x in load) else float("nan"),
                     "wall_s": w, "n_steps": steps, "particle_steps_per_s": n * steps / w,
                     "speedup": t1 / w, "speedup_min": min(t1_all) / max(walls),
                     "speedup_max": max(t1_all) / min(walls), "efficiency": t1 / w / p,
                     "repeats": len(walls)})
    return rows


def measure(out, repeats=3, sizes=SIZES, max_threads=None):
    from ..engines.fast import max_threads as numba_threads
    from ..run.runner import git_commit, versions
    commit = git_commit()
    top = max_threads or numba_threads()
    threads = list(range(1, top + 1))
    for n in sizes:                            # build (and cache) the packings, untimed
        bench.bench_spec(n, True, 1, "tiled")
    rows, fit = [], {}
    for n in sizes:
        got = _measure([_case(n, p) for p in threads], repeats, 0)
        rows += _rows(n, got, threads, 0)
        fit[str(n)] = amdahl_fraction([(r["threads"], r["speedup"]) for r in rows
                                       if r["grains"] == n])
        _say(rows, n, fit[str(n)])
    busy = {}
    if top > 1:                                # every core but one held by other work
        n = sizes[0]
        got = _measure([_case(n, 1), _case(n, top)], repeats, top - 1)
        brow = _rows(n, got, [1, top], top - 1)
        rows += brow
        busy = {"grains": n, "threads": top, "busy_cores": top - 1,
                "speedup": brow[-1]["speedup"]}
        print(f"{n} grains, {top - 1} core(s) held by other work: {top} threads run "
              f"{brow[-1]['speedup']:.2f}x one thread", flush=True)
    os.makedirs(out, exist_ok=True)
    with atomic.replacing(os.path.join(out, "speedup.csv")) as f:
        f.write(",".join(COLUMNS) + "\n")
        for r in rows:
            f.write(",".join(f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c])
                             for c in COLUMNS) + "\n")
    write_json(os.path.join(out, "speedup.json"),
               {"serial_fraction_amdahl": fit, "busy_machine": busy, "cores": os.cpu_count(),
                "git_commit": commit, "versions": versions("fast"), "repeats": repeats})
    figure(out)
    write_table(out)
    return 0


def _say(rows, n, f):
    for r in rows:
        if r["grains"] == n and r["busy_cores"] == 0:
            print(f"{n:6d} grains, {r['threads']} thread(s): {r['particle_steps_per_s']:.3g} "
                  f"particle-steps/s, speed-up {r['speedup']:.2f} (efficiency "
                  f"{r['efficiency']:.2f}; others' load {r['others_load']:.2f} cores)", flush=True)
    if f is not None:
        print(f"{n:6d} grains: Amdahl serial fraction {f:.3f}", flush=True)


def read_rows(out):
    import csv
    with open(os.path.join(out, "speedup.csv"), newline="") as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def busy_cost(out=None):
    """(threads, busy cores, speed-up) of the committed busy-machine row, or None."""
    out = out or os.path.join(bench.ROOT, "results", "bench")
    try:
        rows = [r for r in read_rows(out) if r["busy_cores"] > 0 and r["threads"] > 1]
    except (OSError, ValueError, KeyError):
        return None
    if not rows:
        return None
    r = rows[-1]
    return int(r["threads"]), int(r["busy_cores"]), r["speedup"]


def table(out):
    """speedup.md: the measured points and the fits, from speedup.csv and speedup.json."""
    import json
    rows = read_rows(out)
    with open(os.path.join(out, "speedup.json")) as f:
        meta = json.load(f)
    lines = ["# Speed-up of the fast engine against threads", "",
             "Written by `make bench-speedup` (wetlib/drivers/speedup.py) from speedup.csv; do "
             "not edit.", f"Commit {meta['git_commit']}, {meta['cores']} cores, medians of "
             f"{meta['repeats']} runs each; spread: the fastest and slowest run's ratio.", "",
             "| grains | threads | cores held by other work | particle-steps/s | speed-up "
             "[spread] | efficiency |", "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {int(r['grains']):,} | {int(r['threads'])} | {int(r['busy_cores'])} "
                     f"(measured {r['others_load']:.2f}) | {r['particle_steps_per_s']:.3g} | "
                     f"{r['speedup']:.2f} [{r['speedup_min']:.2f}, {r['speedup_max']:.2f}] | "
                     f"{r['efficiency']:.2f} |")
    lines += ["", "Amdahl's serial fraction f (S = 1 / (f + (1 - f) / p), least squares in 1 / S):"]
    lines += [f"- {int(n):,} grains: f = {f:.3f}" for n, f in sorted(meta["serial_fraction_amdahl"].items(),
                                                               key=lambda kv: int(kv[0]))
              if f is not None]
    return "\n".join(lines) + "\n"


def write_table(out):
    atomic.write_text(os.path.join(out, "speedup.md"), table(out))


def figure(out):
    """speedup.png from speedup.csv: speed-up with its spread over the repeats, the ideal
    line and the fitted Amdahl curve; efficiency below."""
    import json
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = read_rows(out)
    with open(os.path.join(out, "speedup.json")) as f:
        meta = json.load(f)
    fit = meta["serial_fraction_amdahl"]
    fig, (ax, ae) = plt.subplots(2, 1, figsize=(5.2, 6.4), sharex=True)
    top = int(max(r["threads"] for r in rows))
    p_line = [1 + (top - 1) * i / 50 for i in range(51)]
    ax.plot(p_line, p_line, "k:", lw=1, label="ideal")
    for n, colour in zip(sorted({int(r["grains"]) for r in rows}), ("C0", "C1", "C2")):
        rs = [r for r in rows if r["grains"] == n and r["busy_cores"] == 0]
        p = [r["threads"] for r in rs]
        s = [r["speedup"] for r in rs]
        err = [[r["speedup"] - r["speedup_min"] for r in rs],
               [r["speedup_max"] - r["speedup"] for r in rs]]
        ax.errorbar(p, s, yerr=err, fmt="o-", color=colour, capsize=3, label=f"{n:,} grains")
        f = fit.get(str(n))
        if f is not None:
            ax.plot(p_line, [1 / (f + (1 - f) / q) for q in p_line], "--", color=colour, lw=1,
                    label=f"Amdahl, serial fraction {f:.3f}")
        ae.plot(p, [r["efficiency"] for r in rs], "o-", color=colour)
    for r in rows:
        if r["busy_cores"] > 0 and r["threads"] > 1:
            ax.plot([r["threads"]], [r["speedup"]], "kx", ms=8,
                    label=f"{int(r['grains']):,} grains, {int(r['busy_cores'])} core(s) busy")
    ax.set_ylabel("speed-up over one thread")
    ax.legend(fontsize=7)
    ax.set_title(f"fast engine, wet aggregate, energy budget on ({meta['cores']} cores, "
                 f"{meta['git_commit'][:7]})", fontsize=8)
    ae.axhline(1.0, color="k", ls=":", lw=1)
    ae.set_ylim(0, 1.1)
    ae.set_xlabel("threads")
    ae.set_ylabel("efficiency S/p")
    ae.set_xticks(range(1, top + 1))
    fig.tight_layout()
    fig.savefig(os.path.join(out, "speedup.png"), dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python3 -m wetlib.drivers.speedup", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join(bench.ROOT, "results", "bench"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--figure-only", action="store_true",
                    help="redraw speedup.png and speedup.md from the csv")
    a = ap.parse_args(argv)
    if a.figure_only:
        figure(a.out)
        write_table(a.out)
        return 0
    return measure(a.out, a.repeats)


if __name__ == "__main__":
    sys.exit(main())
