"""The impact's stress as a mean over each output interval (issue 41): a grain's collision
with the plane lasts pi sqrt(m / kn), a few us, less than an output interval, so the snapshot
of one step a row caught some collisions and missed others. The interval mean is every step's
Love-Weber sum, averaged: held here to its definition (the mean of the per-step snapshots),
between the engines, and before touchdown (zero: nothing precedes its cause)."""
import dataclasses

import numpy as np
import pytest

from wetlib import scenes
from wetlib.engines import backends
from wetlib.physics.params import Liquid, Numerics, Params
from wetlib.run.runner import simulate
from wetlib.scenes import measures

DT = 8e-8


def _impact(every, wet=True, n=40, steps=3000, gap=2e-6):
    """A small aggregate `gap` above the plane at 1 m/s (2 us before it touches), rows every
    `every` steps."""
    liquid = Liquid(gamma_s=0.072) if wet else Liquid(gamma_s=0.0, eta=0.0)
    spec = scenes.impact(Params(liquid=liquid, numerics=Numerics(dt=DT)), n=n, duration=1.0)
    pos = spec.pos.copy()
    pos[:, 2] -= np.min(pos[:, 2] - spec.radii) - gap
    return dataclasses.replace(spec, pos=pos, output_dt=every * DT, duration=steps * DT,
                               at_rest=None)


def _rows(spec, engine):
    return simulate(spec, backends.make_backend(spec, engine))[0]


def _col(rows, key):
    return np.array([r[key] for r in rows[1:]])     # the first row closes no interval


@pytest.mark.parametrize("engine", ["reference", "fast"])
def test_an_interval_of_one_step_is_its_snapshot(engine):
    if engine not in backends.available():
        pytest.skip(f"{engine} is not installed")
    rows = _rows(_impact(1, steps=400), engine)
    assert np.isnan(rows[0]["sigma_zz_interval"])
    snap, mean = _col(rows, "sigma_zz"), _col(rows, "sigma_zz_interval")
    scale = np.abs(snap).max()
    assert scale > 0 and np.max(np.abs(mean - snap)) <= 1e-12 * scale   # sum order only
    assert np.array_equal(_col(rows, "F_ground_z_interval"), _col(rows, "F_ground_z"))


@pytest.mark.parametrize("engine", ["reference", "fast"])
def test_the_interval_mean_is_the_mean_of_its_steps(engine):
    """Rows every 10 steps against rows every step of the same run: the mean of ten
    snapshots' sum f_z b_z (sigma_zz V), over the row's hull volume."""
    if engine not in backends.available():
        pytest.skip(f"{engine} is not installed")
    k = 10
    coarse = _rows(_impact(k, steps=600), engine)
    fine = _rows(_impact(1, steps=600), engine)
    m = (len(fine) - 1) // k            # whole intervals (the grid may add a last row)
    fine, coarse = fine[:1 + m * k], coarse[:1 + m]
    S = np.array([r["sigma_zz"] * r["volume"] for r in fine[1:]]).reshape(-1, k).mean(axis=1)
    V = np.array([r["volume"] for r in coarse[1:]])
    mean = _col(coarse, "sigma_zz_interval")
    assert np.abs(mean).max() > 0
    assert np.max(np.abs(mean - S / V)) <= 1e-12 * np.abs(mean).max()
    F = np.array([r["F_ground_z"] for r in fine[1:]]).reshape(-1, k).mean(axis=1)
    assert np.allclose(_col(coarse, "F_ground_z_interval"), F, rtol=1e-13, atol=0)
    # the snapshot is the last of the ten only: another number during the collisions
    assert np.max(np.abs(_col(coarse, "sigma_zz") - mean)) > 1e-3 * np.abs(mean).max()


def test_fast_and_reference_interval_means_agree_to_round_off():
    if "fast" not in backends.available():
        pytest.skip("numba is not installed")
    spec = _impact(25, steps=1500)
    a, b = _rows(spec, "reference"), _rows(spec, "fast")
    for key in ("sigma_zz_interval", "F_ground_z_interval"):
        x, y = _col(a, key), _col(b, key)
        assert np.max(np.abs(x - y)) <= 1e-9 * np.abs(x).max(), key


def test_nothing_precedes_the_first_ground_force():
    """A dry aggregate falls without a contact force (its grains 1e-7 d apart): its interval
    stress is exactly zero until the first step with a force on the plane, and the summary's
    touchdown is that row's."""
    spec = _impact(25, wet=False, steps=2500, gap=2e-5)     # touches after 250 steps
    rows = _rows(spec, backends.default())
    sigma, touching, sampling = measures.impact_series(
        {k: [r.get(k, np.nan) for r in rows] for k in rows[-1]})
    assert sampling == "interval_mean" and touching.any() and not touching[0]
    first = int(np.argmax(touching))
    assert first > 1 and np.all(sigma[1:first] == 0.0) and sigma[first] != 0.0
    s = spec.summarize(spec, rows)
    assert s["impact_stress_sampling"] == "interval_mean"
    assert s["touchdown_time"] == rows[first]["time"]
    assert s["hump_time"] > s["touchdown_time"]
    assert "hump_sigma_zz_snapshot" in s


def test_rows_without_interval_means_are_read_as_snapshots():
    """YADE's rows (and every row run before the interval means) carry the snapshot alone:
    the summary says so, and reads the touchdown from the wall contacts."""
    t = np.arange(0, 2e-3, 1e-5)
    rows = [{"time": x, "sigma_zz": 1000.0 * (x >= 1e-3), "n_wall_contacts": int(x >= 1e-3)}
            for x in t]
    s = scenes._impact_summary(None, rows)
    assert s["impact_stress_sampling"] == "snapshot"
    assert s["touchdown_time"] == pytest.approx(1e-3)
    assert s["hump_sigma_zz_snapshot"] == s["hump_sigma_zz"]


def test_only_the_impact_keeps_interval_sums():
    """Leave out what a scene does not need: compression and the column keep none."""
    p = Params(liquid=Liquid(gamma_s=0.072))
    assert scenes.impact(p, n=20).interval_stress
    for spec in (scenes.compression(p, n=20), scenes.column(p, n=20)):
        be = backends.make_backend(spec, "reference")
        assert not spec.interval_stress and be.engine.interval_sums is None
