"""Validation errors and the SPEC's two-particle facts."""
import math

import pytest

from wetlib.physics.params import Liquid, Material, Numerics, ParameterError, Params
from wetlib.physics.timestep import (UnsafeTimeStep, check_timestep, critical_timesteps, sphere_mass,
                             two_body_facts)


@pytest.mark.parametrize("cls, kwargs, name", [
    (Material, {"kn": -1.0}, "kn"),
    (Material, {"mu": -0.1}, "mu"),
    (Material, {"rho": 0.0}, "rho"),
    (Material, {"gamma_n": float("nan")}, "gamma_n"),
    (Material, {"kt": float("inf")}, "kt"),
    (Liquid, {"theta": math.pi / 2}, "theta"),
    (Liquid, {"theta": -0.1}, "theta"),
    (Liquid, {"V_b": 0.0}, "V_b"),
    (Liquid, {"V_b": -1e-12}, "V_b"),
    (Liquid, {"gamma_s": -1.0}, "gamma_s"),
    (Liquid, {"eta": -1.0}, "eta"),
    (Liquid, {"w": 0.0, "V_b": None}, "w"),
    (Liquid, {"delta0_rel": 0.0}, "delta0_rel"),
    (Numerics, {"dt": 0.0}, "dt"),
    (Numerics, {"dt": -1e-8}, "dt"),
    (Numerics, {"dt": float("nan")}, "dt"),
    (Numerics, {"bridge_every": 0}, "bridge_every"),
    (Numerics, {"bridge_every": 2.5}, "bridge_every"),
    (Numerics, {"coulomb": "bogus"}, "coulomb"),
    (Numerics, {"dt_safety": 1.5}, "dt_safety"),
])
def test_bad_values_name_parameter_and_range(cls, kwargs, name):
    with pytest.raises(ParameterError) as err:
        cls(**kwargs)
    msg = str(err.value)
    assert msg.startswith(name + " =")
    assert "\n" not in msg


def test_range_is_in_message():
    with pytest.raises(ParameterError, match=r"theta = .* range \[0, 1.5708\)"):
        Liquid(theta=2.0)


def test_unknown_parameter_in_dict():
    with pytest.raises(ParameterError, match="unknown Material"):
        Params.from_dict({"material": {"stiffness": 1}})


def test_params_roundtrip():
    p = Params(liquid=Liquid(gamma_s=0.05, V_b=1e-12))
    assert Params.from_dict(p.to_dict()).to_dict() == p.to_dict()


def test_two_particle_facts_table1():
    m = float(sphere_mass(5e-4, 2600.0))
    f = two_body_facts(m / 2, 1e6, 0.5)
    assert f["zeta"] == pytest.approx(0.303, abs=5e-4)
    assert f["restitution"] == pytest.approx(0.368, abs=5e-4)
    assert f["contact_time"] == pytest.approx(2.72e-6, rel=2e-3)
    assert round(f["contact_time"] / 8e-8) == 34


def test_overdamped_threshold_near_045mm():
    def zeta(d):
        return two_body_facts(float(sphere_mass(d / 2, 2600.0)) / 2, 1e6, 0.5)["zeta"]
    # zeta = 1 where m* = gamma^2 / (4 kn): d = 0.451 mm
    assert zeta(0.46e-3) < 1.0 < zeta(0.44e-3)


def test_critical_steps_and_refusal():
    p = Params()
    rep = critical_timesteps([5e-4, 5e-4], p.material, p.liquid, p.numerics, 1e-6, has_walls=True)
    assert set(rep.terms) == {"normal", "tangential", "lubrication"}
    m = float(sphere_mass(5e-4, 2600.0))
    w = math.sqrt(1e6 / (m / 2))
    z = 0.5 / (2 * math.sqrt(m / 2 * 1e6))
    assert rep.terms["normal"] == pytest.approx(2 / w * (math.sqrt(1 + z * z) - z))
    assert rep.terms["lubrication"] == pytest.approx(2 * (m / 2) / (1.5 * math.pi * 1e-3 * (5e-4) ** 2 / 1e-6))
    check_timestep(rep)   # Table 1 dt is safe
    # high viscosity and tiny roughness: the lubrication term binds and dt is refused
    p2 = Params(liquid=Liquid(eta=10.0), numerics=Numerics(dt=8e-8))
    rep2 = critical_timesteps([5e-4], p2.material, p2.liquid, p2.numerics, 1e-9, has_walls=True)
    assert rep2.limiting == "lubrication"
    with pytest.raises(UnsafeTimeStep, match="'lubrication' term .* largest safe dt"):
        check_timestep(rep2)
    assert check_timestep(rep2, allow_unsafe=True) is rep2
