"""Both NumPy-level engines (reference, fast) against analytic two-body results (SPEC section 5)."""
import math

import numpy as np
import pytest

from wetlib.physics.law.capillary import decay_length, pulloff_work, rupture_distance
from wetlib.engines.neighbours import Walls
from wetlib.physics.params import Liquid, Material, Numerics, Params
from wetlib.engines.fast import FastEngine, available as fast_available
from wetlib.engines.reference import ReferenceEngine
from wetlib.physics.timestep import sphere_mass, two_body_facts

R = 5e-4
M = float(sphere_mass(R, 2600.0))
DRY = Liquid(gamma_s=0.0, eta=0.0)
ENGINES = [ReferenceEngine] + ([FastEngine] if fast_available() else [])


@pytest.fixture(params=ENGINES, ids=lambda c: c.__name__)
def Engine(request):
    """Every analytic test runs on the reference and on the compiled engine."""
    return request.param


def collide_pair(Engine, dt, clip=False, gamma_n=0.5, v=0.05):
    """Head-on collision of two d = 1 mm spheres; returns (restitution, contact time, engine)."""
    p = Params(material=Material(gamma_n=gamma_n), liquid=DRY,
               numerics=Numerics(dt=dt, clip_normal=clip))
    # surfaces touch at t = 0: the overlap starts on a step boundary
    e = Engine([[0, 0, 0], [2 * R, 0, 0]], [R, R], p, gravity=(0, 0, 0),
                        vel=[[v, 0, 0], [-v, 0, 0]])
    t_in = None
    for _ in range(200000):
        e.step()
        d = e.last["g"].delta[0]
        if d < 0 and t_in is None:
            t_in = e.time - dt      # forces of this step came from the overlapped state
        if t_in is not None and d >= 0:
            break
    # the last step's force used delta >= 0: contact ended within the last step
    t_out = e.time - dt
    rest = (e.vel[1, 0] - e.vel[0, 0]) / (-2 * v)
    return -rest, t_out - t_in, e


def test_restitution_and_contact_time_converge(Engine):
    f = two_body_facts(M / 2, 1e6, 0.5)
    rel = {}
    for dt in (8e-8, 2e-8, 5e-9, 1.25e-9):
        e, tc, _ = collide_pair(Engine, dt)
        rel[dt] = (abs(e / f["restitution"] - 1), abs(tc / f["contact_time"] - 1))
        # the contact ends somewhere inside a step: both errors are bounded by ~ dt / t_c
        assert rel[dt][0] < 2 * dt / f["contact_time"]
        assert rel[dt][1] < 1.01 * dt / f["contact_time"]
    # Table 1 dt (34 steps per contact): within 5 %; and the error falls with dt
    assert max(rel[8e-8]) < 0.05
    assert max(rel[1.25e-9]) < max(rel[8e-8]) / 16


def test_clipped_dashpot_restitution_is_larger(Engine):
    e_clip, _, _ = collide_pair(Engine, 8e-8, clip=True)
    e_free, _, _ = collide_pair(Engine, 8e-8, clip=False)
    assert e_clip > e_free + 0.02


def test_sphere_on_wall_uses_full_mass(Engine):
    dt, v = 2e-8, 0.05
    p = Params(liquid=DRY, numerics=Numerics(dt=dt, clip_normal=False))
    walls = Walls.from_list([((0, 0, 0), (0, 0, 1), (0, 0, 0))])
    e = Engine([[0, 0, R + 1e-9]], [R], p, walls=walls, gravity=(0, 0, 0),
                        vel=[[0, 0, -v]])
    touched = False
    for _ in range(100000):
        e.step()
        d = e.last["g"].delta[0]
        touched |= d < 0
        if touched and d >= 0:
            break
    f = two_body_facts(M, 1e6, 0.5)
    # m* = m against a wall; the contact ends inside a step: error bounded by ~ dt / t_c
    assert abs(e.vel[0, 2] / v / f["restitution"] - 1) < 2 * dt / f["contact_time"]
    assert e.wall_force.shape == (1, 3)


def test_undamped_collision_conserves_energy_to_leapfrog_bound(Engine):
    dt = 8e-8
    _, _, e = collide_pair(Engine, dt, gamma_n=0.0)
    E0 = 2 * 0.5 * M * 0.05 ** 2
    E1 = e.energies()
    Ek = E1["E_cx"] + E1["E_cy"] + E1["E_cz"] + E1["E_rot"]
    w = math.sqrt(1e6 / (M / 2))
    # leapfrog conserves a modified energy within O((w dt)^2 / 4) of the true one;
    # the contact also starts and ends between steps (another O(w dt)^2 term)
    bound = (w * dt) ** 2
    assert abs(Ek - E0) / E0 < bound
    assert bound < 0.02     # the bound itself is meaningful at Table 1's dt


def bridged_pair(Engine, liquid, gap=0.0, v_sep=0.0, material=None, dt=2e-8):
    """Two spheres touching at wetting (bridge forms), then placed at `gap`, moving apart at v_sep."""
    p = Params(material=material or Material(), liquid=liquid, numerics=Numerics(dt=dt))
    e = Engine([[0, 0, 0], [2 * R, 0, 0]], [R, R], p, gravity=(0, 0, 0))
    e.wet()
    assert e.bridges.n_alive == 1
    e.pos[1, 0] = 2 * R + gap
    e.vel[0, 0], e.vel[1, 0] = -v_sep / 2, v_sep / 2
    return e


def pull_apart(e):
    """Step a bridged pair until it touches again or its bridge breaks: (largest gap, last gap)."""
    max_gap = 0.0
    for _ in range(100000):
        e.step()
        d = e.last["g"].delta[0]
        max_gap = max(max_gap, d)
        if d < 0 or e.bridges.n_ruptured:
            break
    return max_gap, d


def test_capillary_pulloff_escape_threshold(Engine):
    V_b = 1e-12
    liq = Liquid(gamma_s=0.072, eta=0.0, V_b=V_b)
    lam = float(decay_length(V_b, R, 1.0))
    d_rupt = float(rupture_distance(V_b))
    W = float(pulloff_work(liq.xi, R, lam, d_rupt))
    v_esc = math.sqrt(2 * W / (M / 2))
    mat = Material(gamma_n=0.0, gamma_t=0.0)
    for factor, escapes in ((0.9, False), (1.1, True)):
        e = bridged_pair(Engine, liq, gap=0.0, v_sep=factor * v_esc, material=mat, dt=8e-8)
        max_gap, d = pull_apart(e)
        if escapes:
            assert e.bridges.n_ruptured == 1 and e.bridges.n_alive == 0
            assert max_gap == pytest.approx(d_rupt, rel=1e-3)    # broke at d_rupt
            v_rel = e.vel[1, 0] - e.vel[0, 0]
            v_inf = math.sqrt(factor ** 2 * v_esc ** 2 - v_esc ** 2)
            assert v_rel == pytest.approx(v_inf, rel=0.02)
        else:
            assert e.bridges.n_ruptured == 0 and d < 0      # pulled back into contact
            assert max_gap < d_rupt


def test_lubrication_only_approach_matches_exact_solution(Engine):
    eta, V_b = 0.05, 1e-11
    liq = Liquid(gamma_s=0.0, eta=eta, V_b=V_b)
    d_i, v0 = 0.5 * float(rupture_distance(V_b)), 0.5
    e = bridged_pair(Engine, liq, gap=d_i, v_sep=-v0, dt=2e-8)
    delta0 = e.delta0
    A = 1.5 * math.pi * eta * R ** 2
    checks = 0
    for _ in range(200000):
        gap_before = e.pos[1, 0] - e.pos[0, 0] - 2 * R
        e.step()
        gap = e.pos[1, 0] - e.pos[0, 0] - 2 * R
        if gap < 0.02 * d_i:
            break
        v_num = -(e.vel[1, 0] - e.vel[0, 0])
        # velocity at t+dt/2 belongs between the two gaps
        gmid = 0.5 * (gap + gap_before)
        v_exact = v0 - A / (M / 2) * math.log((d_i + delta0) / (gmid + delta0))
        assert v_num == pytest.approx(v_exact, rel=2e-3, abs=1e-4 * v0)
        checks += 1
    assert checks > 100
    assert v_num < 0.9 * v0      # the lubrication force really slowed it down


def test_no_bridge_without_prior_contact(Engine):
    liq = Liquid(gamma_s=0.072, eta=1e-3, V_b=1e-12)
    p = Params(liquid=liq)
    gap = 0.5 * float(rupture_distance(1e-12))
    # a third pair in contact gives the wetting something to do
    e = Engine([[0, 0, 0], [2 * R + gap, 0, 0]], [R, R], p, gravity=(0, 0, 0))
    e.wet()
    assert e.bridges.n_alive == 0
    e.run(100)
    assert np.all(e.vel == 0.0)


def test_bridge_acts_after_contact_and_separation(Engine):
    liq = Liquid(gamma_s=0.072, eta=0.0, V_b=1e-12)
    gap = 0.5 * float(rupture_distance(1e-12))
    e = bridged_pair(Engine, liq, gap=gap, v_sep=0.0)
    e.step()
    lam = float(decay_length(1e-12, R, 1.0))
    f_expected = liq.xi * R * math.exp(-gap / lam)
    a = e.vel[1, 0] / e.dt      # first step from rest: v = a dt
    assert a * M == pytest.approx(-f_expected, rel=1e-9)


def test_sliding_threshold_on_wall(Engine):
    mu = 0.4
    p = Params(material=Material(mu=mu), liquid=DRY, numerics=Numerics(dt=8e-8))
    walls = Walls.from_list([((0, 0, 0), (0, 0, 1), (0, 0, 0))])
    W = M * 9.81
    res = {}
    for ratio in (0.8, 1.2):
        e = Engine([[0, 0, R - W / 1e6]], [R], p, walls=walls)
        e.block_rotations()
        e.run(2000)               # settle on the wall (damping time 2m/gamma_n = 70 steps)
        x0 = e.pos[0, 0]
        e.external_force = np.array([[ratio * mu * W, 0, 0]])
        T = 6000
        e.run(T)
        res[ratio] = (e.pos[0, 0] - x0, e.vel[0, 0], T * e.dt)
    # below mu f_n: sticks (spring elongation only, ~ F / kt)
    assert abs(res[0.8][0]) < 2 * 0.8 * mu * W / 8e5
    # above: slides with a = (F - mu W) / m
    a_exp = (1.2 - 1.0) * mu * W / M
    assert res[1.2][1] == pytest.approx(a_exp * res[1.2][2], rel=0.03)


def test_periodic_image_pair_interacts_like_inner_pair(Engine):
    Ly = 10 * R
    p = Params(liquid=Liquid(gamma_s=0.05, eta=1e-3, V_b=1e-12))
    v = [[0, 0.1, 0.01], [0, -0.1, 0]]
    inner = Engine([[0, 4 * R, 0], [0, 5.9 * R + 1e-7, 0]], [R, R * 0.9], p,
                            gravity=(0, 0, 0), vel=v, period_y=Ly)
    across = Engine([[0, Ly - 0.5 * R, 0], [0, 1.4 * R + 1e-7, 0]], [R, R * 0.9], p,
                             gravity=(0, 0, 0), vel=v, period_y=Ly)
    for e in (inner, across):
        e.run(20)     # come into contact, then switch the liquid on
        e.wet()
        e.run(3000)
    assert across.bridges.n_formed == inner.bridges.n_formed >= 1
    assert np.allclose(across.vel, inner.vel, rtol=1e-9, atol=1e-12)
    assert np.allclose(across.angvel, inner.angvel, rtol=1e-9, atol=1e-9)


def test_energy_budget_closes_for_wet_collision(Engine):
    liq = Liquid(gamma_s=0.072, eta=1e-3, V_b=1e-12)
    p = Params(liquid=liq, numerics=Numerics(dt=8e-8))
    e = Engine([[0, 0, 0], [2 * R + 1e-9, 0, 0]], [R, R], p, gravity=(0, 0, 0),
                        vel=[[0.3, 0.05, 0], [-0.3, 0, 0]])
    e.energies()
    e.run(2)
    e.wet()
    e.run(3000)
    E = e.energies()
    assert E["D_normal"] > 0 and E["D_lubrication"] > 0 and E["W_capillary"] != 0
    assert E["budget_error"] < 0.02


def test_pair_history_survives_neighbour_list_rebuilds(Engine):
    # a sliding, bridged contact: with a tiny skin the list is rebuilt nearly every step, with a
    # wide one almost never; tangential springs and bridges must follow their pairs exactly
    liq = Liquid(gamma_s=0.072, eta=1e-3, V_b=1e-12)
    runs = {}
    for skin in (1e-4, 0.5):
        p = Params(liquid=liq, numerics=Numerics(skin_rel=skin))
        e = Engine([[0, 0, 0], [2 * R - 1e-7, 0, 0], [0, 2 * R - 1e-7, 0]], [R, R, R], p,
                            gravity=(0, 0, 0), vel=[[0, 0.05, 0.02], [0, -0.05, 0], [0.03, 0, 0]])
        e.wet()
        e.run(3000)
        runs[skin] = e
    a, b = runs[1e-4], runs[0.5]
    assert a.verlet.n_builds > 50 * b.verlet.n_builds
    assert np.allclose(a.pos, b.pos, rtol=0, atol=1e-15)
    assert np.allclose(a.vel, b.vel, rtol=0, atol=1e-12)
    assert a.bridges.n_ruptured == b.bridges.n_ruptured


def test_wet_wall_bridge_uses_particle_radius(Engine):
    V_b = 1e-12
    liq = Liquid(gamma_s=0.072, eta=0.0, V_b=V_b, wet_walls=True)
    walls = Walls.from_list([((0, 0, 0), (0, 0, 1), (0, 0, 0))])
    e = Engine([[0, 0, R]], [R], Params(liquid=liq), walls=walls, gravity=(0, 0, 0))
    e.wet()
    assert e.bridges.n_alive == 1
    gap = 0.5 * float(rupture_distance(V_b))
    e.pos[0, 2] = R + gap
    e.step()
    lam = float(decay_length(V_b, R, 1.0))          # wall: R = R_i, r = 1
    assert e.vel[0, 2] / e.dt * M == pytest.approx(-liq.xi * R * math.exp(-gap / lam), rel=1e-9)
    dry = Engine([[0, 0, R]], [R], Params(liquid=Liquid(gamma_s=0.072, V_b=V_b)),
                          walls=walls, gravity=(0, 0, 0))
    dry.wet()
    assert dry.bridges.n_alive == 0                  # walls are dry by default
