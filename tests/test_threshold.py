"""The cohesive-threshold bisection (wetlib.drivers.threshold), on an analytic stand-in for
the column runs: the probes' order, the bracket it ends with, and a bracket that fails."""
import math

import pytest

from wetlib.drivers import study, threshold

G_STAR = 0.0173        # the stand-in column collapses below this surface tension


def fake_probe(calls, g_star=G_STAR):
    def probe(gamma_s, backend, quick, seed=0):
        calls.append(gamma_s)
        H0, ell = 0.03, 1e-3 * gamma_s / 0.01        # l grows linearly with gamma_s
        return {"gamma_s": gamma_s, "H0": H0, "l": ell, "l_c": 5 * ell,
                "H0_over_l_c": H0 / (5 * ell), "runout": 1.5 if gamma_s < g_star else 0.02,
                "collapsed": gamma_s < g_star}
    return probe


def test_bisection_brackets_the_threshold_to_ten_percent(monkeypatch):
    calls = []
    monkeypatch.setattr(threshold, "probe", fake_probe(calls))
    probes, res = threshold.bisect("fast", True, bracket=(0.01, 0.025))
    assert calls[:2] == [0.01, 0.025]                 # the bracket's ends first
    lo, hi = res["gamma_collapses"], res["gamma_stands"]
    assert lo < G_STAR <= hi and hi / lo <= 1.1 ** 2
    # geometric halving from a ratio of 2.5: ln 2.5 / 2^k <= 2 ln 1.1 after k = 3 probes
    assert len(calls) == 2 + math.ceil(math.log2(math.log(2.5) / (2 * math.log(1.1))))
    # H0 / l_c falls as gamma_s grows: the low end is the standing column's
    x = 0.03 / (5 * 1e-3 * G_STAR / 0.01)
    assert res["H0_over_l_c_low"] <= x < res["H0_over_l_c_high"]
    assert res["half_width"] <= threshold.TOLERANCES[True]
    assert [p["gamma_s"] for p in probes] == sorted(calls)


def test_tolerance_sets_the_number_of_probes_and_defaults_by_size(monkeypatch):
    """At study size the bisection narrows to +-5 %: from the collapse rows' 0.025-0.05 N/m it
    probes 0.0354, 0.042 and then 0.0459, one probe more than +-10 % needs. At QUICK it stops
    at +-10 %; --tolerance overrides; a tolerance outside (0, 1) is refused before any probe."""
    calls = []
    monkeypatch.setattr(threshold, "probe", fake_probe(calls, g_star=0.048))
    probes, res = threshold.bisect("fast", False)                  # study size, its default
    assert calls == pytest.approx([0.025, 0.05, 0.025 * 2 ** 0.5, 0.025 * 2 ** 0.75,
                                   0.025 * 2 ** 0.875])
    assert res["tolerance"] == 0.05 and res["half_width"] <= 0.05
    assert (res["gamma_collapses"], res["gamma_stands"]) == (calls[-1], 0.05)
    for tol, given in ((0.1, None), (0.05, 0.05)):                 # QUICK: default, override
        calls.clear()
        monkeypatch.setattr(threshold, "probe", fake_probe(calls))
        probes, res = threshold.bisect("fast", True, bracket=(0.01, 0.025), tol=given)
        assert len(calls) == 2 + math.ceil(math.log2(math.log(2.5) / (2 * math.log(1 + tol))))
        assert res["gamma_stands"] / res["gamma_collapses"] <= (1 + tol) ** 2
        assert res["half_width"] <= tol and res["tolerance"] == tol
    calls.clear()
    for bad in (0.0, 1.0, -0.1, float("nan")):
        with pytest.raises(Exception, match="tolerance"):
            threshold.bisect("fast", True, bracket=(0.01, 0.025), tol=bad)
    assert calls == []


def test_bracket_that_does_not_hold_is_refused(monkeypatch):
    monkeypatch.setattr(threshold, "probe", fake_probe([]))
    with pytest.raises(RuntimeError, match="bracket does not hold"):
        threshold.bisect("fast", True, bracket=(0.02, 0.03))     # both stand
    with pytest.raises(Exception, match="bracket"):
        threshold.bisect("fast", True, bracket=(0.03, 0.02))


def test_probe_is_the_collapse_study_row_at_study_size():
    """A study-size probe at 0.025 N/m is the collapse study's g025_a2 row (its run serves)."""
    rows = study.read_rows("collapse", False)
    assert threshold.probe_row(0.025, False) == rows["g025_a2"]
    assert threshold.probe_row(0.05, False) == rows["g050_a2"]
    quick = threshold.probe_row(0.02, True)
    assert "duration" not in quick["scene_kwargs"]     # QUICK probes run until at rest too


def test_a_seeded_probe_is_the_collapse_study_seed_twin():
    """Seed 1's probes at 0.025 and 0.05 N/m are the study's g025_a2_s1 and g050_a2_s1 rows,
    seed 0's carry no seed key (so the rows and probes run before seeds still match), and a
    seeded probe has its own directory."""
    rows = study.read_rows("collapse", False)
    assert threshold.probe_row(0.025, False, seed=1) == rows["g025_a2_s1"]
    assert threshold.probe_row(0.05, False, seed=2) == rows["g050_a2_s2"]
    assert "seed" not in threshold.probe_row(0.02, True, seed=0)["scene_kwargs"]
    assert threshold.probe_dir(0.02, True, 1) != threshold.probe_dir(0.02, True, 0)
    with pytest.raises(Exception, match="seed"):
        threshold.bisect("fast", True, bracket=(0.01, 0.025), seed=-1)


def test_summary_gives_each_seed_and_their_spread(monkeypatch, tmp_path):
    """Two seeds' bisections written and read back: one summary row each, then their mean and
    sample std (of the brackets' geometric middles), and the outer ends of both brackets."""
    monkeypatch.setattr(study, "out_dir", lambda name, quick: str(tmp_path))
    for seed, g_star in ((0, G_STAR), (1, 0.0150)):
        monkeypatch.setattr(threshold, "probe", fake_probe([], g_star))
        probes, res = threshold.bisect("fast", True, bracket=(0.01, 0.025), seed=seed)
        threshold.write(probes, res, True)
    rows = threshold.summary(True)
    assert [r["seed"] for r in rows] == [0, 1, "mean"]
    x = [r["H0_over_l_c"] for r in rows[:2]]
    assert rows[2]["H0_over_l_c"] == pytest.approx(sum(x) / 2)
    assert rows[2]["std_over_seeds"] == pytest.approx(abs(x[0] - x[1]) / math.sqrt(2))
    assert rows[2]["low"] == min(r["low"] for r in rows[:2])
    assert rows[2]["high"] == max(r["high"] for r in rows[:2])
    # the larger threshold gamma (seed 0) means the smaller H0 / l_c
    assert x[0] < x[1]
