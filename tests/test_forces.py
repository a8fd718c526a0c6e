"""Force terms against hand-computed values (SPEC sections 2-4)."""
import math

import numpy as np
import pytest

from wetlib.physics.law import capillary, lubrication, normal, tangential

R = 5e-4
XI = 2 * math.pi * 0.072


def test_derived_quantities_hand_values():
    V_b = 1e-12
    assert capillary.rupture_distance(V_b, 0.0) == pytest.approx(1e-4, rel=1e-12)
    # Lian: (1 + theta/2) V_b^(1/3), not the paper's garbled (1 + theta/2)^(1/2)
    assert capillary.rupture_distance(V_b, 0.5) == pytest.approx(1.25e-4, rel=1e-12)
    assert capillary.decay_length(V_b, R, 1.0) == pytest.approx(0.9 * math.sqrt(V_b / R), rel=1e-12)
    # size-ratio dependence h(r) = r^-1/2
    assert capillary.decay_length(V_b, R, 4.0) == pytest.approx(0.45 * math.sqrt(V_b / R), rel=1e-12)
    assert capillary.bridge_radius(2e-4, 8e-4) == pytest.approx(4e-4)
    assert capillary.size_ratio(2e-4, 8e-4) == pytest.approx(4.0)
    assert capillary.bridge_volume_from_content(0.01, 1e-9, 50) == pytest.approx(2e-13)


def test_wall_pair_uses_particle_radius_and_unit_ratio():
    assert capillary.bridge_radius(3e-4, np.inf) == pytest.approx(3e-4)
    assert capillary.size_ratio(3e-4, np.inf) == pytest.approx(1.0)


def test_normal_contact_clipped_and_unclipped():
    delta = np.array([-1e-6, -1e-6, 1e-6])
    vn = np.array([-0.1, 10.0, -0.1])
    f = normal.force_array(delta, vn, 1e6, 0.5, clip=False)
    assert f[0] == pytest.approx(1.0 + 0.05)
    assert f[1] == pytest.approx(1.0 - 5.0)      # dashpot pulls when separating fast
    assert f[2] == 0.0                           # no contact
    fc = normal.force_array(delta, vn, 1e6, 0.5, clip=True)
    assert fc[1] == 0.0 and fc[0] == pytest.approx(f[0])


def test_capillary_force_values_continuity_and_rupture_jump():
    lam, d_rupt = 2e-5, 1e-4
    d = np.array([-1e-6, 0.0, 1e-12, lam, d_rupt, d_rupt * (1 + 1e-9)])
    f = capillary.force_array(d, R, XI, lam, d_rupt)
    assert f[0] == pytest.approx(-XI * R) and f[1] == pytest.approx(-XI * R)
    assert f[2] == pytest.approx(-XI * R, rel=1e-6)          # continuous at contact
    assert f[3] == pytest.approx(-XI * R / math.e)
    assert f[4] == pytest.approx(-XI * R * math.exp(-5.0))   # still bridged at d_rupt
    assert f[5] == 0.0                                       # jump to zero just beyond
    assert np.all(f[:5] < 0)                                 # attractive


def test_viscous_force_opposes_relative_motion():
    eta, d0 = 1e-3, 1e-6
    A = 1.5 * math.pi * R ** 2 * eta
    f = lubrication.force_array(np.array([1e-6, 1e-6, -1e-7]), np.array([-0.1, 0.1, -0.1]), R, eta, d0)
    assert f[0] == pytest.approx(A * 0.1 / 2e-6)   # approach -> repulsive
    assert f[1] == pytest.approx(-A * 0.1 / 2e-6)  # separation -> attractive
    assert f[2] == pytest.approx(A * 0.1 / d0)     # in contact: gap clamped to 0
    # equal spheres: Reynolds 6 pi eta R_eff^2 v / h with R_eff = R/2
    assert A == pytest.approx(6 * math.pi * eta * (R / 2) ** 2)


def test_tangential_stick_then_coulomb_slide():
    vt = np.array([[1e-3, 0, 0]])
    u0 = np.zeros((1, 3))
    ft, u = tangential.force_array(u0, vt, np.array([1.0]), 8e5, 0.5, 0.4, 1e-7)
    assert ft[0, 0] == pytest.approx(-8e5 * 1e-10 - 0.5e-3)
    assert u[0, 0] == pytest.approx(1e-10)
    # large displacement: capped at mu f_n, spring rescaled so that kt |u| = mu f_n
    ft, u = tangential.force_array(np.array([[1e-5, 0, 0]]), vt, np.array([1.0]), 8e5, 0.5, 0.4, 1e-7)
    assert np.linalg.norm(ft) == pytest.approx(0.4)
    assert 8e5 * np.linalg.norm(u) == pytest.approx(0.4)
    # YADE's variant caps the spring alone and drops the dashpot while sliding
    ft, u = tangential.force_array(np.array([[1e-5, 0, 0]]), vt, np.array([1.0]), 8e5, 0.5, 0.4, 1e-7,
                               coulomb="elastic")
    assert np.linalg.norm(ft) == pytest.approx(0.4)


def test_rotate_spring_keeps_vector_tangential():
    n_old = np.array([[1.0, 0, 0]])
    a = 1e-3
    n_new = np.array([[math.cos(a), math.sin(a), 0]])
    u = np.array([[0, 1e-6, 0.0]])
    z = np.zeros((1, 3))
    ur = tangential.rotate_spring_array(u, n_old, n_new, z, z, 1e-7)
    assert abs(ur[0] @ n_new[0]) < 1e-15
    assert np.linalg.norm(ur) == pytest.approx(1e-6, rel=1e-5)


def test_capillary_law_object_is_the_functions_and_bounds_its_energy():
    """CapillaryLaw bundles the law: its bridge constants, force and pull-off work are those of
    the functions, bit for bit, and its energy bound exceeds what one bridge can give (the
    work from full contact, delta = -R, out to rupture) for wall and unequal-sphere bridges."""
    from wetlib.physics.params import Liquid
    liq = Liquid(gamma_s=0.072, theta=0.3, lambda_c=0.8)
    law = capillary.CapillaryLaw.of(liq)
    assert (law.xi, law.lambda_c, law.theta) == (liq.xi, 0.8, 0.3)
    Ri = np.array([R, R, 0.8 * R])
    Rj = np.array([R, np.inf, 1.2 * R])
    V_b = np.array([1e-12, 2e-12, 5e-13])
    Rb, lam, d_rupt = law.constants(Ri, Rj, V_b)
    assert np.array_equal(Rb, capillary.bridge_radius(Ri, Rj))
    assert np.array_equal(lam, capillary.decay_length(V_b, Rb, capillary.size_ratio(Ri, Rj), 0.8))
    assert np.array_equal(d_rupt, capillary.rupture_distance(V_b, 0.3))
    delta = np.array([-1e-6, 3e-5, 2e-4])
    assert np.array_equal(law.force(delta, Rb, lam, d_rupt), capillary.force_array(delta, Rb, liq.xi, lam, d_rupt))
    for k in range(3):
        x = np.linspace(-Ri[k], d_rupt[k], 400001)
        work = np.trapz(-law.force(x, Rb[k], lam[k], d_rupt[k]), x)
        assert law.pulloff_work(Rb[k], lam[k], d_rupt[k]) < work < law.energy_bound(1.2 * R, V_b[k])


def test_pulloff_work_formula():
    lam, d_rupt = 2e-5, 1e-4
    x = np.linspace(0, d_rupt, 200001)
    work = np.trapz(-capillary.force_array(x, R, XI, lam, d_rupt), x)
    assert capillary.pulloff_work(XI, R, lam, d_rupt) == pytest.approx(work, rel=1e-8)
