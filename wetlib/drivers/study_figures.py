"""The figures and the table of any study, drawn from its rows' parameters, never their ids.

- `study_summary.csv`: one line a row group (the rows that differ by their packing seed
  alone): its parameters, and for each measure the mean, std, min, max and n;
- `study_rows.csv`: one line a run: parameters, summary, the plan's estimate and the real time;
- `measure_<m>.png`: each summary measure against each swept parameter (a panel each), one
  curve for each value of the other swept parameters: the mean over seeds, in a band (min to
  max, or +-1 std with n stated: [figures] band);
- `series_<c>.png`: a time-series column, one curve a row group, the mean over its seeds in
  the same band, on the output times all its seeds reached (raw samples: no filter, so no
  effect is drawn before its cause);
- whatever the scene's entry in SCENE_FIGURES adds.
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np

from . import study
from ..run import rundir

# the measures a scene's figures show unless the study names its own ([figures] measures)
SCENE_MEASURES = {
    "compression": ["peak_sigma_zz", "plateau_sigma_zz", "time_of_peak", "bridges_ruptured"],
    "impact": ["settled_largest_fragment", "settled_n_singles", "settled_n_clusters",
               "touchdown_spike_sigma_zz",
               "hump_sigma_zz", "hump_sigma_zz_half_window", "hump_sigma_zz_twice_window",
               "hump_sigma_zz_snapshot", "bridges_ruptured"],
    "column": ["final_runout", "final_height_over_H0", "peak_E_cx_over_Ep0", "final_E_k_over_Ep0"],
}
SCENE_SERIES = {"compression": ["sigma_zz"], "impact": ["F_ground_z", "largest_fragment"],
                "column": ["runout", "E_cx"]}


def _flat(row):
    """A row definition's parameters as one dict (scene arguments, liquid, material, numerics)."""
    out = dict(row["scene_kwargs"])
    for part in ("liquid", "material", "numerics"):
        out.update(row.get(part, {}))
    out["engine"] = row["backend"]
    return out


def group_key(row):
    """What makes rows one group: every parameter but the packing seed."""
    p = _flat(row)
    p.pop("seed", None)
    return json.dumps(p, sort_keys=True, default=str)


def done_runs(st, backend):
    """{id: Run} of the rows done by content (a damaged run directory: named, left out)."""
    runs = {}
    for rid, row in st.rows.items():
        be = row["backend"] or backend
        if study.run_state(st.row_dir(rid), row, be)[0] != "done":
            continue
        try:
            run = rundir.load_run(st.row_dir(rid))
        except Exception as exc:      # noqa: BLE001 - a damaged directory is named, not fatal
            print(f"study {st.name}: row {rid} left out of the figures: {exc}", file=sys.stderr)
            continue
        runs[rid] = run
    return runs


def rows_table(st, backend):
    """A pandas DataFrame, a line a row: id, status, parameters, summary, run directory."""
    import pandas as pd
    recs = []
    for rid, row in st.rows.items():
        be = row["backend"] or backend
        state, why = study.run_state(st.row_dir(rid), row, be)
        rec = {"id": rid, "status": state, "why": why, **_flat(row), "engine": be,
               "group": group_key(row)}
        if state != "missing":
            try:
                with open(os.path.join(st.row_dir(rid), "summary.json")) as f:
                    summary = json.load(f)
                rec.update({k: v for k, v in summary.items()
                            if isinstance(v, (int, float, str, bool)) or v is None})
            except (OSError, ValueError):
                rec["status"], rec["why"] = "damaged", "summary.json unreadable"
        rec["run_dir"] = st.row_dir(rid)
        recs.append(rec)
    return pd.DataFrame(recs)


def _measures(st, have):
    """The measures to show that `have` (a predicate on a measure's name) holds."""
    wanted = st.figures.get("measures") or SCENE_MEASURES.get(st.scene, [])
    return [m for m in wanted if have(m)]


def summary_table(st, table):
    """One line a row group: its swept parameters, and mean, std, min, max, n of each measure."""
    import pandas as pd
    done = table[table.status == "done"]
    out = []
    for _, g in done.groupby("group", sort=False):
        rec = {k: g.iloc[0][k] for k in st.swept if k in g}
        rec["rows"] = " ".join(g["id"])
        for m in _measures(st, lambda m: m in table and table[m].notna().any()):
            x = pd.to_numeric(g[m], errors="coerce").dropna()
            rec.update({f"{m}_mean": x.mean(), f"{m}_std": x.std(ddof=1) if len(x) > 1 else 0.0,
                        f"{m}_min": x.min(), f"{m}_max": x.max(), f"{m}_n": len(x)})
        out.append(rec)
    return pd.DataFrame(out)


def _band(ax, x, lo, hi, mean, label, marker="o"):
    line, = ax.plot(x, mean, marker=marker, label=label)
    ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, lw=0)


def _others_label(rec, others):
    return ", ".join(f"{k} = {rec[k]:g}" if isinstance(rec[k], float) else f"{k} = {rec[k]}"
                     for k in others) or "all rows"


def measure_figures(st, summary):
    """measure_<m>.png for each measure: a panel for each swept number (a swept name, such as
    the capillary law, is a curve of each panel, never an abscissa)."""
    import pandas as pd
    from ..run.plots import _save, plt
    paths = []
    swept = [k for k in st.swept if k in summary and summary[k].nunique() > 1]
    panels = [k for k in swept if pd.api.types.is_numeric_dtype(summary[k])]
    std = st.figures.get("band") == "std"
    for m in _measures(st, lambda m: f"{m}_mean" in summary):
        if not panels:
            break
        fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 3.6), squeeze=False)
        for ax, p in zip(axes[0], panels):
            others = [k for k in swept if k != p]
            by = others[0] if len(others) == 1 else others
            for _, g in summary.groupby(by, sort=True) if others else [((), summary)]:
                g = g.sort_values(p)
                mean = g[f"{m}_mean"].to_numpy(float)
                lo, hi = ((mean - g[f"{m}_std"], mean + g[f"{m}_std"]) if std
                          else (g[f"{m}_min"], g[f"{m}_max"]))
                _band(ax, g[p].to_numpy(float), lo, hi, mean, _others_label(g.iloc[0], others))
            ax.set_xlabel(p)
            ax.set_ylabel(m)
            ax.legend(fontsize=7)
        n = int(summary[f"{m}_n"].min())
        fig.suptitle(f"{st.name}: {m}, mean over seeds, band "
                     f"{'+-1 std' if std else 'min to max'} (n >= {n} a point)", fontsize=9)
        path = os.path.join(st.results, f"measure_{m}.png")
        _save(fig, path)
        paths.append(path)
    return paths


def series_figures(st, runs):
    """series_<c>.png: one curve a row group, the mean over its seeds and its band."""
    from ..run.plots import _save, plt
    paths = []
    std = st.figures.get("band") == "std"
    groups = {}
    for rid, run in runs.items():
        groups.setdefault(group_key(st.rows[rid]), []).append(rid)
    columns = st.figures.get("series") or SCENE_SERIES.get(st.scene, [])
    for col in columns:
        have = {g: [r for r in ids if col in runs[r].timeseries] for g, ids in groups.items()}
        if not any(have.values()):
            continue
        fig, ax = plt.subplots(figsize=(6, 4))
        for g, ids in have.items():
            if not ids:
                continue
            # to the longest run's end, a run that ended early held at rest (study.held)
            longest = max(ids, key=lambda r: len(runs[r].timeseries))
            t = runs[longest].timeseries["time"].to_numpy()
            y = study.held([runs[r].timeseries[col].to_numpy(float) for r in ids])
            mean = y.mean(axis=0)
            lo, hi = ((mean - y.std(axis=0, ddof=1), mean + y.std(axis=0, ddof=1))
                      if std and len(ids) > 1 else (y.min(axis=0), y.max(axis=0)))
            params = _flat(st.rows[ids[0]])
            label = ", ".join(f"{p} = {params.get(p)}" for p in st.swept) or st.name
            _band(ax, t, lo, hi, mean, f"{label} (n = {len(ids)})", marker=None)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"{col} ({rundir.unit_of(col)})")
        ax.set_title(f"{st.name}: {col}, mean over seeds, band {'+-1 std' if std else 'min to max'}",
                     fontsize=9)
        ax.legend(fontsize=7)
        path = os.path.join(st.results, f"series_{col}.png")
        _save(fig, path)
        paths.append(path)
    return paths


def draw(st, backend):
    """Every generic figure and table of study `st` (and its scene's own); returns the paths."""
    os.makedirs(st.results, exist_ok=True)
    table = rows_table(st, backend)
    paths = [os.path.join(st.results, "study_rows.csv")]
    rundir.write_table(table.drop(columns=["group"]), paths[0])
    summary = summary_table(st, table)
    if summary.empty:
        print(f"study {st.name}: no row is done yet: nothing to draw", file=sys.stderr)
        return paths
    paths.append(os.path.join(st.results, "study_summary.csv"))
    rundir.write_table(summary, paths[-1])
    paths += measure_figures(st, summary)
    runs = done_runs(st, backend)
    paths += series_figures(st, runs)
    extra = SCENE_FIGURES.get(st.scene)
    if extra:
        paths += extra(st, table, runs)
    return paths


def rumpf_figure(st, table, runs):
    """Compression: each wet run's peak stress above the dry peak of its own packing (the row of
    the same parameters and seed but a dry liquid) against Rumpf's estimate for its own liquid and packing
    (params.json derived.scene.rumpf_stress), with the line where they would be equal."""
    from ..run.plots import _save, plt
    from ..physics.params import Liquid
    dry, wet = {}, []
    for rid, run in runs.items():
        row = st.rows[rid]
        peak = run.summary.get("peak_sigma_zz")
        if peak is None:
            continue
        p = _flat(row)
        # the dry peak of the same packing (seed) and scene: each wet run's own baseline
        for k in ("gamma_s", "eta", "theta", "w", "V_b"):
            p.pop(k, None)
        key = json.dumps(p, sort_keys=True, default=str)
        if Liquid(**row["liquid"]).is_dry:
            dry.setdefault(key, []).append(peak)
        else:
            sr = run.derived.get("scene", {}).get("rumpf_stress")
            if sr is not None:
                wet.append((key, sr, peak, row["liquid"].get("gamma_s", Liquid().gamma_s)))
    pts = [(sr, peak - float(np.mean(dry[key])), g) for key, sr, peak, g in wet if key in dry]
    if not pts:
        return []
    fig, ax = plt.subplots(figsize=(5, 4))
    sr, excess, g = map(np.array, zip(*pts))
    sc = ax.scatter(sr, excess, c=g, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="gamma_s (N/m)")
    top = max(sr.max(), excess.max()) * 1.1
    ax.plot([0, top], [0, top], "k:", lw=0.8, label="excess = Rumpf")
    ax.set_xlabel("Rumpf sigma_R = phi Z xi d / (2 pi d^2) (Pa)")
    ax.set_ylabel("peak sigma_zz - dry peak of its packing (Pa)")
    ax.set_title(f"{st.name}: the wet excess against Rumpf, a point a run", fontsize=9)
    ax.legend(fontsize=7)
    path = os.path.join(st.results, "scene_rumpf.png")
    _save(fig, path)
    return [path]


def runout_figure(st, table, runs):
    """Column: each run's runout against its measured aspect ratio beside Lube et al.'s (2005)
    laws, a curve for each value of the other swept parameters (mean over the seeds at each
    aimed aspect ratio and its band), and the exponent fitted above a = 2.8 for each curve (every
    run a point) in `scene_runout_vs_lube.csv`, with each point's deviation from Lube's law."""
    import pandas as pd
    from ..run.plots import _save, plt
    from .laws import LUBE_2005 as L, lube_runout
    recs = []
    for rid, run in runs.items():
        sc, s = run.derived.get("scene", {}), run.summary
        if "final_runout" not in s or "aspect_ratio" not in sc:
            continue
        p = _flat(st.rows[rid])
        aim = p.pop("aspect", None)
        p.pop("n", None)        # the grains follow the aspect ratio at a fixed L0
        others = [k for k in st.swept if k not in ("aspect", "n")]
        recs.append({"id": rid, "curve": _others_label({k: p.get(k, "default") for k in others}, others),
                     "aspect_aimed": aim,
                     "a": sc["aspect_ratio"], "runout": s["final_runout"],
                     "lube_runout": float(lube_runout(sc["aspect_ratio"]))})
    if not recs:
        return []
    df = pd.DataFrame(recs)
    df["vs_lube"] = df["runout"] / df["lube_runout"] - 1
    std = st.figures.get("band") == "std"
    fig, ax = plt.subplots(figsize=(6, 4.6))
    a_lo = np.linspace(0.3, L["low_a_max"], 50)
    a_hi = np.linspace(L["high_a_min"], max(df["a"].max() * 1.1, 4.0), 50)
    ax.plot(a_lo, lube_runout(a_lo), "k--", lw=1, label=f"Lube et al. 2005: {L['low_coefficient']} a")
    ax.plot(a_hi, lube_runout(a_hi), "k-.", lw=1,
            label=f"Lube et al. 2005: {L['high_coefficient']} a^(2/3)")
    fits = []
    for curve, g in df.groupby("curve", sort=True):
        by = g.groupby("aspect_aimed")
        a, mean = by["a"].mean().to_numpy(), by["runout"].mean().to_numpy()
        lo, hi = ((mean - by["runout"].std().fillna(0).to_numpy(), mean + by["runout"].std().fillna(0).to_numpy())
                  if std else (by["runout"].min().to_numpy(), by["runout"].max().to_numpy()))
        fit = study.exponent_fit([(r.aspect_aimed, r.a, r.runout) for r in g.itertuples()
                                  if r.a >= L["high_a_min"]])
        text = f", above a = 2.8: exponent {fit['b']:.2f} ({fit['b_lo']:.2f} to {fit['b_hi']:.2f})" if fit else ""
        n_lo, n_hi = by.size().min(), by.size().max()    # seeds done at each aspect ratio
        n = f"{n_hi}" if n_lo == n_hi else f"{n_lo} to {n_hi}"
        _band(ax, a, lo, hi, mean, f"{curve} (n = {n}){text}")
        fits.append({"curve": curve, **({f"fit_{k}": v for k, v in fit.items()} if fit else {})})
    study._aspect_axes(ax, "runout (L - L0) / L0 (-), front: 99th percentile",
                       f"{st.name}: runout, mean over seeds, band {'+-1 std' if std else 'min to max'}")
    ax.legend(fontsize=6, loc="lower right")
    path = os.path.join(st.results, "scene_runout_vs_lube.png")
    _save(fig, path)
    csv_path = os.path.join(st.results, "scene_runout_vs_lube.csv")
    rundir.write_table(df.merge(pd.DataFrame(fits), on="curve", how="left"), csv_path)
    return [path, csv_path]


# a scene's own figures, read from each row's parameters (never its id)
SCENE_FIGURES = {"compression": rumpf_figure, "column": runout_figure}
