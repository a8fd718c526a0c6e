"""Willett's capillary law (physics/law/willett.py): its closed form, its NumPy twin, the
engines' two-body pull-off against the work it stores, and YADE's own C++ law (ViscElCapMat,
`Willett_analytic`) on the same bridge: the package's first like-for-like check against an
outside engine."""
import math
import os

import numpy as np
import pytest

from wetlib.engines import backends
from wetlib.engines.yade_env import yade_available
from wetlib.errors import ParameterError
from wetlib.physics.law.capillary import CapillaryLaw
from wetlib.physics.law import willett
from wetlib.physics.params import Liquid, Material, Params

from test_two_body import ENGINES, M, R, bridged_pair, pull_apart

WATER = dict(gamma_s=0.072, eta=0.0, capillary="willett")


def test_force_is_the_closed_form_and_its_twin_the_same_bits():
    xi, Rb, V = 0.45, 4.4e-4, 1e-12
    Rb_, lam = willett.bridge(5e-4, 4e-4, False, V)
    assert Rb_ == pytest.approx(2 * 5e-4 * 4e-4 / 9e-4, rel=1e-15)      # the harmonic mean
    d0, c2 = willett.reach_constants(1e-4, 0.3)                    # V^(1/3) = 1e-4 m
    d_rupt = willett.reach(Rb, d0, c2)
    delta = np.concatenate([[-1e-6, 0.0], np.linspace(1e-9, 1.2 * d_rupt, 2001)])
    scalar = np.array([willett.force(d, Rb, xi, lam, d_rupt) for d in delta])
    assert np.array_equal(scalar, willett.force_array(delta, Rb, xi, lam, d_rupt))
    s = np.maximum(delta, 0) / lam
    closed = np.where(delta <= d_rupt, -xi * Rb / (1 + 2.1 * s + 10 * s ** 2), 0.0)
    assert np.allclose(scalar, closed, rtol=1e-15, atol=0)
    assert scalar[0] == scalar[1] == -xi * Rb                     # contact: the full force
    # Willett's eq. 15, in the form YADE writes it: (1 + theta/2)(V*^(1/3) + 0.1 V*^(2/3)) R
    Vs = 1e-12 / Rb ** 3
    assert d_rupt == pytest.approx(1.15 * (Vs ** (1 / 3) + 0.1 * Vs ** (2 / 3)) * Rb, rel=1e-14)


def test_the_law_object_picks_willett_and_a_bad_name_is_one_line():
    law = CapillaryLaw.of(Liquid(**WATER, V_b=1e-12))
    R_, lam, d = law.constants(np.array([R, R]), np.array([R, np.inf]), np.array([1e-12, 1e-12]))
    assert np.array_equal(R_, [R, R]) and np.array_equal(lam, 2 * np.sqrt(1e-12 / R_))
    x = np.linspace(0, d[0], 200001)
    work = np.trapz(-law.force(x, R_[0], lam[0], d[0]), x)
    assert law.pulloff_work(R_[0], lam[0], d[0]) == pytest.approx(work, rel=1e-8)
    with pytest.raises(ParameterError, match=r"^capillary = 'rabinovich' is not one of: exponential, willett$"):
        Liquid(gamma_s=0.072, capillary="rabinovich")
    assert "willett" not in backends.law.needed(Params(liquid=Liquid(gamma_s=0.0, eta=0.0,
                                                                      capillary="willett")))


@pytest.mark.parametrize("Engine", ENGINES, ids=lambda c: c.__name__)
def test_pulloff_escapes_above_the_stored_work_and_not_below(Engine):
    """Two grains pulled apart from contact: they escape only above v_esc = sqrt(2 W / m*),
    W the closed-form work of the law (atan), and break where the law says (Willett's eq. 15)."""
    liq = Liquid(**WATER, V_b=1e-12)
    law = CapillaryLaw.of(liq)
    Rb, lam, d_rupt = (float(x) for x in law.constants(np.array([R]), np.array([R]), np.array([1e-12])))
    v_esc = math.sqrt(2 * float(law.pulloff_work(Rb, lam, d_rupt)) / (M / 2))
    mat = Material(gamma_n=0.0, gamma_t=0.0)
    for factor, escapes in ((0.9, False), (1.1, True)):
        e = bridged_pair(Engine, liq, gap=0.0, v_sep=factor * v_esc, material=mat, dt=8e-8)
        max_gap, d = pull_apart(e)
        if escapes:
            assert e.bridges.n_ruptured == 1
            assert max_gap == pytest.approx(d_rupt, rel=1e-3)
            # 1.1^2 - 1 of the escape energy is left: the law's work, to the step's error
            v_rel = e.vel[1, 0] - e.vel[0, 0]
            assert v_rel == pytest.approx(v_esc * math.sqrt(1.1 ** 2 - 1), rel=0.02)
        else:
            assert e.bridges.n_ruptured == 0 and d < 0


@pytest.mark.skipif(not yade_available(), reason="YADE not installed (make setup)")
def test_yade_native_willett_gives_the_same_force_and_reach():
    """YADE's ViscElCapMat with CapillarType = Willett_analytic on two unequal grains, at gaps
    from 1e-7 to beyond rupture: its capillary force and rupture distance are ours. Our force
    is evaluated at the gap YADE computed (-penetrationDepth), so the two differ by the order of
    the operations only: 1e-13 relative (a few ulps through a dozen operations)."""
    from wetlib.engines.yade_env import import_yade
    import_yade()
    from yade import O, Vector3, utils
    from yade.wrapper import (Bo1_Sphere_Aabb, ForceResetter, Ig2_Sphere_Sphere_ScGeom,
                              InsertionSortCollider, InteractionLoop,
                              Ip2_ViscElCapMat_ViscElCapMat_ViscElCapPhys,
                              Law2_ScGeom_ViscElCapPhys_Basic, NewtonIntegrator, ViscElCapMat)
    R1, R2, V, gamma, theta = 5e-4, 4e-4, 1e-12, 0.072, 0.35
    liq = Liquid(gamma_s=gamma, theta=theta, eta=0.0, V_b=V, capillary="willett")
    law = CapillaryLaw.of(liq)
    Rb, lam, d_rupt = (float(x) for x in law.constants(np.array([R1]), np.array([R2]), np.array([V])))
    O.reset()
    mat = O.materials.append(ViscElCapMat(kn=1e6, cn=0.0, ks=0.0, cs=0.0, density=2600.0,
                                          frictionAngle=0.0, Capillar=True, Vb=V, gamma=gamma,
                                          theta=math.degrees(theta), CapillarType="Willett_analytic"))
    a = O.bodies.append(utils.sphere((0, 0, 0), R1, material=mat, fixed=True))
    b = O.bodies.append(utils.sphere((R1 + R2 - 1e-8, 0, 0), R2, material=mat, fixed=True))
    O.engines = [ForceResetter(), InsertionSortCollider([Bo1_Sphere_Aabb(aabbEnlargeFactor=3.0)]),
                 InteractionLoop([Ig2_Sphere_Sphere_ScGeom(interactionDetectionFactor=3.0)],
                                 [Ip2_ViscElCapMat_ViscElCapMat_ViscElCapPhys()],
                                 [Law2_ScGeom_ViscElCapPhys_Basic()]),
                 NewtonIntegrator(damping=0.0, gravity=(0, 0, 0))]
    O.dt = 1e-9
    O.step()                       # in contact: the bridge forms
    try:
        for s in np.geomspace(1e-7, 0.99 * d_rupt, 25):
            O.bodies[b].state.pos = Vector3(R1 + R2 + float(s), 0, 0)
            O.step()
            i = O.interactions[a, b]
            ours = willett.force(-i.geom.penetrationDepth, Rb, liq.xi, lam, d_rupt)
            theirs = O.forces.f(b)[0]          # on b, along the normal from a to b
            assert ours < 0.0 and theirs == pytest.approx(ours, rel=1e-13, abs=0.0)
        assert i.phys.sCrit == pytest.approx(d_rupt, rel=1e-14)
        # beyond the reach both break the bridge (YADE drops the interaction)
        O.bodies[b].state.pos = Vector3(R1 + R2 + 1.01 * d_rupt, 0, 0)
        O.step()
        assert O.forces.f(b)[0] == 0.0 == willett.force(1.01 * d_rupt, Rb, liq.xi, lam, d_rupt)
    finally:
        O.reset()


def test_yade_backend_is_not_refused_reference_and_fast_apply_it():
    p = Params(liquid=Liquid(**WATER, V_b=1e-12))
    for name in ("reference", "fast", "yade"):
        backends.check_supported(p, name, True)


def test_a_study_table_names_the_law_and_a_wrong_name_is_one_line(tmp_path):
    from wetlib.drivers import study_file
    st = study_file.read(os.path.join(study_file.PACKAGE_STUDIES, "capillary_law.toml"), True)
    assert st.rows["willett_g072_s2"]["liquid"] == {"capillary": "willett", "gamma_s": 0.072}
    assert "capillary" in st.swept
    (tmp_path / "t.toml").write_text('[study]\nname = "t"\nscene = "compression"\nrows = "t.csv"\n')
    (tmp_path / "t.csv").write_text("id,capillary\nx,rabinovich\n")
    with pytest.raises(ParameterError, match=r"t.csv line 2: capillary = 'rabinovich': allowed "
                                             r"values are exponential, willett$"):
        study_file.read(str(tmp_path / "t.toml"), False)
