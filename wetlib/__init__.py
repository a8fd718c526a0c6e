"""wetlib: wet granular DEM (capillary cohesion + lubrication) on two backends.

Modules: params (validated parameters), forces (the force law, once),
timestep (critical steps and the dt check), neighbours (pair search and
kinematics), bridges (liquid-bridge life cycle), reference (NumPy DEM),
measures (stress, energies, fragments), packing, scenes, runner, cli.
"""
__version__ = "0.1.0"
