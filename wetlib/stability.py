"""`make stability`: predicted against observed stability limits on stiff and extreme cases.

For each case: the critical-step terms of SPEC section 5 and the limiting one, the message the
dt check gives at Table 1's dt, and the dt at which a two-body test actually goes unstable,
found by bisection on both backends (with the expert override): a head-on collision of two
grains, or, for the lubrication cases, a bridged pair approaching through the lubrication
film. "Unstable" means the kinetic energy grows past 10 x its initial value (the capillary pull can
add a few per cent; a numerical instability grows exponentially, far past that) or the state
is no longer finite.
"""
from __future__ import annotations

import json
import math
import os

import numpy as np

from .params import Liquid, Material, Numerics, Params
from .scenes import SceneSpec, WallSpec
from .timestep import UnsafeTimeStep, check_timestep, critical_timesteps

R0 = 5e-4

# name, material overrides, liquid overrides, radius, approach speed, what dominates
CASES = [
    ("table1_dry", {}, {"gamma_s": 0.0, "eta": 0.0}, R0, 0.1, "collision"),
    ("kn_x100", {"kn": 1e8, "kt": 8e7}, {"gamma_s": 0.0, "eta": 0.0}, R0, 0.1, "collision"),
    ("kn_x1e4", {"kn": 1e10, "kt": 8e9}, {"gamma_s": 0.0, "eta": 0.0}, R0, 0.1, "collision"),
    ("d_over_10", {}, {"gamma_s": 0.0, "eta": 0.0}, R0 / 10, 0.1, "collision"),
    ("water", {}, {"gamma_s": 0.072, "eta": 1e-3}, R0, 0.1, "collision"),
    ("gamma_s_x10", {}, {"gamma_s": 0.72, "eta": 1e-3}, R0, 0.1, "collision"),
    ("speed_10", {}, {"gamma_s": 0.072, "eta": 1e-3}, R0, 10.0, "collision"),
    ("eta_1", {}, {"gamma_s": 0.0, "eta": 1.0}, R0, 0.1, "lubrication"),
    ("eta_10", {}, {"gamma_s": 0.0, "eta": 10.0}, R0, 0.1, "lubrication"),
    ("delta0_1e-6d", {}, {"gamma_s": 0.0, "eta": 1e-3, "delta0_rel": 1e-6}, R0, 0.1, "lubrication"),
    # a persistent contact (a grain resting on a wall, perturbed): the linear stability limit
    ("table1_resting", {}, {"gamma_s": 0.0, "eta": 0.0}, R0, 1e-3, "resting"),
    ("kn_x100_resting", {"kn": 1e8, "kt": 8e7}, {"gamma_s": 0.0, "eta": 0.0}, R0, 1e-3, "resting"),
    ("kn_x1e4_resting", {"kn": 1e10, "kt": 8e9}, {"gamma_s": 0.0, "eta": 0.0}, R0, 1e-3, "resting"),
    ("d_over_10_resting", {}, {"gamma_s": 0.0, "eta": 0.0}, R0 / 10, 1e-3, "resting"),
]


def case_params(mat, liq, dt):
    return Params(Material(**mat), Liquid(V_b=1e-12, **liq), Numerics(dt=dt, allow_unsafe_dt=True))


def two_body(params, R, v, test):
    """Two equal grains touching at t = 0, approaching at v and sliding past each other at v
    (so that the tangential spring works too); a wet pair is bridged (it is wetted in
    contact), so that the lubrication film acts through the whole collision."""
    if test == "resting":
        # one grain at its equilibrium overlap on a wall under gravity, kicked at v (normal)
        # and v/10 (tangential, sticking)
        m = params.material.rho * 4 / 3 * math.pi * R ** 3
        pos = np.array([[0.0, 0, R - m * 9.81 / params.material.kn]])
        vel = np.array([[0.1 * v, 0, v]])
        return SceneSpec("rest", pos, np.array([R]), params, duration=0.0, output_dt=1.0, vel=vel,
                         walls=[WallSpec((0, 0, 0), (0, 0, 1))], gravity=(0, 0, -9.81))
    pos = np.array([[0.0, 0, 0], [2 * R, 0, 0]])
    vel = np.array([[v / 2, v / 2, 0], [-v / 2, -v / 2, 0]])
    return SceneSpec("pair", pos, np.array([R, R]), params, duration=0.0, output_dt=1.0, vel=vel)


def unstable(params, R, v, test, backend, t_end):
    from .runner import make_backend
    spec = two_body(params, R, v, test)
    be = make_backend(spec, backend)
    pos, vel, _, _ = be.state()
    m = params.material.rho * 4 / 3 * math.pi * R ** 3
    E0 = 0.5 * m * float(np.sum(vel ** 2))
    if test == "resting":
        E0 += 0.5 * m * (9.81 * params.numerics.dt) ** 2 * 100   # gravity's kick per step
    n = max(20, int(t_end / params.numerics.dt))
    chunk = max(1, n // 20)
    done = 0
    try:
        while done < n:
            be.advance(chunk)
            done += chunk
            pos, vel, _, _ = be.state()
            if not np.isfinite(vel).all():
                return True
            if 0.5 * m * float(np.sum(vel ** 2)) > 10.0 * E0:
                return True
    except Exception:       # noqa: BLE001 - a diverged run (BlowUp, YADE error) is unstable
        return True
    finally:
        be.close()
    return False


def observed_limit(mat, liq, R, v, test, backend, dt_pred):
    """Bisect the smallest unstable dt between 0.05 and 20 x the prediction (within 3 %)."""
    lo, hi = 0.05 * dt_pred, 20 * dt_pred
    t_end = 200 * dt_pred          # the collision, and time for an instability to grow
    def bad(dt):
        return unstable(case_params(mat, liq, dt), R, v, test, backend, t_end)
    if bad(lo):
        return None, "unstable already at 0.05 x prediction"
    if not bad(hi):
        return None, "stable up to 20 x prediction"
    while hi / lo > 1.03:
        mid = math.sqrt(lo * hi)
        if bad(mid):
            hi = mid
        else:
            lo = mid
    return math.sqrt(lo * hi), ""


def stability(out, backends=("reference", "yade")):
    os.makedirs(out, exist_ok=True)
    rows = []
    for name, mat, liq, R, v, test in CASES:
        p = case_params(mat, liq, 8e-8)
        delta0 = p.liquid.delta0_rel * 2 * R
        radii = [R] if test == "resting" else [R, R]
        rep = critical_timesteps(radii, p.material, p.liquid, p.numerics, delta0,
                                 has_walls=test == "resting")
        try:
            check_timestep(rep)
            message = "accepted"
        except UnsafeTimeStep as exc:
            message = f"refused: {exc}"
        row = {"case": name, "test": test, "predicted_dt": rep.critical, "limiting_term": rep.limiting,
               "terms": rep.terms, "check_at_8e-8": message}
        for be in backends:
            dt_obs, note = observed_limit(mat, liq, R, v, test, be, rep.critical)
            row[f"observed_dt_{be}"] = dt_obs
            row[f"ratio_{be}"] = None if dt_obs is None else dt_obs / rep.critical
            if note:
                row[f"note_{be}"] = note
        rows.append(row)
        print(json.dumps(row), flush=True)
    from .runner import write_json
    write_json(os.path.join(out, "stability.json"), rows)
    cols = ["case", "test", "limiting_term", "predicted_dt"] + \
        [f"{k}_{b}" for b in backends for k in ("observed_dt", "ratio")] + ["check_at_8e-8"]
    tmp = os.path.join(out, "stability.csv.tmp")
    with open(tmp, "w") as f:
        f.write(",".join(cols) + "\n")
        for r in rows:
            f.write(",".join('"' + str(r.get(c, "")).replace('"', "'") + '"' for c in cols) + "\n")
    os.replace(tmp, os.path.join(out, "stability.csv"))
    return 0
