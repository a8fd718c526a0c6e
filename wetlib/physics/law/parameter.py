"""How a part of the law declares one parameter (physics/law/__init__.py)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional


@dataclass(frozen=True)
class Parameter:
    """Where the parameter lives in Params (its default is the dataclass field's), its unit,
    range and meaning: the CLI flag and the validation come from this."""
    name: str
    group: str              # "material" | "liquid" | "numerics"
    unit: str
    low: Optional[float]
    high: Optional[float]   # None: no upper bound
    help: str
    choices: tuple = ()     # a parameter that names one of these (low, high: None)
    low_open: bool = False  # low itself is outside the range (a stiffness: > 0)

    @property
    def flag(self):
        return "--" + self.name.replace("_", "-")
