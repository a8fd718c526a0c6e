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

from .run.rundir import load_run  # noqa: E402,F401  (the one way to read a run back)
