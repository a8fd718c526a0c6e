"""A run directory: where it may be written, how it is replaced, how it is read back.

A run is written into a hidden temporary sibling (`.NAME.tmp-PID`) and renamed into place
when it has finished. Nothing else is ever deleted: an existing `--out` is replaced only when
it is an empty directory or a previous run directory of ours (its params.json says so, and it
holds nothing but run files). Anything else is refused before the run starts, with one line.
Leftovers of a process that died (kill -9) are removed by the next run into the same place.
"""
from __future__ import annotations

import json
import os
import shutil
import signal

import numpy as np

from .errors import ParameterError

# what a run directory holds: anything else in it is a user's, and the directory is not ours
RUN_FILES = {"params.json", "timeseries.csv", "summary.json", "snapshots.npz", "vtk"}
TMP_TAG = ".tmp-"


def is_run_dir(path) -> bool:
    """A directory written by run_scene (this or an earlier version of wetlib)."""
    try:
        names = os.listdir(path)
        with open(os.path.join(path, "params.json")) as f:
            meta = json.load(f)
    except (OSError, ValueError):
        return False
    if not isinstance(meta, dict) or not {"scene", "backend", "params"} <= set(meta):
        return False
    return all(n in RUN_FILES or n.endswith(".png") for n in names)


def check_out_dir(out_dir) -> str:
    """Refuse an output path we may not write or replace (ParameterError, one line).

    Returns the absolute path. Checked before any packing is built or anything is written.
    """
    if not isinstance(out_dir, str) or not out_dir.strip():
        raise ParameterError("--out = '': a directory name is required")
    path = os.path.abspath(out_dir)
    if os.path.normpath(out_dir) in (".", "..") or path == os.sep:
        raise ParameterError(f"--out = {out_dir!r}: name a new or a run directory, not '.', '..' or '/'")
    if path.startswith(("/proc/", "/sys/", "/dev/")):
        raise ParameterError(f"--out = {out_dir!r}: not a place for files ({path.split('/')[1]})")
    if os.path.lexists(path):
        if not os.path.isdir(path) or os.path.islink(path):
            raise ParameterError(f"--out = {out_dir!r} exists and is not a directory: refusing to replace it")
        if os.listdir(path) and not is_run_dir(path):
            raise ParameterError(f"--out = {out_dir!r} is an existing directory that is not a wetlib "
                                 "run directory: refusing to replace it (choose another --out)")
    # the nearest existing ancestor must be a writable directory
    parent = os.path.dirname(path)
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise ParameterError(f"--out = {out_dir!r}: {parent} is a file, not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ParameterError(f"--out = {out_dir!r}: {parent} is not writable")
    return path


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_dead_leftovers(path):
    """Remove `.NAME.tmp-PID[.old]` siblings whose process is gone (a killed earlier run)."""
    parent, base = os.path.split(path)
    prefix = f".{base}{TMP_TAG}"
    try:
        names = os.listdir(parent)
    except OSError:
        return
    for name in names:
        if not name.startswith(prefix):
            continue
        pid = name[len(prefix):].split(".")[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            shutil.rmtree(os.path.join(parent, name), ignore_errors=True)


def make_tmp(path) -> str:
    """A fresh hidden sibling to write the run into (checked and cleaned first)."""
    parent = os.path.dirname(path)
    try:
        os.makedirs(parent, exist_ok=True)
        remove_dead_leftovers(path)
        tmp = os.path.join(parent, f".{os.path.basename(path)}{TMP_TAG}{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        os.makedirs(tmp)
    except OSError as exc:
        raise ParameterError(f"--out = {path!r}: cannot write there ({exc.strerror})") from exc
    return tmp


def commit(tmp, path):
    """Put the finished run in place; the previous run directory is removed only after."""
    if os.path.exists(path):
        if os.listdir(path) and not is_run_dir(path):
            # someone put files there while we ran: keep both, under a visible name
            kept = f"{path}.run-{os.getpid()}"
            os.replace(tmp, kept)
            raise ParameterError(f"--out = {path!r} became a non-run directory during the run; "
                                 f"refusing to replace it, the result is in {kept}")
        old = tmp + ".old"
        os.replace(path, old)
        os.replace(tmp, path)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, path)


class Terminated(BaseException):
    """SIGTERM arrived: unwind like Ctrl-C so that temporary directories are removed."""


def terminate_cleanly():
    """Turn SIGTERM into an exception (run_scene then removes its temporary directory)."""
    def handler(signum, frame):
        raise Terminated(f"terminated by signal {signum}")
    try:
        signal.signal(signal.SIGTERM, handler)
    except ValueError:      # not the main thread
        pass


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x))


def write_json(path, data):
    """JSON written under a temporary name, then renamed (never half-written)."""
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(data, f, indent=2, sort_keys=True, default=_jsonable)
    os.replace(tmp, path)
