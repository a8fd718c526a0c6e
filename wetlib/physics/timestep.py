"""Critical time steps of the explicit scheme (SPEC section 5) and the dt check."""
from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from .params import Liquid, Material, Numerics


from ..errors import UnsafeTimeStep  # noqa: F401 - re-exported


def damped_oscillator_dt(k, m, c):
    """Largest stable leapfrog step for m x'' + c x' + k x = 0: (2/w)(sqrt(1+z^2) - z)."""
    if k <= 0:
        return math.inf
    w = math.sqrt(k / m)
    z = c / (2.0 * math.sqrt(m * k))
    return 2.0 / w * (math.sqrt(1.0 + z * z) - z)


def two_body_facts(m_star, kn, gamma_n):
    """Damping ratio, restitution and contact time of a linear spring-dashpot pair."""
    zeta = gamma_n / (2.0 * math.sqrt(m_star * kn))
    out = {"zeta": zeta, "overdamped": zeta >= 1.0}
    if zeta < 1.0:
        out["restitution"] = math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta ** 2))
        out["contact_time"] = math.pi / math.sqrt(kn / m_star - (gamma_n / (2.0 * m_star)) ** 2)
    return out


def sphere_mass(R, rho):
    return rho * 4.0 / 3.0 * math.pi * np.asarray(R, dtype=float) ** 3


@dataclass
class TimeStepReport:
    terms: dict          # name -> critical dt (s)
    m_star: float        # smallest reduced mass used (kg)
    dt: float
    safety: float

    @property
    def critical(self) -> float:
        return min(self.terms.values())

    @property
    def limiting(self) -> str:
        return min(self.terms, key=self.terms.get)

    @property
    def safe_dt(self) -> float:
        return self.safety * self.critical

    def lines(self):
        out = [f"  {k:12s} critical dt = {v:.3e} s" for k, v in self.terms.items()]
        out.append(f"  requested dt = {self.dt:.3e} s = {self.dt / self.critical:.3f} x critical "
                   f"(limit {self.safety:g} x; limiting term: {self.limiting})")
        return out

    def diagnosis(self) -> str:
        """dt against the critical step, and whether dt is the likely cause of a divergence."""
        ratio = self.dt / self.critical
        head = (f"dt = {self.dt:.3e} s is {ratio:.2f} x the critical step of the "
                f"'{self.limiting}' term ({self.critical:.3e} s)")
        if ratio > self.safety:
            return head + f"; reduce dt (largest safe dt {self.safe_dt:.3e} s)"
        return head + ", within the safe range: dt is not the likely cause (check the inputs)"

    def to_dict(self) -> dict:
        return {"terms": self.terms, "m_star_min": self.m_star, "critical_dt": self.critical,
                "limiting_term": self.limiting, "largest_safe_dt": self.safe_dt,
                "dt": self.dt, "dt_safety": self.safety}


def critical_timesteps(radii, material: Material, liquid: Liquid, numerics: Numerics,
                       delta0: float, has_walls: bool, liquid_hold: int = 1) -> TimeStepReport:
    """Evaluate every critical-step term for the smallest reduced mass of the scene.

    radii: radii of the mobile particles. Walls and fixed spheres pair with a
    particle of mass m (m* = m); two particles give m* = m_i m_j / (m_i + m_j).
    The lubrication term uses c_lub at contact, R of the same pair. liquid_hold = k when
    the liquid forces are computed every k steps and held in between (YADE's multi-rate
    engine): the explicit lubrication update then steps by k dt, stable below 2 m*/c_lub.
    """
    from . import law
    from .law.normal import reduced_mass
    radii = np.sort(np.asarray(radii, dtype=float))
    m = sphere_mass(radii, material.rho)
    pairs = []   # (m_i, R_i, m_j, R_j) of the candidate pair types, m_j = inf for a wall
    if len(radii) >= 2:
        pairs.append((float(m[0]), float(radii[0]), float(m[1]), float(radii[1])))
    if has_walls or len(radii) == 1:
        pairs.append((float(m[0]), float(radii[0]), math.inf, math.inf))
    m_star = min(reduced_mass(mi, mj) for mi, _, mj, _ in pairs)
    # each part of the law this run needs gives its term (physics/law/)
    terms = {}
    params = SimpleNamespace(material=material, liquid=liquid, numerics=numerics)
    for part in law.PARTS:
        dt_part = part.critical_dt(pairs, params, delta0) if part.needed(params) else math.inf
        if dt_part < math.inf:         # a part may add no term (willett: it says why)
            terms[part.NAME] = dt_part
    if "lubrication" in terms and liquid_hold > 1:
        terms[f"lubrication held {liquid_hold} steps"] = terms["lubrication"] / liquid_hold
    return TimeStepReport(terms, m_star, numerics.dt, numerics.dt_safety)


def check_timestep(report: TimeStepReport, allow_unsafe: bool = False) -> TimeStepReport:
    """Refuse dt above the safety fraction of the critical step, unless overridden."""
    if report.dt > report.safe_dt and not allow_unsafe:
        raise UnsafeTimeStep(
            f"dt = {report.dt:.3e} s exceeds {report.safety:g} x the critical step of the "
            f"'{report.limiting}' term ({report.critical:.3e} s); largest safe dt = "
            f"{report.safe_dt:.3e} s (use --allow-unsafe-dt to run anyway)")
    return report
