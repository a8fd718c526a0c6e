"""The paper's three scenes as data: what bodies, walls and loads each one has.

A scene is a `SceneSpec`, built by one short function per scene from a packing
and the parameters; both backends run a SceneSpec. A scene holds only what
its parameters need: a dry scene has no liquid, compression no gravity by
default, impact one plane, the column after release only its back wall and bed.
"""
from __future__ import annotations

import math

import numpy as np

from . import measures, packing
from ..physics.params import ParameterError, Params
from ..physics.scene import SceneSpec, WallSpec  # noqa: F401  (a scene is this data)
from ..physics.timestep import check_timestep, critical_timesteps


def _positive(name, value):
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and value > 0
                                       and math.isfinite(value)):
        raise ParameterError(f"{name} = {value!r} is outside the allowed range (0, inf)")


def _finite(name, value, low=0.0):
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)
                                       and value >= low):
        raise ParameterError(f"{name} = {value!r} is outside the allowed range [{low:g}, inf)")


def _common(n, seed, output_dt, n_min=2):
    """The arguments every scene takes, checked before any packing is built."""
    if isinstance(n, bool) or not isinstance(n, int) or n < n_min:
        raise ParameterError(f"n = {n!r} is outside the allowed range [{n_min}, inf)")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2 ** 32:
        raise ParameterError(f"seed = {seed!r} is outside the allowed range [0, 2^32)")
    _positive("output_dt", output_dt)


def precheck_timestep(params: Params, d_min, d_max):
    """The dt check before any packing is built (minutes at study size): the smallest grain
    the packing can draw sets the masses, the expected mean diameter delta_0. The engine
    checks again on the real packing, whose mean diameter differs by about 1 %."""
    num = params.numerics
    if num.allow_unsafe_dt:
        return
    delta0 = params.liquid.delta0_rel * 0.5 * (d_min + d_max)
    rep = critical_timesteps([0.5 * d_min, 0.5 * d_min], params.material, params.liquid, num,
                             delta0, has_walls=True, liquid_hold=int(num.bridge_every))
    check_timestep(rep)


def aggregate_packing(n, seed, params: Params):
    """The dense aggregate, released from its hold and relaxed (wet: under its capillary
    forces) so that a scene starts at rest and without prestress (cached)."""
    pk = packing.aggregate(packing.AggregateSpec(n=n, seed=seed, rho=params.material.rho,
                                                 kn=params.material.kn))
    return packing.relaxed(pk, params)


def compression(params: Params, n=150, seed=0, wall_speed=0.05, strain=0.3, gravity=0.0,
                ramp=0.05, output_dt=2e-5):
    """Diametrical compression (paper 3.1.1): bottom plate fixed, top plate moving down.

    The top plate accelerates uniformly to wall_speed over a fraction `ramp` of the run: a
    plate started at full speed hits the first grain like a hammer (force v sqrt(k m), some
    500 times the capillary force at 0.1 m/s), a spike that has nothing to do with strength.
    """
    _common(n, seed, output_dt)
    _positive("wall_speed", wall_speed)
    _finite("gravity", gravity)
    if not 0 < strain < 0.9:
        raise ParameterError(f"strain = {strain!r} is outside the allowed range (0, 0.9)")
    if not 0 <= ramp < 1:
        raise ParameterError(f"ramp = {ramp!r} is outside the allowed range [0, 1)")
    precheck_timestep(params, packing.AggregateSpec.d_min, packing.AggregateSpec.d_max)
    pk = aggregate_packing(n, seed, params)
    pos, radii = pk["pos"], pk["radii"]
    z_lo = float(np.min(pos[:, 2] - radii))
    z_hi = float(np.max(pos[:, 2] + radii))
    D = z_hi - z_lo
    # plates start touching the lowest and highest grain surfaces
    walls = [WallSpec((0, 0, z_lo), (0, 0, 1), name="bottom"),
             WallSpec((0, 0, z_hi), (0, 0, -1), (0, 0, -wall_speed), name="top")]
    info = _aggregate_info(pk, params, D)
    info["strain_rate"] = wall_speed / D
    # inertial number I = eps_dot d sqrt(rho / sigma), sigma the Rumpf strength scale
    sig = info["rumpf_stress"]
    info["inertial_number"] = (wall_speed / D * 2 * float(radii.mean())
                               * math.sqrt(params.material.rho / sig)) if sig > 0 else math.inf
    t_full = strain * D / wall_speed
    t_ramp = ramp * t_full
    return SceneSpec("compression", pos, radii, params, duration=t_full + 0.5 * t_ramp,
                     output_dt=output_dt, walls=walls, gravity=(0, 0, -gravity), z_ref=z_lo,
                     focus_time=0.1 * t_full + t_ramp, wall_ramp_time=t_ramp, info=info,
                     row_measures=(_compression_row,))


SETTLE_WINDOW = 1.0     # an impact stops once its fragments are unchanged over this many D / v
SETTLE_LONGEST = 8.0    # and runs at most this many D / v after the fall
SETTLE_TOLERANCE = 0.01  # "unchanged": within this share of the grains (and 2 grains)


def impact(params: Params, n=150, seed=0, speed=1.0, duration=None, output_dt=1e-5):
    """Vertical impact (paper 3.1.2): lowest point at half the radius above a rigid plane.

    Without a duration the run lasts until the fragment counts (measures.fragments) have
    stayed within SETTLE_TOLERANCE of the grains over SETTLE_WINDOW D / v, checked from the
    fall plus 2 D / v on (the fixed duration of the rows before this rule), and at most the
    fall plus SETTLE_LONGEST D / v; `fragments_settled` in the summary says which ended it."""
    _common(n, seed, output_dt)
    _positive("speed", speed)
    if duration is not None:
        _positive("duration", duration)
    precheck_timestep(params, packing.AggregateSpec.d_min, packing.AggregateSpec.d_max)
    pk = aggregate_packing(n, seed, params)
    pos, radii = pk["pos"].copy(), pk["radii"]
    z_lo = float(np.min(pos[:, 2] - radii))
    D = float(np.max(pos[:, 2] + radii)) - z_lo
    pos[:, 2] += 0.25 * D - z_lo            # lowest point at R_agg / 2 above z = 0
    vel = np.zeros_like(pos)
    vel[:, 2] = -speed
    t_hit = (math.sqrt(speed ** 2 + 2 * 9.81 * 0.25 * D) - speed) / 9.81
    settled = None
    if duration is None:
        # the squash takes about D / v; the fragments are counted once they stop changing
        duration = t_hit + SETTLE_LONGEST * D / speed
        settled = _fragments_settled(t_hit + SETTLE_WINDOW * D / speed, SETTLE_WINDOW * D / speed, n)
    info = _aggregate_info(pk, params, D)
    info.update(time_to_impact=t_hit, settle_window=SETTLE_WINDOW * D / speed)
    return SceneSpec("impact", pos, radii, params, duration=duration, output_dt=output_dt,
                     summarize=_impact_summary, at_rest=settled,
                     vel=vel, walls=[WallSpec((0, 0, 0), (0, 0, 1), name="ground")],
                     gravity=(0, 0, -9.81), z_ref=0.0, focus_time=t_hit + 0.04 * D / speed,
                     info=info, row_measures=(_impact_row,), interval_stress=True)


PREPARATIONS = ("settled", "wetted_at_release")
REST_WINDOW = 0.5       # at rest over this many sqrt(H0 / g) before a run stops early
REST_EARLIEST = 1.0     # and never before this many: at release every column is at rest
REST_THRESHOLD = 1e-5   # at rest: E_k of the grains on the bed below this many E_p0


def column(params: Params, n=600, seed=0, aspect=2.0, width_y=5e-3, duration=None,
           output_dt=2e-4, duration_factor=12.0, preparation="settled", rest_threshold=REST_THRESHOLD):
    """Column collapse (paper 3.2): release of a column on a rough bed, periodic along y.

    preparation "settled": a wet column is wetted in its box and settles with both walls in
    place until at rest (packing.wet_settled), then the front wall is removed; the paper's
    prepared state. "wetted_at_release": the dry deposit wetted at release (the MODEL_VERSION
    2 rows before the prepared state; at 200 grains it starts with 172 bridges, against the
    settled column's 410).
    Without a duration the run lasts until the deposit is at rest, E_k / E_p0 below
    rest_threshold over REST_WINDOW sqrt(H0/g) (E_k of the grains on the bed: one fallen
    off its end falls for ever), and at most duration_factor x sqrt(H0 / g); 4 covers the
    collapse and most of the spreading (Lube et al. 2005). rest_threshold = 0 runs the whole
    duration."""
    _common(n, seed, output_dt, n_min=10)
    _positive("aspect", aspect)
    _positive("width_y", width_y)
    if duration is None:
        _positive("duration_factor", duration_factor)
    else:
        _positive("duration", duration)
    if preparation not in PREPARATIONS:
        raise ParameterError(f"preparation = {preparation!r}: allowed values are {', '.join(PREPARATIONS)}")
    _finite("rest_threshold", rest_threshold)
    col = packing.ColumnSpec(n=n, seed=seed, aspect=aspect, width_y=width_y,
                             rho=params.material.rho, kn=params.material.kn)
    precheck_timestep(params, col.d_min, col.d_max)
    pk = packing.column(col)
    prepared = {}
    if preparation == "settled" and not params.liquid.is_dry:
        pk = packing.wet_settled(pk, params)
        prepared = {k: float(v) for k, v in pk.items() if k.startswith("prepared_")}
    H0, L0 = float(pk["H0"]), float(pk["L0"])
    T = math.sqrt(H0 / 9.81)
    at_rest = None
    if duration is None:
        duration = duration_factor * T
        if rest_threshold > 0:
            at_rest = _column_at_rest(rest_threshold, REST_EARLIEST * T, REST_WINDOW * T)
    # the bed must cover the runout: extend it well beyond the column (dry runout ~ 1.2 a L0
    # to a^(2/3) L0, longer when the material is wet-lubricated but not cohesive)
    bed_len = L0 * (1.0 + 3.0 * max(1.0, aspect))
    d_bed = 2 * float(np.mean(pk["bed_radii"]))
    bed_pos, bed_r = packing.rough_bed(bed_len, width_y, d_bed)
    pos = np.vstack([pk["pos"], bed_pos])
    radii = np.concatenate([pk["radii"], bed_r])
    fixed = np.concatenate([np.zeros(len(pk["radii"]), bool), np.ones(len(bed_r), bool)])
    info = {"L0": L0, "H0": H0, "aspect_ratio": H0 / L0, "width_y": width_y,
            "bed_length": bed_len, "solid_fraction": float(pk["solid_fraction"]),
            "n_bed": int(len(bed_r)),
            "preparation": "dry deposit" if params.liquid.is_dry else preparation, **prepared}
    # no front wall: the column is released at t = 0
    return SceneSpec("column", pos, radii, params, duration=duration, output_dt=output_dt,
                     fixed=fixed, walls=[WallSpec((0, 0, 0), (1, 0, 0), name="back")],
                     gravity=(0, 0, -9.81), period_y=width_y, z_ref=0.0,
                     stress_volume="none", info=info, row_measures=(_column_row,),
                     summarize=_column_summary, at_rest=at_rest)


def _column_at_rest(threshold, earliest, window):
    """(spec, rows) -> True once the deposit's E_k / E_p0 has stayed below threshold over
    the last `window` seconds, after `earliest`."""
    return _held_over(earliest, window, lambda rows, r: r["E_k_deposit"] < threshold * rows[0]["E_p"])


FRAGMENT_COUNTS = ("n_clusters", "n_singles", "largest_fragment_grains")


def _fragments_settled(earliest, window, n_grains):
    """(spec, rows) -> True once no fragment count has moved by more than SETTLE_TOLERANCE
    from its latest value over the last `window` seconds, after `earliest`. Exactly
    unchanged would never hold for a dry aggregate: its flying singles collide now and then,
    a 2-grain cluster for a contact's duration (two singles fewer, one cluster more)."""
    tol = max(2, SETTLE_TOLERANCE * n_grains)

    def near(rows, r):
        return all(abs(r[k] - rows[-1][k]) <= tol for k in FRAGMENT_COUNTS)
    return _held_over(earliest, window, near)


def _held_over(earliest, window, holds):
    """A stop rule: (spec, rows) -> True once holds(rows, row) is true of every output row of
    the last `window` seconds, and that window began after `earliest`."""
    def stop(spec, rows):
        t = rows[-1]["time"]
        if t < earliest + window:
            return False
        for r in reversed(rows):
            if not holds(rows, r):
                return False
            if r["time"] <= t - window:
                return True
        return False
    return stop


def _column_row(spec, fr):
    out = measures.column_shape(fr.pos, fr.radii, fr.fixed, spec.info["L0"])
    out["E_k_deposit"] = measures.deposit_kinetic(fr.pos, fr.vel, fr.radii, fr.fixed,
                                                  spec.params.material.rho)
    return out


def _column_summary(spec, rows):
    Ep0 = rows[0]["E_p"]
    return {"E_p0": Ep0,
            "peak_E_cx_over_Ep0": float(max(r["E_cx"] for r in rows) / Ep0),
            "peak_E_cz_over_Ep0": float(max(r["E_cz"] for r in rows) / Ep0),
            "final_height_over_H0": rows[-1]["height"] / spec.info["H0"],
            # has the deposit come to rest? (runouts are final only when this is small)
            "final_E_k_over_Ep0": rows[-1]["E_k"] / Ep0,
            "final_E_k_deposit_over_Ep0": rows[-1]["E_k_deposit"] / Ep0,
            "stopped_at_rest": bool(spec.at_rest is not None and spec.at_rest(spec, rows)),
            # the front's definition: the runout read at three percentiles of x + R
            **{f"final_runout_{q}": rows[-1][f"runout_{q}"] for q in measures.FRONT_PERCENTILES},
            **{k: v for k, v in spec.info.items() if k.startswith("prepared_")}}


def _compression_row(spec, fr):
    """The plate's nominal strain: its displacement over the aggregate's diameter D0. The
    plate moves at the ramp's piecewise-constant speed, one value an output interval (the
    runner's), so the displacement is that sum, exactly as the engines moved it."""
    interval = max(1, round(spec.output_dt / spec.params.numerics.dt)) * spec.params.numerics.dt
    rows = int(round(fr.time / interval))
    speed = -spec.walls[1].velocity[2]
    if spec.wall_ramp_time > 0:
        mid = (np.arange(1, rows + 1) - 0.5) * interval
        factor = np.minimum(1.0, mid / spec.wall_ramp_time).sum()
    else:
        factor = rows
    return {"strain": float(factor * speed * interval / spec.info["diameter"])}


def _impact_summary(spec, rows):
    """The impact stress measured causally (touchdown, its spike apart, the hump after it),
    from the interval means where the rows have them (else the snapshots), and whether the
    fragments had settled when the run ended."""
    columns = {k: [r.get(k, np.nan) for r in rows] for k in rows[-1]}
    sigma, touching, sampling = measures.impact_series(columns)
    out = measures.impact_stress(columns["time"], sigma, touching)
    out["impact_stress_sampling"] = sampling
    # the snapshots' numbers beside (the same where the rows hold snapshots only), to show
    # what sampling one step a row did
    snap = (dict(out) if sampling == "snapshot" else
            measures.impact_stress(columns["time"], *measures.impact_series(columns, "snapshot")[:2]))
    out.update({f"{k}_snapshot": v for k, v in snap.items() if "sigma" in k})
    if spec is not None and all(k in rows[-1] for k in FRAGMENT_COUNTS):
        out["fragments_settled"] = bool(spec.at_rest is not None and spec.at_rest(spec, rows))
        # the fragments read over the last window (median), not at the last row alone, which
        # may fall on a passing collision of two singles
        window = spec.info.get("settle_window", 0.0)
        last = [r for r in rows if r["time"] >= rows[-1]["time"] - window]
        for k in ("n_clusters", "n_singles", "largest_fragment"):
            out[f"settled_{k}"] = float(np.median([r[k] for r in last]))
        out["settled_window"] = window
    return out


# summary measures a scene computes from its time series alone: `python3 -m
# wetlib.drivers.study restamp NAME` adds them to committed rows without running them again
FROM_SERIES = {"impact": _impact_summary}


def _impact_row(spec, fr):
    return measures.fragments(fr.pos, fr.radii, fr.fixed, fr.bridge_pairs)


def _aggregate_info(pk, params: Params, D):
    """Solid fraction, coordination and Rumpf's strength estimate of the aggregate."""
    phi = float(pk["solid_fraction"])
    Z = float(pk["coordination"])
    d = 2 * float(np.mean(pk["radii"]))
    F_max = params.liquid.xi * d / 2
    return {"diameter": D, "solid_fraction": phi, "coordination": Z,
            "rumpf_stress": phi * Z * F_max / (math.pi * d ** 2), "n_primary": int(len(pk["radii"]))}


def _recording_arguments(scene):
    """The scene function, recording its arguments (defaults filled in) on the spec, so that
    every run's params.json says what it was built from."""
    import functools
    import inspect
    sig = inspect.signature(scene)

    @functools.wraps(scene)
    def build(params, *args, **kw):
        bound = sig.bind(params, *args, **kw)
        bound.apply_defaults()
        spec = scene(params, *args, **kw)
        spec.arguments = {k: v for k, v in bound.arguments.items() if k != "params"}
        return spec
    return build


compression, impact, column = map(_recording_arguments, (compression, impact, column))
SCENES = {"compression": compression, "impact": impact, "column": column}
