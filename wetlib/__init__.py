"""wetlib: wet granular DEM (capillary cohesion + lubrication) on two backends.

Modules: params (validated parameters), forces (the force law, once),
timestep (critical steps and the dt check), neighbours (pair search and
kinematics), bridges (liquid-bridge life cycle), reference (NumPy DEM),
measures (stress, energies, fragments), packing, scenes, runner, cli.
"""
import os as _os

# One OpenMP thread per process unless the user says otherwise. It must be set before any
# library loads libgomp (matplotlib's and scipy's imports can), or YADE starts with one
# spinning thread per core: -j2 is slower than -j1 on this 2-core machine (make bench) and
# two runs side by side (make -j2) then slow down ~15x.
_os.environ.setdefault("OMP_NUM_THREADS", "1")
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
