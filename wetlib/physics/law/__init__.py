"""The contact law's optional parts, one module each (README, "Extending it").

A part owns its parameters (`PARAMETERS`: name, unit, range, help; the CLI flags and the
validation come from them), whether a run needs it (`needed`), its force or torque (a scalar
function the compiled kernels call, and its NumPy twin the reference engine calls, held
pointwise equal by the tests), its critical time-step term and its energy term.

A part the run's parameters do not need is not in the step. The classical terms (spring-dashpot,
Coulomb, capillary, lubrication) are still in physics/forces.py; moving them here is the rest of
issue 42.
"""
from __future__ import annotations

from . import migration, rolling, willett
from .parameter import Parameter  # noqa: F401 - a part's declaration of one parameter

# every optional part, in the order the step applies them
PARTS = (rolling, willett, migration)


def needed(params):
    """The names of the optional parts this run's parameters switch on."""
    return tuple(p.NAME for p in PARTS if p.needed(params))


def parameters():
    """Every part's parameters, in PARTS order."""
    return tuple(q for p in PARTS for q in p.PARAMETERS)
