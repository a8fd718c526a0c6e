"""Packings and the three scenes on both backends (smoke sizes), run outputs, CLI errors."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from wetlib.engines import backends
from wetlib.scenes import packing
from wetlib import scenes
from wetlib.physics.params import Liquid, Numerics, Params
from wetlib.run.runner import run_scene
from wetlib.physics.timestep import UnsafeTimeStep
from wetlib.engines.yade_env import yade_available

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BACKENDS = backends.available()
WET = Params(liquid=Liquid(gamma_s=0.072))
DRY = Params(liquid=Liquid(gamma_s=0.0, eta=0.0))


def test_aggregate_packing_dense_and_reproducible():
    spec = packing.AggregateSpec(n=40, seed=3)
    a = packing.aggregate(spec)            # built once, then cached
    b = packing._build_aggregate(spec)     # built again from the seed
    assert np.array_equal(a["pos"], b["pos"]) and np.array_equal(a["radii"], b["radii"])
    # a 40-grain cluster has a large surface layer: its hull fraction is below the bulk 0.55-0.6
    assert 0.45 < float(a["solid_fraction"]) < 0.66
    assert float(a["coordination"]) > 3.0          # in contact: wetting finds the network
    d = 2 * a["radii"]
    assert d.min() >= 0.8e-3 and d.max() <= 1.2e-3


@pytest.mark.parametrize("backend", BACKENDS)
def test_compression_run_directory_is_complete(backend, tmp_path):
    spec = scenes.compression(WET, n=40, wall_speed=0.2, strain=0.05, output_dt=2e-5)
    out = tmp_path / "run"
    s = run_scene(spec, backend, str(out), progress=False)
    assert sorted(os.listdir(out)) == ["params.json", "snapshots.npz", "summary.json",
                                       "timeseries.csv.gz", "vtk"]
    from wetlib.run.vtk import read_grains
    vtks = sorted(n for n in os.listdir(out / "vtk") if n.startswith("grains_"))
    assert len(vtks) >= 6 and "run.pvd" in os.listdir(out / "vtk")
    pos, radii = read_grains(str(out / "vtk" / vtks[0]))
    assert np.array_equal(pos, spec.pos) and np.array_equal(radii, spec.radii)
    meta = json.load(open(out / "params.json"))
    der = meta["derived"]
    for key in ("d_rupt", "lambda_equal_mean_pair", "V_b", "critical_dt", "delta0"):
        assert key in der
    assert der["critical_dt"]["limiting_term"] in ("normal", "tangential", "lubrication")
    assert meta["backend"] == backend and meta["git_commit"] and "numpy" in meta["versions"]
    ts = pd.read_csv(out / "timeseries.csv.gz")
    for col in ("time", "sigma_zz", "sigma_zz_contact", "sigma_zz_capillary", "sigma_zz_viscous",
                "F_top_z", "n_bridges", "n_contacts", "E_cx", "E_cz"):
        assert col in ts
    assert ts["n_bridges"].iloc[0] > 0
    # the plates push: the top wall feels a downward... i.e. the grains push it up
    assert ts["F_top_z"].iloc[1:].max() > 0
    # whole output intervals of 250 steps covering the duration
    assert s["n_steps"] == math.ceil(spec.duration / 8e-8 / 250) * 250


@pytest.mark.parametrize("backend", BACKENDS)
def test_impact_stress_zero_before_touchdown_then_loaded(backend, tmp_path):
    spec = scenes.impact(WET, n=40, speed=1.0, output_dt=1e-5)
    spec.duration = spec.info["time_to_impact"] + 4e-4
    run_scene(spec, backend, str(tmp_path / "imp"), progress=False)
    ts = pd.read_csv(tmp_path / "imp" / "timeseries.csv.gz")
    before = ts[ts["time"] < 0.8 * spec.info["time_to_impact"]]
    after = ts[ts["time"] > spec.info["time_to_impact"]]
    peak = after["sigma_zz"].abs().max()
    assert peak > 0
    # in free fall the contact push and the capillary pull balance: total ~ 0 beside the impact
    assert before["sigma_zz"].abs().max() < 0.05 * peak
    assert before["F_ground_z"].abs().max() == 0.0 and after["F_ground_z"].abs().max() > 0
    assert ts["n_clusters"].iloc[0] == 1 and ts["n_singles"].iloc[0] == 0


def test_dry_aggregate_stops_bouncing_on_plane(tmp_path):
    p = Params(liquid=Liquid(gamma_s=0.0, eta=0.0), numerics=Numerics(dt=1.5e-7))
    # a cohesionless heap collapses on the time scale sqrt(D/g) ~ 20 ms
    spec = scenes.impact(p, n=20, speed=0.5, output_dt=5e-4)
    spec.duration = spec.info["time_to_impact"] + 20e-3
    run_scene(spec, "reference", str(tmp_path / "rest"), progress=False)
    ts = pd.read_csv(tmp_path / "rest" / "timeseries.csv.gz")
    # vertical motion dies out and the heap ends below where it started. Grains that roll
    # away keep their horizontal speed: with no rolling resistance (SPEC section 2) nothing
    # dissipates pure rolling on a plane, so "all at rest" is not what this model predicts
    # restitution e ~ 0.4 removes 1 - e^2 ~ 84 % of the vertical energy per bounce: two
    # bounces' worth is a factor ~40; we ask for 30 (measured: ~100 after 20 ms)
    assert ts["E_cz"].iloc[-1] < ts["E_cz"].max() / 30
    assert ts["E_p"].iloc[-1] < 0.8 * ts["E_p"].iloc[0]
    assert ts["E_k"].iloc[-1] < 0.5 * ts["E_k"].max()
    # budget of the reference engine closes
    assert ts["energy_budget_error"].max() < 0.01


@pytest.mark.parametrize("backend", BACKENDS)
def test_column_collapse_smoke(backend, tmp_path):
    p = Params(liquid=Liquid(gamma_s=0.0, eta=0.0), numerics=Numerics(dt=1.5e-7))
    spec = scenes.column(p, n=120, aspect=2.0, duration=0.02, output_dt=1e-3)
    assert [w.name for w in spec.walls] == ["back"]         # front wall removed at release
    run_scene(spec, backend, str(tmp_path / "col"), progress=False)
    ts = pd.read_csv(tmp_path / "col" / "timeseries.csv.gz")
    # the released dry column falls and spreads: E_cz rises first, the front moves out
    assert ts["E_cz"].max() > 0 and ts["E_cx"].max() > 0
    assert ts["front"].iloc[-1] > ts["front"].iloc[0]
    assert ts["height"].iloc[-1] < ts["height"].iloc[0]
    assert ts["E_p"].iloc[-1] < ts["E_p"].iloc[0]


def test_unsafe_dt_refused_before_any_file(tmp_path):
    p = Params(liquid=Liquid(eta=10.0), numerics=Numerics(dt=8e-8))
    with pytest.raises(UnsafeTimeStep):       # refused by the scene, before its packing
        spec = scenes.compression(p, n=40, strain=0.05)
        run_scene(spec, "reference", str(tmp_path / "bad"), progress=False)
    assert not os.listdir(tmp_path)


def test_failed_run_keeps_previous_result(tmp_path):
    spec = scenes.compression(WET, n=40, wall_speed=0.2, strain=0.02, output_dt=2e-5)
    out = tmp_path / "run"
    run_scene(spec, "reference", str(out), progress=False)
    before = (out / "timeseries.csv.gz").read_bytes()

    class Boom(Exception):
        pass

    import wetlib.run.runner as runner
    orig = runner.frame_measures
    calls = {"n": 0}

    def failing(*a, **k):
        calls["n"] += 1
        if calls["n"] > 3:
            raise Boom()
        return orig(*a, **k)

    runner.frame_measures = failing
    try:
        with pytest.raises(Boom):
            run_scene(spec, "reference", str(out), progress=False)
    finally:
        runner.frame_measures = orig
    assert (out / "timeseries.csv.gz").read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["run"]        # no temporary left behind


def test_cli_bad_parameter_is_one_line_error(tmp_path):
    out = tmp_path / "x"
    r = subprocess.run([sys.executable, "-m", "wetlib", "run", "impact", "--theta", "3",
                        "--out", str(out)], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2
    err = [l for l in r.stderr.splitlines() if l.strip() and not l.startswith("Using python")]
    assert err == ["error: theta = 3.0 is outside the allowed range [0, 1.5708)"]
    assert not out.exists()


@pytest.mark.skipif(not yade_available(), reason="YADE not installed")
def test_yade_scene_builds_only_what_it_needs():
    from wetlib.engines.yade_backend import O, YadeBackend
    dry = scenes.impact(DRY, n=40)
    YadeBackend(dry)
    names = [type(e).__name__ for e in O.engines]
    assert "PyRunner" not in names                    # a dry run carries no liquid code
    assert sum(1 for b in O.bodies if type(b.shape).__name__ == "Wall") == 1   # one plane
    wet = scenes.compression(WET, n=40)
    YadeBackend(wet)
    names = [type(e).__name__ for e in O.engines]
    assert names.count("PyRunner") == 1
    assert names.index("PyRunner") == names.index("InteractionLoop") + 1
    assert names[-1] == "NewtonIntegrator"
    assert tuple(O.engines[-1].gravity) == (0.0, 0.0, 0.0)     # compression: no gravity


def test_unsafe_override_blowup_is_reported_not_written(tmp_path):
    # 60 x the critical step with the expert override: the run must stop with a clear error
    from wetlib.engines.reference import BlowUp
    p = Params(liquid=Liquid(gamma_s=0.072), numerics=Numerics(dt=2e-5, allow_unsafe_dt=True))
    spec = scenes.compression(p, n=40, wall_speed=0.2, strain=0.3, output_dt=2e-4)
    with pytest.raises(BlowUp, match=r"at step \d+ .*critical step of the '\w+' term.*reduce dt"):
        run_scene(spec, "reference", str(tmp_path / "boom"), progress=False)
    assert not os.listdir(tmp_path)


@pytest.mark.skipif("yade" not in BACKENDS, reason="YADE not installed")
def test_yade_periodic_cell_holds_a_tall_column():
    # YADE's collider refuses a body larger than half the cell; the back wall's boxes are
    # twice the column's height, so a tall column (a = 4 at study size is ~45 mm) needs a cell
    # sized from them. One grain 30 mm up: the old cell (4 x span + 5 cm) failed here.
    from wetlib.run.runner import make_backend
    from wetlib.scenes import SceneSpec, WallSpec
    spec = SceneSpec("column", np.array([[1e-3, 2.5e-3, 0.03], [1e-3, 2.5e-3, 5e-4]]),
                     np.array([5e-4, 5e-4]), DRY, duration=1e-6, output_dt=1e-7,
                     walls=[WallSpec((0, 0, 0), (1, 0, 0), name="back")], gravity=(0, 0, -9.81),
                     period_y=5e-3, stress_volume="none")
    be = make_backend(spec, "yade")
    be.advance(3)
    fr = be.frame()
    pos, vel = fr.pos, fr.vel
    assert np.allclose(vel[:, 2], -9.81 * 3 * DRY.numerics.dt)   # both in free fall
    be.close()


@pytest.mark.skipif("yade" not in BACKENDS, reason="YADE not installed")
def test_yade_liquid_engine_failure_stops_the_run():
    # YADE's PyRunner prints an exception and goes on without the forces; ours must stop the
    # run and raise, naming the step, instead of yielding a silently force-free run
    from wetlib.run.runner import make_backend
    from wetlib.scenes import SceneSpec
    p = Params(liquid=Liquid(gamma_s=0.072, V_b=1e-12))
    spec = SceneSpec("pair", np.array([[0.0, 0, 0], [1e-3, 0, 0]]), np.array([5e-4, 5e-4]), p,
                     duration=1e-6, output_dt=1e-7)
    be = make_backend(spec, "yade")
    be.advance(2)

    def boom():
        raise ValueError("injected failure")
    be.liquid._forces = boom
    with pytest.raises(RuntimeError, match="liquid-bridge engine failed at step .*injected failure"):
        be.advance(5)
    be.close()


def test_off_bed_count_separates_grains_on_the_bed_from_fallen_ones():
    """n_off_bed: a grain resting on the rough bed has its centre above z = 0, one that
    rolled off the bed's end falls below it (the geometry of packing.rough_bed)."""
    from wetlib.scenes.measures import column_shape
    spec = packing.ColumnSpec()
    d_bed = 0.5 * (spec.d_min + spec.d_max)             # the bed takes the grains' mean d
    bed, bed_r = packing.rough_bed(5 * d_bed, 2 * d_bed, d_bed)
    # the smallest grain sits lowest: in a square hollow, touching its four bed spheres
    R = 0.5 * spec.d_min
    z_rest = -0.5 * d_bed + math.sqrt((R + 0.5 * d_bed) ** 2 - 2 * (0.5 * d_bed) ** 2)
    hollow = bed[0] + [0.5 * d_bed, 0.5 * d_bed, 0.0]
    # the contact distance to every bed sphere is at least R + R_bed (no overlap): a true rest
    on_bed = np.array([hollow[0], hollow[1], z_rest])
    assert np.min(np.linalg.norm(bed - on_bed, axis=1) - bed_r) >= R * (1 - 1e-12)
    fallen = np.array([10 * d_bed, hollow[1], -2 * R])
    pos = np.vstack([on_bed, fallen, bed])
    radii = np.concatenate([[R, R], bed_r])
    fixed = np.concatenate([[False, False], np.ones(len(bed_r), bool)])
    assert z_rest > 0
    assert column_shape(pos, radii, fixed, L0=d_bed)["n_off_bed"] == 1
