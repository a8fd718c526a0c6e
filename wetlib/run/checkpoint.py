"""A long run's resumable state: saved every few minutes, picked up by the next run into the
same place, removed once the run has finished.

A study row of 3000 grains takes one to three hours; a session, a Slurm slot or a laptop
lid ends sooner. The checkpoint is a hidden sibling of the run directory,
`.NAME.checkpoint.pkl`, written under a temporary name and renamed (never half-written). It
holds the engine whole (positions, velocities, springs, bridges, neighbour list, energy
sums) and the run loop's state (the rows so far, snapshots, the energy guard's wall power,
the seconds spent), taken between output rows. A resumed run continues bit for bit where the
checkpoint was taken: a test holds a run interrupted and resumed equal to one run straight.

A checkpoint is used only by the same run: its key is a digest of the parameters, the scene,
the engine, the versions (numpy, numba, the CPU's SIMD set: they fix the last bits) and the
source of the wetlib code that steps and measures a run (not the drivers: see SOURCE_NOT_IN_KEY).
Anything else starts over, and says why.
"""
from __future__ import annotations

import hashlib
import json
import os
import pickle
import sys
import time

PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EVERY_S = 600.0          # wall seconds between checkpoints: at most 10 minutes of a row lost
# what a run's params.json records that does not change its result
NOT_IN_KEY = ("git_commit", "command", "host")
# wetlib's source that cannot change a run once its parameters are fixed (those are in the
# key): the command line and the drivers (studies, figures, Slurm, bench). Rows run for hours
# across sessions, and these are the files edited most between them.
SOURCE_NOT_IN_KEY = ("drivers", "cli.py", "__main__.py")


def path_for(out_dir) -> str:
    parent, base = os.path.split(os.path.abspath(out_dir))
    return os.path.join(parent, f".{base}.checkpoint.pkl")


def source_digest() -> str:
    """A digest of the wetlib source that steps and measures a run: a run resumed on other
    code is not one run."""
    h = hashlib.sha1()
    for folder, dirs, files in os.walk(PACKAGE):
        top = folder == PACKAGE
        dirs[:] = sorted(d for d in dirs if d != "__pycache__"
                         and not (top and d in SOURCE_NOT_IN_KEY))
        for name in sorted(f for f in files if f.endswith(".py")
                           and not (top and f in SOURCE_NOT_IN_KEY)):
            path = os.path.join(folder, name)
            h.update(os.path.relpath(path, PACKAGE).encode())
            with open(path, "rb") as f:
                h.update(f.read())
    return h.hexdigest()


def run_key(meta) -> str:
    """What makes two runs the same run: their params.json, less what does not change the
    result, and the source."""
    same = {k: v for k, v in meta.items() if k not in NOT_IN_KEY}
    # the thread count is recorded but leaves every bit the same (a test holds it)
    same["versions"] = {k: v for k, v in same.get("versions", {}).items() if k != "fast_threads"}
    text = json.dumps(same, sort_keys=True, default=str)
    return hashlib.sha1((text + source_digest()).encode()).hexdigest()


class Keeper:
    """Saves and restores one run's checkpoint (see the module's docstring)."""

    def __init__(self, out_dir, meta, every_s=EVERY_S, stream=None):
        self.path = path_for(out_dir)
        self.key = run_key(meta)
        self.commit = meta.get("git_commit")     # this stretch's, for params.json's segments
        self.every_s = every_s
        self.stream = stream or sys.stderr
        self.last_save = time.perf_counter()

    def load(self):
        """The saved state of this run, or None (no checkpoint, or another run's: removed)."""
        if not os.path.exists(self.path):
            return None
        try:
            with open(self.path, "rb") as f:
                saved = pickle.load(f)
        except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError) as exc:
            why = f"unreadable ({exc.__class__.__name__})"
            saved = None
        else:
            why = "written by other parameters, versions or code"
        if saved is None or saved.get("key") != self.key:
            print(f"checkpoint {self.path}: {why}; starting over", file=self.stream, flush=True)
            self.remove()
            return None
        st = saved["state"]
        print(f"resuming from checkpoint {self.path}: row {st['next_row'] - 1}, step "
              f"{st['engine'].step_count}, t = {st['engine'].time:.4e} s", file=self.stream,
              flush=True)
        return st

    def due(self) -> bool:
        return time.perf_counter() - self.last_save >= self.every_s

    def save(self, state):
        tmp = self.path + ".tmp"
        with open(tmp, "wb") as f:
            pickle.dump({"key": self.key, "state": state}, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, self.path)
        self.last_save = time.perf_counter()

    def remove(self):
        for p in (self.path, self.path + ".tmp"):
            if os.path.exists(p):
                os.remove(p)


def describe(out_dir):
    """'checkpoint at t = T s (step N)' for a run directory, or None (for a study's status)."""
    path = path_for(out_dir)
    if not os.path.exists(path):
        return None
    try:
        with open(path, "rb") as f:
            st = pickle.load(f)["state"]
    except Exception as exc:          # a status line must not fail on a damaged file
        return f"checkpoint unreadable ({exc.__class__.__name__})"
    return f"checkpoint at t = {st['engine'].time:.4g} s (step {st['engine'].step_count})"
