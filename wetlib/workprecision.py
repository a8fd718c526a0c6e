"""`make workprecision`: error against run time for the time step, the backend and YADE's k.

Scene: the wet compression of a 60-grain aggregate over its first 0.4 ms (plates at 0.2 m/s):
short enough that the many-body chaos (which amplifies any difference exponentially, see the
cross-backend test) has not yet decorrelated the runs, long enough to hold the loading, the
first contacts with the plates and bridge ruptures. Converged reference: the NumPy engine at
dt = 5e-9 s (shown converged by the dt sequence itself). For each method: wall time, relative
L2 error of sigma_zz(t) sampled every 250 steps of 8e-8 s, and the error of the peak stress.
"""
from __future__ import annotations

import os
import time

import numpy as np

from .params import Liquid, Numerics, Params

T_END = 4e-4
OUT_DT = 2e-5


def _run(backend, dt, k=1, coulomb="elastic"):
    from . import scenes
    from .runner import make_backend, row_measures
    p = Params(liquid=Liquid(gamma_s=0.072),
               numerics=Numerics(dt=dt, bridge_every=k, coulomb=coulomb, allow_unsafe_dt=True))
    spec = scenes.compression(p, n=60, wall_speed=0.2, strain=0.3, output_dt=OUT_DT)
    be = make_backend(spec, backend)
    per = int(round(OUT_DT / dt))
    rows = []
    t0 = time.perf_counter()
    for _ in range(int(round(T_END / OUT_DT))):
        be.advance(per)
        rows.append(row_measures(spec, be)["sigma_zz"])
    wall = time.perf_counter() - t0
    be.close()
    return np.array(rows), wall


def workprecision(out):
    os.makedirs(out, exist_ok=True)
    ref, wall_ref = _run("reference", 5e-9)
    methods = [("reference", dt, 1) for dt in (1e-8, 2e-8, 4e-8, 8e-8, 1.6e-7)]
    methods += [("yade", 8e-8, k) for k in (1, 2, 5, 10, 20)]
    methods += [("yade", 1.6e-7, k) for k in (1, 5)]
    rows = [{"method": "reference", "dt": 5e-9, "k": 1, "wall_s": wall_ref, "rel_L2_error": 0.0,
             "peak_error": 0.0}]
    for backend, dt, k in methods:
        s, wall = _run(backend, dt, k)
        rows.append({"method": backend, "dt": dt, "k": k, "wall_s": wall,
                     "rel_L2_error": float(np.linalg.norm(s - ref) / np.linalg.norm(ref)),
                     "peak_error": float(abs(s.max() - ref.max()) / abs(ref.max()))})
        print(rows[-1], flush=True)
    # observed order in dt from the reference sequence (log-log slope)
    seq = [r for r in rows if r["method"] == "reference" and r["dt"] > 5e-9]
    slope = np.polyfit(np.log([r["dt"] for r in seq]), np.log([r["rel_L2_error"] for r in seq]), 1)[0]
    _write(out, rows, slope)
    return 0


def _write(out, rows, slope):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd
    df = pd.DataFrame(rows)
    df.to_csv(os.path.join(out, "workprecision_compression.csv.tmp"), index=False)
    os.replace(os.path.join(out, "workprecision_compression.csv.tmp"),
               os.path.join(out, "workprecision_compression.csv"))
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for (method, k_fixed), grp in (
            (("reference", None), df[(df.method == "reference") & (df.dt > 5e-9)]),
            (("yade", 8e-8), df[(df.method == "yade") & (df.dt == 8e-8)]),
            (("yade", 1.6e-7), df[(df.method == "yade") & (df.dt == 1.6e-7)])):
        if grp.empty:
            continue
        lab = ("reference, dt sweep 1e-8 - 1.6e-7 s" if method == "reference"
               else f"YADE, dt = {k_fixed:g} s, k = {', '.join(str(int(k)) for k in grp.k)}")
        ax.loglog(grp.wall_s, np.maximum(grp.rel_L2_error, 1e-12), "o-", label=lab)
    ax.axhline(0.01, color="0.6", ls=":", lw=1)
    ax.axhline(0.05, color="0.6", ls="--", lw=1)
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("relative L2 error of sigma_zz(t) (-)")
    ax.set_title(f"work-precision, wet compression (60 grains, 0.4 ms); "
                 f"observed order in dt: {slope:.2f}", fontsize=9)
    ax.legend(fontsize=7)
    fig.savefig(os.path.join(out, "workprecision_compression.png"), dpi=120, bbox_inches="tight")
    plt.close(fig)
    with open(os.path.join(out, "workprecision_summary.txt"), "w") as f:
        f.write(f"observed order in dt (reference, rel. L2 of sigma_zz): {slope:.2f}\n")
        for tol in (0.01, 0.05):
            ok = df[(df.rel_L2_error <= tol) & (df.dt > 5e-9)]
            best = ok.sort_values("wall_s").head(1)
            f.write(f"cheapest setting within {tol:.0%}: " + (
                "none" if best.empty else
                f"{best.method.iloc[0]}, dt = {best.dt.iloc[0]:g} s, k = {int(best.k.iloc[0])}, "
                f"{best.wall_s.iloc[0]:.2f} s") + "\n")
    print(open(os.path.join(out, "workprecision_summary.txt")).read())
