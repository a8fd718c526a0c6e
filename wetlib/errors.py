"""The errors every layer raises, below every engine (so no engine imports another for them).

The command line maps them to exit statuses: bad input 2, a diverged run 3.
"""


class ParameterError(ValueError):
    """A parameter or an input file is outside its allowed range (raised before any run)."""


class UnsafeTimeStep(ParameterError):
    """dt exceeds the safety fraction of the critical step (raised before the run)."""


class BlowUp(RuntimeError):
    """The integration diverged (non-finite state, runaway overlap or energy)."""


class Unsupported(ParameterError):
    """A setting the chosen engine does not apply (it would be recorded but not used)."""
