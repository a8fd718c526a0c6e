"""YADE backend against the reference engine: same scheme, so agreement to round-off."""

import numpy as np
import pytest

from wetlib.physics.params import Liquid, Material, Numerics, Params
from wetlib.scenes import SceneSpec, WallSpec
from wetlib.engines.yade_env import yade_available

pytestmark = pytest.mark.skipif(not yade_available(), reason="YADE not installed (make setup)")

R = 5e-4
DRY = Liquid(gamma_s=0.0, eta=0.0)


def both(spec, n_steps, chunk=None):
    from wetlib.engines.reference_backend import ReferenceBackend
    from wetlib.engines.yade_backend import YadeBackend
    out = []
    for cls in (ReferenceBackend, YadeBackend):
        be = cls(spec)
        hist = []
        done = 0
        while done < n_steps:
            k = min(chunk or n_steps, n_steps - done)
            be.advance(k)
            done += k
            fr = be.frame()
            pos, vel = fr.pos, fr.vel
            hist.append((pos.copy(), vel.copy()))
        out.append((be, hist))
    return out


def pair_spec(liquid, gap, v, material=None, walls=(), numerics=None, two=True):
    # the reference runs YADE's Coulomb variant (cap on the spring alone): one law on both
    p = Params(material=material or Material(), liquid=liquid,
               numerics=numerics or Numerics(coulomb="elastic"))
    if two:
        pos = np.array([[0.0, 0, 0], [2 * R + gap, 0, 0]])
        vel = np.array([[v / 2, 0, 0], [-v / 2, 0, 0]])
        radii = np.array([R, R])
    else:
        pos = np.array([[0.0, 0, R + gap]])
        vel = np.array([[0.0, 0, -v]])
        radii = np.array([R])
    return SceneSpec("pair", pos, radii, p, duration=0.0, output_dt=1.0, vel=vel,
                     walls=list(walls))


def test_yade_pair_gets_table1_pair_values():
    from wetlib.engines.yade_backend import O, YadeBackend
    spec = pair_spec(DRY, -1e-7, 0.0)
    be = YadeBackend(spec)
    be.advance(2)
    I = [i for i in O.interactions if i.isReal]
    assert len(I) == 1
    ph = I[0].phys
    m = spec.params.material
    assert ph.kn == pytest.approx(m.kn, rel=1e-12)
    assert ph.ks == pytest.approx(m.kt, rel=1e-12)
    assert ph.cn == pytest.approx(m.gamma_n, rel=1e-12)
    assert ph.cs == pytest.approx(m.gamma_t, rel=1e-12)
    assert ph.tangensOfFrictionAngle == pytest.approx(m.mu, rel=1e-12)
    assert [type(e).__name__ for e in O.engines] == [
        "ForceResetter", "InsertionSortCollider", "InteractionLoop", "NewtonIntegrator"]
    assert O.engines[-1].damping == 0.0


def _agree(hist_a, hist_b, scale_x, scale_v, rtol):
    for (pa, va), (pb, vb) in zip(hist_a, hist_b):
        assert np.max(np.abs(pa - pb)) <= rtol * scale_x
        assert np.max(np.abs(va - vb)) <= rtol * scale_v


def test_oblique_pair_contact_with_sliding_agrees():
    spec = pair_spec(DRY, -1e-7, 0.0)
    spec.vel[0] = (0.0, 0.05, 0.0)     # tangential: sticks, then slides as f_n falls
    (ref, hr), (yd, hy) = both(spec, 30, chunk=3)
    _agree(hr, hy, R, 0.05, 1e-9)


def test_normal_collision_agrees():
    # two equal spheres 1 nm apart (YADE's law also acts at delta = 0 exactly, ours from
    # delta < 0), approaching at 0.1 m/s, through and out of the contact
    (ref, hr), (yd, hy) = both(pair_spec(DRY, 1e-9, 0.1), 60, chunk=5)
    # same leapfrog and law in double precision: differences are round-off, ~1e-16 of R
    _agree(hr, hy, R, 0.1, 1e-9)
    assert hr[-1][1][1, 0] > 0     # rebounded


def test_oblique_sphere_on_wall_agrees():
    spec = pair_spec(DRY, 1e-9, 0.1, walls=[WallSpec((0, 0, 0), (0, 0, 1))], two=False)
    spec.vel[0, 0] = 0.05        # oblique: friction, spin-up and sliding
    spec.gravity = (0, 0, -9.81)
    (ref, hr), (yd, hy) = both(spec, 80, chunk=5)
    _agree(hr, hy, R, 0.1, 1e-9)
    assert hr[-1][1][0, 2] > 0 and abs(ref.engine.angvel[0, 1]) > 1.0


@pytest.mark.parametrize("liquid", [
    Liquid(gamma_s=0.072, eta=0.0, V_b=1e-12),     # capillary pull-off
    Liquid(gamma_s=0.0, eta=0.05, V_b=1e-12),      # lubrication only
    Liquid(gamma_s=0.072, eta=1e-3, V_b=1e-12),    # both
])
def test_bridged_pair_separation_agrees(liquid):
    # touching at wetting, then separating at 0.15 m/s: bridge stretches (and may break)
    (ref, hr), (yd, hy) = both(pair_spec(liquid, 0.0, -0.15), 3000, chunk=250)
    _agree(hr, hy, R, 0.15, 1e-8)
    assert ref.engine.bridges.n_formed == yd.liquid.bridges.n_formed == 1
    assert ref.engine.bridges.n_ruptured == yd.liquid.bridges.n_ruptured


def test_multirate_k1_is_the_exact_engine():
    liq = Liquid(gamma_s=0.072, eta=1e-3, V_b=1e-12)
    (_, hr), (_, h1) = both(pair_spec(liq, 0.0, -0.15), 1000, chunk=100)
    spec = pair_spec(liq, 0.0, -0.15, numerics=Numerics(bridge_every=10, coulomb="elastic"))
    (_, _), (_, h10) = both(spec, 1000, chunk=100)
    _agree(hr, h1, R, 0.15, 1e-8)
    # k = 10 holds forces for 10 steps: close, but not round-off close
    d10 = max(np.max(np.abs(a[1] - b[1])) for a, b in zip(hr, h10))
    assert 1e-12 < d10 < 0.05 * 0.15


def test_wet_aggregate_compression_stress_history_agrees():
    from wetlib import scenes
    from wetlib.run.runner import make_backend, row_measures
    # the reference in YADE's Coulomb variant (cap on the spring alone), so that both run one law
    p = Params(liquid=Liquid(gamma_s=0.072), numerics=Numerics(coulomb="elastic"))
    spec = scenes.compression(p, n=60, wall_speed=0.2, strain=0.3, output_dt=1e-5)
    rows = {}
    for name in ("reference", "yade"):
        be = make_backend(spec, name)
        rows[name] = []
        for k in range(40):
            be.set_wall_speed_factor(min(1.0, (k + 0.5) / 10))     # the plate's ramp, as runs do
            be.advance(125)
            rows[name].append(row_measures(spec, be))
        be.close()
    s_ref = np.array([r["sigma_zz"] for r in rows["reference"]])
    s_yd = np.array([r["sigma_zz"] for r in rows["yade"]])
    rms = np.sqrt(np.mean(s_ref ** 2))
    dev = np.abs(s_ref - s_yd) / rms
    print(f"\n|sigma_zz difference| / rms, reference vs YADE, per 125 steps: {np.array2string(dev, precision=5)}")
    # same scheme and law: they differ by round-off, plus the tangential-spring projection
    # (ours keeps u_t in the tangent plane, YADE does not), a second-order term. A dense
    # packing is chaotic, so any difference grows exponentially: over the first 2500 steps
    # (0.2 ms) the histories agree to 1e-5 of the rms stress, later only statistically
    assert dev[:20].max() < 1e-5
    assert np.linalg.norm(s_ref - s_yd) / np.linalg.norm(s_ref) < 0.05
    nb_ref = [r["n_bridges"] for r in rows["reference"]]
    nb_yd = [r["n_bridges"] for r in rows["yade"]]
    assert nb_ref[0] == nb_yd[0] > 0
