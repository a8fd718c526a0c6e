"""`make workprecision`: error against run time, per scene, for dt, the engine and YADE's k.

    python3 -m wetlib.drivers.workprecision run SCENE     # one scene's sweep -> wp_SCENE.csv (+ curves)
    python3 -m wetlib.drivers.workprecision summary       # errors, figures, the cheapest-setting table
                                                  # (wetlib/drivers/workprecision_report.py)

Each scene runs at a small size through the same row loop as the studies (runner.simulate:
wall ramp, measures, energy guard); the cost is the wall time of the stepping (one core). All
three engines (reference, fast, YADE) run one law (YADE's Coulomb variant), so that they differ
in numerics only. Errors
are taken against the finest run (YADE at dt0 / 8, k = 1), whose own error is estimated by
Richardson from the dt sequence (the wet collapse sweeps k only, against k = 1 at dt0). Three errors per run:
  * window: relative L2 difference of the plotted curve (sigma_zz(t) or E_cx(t)/E_p0, the
    running mean over 1/25 of the run, as in the study figures) over the deterministic window;
  * curve: the same over the whole run;
  * the scalars the paper reports: peak and plateau stress, fragments after impact, runout.

A dense granular packing is chaotic: two runs that differ at round-off decorrelate, and past
that point their curves differ at a level no time step can remove. Twins of the dt0 run with
one grain moved by 1e-9, 1e-7 and 1e-5 of its diameter measure that floor for each error; the
deterministic window ends where the 1e-9 twin departs by 1 % of the curve's maximum. An error
is resolved only above its floor, so the cheapest setting is sought among the settings that
reach max(tolerance, floor) and that the dt check accepts without the override.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

from ..physics.params import Liquid, Numerics, Params
from ..run.rundir import write_table

OUT = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                   "results", "workprecision")


@dataclasses.dataclass
class WPCase:
    scene: str                 # scenes.SCENES key
    kwargs: dict               # small size for the sweep
    liquid: dict
    dt0: float                 # the study's time step
    curve: str                 # column of the plotted curve
    scalars: tuple             # summary keys the paper reports
    duration_D_over_v: float = None   # impact: stop this many D/v after touchdown
    ref_factors: tuple = (1 / 2, 1, 2, 4)            # dt / dt0 swept on the reference
    yade_factors: tuple = (1 / 4, 1 / 2, 1, 2, 4)    # and on YADE (k = 1)
    k_only: bool = False   # only YADE's k at dt0, against k = 1 at dt0 (no dt sweep)
    twin_k: int = 1        # k of the chaos twins (and of the unperturbed run they depart from)

    @property
    def wet(self):
        return self.liquid.get("gamma_s", 0.072) > 0 or self.liquid.get("eta", 1e-3) > 0


# Output every 16 x 8e-8 s = 1.28e-6 s, below half a contact time (2 to 3e-6 s): a contact
# spike is then sampled, not aliased, and the running mean of the curve is a true average.
# (It also divides every dt of the sweeps.)
FINE_OUT = 1.28e-6
CASES = {
    # 60 grains, water, plates ramped to 0.2 m/s, 15 % strain (loading, peak, early decline)
    "compression": WPCase("compression", dict(n=60, wall_speed=0.2, strain=0.15, output_dt=FINE_OUT),
                          dict(gamma_s=0.072), 8e-8, "sigma_zz", ("peak_sigma_zz", "plateau_sigma_zz")),
    # 60 grains, water, 2 m/s: fall, touchdown, squash over one diameter
    "impact": WPCase("impact", dict(n=60, speed=2.0, output_dt=FINE_OUT), dict(gamma_s=0.072), 8e-8,
                     "sigma_zz", ("peak_sigma_zz", "final_n_singles"), duration_D_over_v=1.0),
    # 80 grains, dry, a = 2, the first 40 ms (fall and spreading); dry: no liquid engine, so
    # no k sweep
    "collapse": WPCase("column", dict(n=80, aspect=2.0, duration=0.04, output_dt=2.4e-5),
                       dict(gamma_s=0.0, eta=0.0), 1.5e-7, "E_cx_over_Ep0",
                       ("final_runout", "peak_E_cx_over_Ep0"), ref_factors=(1, 2, 4)),
    # 200 grains, gamma_s = 0.01 N/m, a = 2, the first 0.12 s (onset, collapse, E_cx peak at
    # ~80 ms): the study's wet collapse rows, for YADE's k only. dt is the dry case's (its
    # largest accepted step, at the floor there); a k = 1 run costs ~8 min here, so the
    # reference for k is k = 1 at dt0 and the twins run at the k the study uses. Its
    # committed results were run on the column wetted at release (before the prepared state)
    "collapse_wet": WPCase("column", dict(n=200, aspect=2.0, duration=0.12, output_dt=2.4e-5,
                                          preparation="wetted_at_release"),
                           dict(gamma_s=0.01), 1.5e-7, "E_cx_over_Ep0",
                           ("final_runout", "peak_E_cx_over_Ep0"), k_only=True, twin_k=10),
}
# perturbed twins of the dt0 run that measure the chaotic floor: one grain each moved by
# these fractions of its diameter, all far below anything a user controls (a packing's own
# overlaps are ~1e-5 d); the first, round-off-like one also sets the deterministic window
TWIN_SHIFTS = (1e-9, 1e-7, 1e-5)
N_REPLICAS = len(TWIN_SHIFTS)
DEPART = 0.01           # the deterministic window ends when that twin departs by 1 % of the curve's max


def reference_method(case: WPCase):
    """The run every error is taken against."""
    return "k = 1 at dt0" if case.k_only else "converged"


def methods(case: WPCase):
    """(label, backend, dt factor, k, perturbation index) in the order they run. The converged
    run is YADE's (cheaper than the reference on every scene here: same scheme, C++ contacts)."""
    if case.k_only:
        out = [(reference_method(case), "yade", 1, 1, 0)]
        out += [("YADE dt0, k sweep", "yade", 1, k, 0) for k in (2, 5, 10, 20)]
        return out + [("chaos floor", "yade", 1, case.twin_k, i) for i in range(1, N_REPLICAS + 1)]
    out = [("converged", "yade", 1 / 8, 1, 0)]
    out += [("reference, dt sweep", "reference", f, 1, 0) for f in case.ref_factors]
    out += [("YADE k = 1, dt sweep", "yade", f, 1, 0) for f in case.yade_factors]
    out += [("fast, dt sweep", "fast", f, 1, 0) for f in case.yade_factors]
    if case.wet:
        out += [("YADE dt0, k sweep", "yade", 1, k, 0) for k in (2, 5, 10, 20, 50)]
        out += [("YADE 2 dt0, k sweep", "yade", 2, k, 0) for k in (5, 10)]
    out += [("chaos floor", "yade", 1, 1, i) for i in range(1, N_REPLICAS + 1)]
    return out


def make_spec(case: WPCase, dt, k, perturbation=0):
    from .. import scenes
    # reference and fast run YADE's Coulomb variant, so that the engines differ in numerics only
    p = Params(liquid=Liquid(**case.liquid),
               numerics=Numerics(dt=dt, bridge_every=k, allow_unsafe_dt=True, coulomb="elastic"))
    spec = scenes.SCENES[case.scene](p, **case.kwargs)
    if case.duration_D_over_v:
        D, v = spec.info["diameter"], case.kwargs["speed"]
        spec = dataclasses.replace(spec, duration=spec.info["time_to_impact"] + case.duration_D_over_v * D / v)
    if perturbation:
        # grain number `perturbation` moved by TWIN_SHIFTS[perturbation - 1] of a diameter
        pos = spec.pos.copy()
        pos[perturbation, 0] += TWIN_SHIFTS[perturbation - 1] * 2 * spec.radii[perturbation]
        spec = dataclasses.replace(spec, pos=pos)
    return spec


def curve_of(case: WPCase, rows):
    from ..scenes.measures import running_mean
    if case.curve == "E_cx_over_Ep0":
        y = np.array([r["E_cx"] for r in rows]) / rows[0]["E_p"]
    else:
        y = np.array([r.get(case.curve, 0.0) for r in rows])
    return running_mean(y)


def run_one(case: WPCase, backend, dt, k, perturbation):
    from ..engines.reference import BlowUp
    from ..run.runner import make_backend, simulate, summarize
    spec = make_spec(case, dt, k, perturbation)
    be = make_backend(spec, backend)
    try:
        rows, wall, stepping = simulate(spec, be)
    except BlowUp as exc:
        return None, {"status": f"blew up: {str(exc).splitlines()[0]}"}
    finally:
        be.close()
    summary = summarize(spec, rows)
    steps = rows[-1]["step"]
    curve = np.vstack([[r["time"] for r in rows], curve_of(case, rows)])
    # the cost is the stepping: the fine output's measures (hull, stress, fragments every
    # 1.28e-6 s) would otherwise weigh on the coarse steps far more than a study's output does
    return curve, {"status": "ok", "wall_s": stepping, "wall_with_measures_s": wall,
                   "n_steps": steps, "particle_steps_per_s": spec.n_mobile * steps / stepping,
                   **{s: summary.get(s) for s in case.scalars}}


def run_case(name, out=OUT):
    """Run one scene's methods; write the raw runs (wp_NAME.csv) and their curves (npz)."""
    case = CASES[name]
    os.makedirs(out, exist_ok=True)
    ms = methods(case)
    recs, curves = [], {}
    t_start = time.perf_counter()
    for i, (label, backend, f, k, pert) in enumerate(ms):
        dt = f * case.dt0
        curve, rec = run_one(case, backend, dt, k, pert)
        run_id = f"run{i:02d}"
        rec.update(run=run_id, method=label, backend=backend, dt=dt, dt_over_dt0=f, k=k,
                   perturbation=pert)
        if curve is not None:
            curves[run_id] = curve
        recs.append(rec)
        el = time.perf_counter() - t_start
        print(f"[{name} {i + 1}/{len(ms)}] {label:22s} {backend:9s} dt = {dt:.3g} s k = {k:2d}: "
              f"{rec['status']}, wall {rec.get('wall_s', float('nan')):.1f} s; elapsed {el:.0f} s",
              flush=True)
    import pandas as pd
    from ..run import atomic
    with atomic.replacing(os.path.join(out, f"wp_{name}_curves.npz"), binary=True) as f:
        np.savez(f, **curves)
    write_table(pd.DataFrame(recs), os.path.join(out, f"wp_{name}.csv"))


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python3 -m wetlib.drivers.workprecision")
    ap.add_argument("what", choices=["run", "summary"])
    ap.add_argument("scene", nargs="?", choices=list(CASES))
    a = ap.parse_args(argv)
    if a.what == "run":
        if not a.scene:
            ap.error("run needs a scene: " + ", ".join(CASES))
        run_case(a.scene)
    else:
        from .workprecision_report import summary
        summary()
    return 0


if __name__ == "__main__":
    sys.exit(main())
