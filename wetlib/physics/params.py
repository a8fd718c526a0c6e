"""Typed, validated parameters (SI units) with the paper's Table 1 as defaults.

Every value is checked when the object is built, so a bad input fails before any
simulation starts, with one line naming the parameter, the value and the range.
Stiffnesses and damping coefficients are *pair* values (what one contact gets);
the YADE builder converts them to YADE's per-material values.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Optional


from ..errors import ParameterError  # noqa: F401 - re-exported


def _check(name: str, value, low=None, high=None, low_open=False, high_open=False,
           allow_none=False):
    """Raise ParameterError unless low <= value <= high (open ends where asked)."""
    if value is None:
        if allow_none:
            return
        raise ParameterError(f"{name} = None: a number is required")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{name} = {value!r}: a number is required")
    if math.isnan(value):
        raise ParameterError(f"{name} = nan: a finite number is required")
    lo_txt = "-inf" if low is None else f"{low:g}"
    hi_txt = "inf" if high is None else f"{high:g}"
    rng = f"{'(' if low_open or low is None else '['}{lo_txt}, {hi_txt}{')' if high_open or high is None else ']'}"
    bad = ((low is not None and (value < low or (low_open and value == low)))
           or (high is not None and (value > high or (high_open and value == high)))
           or (high is None and math.isinf(value)))
    if bad:
        raise ParameterError(f"{name} = {value!r} is outside the allowed range {rng}")


def _check_parts(group, obj):
    """The ranges the law's parts declare for their parameters in this group."""
    from .law import parameters
    for q in parameters():
        if q.group != group:
            continue
        value = getattr(obj, q.name)
        if q.choices and value not in q.choices:
            raise ParameterError(f"{q.name} = {value!r} is not one of: {', '.join(q.choices)}")
        if not q.choices:
            _check(q.name, value, q.low, q.high, low_open=q.low_open)


class _Validated:
    """Dataclass mix-in: validate on construction, export as a plain dict."""

    def __post_init__(self):
        self.validate()

    def validate(self):  # pragma: no cover - overridden
        pass

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict):
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ParameterError(f"unknown {cls.__name__} parameter(s): {sorted(unknown)}")
        return cls(**data)


@dataclass
class Material(_Validated):
    """Grain material and contact law (pair values, Table 1 of the paper). The law's parts
    (physics/law/) declare the ranges of their own parameters: kn and gamma_n (normal), mu, kt
    and gamma_t (tangential), mu_r and eta_r (rolling)."""
    rho: float = 2600.0        # kg/m3, particle density
    mu: float = 0.4            # Coulomb friction coefficient
    kn: float = 1e6            # N/m, normal stiffness
    kt: float = 8e5            # N/m, tangential stiffness
    gamma_n: float = 0.5       # N s/m, normal damping
    gamma_t: float = 0.5       # N s/m, tangential damping
    # the law's optional parts (physics/law/): their defaults switch them off
    mu_r: float = 0.0          # rolling friction coefficient (law/rolling.py)
    eta_r: float = 0.3         # rolling damping ratio (law/rolling.py)

    def validate(self):
        _check("rho", self.rho, 0, None, low_open=True)
        _check_parts("material", self)     # kn, gamma_n, mu, kt, gamma_t, ...: law/


@dataclass
class Liquid(_Validated):
    """Interstitial liquid: capillary cohesion (eq. 2) and lubrication (eq. 4).

    gamma_s = 0 and eta = 0 is a dry material: no liquid code runs at all.
    V_b: liquid volume per bridge (m3); None means "from the liquid content w",
    V_b = w V_solid / N_bridges0 when the packing is wetted.
    delta0_rel: roughness length delta_0 as a fraction of the mean diameter.
    """
    gamma_s: float = 0.072     # N/m, liquid-vapour surface tension
    theta: float = 0.0         # rad, contact angle
    eta: float = 1.0e-3        # Pa s, dynamic viscosity
    w: float = 0.01            # liquid content V_liquid / V_solid
    V_b: Optional[float] = None
    delta0_rel: float = 1e-3   # delta_0 / d_mean
    lambda_c: float = 0.9      # prefactor c of lambda = c h(r) sqrt(V_b/R)
    wet_walls: bool = False    # walls form bridges too
    capillary: str = "exponential"   # the capillary law: the paper's, or "willett" (law/willett.py)
    migration: str = "none"    # "films": ruptured bridges' liquid moves (law/migration.py)

    def validate(self):
        # 10 N/m: above any liquid (water 0.072, mercury 0.49, molten metals up to ~2 N/m)
        _check("gamma_s", self.gamma_s, 0, 10)
        _check("theta", self.theta, 0, math.pi / 2, high_open=True)
        _check("w", self.w, 0, 1)
        if 0 < self.w < 1e-6:
            raise ParameterError(f"w = {self.w!r} is outside the allowed range: 0 or [1e-06, 1] "
                                 "(below 1e-6 a bridge holds a few molecules' worth of liquid)")
        _check("V_b", self.V_b, 0, None, low_open=True, allow_none=True)
        _check_parts("liquid", self)       # eta, delta0_rel, lambda_c, ...: law/
        if self.gamma_s > 0 and self.V_b is None and self.w <= 0:
            raise ParameterError(f"w = {self.w!r}: with gamma_s > 0 and no V_b the liquid "
                                 "content must be in (0, 1]")

    @property
    def is_dry(self) -> bool:
        return self.gamma_s == 0 and self.eta == 0

    @property
    def xi(self) -> float:
        """Capillary prefactor xi = 2 pi gamma_s cos(theta), N/m."""
        return 2.0 * math.pi * self.gamma_s * math.cos(self.theta)


@dataclass
class Numerics(_Validated):
    """Time integration and safety settings."""
    dt: float = 8e-8            # s, time step (Table 1)
    dt_safety: float = 0.5      # refuse dt > dt_safety * critical dt
    allow_unsafe_dt: bool = False   # expert override, for the stability study
    clip_normal: bool = True    # YADE's clip f_n >= 0 (the dashpot never pulls)
    # "trial": cap |kt u + gt v| (SPEC); "elastic": cap the spring only (YADE's C++ law).
    # None: the engine's native rule (reference: trial, YADE: elastic), recorded as applied
    coulomb: Optional[str] = None
    skin_rel: float = 0.1       # Verlet skin / d_mean
    bridge_every: int = 1       # YADE multi-rate: liquid forces recomputed every k steps
    blowup_factor: float = 1e3  # stop if kinetic energy exceeds this x its bound

    def validate(self):
        _check("dt", self.dt, 0, None, low_open=True)
        _check("dt_safety", self.dt_safety, 0, 1, low_open=True)
        _check("skin_rel", self.skin_rel, 0, None, low_open=True)
        _check("bridge_every", self.bridge_every, 1, None)
        if int(self.bridge_every) != self.bridge_every:
            raise ParameterError(f"bridge_every = {self.bridge_every!r}: a whole number >= 1 is required")
        _check("blowup_factor", self.blowup_factor, 1, None, low_open=True)
        if self.coulomb not in (None, "trial", "elastic"):
            raise ParameterError(f"coulomb = {self.coulomb!r}: allowed values are 'trial', 'elastic'")


@dataclass
class Params:
    """All physical and numerical parameters of one run."""
    material: Material = field(default_factory=Material)
    liquid: Liquid = field(default_factory=Liquid)
    numerics: Numerics = field(default_factory=Numerics)

    def to_dict(self) -> dict:
        return {"material": self.material.to_dict(), "liquid": self.liquid.to_dict(),
                "numerics": self.numerics.to_dict()}

    @classmethod
    def from_dict(cls, data: dict) -> "Params":
        return cls(Material.from_dict(data.get("material", {})),
                   Liquid.from_dict(data.get("liquid", {})),
                   Numerics.from_dict(data.get("numerics", {})))
