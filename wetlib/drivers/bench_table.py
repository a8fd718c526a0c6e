"""results/bench/bench.md: the `make bench` table and its side-by-side ratios, written from
bench.csv and bench.json alone (so that the docs quote no number by hand: a test writes it
again from the committed files and requires it unchanged). `make bench` writes it after
each run; `python3 -m wetlib.drivers.bench_table` writes it again from the files.
"""
from __future__ import annotations

import csv
import json
import os
import sys

from ..run import atomic

OUT = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                   "results", "bench")


def table(out=OUT):
    with open(os.path.join(out, "bench.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    with open(os.path.join(out, "bench.json")) as f:
        meta = json.load(f)
    lines = ["# `make bench`: every engine side by side", "",
             "Written from bench.csv and bench.json (wetlib/drivers/bench_table.py); do not edit.",
             f"One run at commit {meta['git_commit']}; medians of each row's repeats, one core "
             "unless `threads` says more. Rates move 1.5-2x between runs on this machine: read "
             "the ratios below, which are measured in the same run.", "",
             "| case | engine | grains | threads | energy budget | particle-steps/s | "
             "ns a particle-step | force carriers a grain |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['backend']} | {int(r['n_particles']):,} | {r['threads']} "
                     f"| {'on' if r['energy_budget'] == 'True' else 'off'} | "
                     f"{float(r['particle_steps_per_s']):.3g} | {float(r['ns_per_particle_step']):.0f} "
                     f"| {float(r['carriers_per_grain']):.2f} |")
    lines += ["", "| ratio (same run) | value |", "| --- | --- |"]
    for name, value in meta["notes"].items():
        lines.append(f"| {name} | {'-' if value is None else f'{value:.3g}'} |")
    return "\n".join(lines) + "\n"


def write(out=OUT):
    atomic.write_text(os.path.join(out, "bench.md"), table(out))
    return os.path.join(out, "bench.md")


if __name__ == "__main__":
    print(write(sys.argv[1] if len(sys.argv) > 1 else OUT))
