"""wetlib: wet granular DEM (capillary cohesion + lubrication) on three engines.

Subpackages, one layer each (README, Layout):
    physics   the model: parameters, the force law (NumPy), critical time steps
    engines   the engines behind one contract: NumPy reference, compiled `fast`, YADE
    scenes    the three scenes as data, their packings and their measures
    run       a run and its outputs: stepping, run directory, VTK, figures
    drivers   what drives many runs: studies (make, Slurm), bench, work-precision, stability
and errors.py (below every layer) and cli.py (`python3 -m wetlib`).
"""
import os as _os

# One OpenMP thread per process unless the user says otherwise. It must be set before any
# library loads libgomp (matplotlib's and scipy's imports can), or YADE starts with one
# spinning thread per core: -j2 is slower than -j1 on this 2-core machine (make bench) and
# two runs side by side (make -j2) then slow down ~15x. The wait policy is left at libgomp's
# default (spin briefly, then sleep): with one YADE thread nothing waits, and the fast engine's
# threads need the brief spin (its step is several parallel loops: 5 us a step of thread
# hand-over against 150 us with OMP_WAIT_POLICY=PASSIVE, measured at 2 threads).
_os.environ.setdefault("OMP_NUM_THREADS", "1")
if not _os.environ["OMP_NUM_THREADS"].strip().isdigit() or int(_os.environ["OMP_NUM_THREADS"]) < 1:
    raise SystemExit(f"wetlib: OMP_NUM_THREADS = {_os.environ['OMP_NUM_THREADS']!r}: a whole number "
                     ">= 1 is required (unset it for one thread)")


def _numba_cache_fallback():
    """numba caches the compiled kernels beside their source, else under HOME; where neither
    can be written (a read-only install, no HOME) every run would compile for minutes or
    fail. Then the cache goes to a private folder in the temporary directory, said once."""
    if "NUMBA_CACHE_DIR" in _os.environ:
        return
    here = _os.path.join(_os.path.dirname(__file__), "engines", "__pycache__")
    home = _os.path.expanduser("~")
    if _os.access(here if _os.path.isdir(here) else _os.path.dirname(here), _os.W_OK) or (
            _os.path.isdir(home) and _os.access(home, _os.W_OK)):
        return
    import tempfile
    folder = _os.path.join(tempfile.gettempdir(), f"wetlib-numba-{_os.getuid()}")
    _os.makedirs(folder, mode=0o700, exist_ok=True)
    _os.environ["NUMBA_CACHE_DIR"] = folder
    print(f"wetlib: neither {here} nor HOME ({home}) is writable: the compiled kernels are "
          f"cached in {folder} (set NUMBA_CACHE_DIR to choose)", file=__import__("sys").stderr)


_numba_cache_fallback()

# Imported from an interpreter without the Debian packages (a pyenv or venv `python3` on
# PATH): stop at once with one line, not a traceback from deep inside a run.
import importlib.util as _ilu  # noqa: E402
import sys as _sys  # noqa: E402

_MISSING = [m for m in ("numpy", "scipy", "matplotlib", "pandas") if _ilu.find_spec(m) is None]
if _MISSING:
    raise SystemExit(f"wetlib: {_sys.executable} has no {', '.join(_MISSING)}. Run wetlib with "
                     "/usr/bin/python3 (Debian's, which YADE uses; `make setup` installs the "
                     "packages), or through ./wetdem, which always does.")

__version__ = "0.2.0"

# The version of the *results*: bump it when a change alters what a run computes by design
# (force law, integrator, packing, a default). A study row is done when its summary records
# this version, its row definition and its backend (wetlib.drivers.study.row_hash); refactors that
# leave results bit for bit the same do not invalidate hours of committed rows. The test
# that re-runs a committed row (tests/test_study_done.py) catches a forgotten bump.
# 2: packings built by the compiled engine at every size (the reference built those up to 5000
#    grains): every packing, so every run, changes at round-off level and then chaotically.
MODEL_VERSION = "2"

# The version of the energy budget's accounting, stamped on every summary that has one. A row
# with an older stamp (or none) is stale: its budget field does not say what it seems to.
# 2 (efe011a): a fixed grain against a wall is no pair. Before it, the column's bed grains,
#    half inside the back wall, added a constant elastic energy to the budget's scale, which
#    masked its error (1e-13 reported where it was 2e-4). Trajectories did not change, and
#    scenes without fixed grains (compression, impact) computed the same budget before.
ENERGY_BUDGET_VERSION = 2

from .run.rundir import load_run  # noqa: E402,F401  (the one way to read a run back)


def load_study(path, quick=False, results=None):
    """A study file's runs as one pandas DataFrame, a line a row: id, status (done, stale,
    missing), its parameters, its summary and its run directory (`run_dir`). A row's time
    series, on demand: `wetlib.load_run(df.run_dir[k]).timeseries`."""
    from .drivers import study_figures, study_file
    st = study_file.read(path, quick, results)
    return study_figures.rows_table(st, st.backend).drop(columns=["group"])
