"""Liquid migration (physics/law/migration.py): the exchange rules, a two-grain pull-off and
re-contact on each engine, the liquid conserved through many ruptures, the two engines
against each other, and the engine that does not apply it refusing it in one line."""
from dataclasses import replace

import numpy as np
import pytest

from wetlib import scenes
from wetlib.engines import backends
from wetlib.errors import ParameterError, Unsupported
from wetlib.physics.law import migration
from wetlib.physics.params import Liquid, Material, Numerics, Params

from test_two_body import ENGINES, bridged_pair

V = 1e-12
MIGRATING = dict(gamma_s=0.072, eta=1e-3, V_b=V, migration="films")


def test_rupture_gives_half_to_each_film_and_a_wall_gives_all():
    film = np.array([1e-13, 0.0, 3e-13])
    migration.give_back(film, 0, 1, False, V)
    assert film[0] == 1e-13 + 0.5 * V and film[1] == 0.5 * V    # 0.5 V: exact in binary
    migration.give_back(film, 2, 7, True, V)
    assert film[2] == 3e-13 + V


def test_a_new_bridge_takes_the_films_up_to_the_cap_in_proportion():
    film = np.array([0.3 * V, 0.1 * V])
    assert migration.draw(film, 0, 1, False, V) == pytest.approx(0.4 * V, rel=1e-15)
    assert np.array_equal(film, [0.0, 0.0])
    film = np.array([1.5 * V, 0.5 * V])                 # more than the cap: 3 to 1
    assert migration.draw(film, 0, 1, False, V) == V
    assert film[0] == pytest.approx(0.75 * V, rel=1e-15)
    assert film[1] == pytest.approx(0.25 * V, rel=1e-15)
    film = np.array([2.5 * V])                          # at a wall: the grain's alone
    assert migration.draw(film, 0, 5, True, V) == V and film[0] == 2.5 * V - V
    film = np.zeros(2)                                  # two dry films: no bridge
    assert migration.draw(film, 0, 1, False, V) == 0.0


@pytest.mark.parametrize("Engine", ENGINES, ids=lambda c: c.__name__)
def test_two_grains_pulled_off_and_brought_back_keep_their_liquid(Engine):
    """A bridge pulled off leaves V/2 on each grain; brought back into contact, the grains form
    a bridge of V again from their films (the volume a re-formed bridge has without migration
    too, but here taken from the films, which are then dry)."""
    liq = Liquid(**MIGRATING)
    mat = Material(gamma_n=0.0, gamma_t=0.0)
    e = bridged_pair(Engine, liq, gap=0.0, v_sep=1.0, material=mat, dt=8e-8)
    b = e.bridges
    assert b.n_alive == 1 and b.liquid_volumes() == {"V_bridges": V, "V_films": 0.0}
    for _ in range(20000):
        e.step()
        if b.n_alive == 0:
            break
    assert b.n_ruptured == 1 and np.array_equal(b.film, [0.5 * V, 0.5 * V])
    e.vel[:] = -e.vel                              # back towards each other
    formed = b.n_formed
    for _ in range(40000):
        e.step()
        if b.n_alive:
            break
    assert b.n_formed == formed + 1
    assert b.table["V_b"][b.table["alive"]].tolist() == [V]
    assert np.array_equal(b.film, [0.0, 0.0])
    # the re-formed bridge's constants are those of its volume: it ruptures at d_rupt(V)
    k = np.nonzero(b.table["alive"])[0][0]
    assert b.table["d_rupt"][k] == pytest.approx(V ** (1 / 3), rel=1e-14)


def _impact(n, speed, liquid):
    p = Params(liquid=liquid, numerics=Numerics(dt=8e-8))
    return scenes.impact(p, n=n, seed=0, speed=speed, duration=2e-3, output_dt=2e-4)


def _run(spec, engine, rows):
    be = backends.make_backend(spec, engine)
    out = []
    for _ in range(rows):
        be.advance(2500)
        fr = be.frame()
        out.append((fr.pos.copy(), fr.liquid, fr.bridges_ruptured, fr.bridges_formed,
                     be.engine.bridges.film.copy()))
    return out


def test_liquid_is_conserved_through_many_ruptures_on_both_engines():
    """A 100-grain water aggregate hits the plane at 3 m/s: hundreds of bridges break and form.
    The liquid in bridges plus films stays w V_solid to round-off (each exchange adds or moves
    one volume: a relative 1e-16 each, so 1e-12 bounds thousands of them). The two engines
    agree to round-off until the impact's chaos amplifies it: the first three rows (0.6 ms,
    the first ruptures). After that their trajectories part exponentially, with migration as
    without it (measured: 1e-15 m at 0.6 ms, 5e-10 and 3e-8 m at 1 ms without and with), so
    later rows are compared by their conservation only; the exchange itself is compared bit
    for bit below."""
    spec = _impact(100, 3.0, Liquid(gamma_s=0.072, w=0.01, migration="films"))
    total = 0.01 * float(np.sum(4.0 / 3.0 * np.pi * spec.radii ** 3))
    runs = {name: _run(spec, name, 8) for name in [n for n in ("reference", "fast")
                                                   if n in backends.available()]}
    for name, rows in runs.items():
        for pos, liq, ruptured, formed, film in rows:
            assert liq["V_bridges"] + liq["V_films"] == pytest.approx(total, rel=1e-12, abs=0)
            assert film.min() >= 0.0
        assert rows[-1][2] > 200 and rows[-1][3] > 50      # many ruptures, and bridges re-formed
        assert rows[-1][1]["V_films"] > 0.1 * total        # the liquid moved
    if "fast" in runs:
        for a, b in list(zip(runs["reference"], runs["fast"]))[:3]:
            assert np.max(np.abs(a[0] - b[0])) < 1e-12 * np.abs(a[0]).max()
            assert np.allclose(a[4], b[4], rtol=0, atol=1e-12 * total)
            assert (a[2], a[3]) == (b[2], b[3])
        assert runs["reference"][2][2] > 0                 # ruptures inside the compared rows


@pytest.mark.skipif("fast" not in backends.available(), reason="numba not installed")
def test_compiled_exchange_is_the_bridge_tables_bit_for_bit():
    """The fast engine's serial exchange (fast_kernels._migrate) and the bridge table's
    (LiquidBridges.exchange) on the same pairs, films and bridges: the same bits, for both
    capillary laws, with wall pairs, caps and dry films among them."""
    from types import SimpleNamespace
    from wetlib.engines import fast, fast_kernels as K
    from wetlib.engines.bridges import LiquidBridges
    rng = np.random.default_rng(7)
    n, npair = 40, 300
    I = rng.integers(0, n, npair)
    J = np.where(rng.random(npair) < 0.15, n + rng.integers(0, 2, npair), rng.integers(0, n, npair))
    radii = rng.uniform(4e-4, 6e-4, n)
    delta = np.where(rng.random(npair) < 0.5, -rng.uniform(0, 1e-6, npair), rng.uniform(0, 1e-4, npair))
    for capillary in ("exponential", "willett"):
        liq = Liquid(gamma_s=0.072, V_b=V, theta=0.3, wet_walls=True, migration="films",
                     capillary=capillary)
        b = LiquidBridges(liq, 1e-6, n, float(radii.min()))
        b.wetted = True
        t = b.table
        t.remap(np.arange(npair))
        alive = rng.random(npair) < 0.4
        t["alive"][:] = alive
        t["V_b"][:] = np.where(alive | (rng.random(npair) < 0.3), rng.uniform(0.2, 1.0, npair) * V, 0.0)
        b.film[:] = np.where(rng.random(n) < 0.7, rng.uniform(0, 1.5, n) * V, 0.0)
        start = (t["alive"].copy(), t["V_b"].copy(), t["R"].copy(), t["lam"].copy(),
                 t["d_rupt"].copy(), b.film.copy())
        Rj = np.where(J >= n, np.inf, radii[np.minimum(J, n - 1)])
        b.exchange(SimpleNamespace(i=I, j=J, delta=delta, Ri=radii[I], Rj=Rj))
        al, Vb, Rb, lam, dr, film = (x.copy() for x in start)
        cflag = np.where(delta <= 0, 2, 0).astype(np.int64)
        formed = np.zeros(npair, dtype=np.int64)
        prm, flg = fast.law_vectors(Params(liquid=liq), 8e-8, 1e-6, b, 0.0, 1e-4)
        K._migrate(I, J, n, radii, cflag, al, Vb, Rb, lam, dr, formed, film, prm, flg)
        assert np.array_equal(al, t["alive"]) and np.array_equal(Vb, t["V_b"])
        new = al & ~start[0]
        assert new.sum() > 20 and (~al & (delta <= 0)).sum() > 0    # formed, and dry films
        for got, want in ((Rb, t["R"]), (lam, t["lam"]), (dr, t["d_rupt"])):
            assert np.array_equal(got[new], want[new])      # the new bridges' constants
        assert np.array_equal(film, b.film)
        assert formed.sum() == new.sum() == b.n_formed


def test_without_migration_every_new_bridge_gets_the_wetting_volume():
    """The paper's rule, for contrast: the same impact without migration adds V_b0 with every
    bridge formed, so its liquid grows; and it keeps no films at all."""
    spec = _impact(100, 3.0, Liquid(gamma_s=0.072, w=0.01))
    be = backends.make_backend(spec, "reference")
    be.advance(2500)
    fr = be.frame()
    assert fr.liquid is None and be.engine.bridges.film is None
    assert fr.bridges_formed > 0


def test_an_engine_without_the_part_refuses_it_in_one_line():
    p = Params(liquid=Liquid(**MIGRATING))
    with pytest.raises(Unsupported, match=r"^migration = 'films': the migration part of the law "
                                          r"is not applied by the yade engine; engines with it: "
                                          r"reference, fast$"):
        backends.check_supported(p, "yade", wet=True)
    with pytest.raises(ParameterError, match=r"^migration = 'rivers' is not one of: none, films$"):
        Liquid(gamma_s=0.072, migration="rivers")
    # a dry run has no liquid to move: the part is not in its step
    assert "migration" not in backends.law.needed(Params(liquid=replace(
        Liquid(**MIGRATING), gamma_s=0.0, eta=0.0)))
