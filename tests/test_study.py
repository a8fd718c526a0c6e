"""The study tables: every row's numerics pass the dt check before any packing is built.

A study-size row refused only after its packing (minutes to build) would fail late; this
checks each row at the smallest grains the scene can hold (the dt check's worst pair)."""
import os

import pytest

from wetlib.scenes import packing
from wetlib.drivers import study
from wetlib.physics.params import Liquid, Material, Numerics
from wetlib.physics.timestep import check_timestep, critical_timesteps


@pytest.mark.parametrize("quick", [False, True])
@pytest.mark.parametrize("name", list(study.STUDIES))
def test_every_study_row_passes_the_dt_check(name, quick):
    r_min = 0.5 * packing.ColumnSpec().d_min       # every scene draws d from [0.8, 1.2] mm
    for rid, row in study.read_rows(name, quick).items():
        liquid = Liquid(**row["liquid"])
        num = Numerics(**row["numerics"])
        delta0 = liquid.delta0_rel * 2 * r_min
        # as the YADE backend calls it (the held-lubrication term exists only where eta > 0)
        rep = critical_timesteps([r_min, r_min], Material(), liquid, num, delta0, True,
                                 liquid_hold=num.bridge_every)
        check_timestep(rep)     # raises UnsafeTimeStep, naming the row's limiting term


@pytest.mark.parametrize("quick", [False, True])
@pytest.mark.parametrize("name", list(study.STUDIES))
def test_every_study_row_runs_on_every_engine(name, quick):
    """BACKEND=fast (or reference) for any row: the engine accepts the row's settings; an engine
    without multi-rate, and a dry row on any engine, run at k = 1 (exact); YADE keeps a wet
    row's k."""
    from wetlib.engines import backends
    for rid, row in study.read_rows(name, quick).items():
        for be in backends.names():
            p = study.row_params(row, be)
            backends.check_supported(p, be, wet=not p.liquid.is_dry)
            k = p.numerics.bridge_every
            holds = backends.info(be).multirate and not p.liquid.is_dry
            assert k == (row["numerics"].get("bridge_every", 1) if holds else 1), (rid, be)


def test_max_bridge_every_caps_k_at_study_size_only():
    full, quick = study.read_rows("collapse", False), study.read_rows("collapse", True)
    assert full["g010_a2"]["numerics"]["bridge_every"] == 10
    # the viscous rows keep k = 1 (the k check was at eta = 1 mPa s; 1 Pa s is unstable at k = 10)
    assert full["g010_a2_eta1"]["numerics"]["bridge_every"] == 1
    # QUICK rows were run with k = 1 and keep exactly their numerics
    assert all(r["numerics"] == {"dt": 1.5e-7} for r in quick.values())


def test_study_size_only_keys():
    full, quick = study.read_rows("collapse", False), study.read_rows("collapse", True)
    # the engine twins run the collapse phase only at study size (2 sqrt(H0/g)); QUICK keeps
    # its default length
    assert full["dry_a2_yade"]["scene_kwargs"]["duration_factor"] == 2.0
    assert "duration_factor" not in quick["dry_a2_yade"]["scene_kwargs"]
    assert full["dry_a2"]["scene_kwargs"]["duration_factor"] == 8.0
    # study_n: the runout rows' grains at study size only
    assert full["runout_a8"]["scene_kwargs"]["n"] == 4858
    assert quick["runout_a8"]["scene_kwargs"]["n"] == 200


def test_strength_rows_take_their_size_at_each_size():
    full, quick = study.read_rows("strength", False), study.read_rows("strength", True)
    assert [full[f"n{n}"]["scene_kwargs"]["n"] for n in (250, 500, 1000, 2000, 4000)] == [250, 500, 1000, 2000, 4000]
    assert [quick[f"n{n}"]["scene_kwargs"]["n"] for n in (250, 500, 1000, 2000, 4000)] == [25, 50, 100, 200, 400]
    # the quasi-static rows: inertial number below 1e-3 at study size (I scales with v)
    assert full["slow"]["scene_kwargs"]["wall_speed"] == 0.002
    assert full["n1000"]["scene_kwargs"]["strain"] == 0.15


def test_strain_of_a_compression_row_is_the_plate_travel():
    """The ramped plate: v t^2 / (2 t_r) during the ramp, then v (t - t_r / 2); at the
    scene's end (t_full + t_r / 2) the strain is the row's strain exactly."""
    import numpy as np
    import pandas as pd
    from wetlib import scenes
    from wetlib.physics.params import Params
    spec = scenes.compression(Params(), n=40, wall_speed=0.1, strain=0.2)
    args, D = spec.arguments, spec.info["diameter"]
    t_ramp = spec.wall_ramp_time
    run = {"meta": {"scene_arguments": args, "derived": {"scene": {"diameter": D}}}}
    ts = pd.DataFrame({"time": [0.0, 0.5 * t_ramp, t_ramp, spec.duration]})
    eps = study._strain(ts, run)
    v = args["wall_speed"]
    assert np.allclose(eps, [0.0, v * t_ramp / 8 / D, v * t_ramp / 2 / D, 0.2], rtol=1e-12, atol=0)


def test_runout_rows_are_ten_grains_wide_at_study_size():
    """Issue 19: columns at least 10 grains wide (L0 >= 10 d), from the radii each row's
    packing will draw (the builder's own footprint, no packing built)."""
    import numpy as np
    from wetlib.scenes import packing
    rows = {rid: r for rid, r in study.read_rows("collapse", False).items()
            if rid.startswith(study.RUNOUT_ROWS)}
    assert {r["scene_kwargs"]["aspect"] for r in rows.values()} == {0.5, 1, 2, 3, 5, 8}
    for rid, r in rows.items():
        kw = r["scene_kwargs"]
        assert r["liquid"] == {"gamma_s": 0.0, "eta": 0.0}
        spec = packing.ColumnSpec(n=kw["n"], seed=kw.get("seed", 0), aspect=kw["aspect"],
                                  width_y=kw["width_y"])
        radii, _ = packing.column_radii(spec)
        L0 = packing.column_footprint(radii, spec.aspect, spec.width_y)
        assert 10.0 <= L0 / (2 * np.mean(radii)) < 11.5, rid


def test_lube_constants_are_the_published_ones():
    """Lube et al. 2005, PRE 72, 041301: 1.2 a below a ~ 1.8, 1.9 a^(2/3) above a ~ 2.8."""
    import math
    from wetlib.drivers.laws import LUBE_2005, fit_power_law, lube_runout
    assert LUBE_2005["low_coefficient"] == 1.2 and LUBE_2005["low_a_max"] == 1.8
    assert LUBE_2005["high_coefficient"] == 1.9 and LUBE_2005["high_a_min"] == 2.8
    assert abs(LUBE_2005["high_exponent"] - 2 / 3) < 1e-15
    assert lube_runout(1.0) == 1.2
    assert math.isnan(float(lube_runout(2.2)))          # the transition has no formula
    # the check values: a = 3.24 -> 4.16, a = 4.33 -> 5.05
    assert abs(float(lube_runout(3.24)) - 4.16) < 0.005
    assert abs(float(lube_runout(4.33)) - 5.05) < 0.01
    # the fit recovers an exact power law
    f = fit_power_law([3.0, 4.0, 5.0], [1.9 * a ** 0.7 for a in (3.0, 4.0, 5.0)])
    assert abs(f["b"] - 0.7) < 1e-12 and abs(f["c"] - 1.9) < 1e-12


def test_packing_cache_key_covers_every_module_on_its_path(tmp_path):
    """A change to the bridge life cycle (used by wet relaxed packings) must make a new key."""
    import shutil
    from wetlib.scenes import packing
    src = packing.packing_sources()
    for name in ("scenes/packing.py", "engines/reference.py", "engines/bridges.py",
                 "physics/law/capillary.py", "engines/neighbours.py", "physics/timestep.py",
                 "physics/params.py", "scenes/measures.py", "engines/fast.py",
                 "engines/fast_kernels.py"):
        assert name in src
    here = tmp_path / "wetlib"
    shutil.copytree(packing.WETLIB_DIR, here, ignore=shutil.ignore_patterns("__pycache__"))
    before = packing._code_hash(str(here))
    for name in src:
        with open(here / name, "a") as f:
            f.write("\n# changed\n")
        after = packing._code_hash(str(here))
        assert after != before, name
        before = after


def test_ensemble_groups_rows_that_differ_by_seed_only(tmp_path):
    """Mean and sample std of the peak over seeds; a pinned twin, another engine's (stale)
    row and a row of another speed stay out of the group."""
    import pandas as pd
    from wetlib.drivers import study

    def run(peak, seed=0, backend=None, engine="fast", speed=1.0):
        kw = {"n": 100, "speed": speed} | ({"seed": seed} if seed else {})
        return {"row": {"liquid": {"gamma_s": 0.072}, "scene_kwargs": kw, "backend": backend},
                "summary": {"peak_sigma_zz": peak, "row_stamp": {"model_version": "2"}},
                "meta": {"backend": engine}}
    runs = {"g": run(100.0), "g_s1": run(110.0, 1), "g_s2": run(120.0, 2),
            "g_ref": run(1e6, backend="reference", engine="reference"),
            "g_s3": run(1e6, 3, engine="yade"), "g_v2": run(1e6, speed=2.0)}
    study._ensemble(str(tmp_path), "impact", runs, "peak_sigma_zz", "peak (Pa)", "t")
    df = pd.read_csv(tmp_path / "impact_ensemble.csv")
    assert len(df) == 1 and df.n_packings[0] == 3 and df.rows[0] == "g g_s1 g_s2"
    assert df.peak_sigma_zz_mean[0] == 110.0 and abs(df.peak_sigma_zz_std[0] - 10.0) < 1e-12
    assert (tmp_path / "impact_ensemble.png").exists()


def test_ensemble_tabulates_several_measures_of_the_named_rows_only(tmp_path):
    """Each measure gets its own mean and spread; `ids` keeps other sweeps' seeds out (the
    column study's runout rows beside figure 6's)."""
    import pandas as pd
    from wetlib.drivers import study

    def run(runout, height, aspect=2.0, seed=0):
        kw = {"aspect": aspect} | ({"seed": seed} if seed else {})
        return {"row": {"liquid": {"gamma_s": 0.05}, "scene_kwargs": kw, "backend": None},
                "summary": {"final_runout": runout, "final_height_over_H0": height,
                            "row_stamp": {"model_version": "2"}},
                "meta": {"backend": "fast"}}
    runs = {"g050_a2": run(0.02, 0.99), "g050_a2_s1": run(0.04, 0.97),
            "runout_a3": run(4.0, 0.3, 3.0), "runout_a3_s1": run(4.2, 0.3, 3.0, 1)}
    study._ensemble(str(tmp_path), "collapse", runs, ("final_runout", "final_height_over_H0"),
                    "runout (-)", "t", ids=["g050_a2"])
    df = pd.read_csv(tmp_path / "collapse_ensemble.csv")
    assert len(df) == 1 and df.rows[0] == "g050_a2 g050_a2_s1"
    assert abs(df.final_runout_mean[0] - 0.03) < 1e-15 and abs(df.final_height_over_H0_mean[0] - 0.98) < 1e-15
    # sample std of two values a apart: a / sqrt(2)
    assert abs(df.final_height_over_H0_std[0] - 0.02 / 2 ** 0.5) < 1e-15
    assert abs(df.rel_spread[0] - (0.02 / 2 ** 0.5) / 0.03) < 1e-12   # of the first measure


def test_ensemble_against_viscosity_keeps_each_eta_apart(tmp_path):
    """The viscosity sweep: one group per eta (an empty eta cell is the default liquid's),
    sorted by eta, in its own table; the surface-tension sweep's rows stay out."""
    import numpy as np
    import pandas as pd
    from wetlib.drivers import study
    from wetlib.physics.params import Liquid

    def run(runout, eta=None, seed=0, gamma_s=0.01):
        liq = {"gamma_s": gamma_s} | ({"eta": eta} if eta is not None else {})
        # 0.05 s before the end (inside the last sqrt(H0/g) = 0.1 s) every runout stepped up by
        # 5 %. Final all the same: at 1 mPa s the runs then stopped at rest; at 0.1 Pa s they
        # met their cap at rest (E_k below the rest threshold). At 1 Pa s still moving at the cap.
        t = np.linspace(0.3, 0.5, 21)
        grown = np.where(t < 0.45, 0.95 * runout, runout)
        return {"row": {"liquid": liq, "scene_kwargs": {"aspect": 2.0} | ({"seed": seed} if seed else {}),
                        "backend": None},
                "summary": {"final_runout": runout, "stopped_at_rest": eta is None,
                            "final_E_k_deposit_over_Ep0": 1e-9 if eta == 0.1 else 1e-4,
                            "row_stamp": {"model_version": "2"}},
                "meta": {"backend": "fast", "derived": {"scene": {"H0": 9.81 * 0.1 ** 2}}},
                "ts": pd.DataFrame({"time": t, "runout": grown})}
    runs = {"g010_a2": run(2.2), "g010_a2_s1": run(2.1, seed=1),
            "g010_a2_eta1": run(1.4, 1.0), "g010_a2_eta1_s1": run(1.2, 1.0, 1),
            "g010_a2_eta01": run(2.0, 0.1), "g010_a2_eta01_s1": run(1.8, 0.1, 1),
            "g050_a2": run(0.0, gamma_s=0.05), "g050_a2_s1": run(0.0, seed=1, gamma_s=0.05)}
    study._ensemble(str(tmp_path), "collapse", runs, "final_runout", "runout (-)", "t",
                    ids=["g010_a2", "g010_a2_eta01", "g010_a2_eta1"], x="eta", stem="collapse_viscosity")
    df = pd.read_csv(tmp_path / "collapse_viscosity.csv")
    assert list(df.eta) == [Liquid().eta, 0.1, 1.0] and set(df.gamma_s) == {0.01}
    assert list(df.rows) == ["g010_a2 g010_a2_s1", "g010_a2_eta01 g010_a2_eta01_s1",
                             "g010_a2_eta1 g010_a2_eta1_s1"]
    assert abs(df.final_runout_mean[2] - 1.3) < 1e-12
    # the 1 Pa s runout moved 5 % of its end value within the last sqrt(H0/g) at its cap
    assert abs(df.max_runout_drift_at_cap[2] - 0.05) < 1e-12 and list(df.max_runout_drift_at_cap[:2]) == [0, 0]
    assert (tmp_path / "collapse_viscosity.png").exists() and not (tmp_path / "collapse_ensemble.csv").exists()


def test_no_runout_exponent_from_the_seeds_of_one_aspect_ratio():
    """Three packings at a = 3 scatter in measured a (2.94-2.97): no slope through them."""
    from wetlib.drivers.study import exponent_fit
    one_aim = [(3.0, 2.955, 4.34), (3.0, 2.949, 4.50), (3.0, 2.962, 4.43)]
    assert exponent_fit(one_aim) is None
    assert exponent_fit(one_aim[:1] + [(5.0, 4.97, 6.1)]) is None        # two points
    f = exponent_fit(one_aim + [(5.0, 4.97, 6.1), (8.0, 7.95, 8.4)])
    assert f is not None and f["n"] == 5 and 0.3 < f["b"] < 1.0


def test_a_wet_packing_loads_no_wetlib_module_outside_its_declared_sources(tmp_path):
    """The packing cache key covers declared sources (packing.PACKING_SOURCES): a packing built
    in a fresh interpreter, its cache elsewhere, may load no other wetlib module."""
    import json
    import subprocess
    import sys
    from wetlib.scenes import packing
    code = ("import sys, json; from wetlib import scenes; from wetlib.physics.params import Liquid, Params;"
            "scenes.compression(Params(liquid=Liquid(gamma_s=0.072)), n=20);"
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith('wetlib'))))")
    env = dict(__import__("os").environ, WETLIB_CACHE=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-c", code], cwd=packing.WETLIB_DIR + "/..", env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    loaded = json.loads(r.stdout.strip().splitlines()[-1])
    declared = set(packing.packing_sources())
    for mod in loaded:
        parts = mod.split(".")[1:]
        path = "/".join(parts) + ".py" if parts else "__init__.py"
        pkg = "/".join(parts) + "/__init__.py"
        assert path in declared or pkg in declared, mod


def test_a_run_that_ended_early_is_held_at_rest_in_the_seed_bands():
    """A column that stood stops at rest while its twin fails later: the band's mean over the
    packings holds the stopped run's last value to the end (not the failing run alone)."""
    import numpy as np
    stood, failed = np.array([0.0, 1e-3, 1e-6]), np.array([0.0, 1e-3, 0.02, 0.03, 0.01])
    y = study.held([stood, failed])
    assert y.shape == (2, 5) and np.array_equal(y[0], [0.0, 1e-3, 1e-6, 1e-6, 1e-6])
    assert np.array_equal(y[1], failed)
    assert abs(y.mean(axis=0)[3] - (0.03 + 1e-6) / 2) < 1e-15


def test_run_of_a_done_row_runs_nothing_without_again(capsys):
    """A repeated `study run NAME ID` of a done row would spend its hours again (a study row
    runs for up to two hours) and rewrite its files: it says the row is done and leaves it."""
    rows = study.read_rows("compression", True)
    rid = next(r for r in rows
               if study.run_state(os.path.join(study.out_dir("compression", True), r), rows[r],
                                  study.DEFAULT_BACKEND)[0] == "done")
    summary = os.path.join(study.out_dir("compression", True), rid, "summary.json")
    before = os.stat(summary).st_mtime_ns
    assert study.main(["run", "compression", rid, "--quick"]) == 0
    assert "is done" in capsys.readouterr().err
    assert os.stat(summary).st_mtime_ns == before
