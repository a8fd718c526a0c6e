"""The impact's measures: a stress that never precedes its cause, fragments held by contacts
or bridges, and the stop rule that ends a run once its fragments have settled."""
import numpy as np
import pandas as pd
import pytest

from wetlib import scenes
from wetlib.physics.params import Liquid, Params
from wetlib.run.runner import run_scene
from wetlib.scenes import measures, packing


def _aggregate(n=60, seed=0, wet=True):
    p = Params(liquid=Liquid(gamma_s=0.072) if wet else Liquid(gamma_s=0.0, eta=0.0))
    return scenes.aggregate_packing(n, seed, p)


# ----------------------------------------------------------------- the causal impact stress
def test_the_impact_curve_is_zero_until_the_first_wall_contact():
    """A step of stress at touchdown: the trailing mean is 0 before it (a centred mean rose
    half a window early, the artefact of the old figure 4), the spike is reported apart."""
    t = np.arange(0, 5e-3, 1e-5)
    touch = t >= 3.1e-3
    sigma = np.where(touch, 1000.0, 0.0)
    sigma[touch.argmax():touch.argmax() + 3] = 45e3           # three spike samples at touchdown
    curve = measures.impact_curve(t, sigma, touch.astype(int))
    assert np.all(np.nan_to_num(curve[~touch]) == 0.0)
    centred = measures.running_mean(sigma)
    assert centred[~touch].max() > 0                             # what the causal mean avoids
    s = measures.impact_stress(t, sigma, touch.astype(int))
    assert s["touchdown_time"] == pytest.approx(t[touch.argmax()])
    assert s["touchdown_spike_sigma_zz"] == 45e3
    assert s["hump_sigma_zz"] == pytest.approx(1000.0)           # the spike left out of the hump
    assert s["hump_time"] >= s["touchdown_time"]


# ---------------------------------------------------------------------------- fragments
def test_an_aggregate_at_rest_is_one_fragment_wet_or_dry():
    """Dry too: its grains touch (1e-7 d apart) without any force, and it is one cluster, not
    n singles (the bridge-graph count made a dry aggregate n fragments at t = 0)."""
    for wet in (True, False):
        pk = _aggregate(wet=wet)
        n = len(pk["radii"])
        fixed = np.zeros(n, bool)
        f = measures.fragments(pk["pos"], pk["radii"], fixed, None)
        assert f == {"n_clusters": 1, "n_singles": 0, "largest_fragment": 1.0,
                     "largest_fragment_grains": n}, wet


def test_two_separated_halves_are_two_fragments_and_bridges_join():
    pk = _aggregate()
    pos, r = pk["pos"].copy(), pk["radii"]
    fixed = np.zeros(len(r), bool)
    half = pos[:, 0] > np.median(pos[:, 0])
    pos[half, 0] += 4 * r.max()                                   # pulled apart by two diameters
    f = measures.fragments(pos, r, fixed, None)
    mass = r ** 3
    share = max(mass[half].sum(), mass[~half].sum()) / mass.sum()
    assert f["n_clusters"] == 2 and f["n_singles"] == 0
    assert f["largest_fragment"] == pytest.approx(share, rel=1e-12)
    # a bridge across the gap holds the halves together as one fragment
    i, j = int(np.nonzero(half)[0][0]), int(np.nonzero(~half)[0][0])
    f = measures.fragments(pos, r, fixed, (np.array([i]), np.array([j])))
    assert f["n_clusters"] == 1 and f["largest_fragment"] == pytest.approx(1.0)


def test_grains_apart_are_singles_and_walls_join_nothing():
    r = np.full(3, 1e-4)
    pos = np.array([[0, 0, 1e-4], [3e-4, 0, 1e-4], [6e-4, 0, 1e-4]], float)   # apart, on a plane
    fixed = np.zeros(3, bool)
    bridges = (np.array([0, 1]), np.array([3, 3]))              # j = n: bridges to a wall
    f = measures.fragments(pos, r, fixed, bridges)
    assert f["n_clusters"] == 0 and f["n_singles"] == 3
    assert f["largest_fragment"] == pytest.approx(1 / 3)
    pos[1, 0] = 2e-4 * (1 + 0.5 * measures.TOUCH_GAP)           # within the touch gap: a pair
    f = measures.fragments(pos, r, fixed, None)
    assert f["n_clusters"] == 1 and f["n_singles"] == 1 and f["largest_fragment_grains"] == 2


# ---------------------------------------------------------------------------- stop rule
def _rows(times, singles):
    return [{"time": t, "n_clusters": 1, "n_singles": s, "largest_fragment_grains": 10}
            for t, s in zip(times, singles)]


def test_the_stop_rule_waits_for_settled_fragments():
    stop = scenes._fragments_settled(earliest=1.0, window=1.0, n_grains=100)
    t = np.arange(0, 3.01, 0.1)
    assert not stop(None, _rows(t[t <= 1.95], np.full(len(t), 50)))     # before earliest + window
    assert stop(None, _rows(t, np.full(len(t), 50)))
    changing = np.where(t < 2.5, 40, 50)                                  # 10 grains: > tolerance
    assert not stop(None, _rows(t, changing))
    flicker = np.where(np.isclose(t, 2.5), 48, 50)                        # a passing collision
    assert stop(None, _rows(t, flicker))


def test_an_impact_without_a_duration_stops_once_settled(tmp_path):
    """A water-wet 40-grain aggregate at 1 m/s: it stops once its fragments have settled,
    between the old fixed end (fall + 2 D/v) and the cap (fall + 8 D/v), and its summary
    reads the fragments over the settling window."""
    spec = scenes.impact(Params(liquid=Liquid(gamma_s=0.072)), n=40, speed=1.0, output_dt=2e-5)
    t_hit, D = spec.info["time_to_impact"], spec.info["diameter"]
    s = run_scene(spec, "fast", str(tmp_path / "imp"), progress=False)
    assert s["fragments_settled"]
    assert t_hit + 2 * D - 1e-9 <= s["final_time"] < t_hit + 8 * D
    ts = pd.read_csv(tmp_path / "imp" / "timeseries.csv.gz")
    last = ts[ts.time >= ts.time.iloc[-1] - spec.info["settle_window"]]
    assert s["settled_n_singles"] == last.n_singles.median()
    assert ts.n_clusters.iloc[0] == 1 and ts.n_singles.iloc[0] == 0
