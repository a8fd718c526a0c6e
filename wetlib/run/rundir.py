"""A run directory: where it may be written, how it is replaced, how it is read back.

A run is written into a hidden temporary sibling (`.NAME.tmp-PID`) and renamed into place
when it has finished. Nothing else is ever deleted: an existing `--out` is replaced only when
it is an empty directory or a previous run directory of ours (its params.json says so, and it
holds nothing but run files). Anything else is refused before the run starts, with one line.
Leftovers of a process that died (kill -9) are removed by the next run into the same place.
"""
from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal

import numpy as np

from . import atomic
from ..errors import ParameterError

# what a run directory holds: anything else in it is a user's, and the directory is not ours
# the time series: written compressed since 2026-12-22; committed rows before keep their CSV
TIMESERIES = "timeseries.csv.gz"
OLD_TIMESERIES = "timeseries.csv"
RUN_FILES = {"params.json", TIMESERIES, OLD_TIMESERIES, "summary.json", "snapshots.npz", "vtk",
             "source.diff",
             "movie.gif", "movie.mp4"}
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
    return all(n in RUN_FILES or n.endswith(".png") or atomic.is_temporary(n) for n in names)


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
        if os.path.lexists(parent):       # a link to nowhere, or a loop of links
            raise ParameterError(f"--out = {out_dir!r}: {parent} is a broken or looping symbolic link")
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
    prefix = f".{atomic.short_name(base)}{TMP_TAG}"
    try:
        names = os.listdir(parent)
    except OSError:
        return
    for name in names:
        if not name.startswith(prefix):
            continue
        pid = name[len(prefix):].split("-")[0].split(".")[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            shutil.rmtree(os.path.join(parent, name), ignore_errors=True)


def make_tmp(path) -> str:
    """A fresh hidden sibling to write the run into (checked and cleaned first)."""
    parent = os.path.dirname(path)
    try:
        os.makedirs(parent, exist_ok=True)
        remove_dead_leftovers(path)
        # mkdtemp: a fresh name, never a planted directory or link
        tmp = atomic.make_dir(parent, f".{atomic.short_name(os.path.basename(path))}{TMP_TAG}{os.getpid()}-")
    except OSError as exc:
        raise ParameterError(f"--out = {path!r}: cannot write there ({exc.strerror})") from exc
    return tmp


def commit(tmp, path):
    """Put the finished run in place; the previous run directory is removed only after."""
    atomic.open_dir_for_all(tmp)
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


@contextlib.contextmanager
def exclusive(path):
    """Hold `.NAME.run.lock` beside the run directory for the whole run (fcntl.flock, freed
    by the kernel if the process dies): a second run into the same --out refuses in one line
    instead of both reporting success with one result left. Rows from make and Slurm take it
    too (they run through run_scene); their outer `flock ROW.lock` is a separate file.
    The lock file is removed when the run ends; a run that took the lock on a file removed
    meanwhile (its inode no longer the path's) takes it again on the new one."""
    import fcntl
    parent, base = os.path.split(path)
    lock_path = os.path.join(parent, f".{atomic.short_name(base)}.run.lock")
    os.makedirs(parent, exist_ok=True)
    while True:
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
        except OSError as exc:
            raise ParameterError(f"--out = {path!r}: cannot take its lock {lock_path} ({exc.strerror})") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise ParameterError(f"--out = {path!r}: another run is writing there now (it holds "
                                 f"{lock_path}); wait for it to end, or choose another --out") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock_path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)               # the file we locked was removed by the run before us
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock_path)
        os.close(fd)


class Terminated(BaseException):
    """SIGTERM arrived: unwind like Ctrl-C so that temporary directories are removed."""


_stop_signal = []       # the signal that asked this process to stop, once one has


def terminate_cleanly():
    """Make SIGTERM stop the run at its next safe point (see check_terminated).

    The handler only records the signal. Raising from the handler itself would unwind through
    whatever runs at that instant, an import of a C extension or a compiled call among them,
    and that can crash the interpreter before the temporary folder is removed (seen: a
    segfault when SIGTERM met scipy's import). A run checks between output rows, so it stops
    within one output interval.

    SIGHUP (a closed terminal, a dropped ssh) stops a run as SIGTERM does. Once a stop has
    begun, a further SIGTERM, SIGHUP or Ctrl-C changes nothing: the run still saves its
    checkpoint and ends with the first signal's status (128 + its number).
    """
    def handler(signum, frame):
        _stop_signal.append(signum)

    def interrupt(signum, frame):
        if _stop_signal:            # already stopping: let the checkpoint be written
            return
        raise KeyboardInterrupt
    try:
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, handler)
        signal.signal(signal.SIGINT, interrupt)
    except ValueError:      # not the main thread
        pass


def stop_status() -> int:
    """The exit status of a run stopped by a signal: 128 + the first signal's number."""
    return 128 + (_stop_signal[0] if _stop_signal else signal.SIGTERM)


def terminating() -> bool:
    """SIGTERM has arrived (a run saves its checkpoint before it stops)."""
    return bool(_stop_signal)


def check_terminated():
    """Raise Terminated if SIGTERM has arrived (called where unwinding is safe)."""
    if _stop_signal:
        raise Terminated(f"terminated by signal {_stop_signal[0]}")


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x))


def write_json(path, data):
    """JSON written under a temporary name, then renamed (atomic.py: never half-written)."""
    with atomic.replacing(path) as f:
        json.dump(data, f, indent=2, sort_keys=True, default=_jsonable)


def write_table(df, path):
    """A pandas table as CSV, written under a temporary name, then renamed."""
    with atomic.replacing(path) as f:
        df.to_csv(f, index=False)


# ------------------------------------------------------------------------ reading a run
# units of the time-series columns (SI); a prefix stands for its family (F_bottom_z: N)
UNITS = {"time": "s", "step": "-", "volume": "m^3", "front": "m", "height": "m",
         "runout": "(front - L0) / L0 (-)", "energy_budget_error": "of the energy moved (-)",
         "largest_fragment": "share of the mobile mass (-)",
         "largest_fragment_grains": "count", "bridges_formed": "count (cumulative)",
         "bridges_ruptured": "count (cumulative)", "strain": "plate displacement / D0 (-)",
         "runout_95": "(front of 95 % of the grains - L0) / L0 (-)",
         "runout_99": "(front of 99 % of the grains - L0) / L0 (-)",
         "runout_100": "(front of every grain - L0) / L0 (-)"}
UNIT_PREFIXES = (("sigma_", "Pa"), ("F_", "N"), ("E_", "J"), ("n_", "count"))


def unit_of(column):
    """The unit of a time-series column ('?' for a column this table does not know)."""
    if column in UNITS:
        return UNITS[column]
    return next((u for p, u in UNIT_PREFIXES if column.startswith(p)), "?")


def summary_unit(key):
    """' Pa', ' s', ... for a summary.json value on one line ('' where it has no unit)."""
    if key.startswith("particle_steps"):
        return " /s"
    if key.endswith("_s") or key in ("final_time", "time_of_peak", "time_to_failure"):
        return " s"
    if "_over_" in key:
        return ""
    base = re.sub(r"^(peak|plateau|final|max)_", "", key)
    unit = unit_of(base)
    return "" if unit in ("?", "-") or "(" in unit else f" {unit}"


def run_label(meta):
    """A run's liquid and engine in words, for titles and legends."""
    liq = meta["params"]["liquid"]
    return f"gamma_s = {liq['gamma_s']:g} N/m, eta = {liq['eta']:g} Pa s ({meta['backend']})"


class Snapshots:
    """The grain snapshots of a run (snapshots.npz), read on first use.

    `times` are the snapshot times (s); `frame(k)` is the k-th snapshot as a dict: pos (m),
    vel (m/s), time (s), and where recorded the normal forces of its pairs (pair_i, pair_j,
    pair_fn in N). `radii` (m) and `fixed` hold for every snapshot.
    """

    def __init__(self, path):
        self.path = path
        self._npz = None

    @property
    def npz(self):
        if self._npz is None:
            try:
                self._npz = np.load(self.path, allow_pickle=False)
                self._npz.files      # noqa: B018 - a damaged archive fails here, not later
            except Exception as exc:     # any damage: zip, zlib, a truncated member
                raise ParameterError(f"{self.path} is damaged ({exc.__class__.__name__}): re-run "
                                     "the run to rewrite it") from None
        return self._npz

    @property
    def tags(self):
        return sorted(k[len("pos_"):] for k in self.npz.files if k.startswith("pos_"))

    @property
    def times(self):
        return np.array([float(self.npz[f"time_{t}"]) for t in self.tags])

    @property
    def radii(self):
        return self.npz["radii"]

    @property
    def fixed(self):
        return self.npz["fixed"]

    def frame(self, k):
        tag = self.tags[k]
        out = {"pos": self.npz[f"pos_{tag}"], "vel": self.npz[f"vel_{tag}"],
               "time": float(self.npz[f"time_{tag}"])}
        for name in ("pair_i", "pair_j", "pair_fn"):
            if f"{name}_{tag}" in self.npz.files:
                out[name] = self.npz[f"{name}_{tag}"]
        return out

    def __len__(self):
        return len(self.tags)


class Run:
    """One run directory, read back: `wetlib.load_run(path)`.

    - `meta`: params.json whole (scene, backend, params, derived: lambda, d_rupt, critical dt,
      versions, git commit); `params` is its parameter part, `derived` its derived quantities;
    - `timeseries`: a pandas DataFrame, one row an output time; `units` (also in
      `timeseries.attrs["units"]`) names each column's unit;
    - `summary`: summary.json (peak stress, runout, bridges formed and ruptured, wall time ...);
    - `snapshots`: the grain snapshots (`Snapshots`), read on first use;
    - `vtk_files`: the grains' ParaView files, in time order; `pvd`: the collection to open
      in ParaView (grains, contact and bridge lines, walls, with the snapshot times).
    """

    def __init__(self, path):
        import pandas as pd
        if not is_run_dir(path):
            raise ParameterError(f"path = {path!r} is not a wetlib run directory (no params.json "
                                 "written by wetlib, or files that are not a run's)")
        self.path = os.path.abspath(path)
        with open(os.path.join(path, "params.json")) as f:
            self.meta = json.load(f)
        # what a run directory lacks or holds damaged, named (a study row in git keeps no
        # snapshots; an interrupted copy may lack more): the rest is still read
        self.problems = []
        self.summary = {}
        try:
            with open(os.path.join(path, "summary.json")) as f:
                self.summary = json.load(f)
            if not isinstance(self.summary, dict):
                raise ValueError("not a JSON object")
        except FileNotFoundError:
            self.problems.append("no summary.json")
        except (OSError, ValueError) as exc:
            self.summary = {}
            self.problems.append(f"summary.json unreadable ({exc.__class__.__name__}: {exc})")
        try:
            name = TIMESERIES if os.path.exists(os.path.join(path, TIMESERIES)) else OLD_TIMESERIES
            self.timeseries = pd.read_csv(os.path.join(path, name))
        except FileNotFoundError:
            self.timeseries = pd.DataFrame()
            self.problems.append("no timeseries.csv.gz")
        except (OSError, ValueError, EOFError) as exc:   # ParserError, EmptyDataError, BadGzipFile
            self.timeseries = pd.DataFrame()
            self.problems.append(f"{name} unreadable ({exc.__class__.__name__})")
        self.units = {c: unit_of(c) for c in self.timeseries.columns}
        self.timeseries.attrs["units"] = self.units
        snap = os.path.join(path, "snapshots.npz")
        self.snapshots = Snapshots(snap) if os.path.exists(snap) else None
        if self.snapshots is None:
            self.problems.append("no snapshots.npz (study rows keep none in git: re-run the row "
                                 "to draw its grains)")
        vtk_dir = os.path.join(path, "vtk")
        self.vtk_files = sorted(os.path.join(vtk_dir, n) for n in os.listdir(vtk_dir)
                                if n.startswith("grains_")) if os.path.isdir(vtk_dir) else []
        self.pvd = os.path.join(vtk_dir, "run.pvd") if os.path.isfile(os.path.join(vtk_dir, "run.pvd")) else None

    scene = property(lambda self: self.meta["scene"])
    backend = property(lambda self: self.meta["backend"])
    params = property(lambda self: self.meta["params"])
    derived = property(lambda self: self.meta.get("derived", {}))

    @property
    def label(self):
        return run_label(self.meta)

    def __repr__(self):
        return (f"Run({self.path!r}: {self.scene} on {self.backend}, {len(self.timeseries)} rows, "
                f"{len(self.snapshots) if self.snapshots else 0} snapshots)")


def load_run(path) -> Run:
    """A finished run directory, read back (see `Run`)."""
    return Run(path)
