"""Outside engines on the bench's packing: LIGGGHTS (Debian `liggghts`) and YADE's native wet law.

Their input decks live in peers/ at the repository root. LIGGGHTS is installed on demand by
`make bench` (not by `make setup`); a missing peer gives a row marked "not installed", never a
failed bench. Each peer reports the pairs that carry a force before and after the timed steps,
so that a row is seen to hold the same contact-and-bridge network as ours.
"""
from __future__ import annotations

import glob
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PEERS = os.path.join(ROOT, "peers")


def liggghts_available():
    return shutil.which("liggghts") is not None


def write_liggghts_data(path, pos, radii, rho):
    lo, hi = pos.min(axis=0) - 10 * radii.max(), pos.max(axis=0) + 10 * radii.max()
    with open(path, "w") as f:
        f.write(f"wetlib aggregate\n\n{len(radii)} atoms\n1 atom types\n\n")
        for k, ax in enumerate("xyz"):
            f.write(f"{lo[k]:.12e} {hi[k]:.12e} {ax}lo {ax}hi\n")
        f.write("\nAtoms\n\n")
        for q, (p, r) in enumerate(zip(pos, radii)):
            f.write(f"{q + 1} 1 {2 * r:.15e} {rho:.15e} {p[0]:.15e} {p[1]:.15e} {p[2]:.15e}\n")


def _dump_entries(path):
    with open(path) as f:
        lines = f.read().splitlines()
    return int(lines[lines.index("ITEM: NUMBER OF ENTRIES") + 1])


def run_liggghts(pos, radii, steps, warmup, skin, rho=2600.0):
    """One timed LIGGGHTS run: {'wall_s', 'pairs_before', 'pairs_after'} (its own loop timer)."""
    with tempfile.TemporaryDirectory() as tmp:
        data = os.path.join(tmp, "data.txt")
        write_liggghts_data(data, pos, radii, rho)
        log = os.path.join(tmp, "log.txt")
        cmd = ["liggghts", "-in", os.path.join(PEERS, "liggghts_wet_aggregate.in"),
               "-var", "data", data, "-var", "skin", repr(skin), "-var", "steps", str(steps),
               "-var", "warmup", str(warmup), "-var", "out", tmp, "-log", log, "-screen", "none"]
        subprocess.run(cmd, cwd=tmp, check=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
        text = open(log).read()
        loops = re.findall(r"Loop time of ([0-9.eE+-]+) on 1 procs for (\d+) steps", text)
        wall, n = loops[-1]
        assert int(n) == steps
        dumps = sorted(glob.glob(os.path.join(tmp, "pairs.*.txt")),
                       key=lambda p: int(p.split(".")[-2]))
        return {"wall_s": float(wall), "pairs_before": _dump_entries(dumps[0]),
                "pairs_after": _dump_entries(dumps[-1])}


def run_yade_native(pos, radii, V_b, steps, warmup):
    """One timed run of YADE's ViscElCapMat (Willett) in module mode, in its own process."""
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "packing.npz")
        np.savez(path, pos=pos, radii=radii, V_b=V_b)
        out = subprocess.run([sys.executable, os.path.join(PEERS, "yade_native_wet.py"), path,
                              str(steps), str(warmup)], check=True, capture_output=True, text=True,
                             env=dict(os.environ, OMP_NUM_THREADS="1"))
        return json.loads(out.stdout.strip().splitlines()[-1])
