"""Parameter sweeps: studies/<name>.csv holds one row a run; the Makefile makes one target a
row that is not done.

    python3 -m wetlib.drivers.study status NAME [--quick] [--backend B]   # done, stale (why), missing;
                                                                  # running, pending, failed on Slurm
    python3 -m wetlib.drivers.study todo NAME [--quick] [--backend B] [--stale]   # the rows to run
    python3 -m wetlib.drivers.study run NAME ID [--backend B] [--quick] [--again]   # --again: a done row too
                                  # (and a row that is the same run as a done row: same_run.py)
    python3 -m wetlib.drivers.study figure NAME [--quick]
    python3 -m wetlib.drivers.study submit NAME [--quick] [--partition P] [--dry-run]   # Slurm (slurm.py)

A row is done when its summary.json records row_hash(row, backend): decided by content, never
by file times. Empty cells take the study's defaults; `backend_override` pins a row to one
backend (the twin rows); the others run on DEFAULT_BACKEND unless --backend says otherwise.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import re
import sys

from ..errors import ParameterError
from ..run.rundir import write_table

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# The paper's four studies: study files of the kind any user writes (studies/NAME.toml, their
# rows in studies/NAME.csv); their defaults (sizes, numerics) are in those files.
STUDIES = ("compression", "impact", "collapse", "strength")
# The engine of every row that pins none: the cheapest at the studies' accuracy in the
# work-precision study (README, "Error against run time"). Each table keeps twin rows pinned
# to YADE and to the reference (`backend_override`), drawn and differenced against it.
DEFAULT_BACKEND = "fast"


def tables_dir():
    """Where the study tables are: studies/, or $WETLIB_STUDY_TABLES (the Slurm test's own)."""
    return os.environ.get("WETLIB_STUDY_TABLES") or os.path.join(ROOT, "studies")


def out_dir(name, quick):
    """A study's row directories: results/studies[_quick]/NAME, under $WETLIB_RESULTS if set."""
    base = os.environ.get("WETLIB_RESULTS") or os.path.join(ROOT, "results")
    return os.path.join(base, "studies_quick" if quick else "studies", name)


def paper_study(name, quick):
    """One of the paper's studies, read from its study file (its rows from tables_dir())."""
    from . import study_file
    if name not in STUDIES:
        raise ParameterError(f"study = {name!r}: the paper's studies are {', '.join(STUDIES)} "
                             "(a study of your own: ./wetdem study plan FILE)")
    return study_file.read(os.path.join(study_file.PACKAGE_STUDIES, f"{name}.toml"), quick,
                           rows_dir=tables_dir())


def read_rows(name, quick):
    """The rows of one of the paper's studies, each checked before anything runs (see
    study_file.py: ParameterError naming the file, line and column)."""
    return paper_study(name, quick).rows


def row_hash(row, backend):
    """What defines a row's result: its definition, the engine, and the model version."""
    from .. import MODEL_VERSION
    text = json.dumps({"row": row, "backend": backend, "model_version": MODEL_VERSION},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def content_stamp(row, backend):
    """What a done row's summary records of its content (run_state reads it back)."""
    from .. import MODEL_VERSION
    return {"row_hash": row_hash(row, backend),
            "row_stamp": {"row": row, "backend": backend, "model_version": MODEL_VERSION}}


def row_state(name, rid, row, backend, quick):
    """('done' | 'stale' | 'missing', why) for one row, read from its summary.json alone."""
    return run_state(os.path.join(out_dir(name, quick), rid), row, backend)


def run_state(run_dir, row, backend):
    """('done' | 'stale' | 'missing', why) for a row definition and its run directory."""
    from .. import MODEL_VERSION
    be = row["backend"] or backend
    path = os.path.join(run_dir, "summary.json")
    if not os.path.exists(path):
        from ..run.checkpoint import describe
        part = describe(run_dir)       # a row stopped part-way: where its next run resumes
        return "missing", "no summary.json" + (f"; {part}" if part else "")
    try:
        with open(path) as f:
            s = json.load(f)
    except (OSError, ValueError) as exc:
        return "stale", f"unreadable summary.json ({exc})"
    old_budget = budget_predates(s)
    if s.get("row_hash") == row_hash(row, be):
        return ("stale", old_budget) if old_budget else ("done", "")
    st = s.get("row_stamp")
    if not st:
        return "stale", "summary.json records no row hash (run before content stamps)"
    why = []
    if st.get("backend") != be:
        why.append(f"backend {st.get('backend')} -> {be}")
    if st.get("model_version") != MODEL_VERSION:
        why.append(f"model_version {st.get('model_version')} -> {MODEL_VERSION}")
    old = st.get("row", {})
    for part in ("scene", "scene_kwargs", "liquid", "numerics", "backend"):
        a, b = old.get(part), row.get(part)
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b)):
                if a.get(k) != b.get(k):
                    why.append(f"{part}.{k} {a.get(k)!r} -> {b.get(k)!r}")
        elif a != b:
            why.append(f"{part} {a!r} -> {b!r}")
    if old_budget:
        why.append(old_budget)
    return "stale", "; ".join(why) or "row hash differs"


def done_line(name, rid):
    """What a command to run a done row says instead (hours of a study row are not spent
    again by a repeated command)."""
    return (f"study {name}: row {rid} is done (its summary.json records this row's content); "
            "--again runs it anew")


def budget_predates(summary):
    """Why a summary's energy budget cannot be trusted ('' where it can): it was computed
    before the accounting's last fix (wetlib.ENERGY_BUDGET_VERSION)."""
    from .. import ENERGY_BUDGET_VERSION
    if "final_energy_budget_error" not in summary:
        return ""
    v = summary.get("energy_budget_version", 1)
    return "" if v == ENERGY_BUDGET_VERSION else \
        f"energy budget version {v} -> {ENERGY_BUDGET_VERSION} (its budget field predates the fix)"


def todo(name, quick, backend, stale=False, stream=sys.stderr):
    """The rows to run: missing ones, and stale ones only when asked (a line says why)."""
    out = []
    for rid, row in read_rows(name, quick).items():
        state, why = row_state(name, rid, row, backend, quick)
        if state == "missing":
            out.append(rid)
        elif state == "stale":
            if stale:
                print(f"study {name}: row {rid} is stale and re-runs ({why})", file=stream)
                out.append(rid)
            else:
                print(f"study {name}: row {rid} is stale, kept ({why}); RERUN_STALE=1 re-runs it",
                      file=stream)
    return out


def row_params(row, backend):
    """The row's parameters on one engine. The row's k (bridge_every) is YADE's multi-rate
    setting for the liquid: an engine without multi-rate computes every force every step, and
    a dry row has no liquid forces to hold (both run at k = 1, exact; the engines refuse k > 1
    there rather than record a setting they do not apply)."""
    from ..engines import backends
    from ..physics.params import Liquid, Material, Numerics, Params
    numerics = dict(row["numerics"])
    liquid = Liquid(**row["liquid"])
    if not backends.info(backend).multirate or liquid.is_dry:
        numerics.pop("bridge_every", None)
    return Params(material=Material(**row.get("material", {})), liquid=liquid,
                  numerics=Numerics(**numerics))


def run(name, rid, backend, quick, rows=None):
    """Run one row from the table itself (not from a file that make's times could outdate);
    `rows`: the table as the command read it (once: an edit meanwhile cannot split it)."""
    import time
    from ..run.runner import git_commit
    row = (rows or read_rows(name, quick))[rid]
    # make and Slurm append to the row's log, so that a resumed row keeps every stretch's
    # lines; this header is where each stretch begins
    print(f"== study {name}: row {rid} on {row['backend'] or backend}, "
          f"{time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime())} UTC, commit {git_commit()}",
          file=sys.stderr, flush=True)
    run_row(row, backend, os.path.join(out_dir(name, quick), rid),
            {"study": name, "row": rid, "quick": quick})


def row_spec(row, backend):
    """The row's scene on its engine (its packing built, or read from the cache)."""
    from .. import scenes
    be = row["backend"] or backend
    return scenes.SCENES[row["scene"]](row_params(row, be), **row["scene_kwargs"])


def run_row(row, backend, run_dir, meta, extra_summary=None, spec=None):
    """Run one row definition into run_dir, its summary stamped with the row's hash (so
    that it is done by content), and draw its figures; returns the summary. `spec`: the
    row's scene where the caller has built it already."""
    from ..run.plots import plot_run
    from ..run.runner import run_scene
    from ..run.resources import check_memory
    be = row["backend"] or backend
    check_memory(row["scene_kwargs"].get("n"), be)
    spec = spec or row_spec(row, backend)
    from ..run.provenance import source_record
    stamp = content_stamp(row, be)
    # a row is done by content: it must name the exact code that ran it
    source, diff = source_record()
    if diff:
        print(f"row {os.path.basename(run_dir)}: wetlib/ differs from its commit; the diff is kept "
              f"beside the row (source.diff, sha256 {source['wetlib_diff_sha256'][:12]})",
              file=sys.stderr, flush=True)
    summary = run_scene(spec, be, run_dir, extra_meta=dict(meta, source=source),
                        extra_summary=dict(stamp, **(extra_summary or {})),
                        extra_files={"source.diff": diff} if diff else None)
    plot_run(run_dir)
    return summary


def restamp(name, quick, stream=sys.stdout):
    """Add to every done row's summary.json the measures its scene computes from the time
    series alone (scenes.FROM_SERIES), read from the committed timeseries file: a new
    measure for rows that took hours, without running them again. Existing values are never
    changed; the summary records what was added, when and by which commit (`restamped`)."""
    from .. import scenes
    from ..run.rundir import load_run, write_json
    from ..run.runner import git_commit
    st = paper_study(name, quick)
    fn = scenes.FROM_SERIES.get(st.scene)
    if fn is None:
        raise ParameterError(f"study {name}: its scene ({st.scene}) has no measures to add from "
                             "its time series")
    n, commit = 0, git_commit()        # once: the summaries it rewrites make the tree dirty
    for rid, row in st.rows.items():
        d = st.row_dir(rid)
        if run_state(d, row, row["backend"] or DEFAULT_BACKEND)[0] != "done":
            continue
        run = load_run(d)
        new = {k: v for k, v in fn(None, run.timeseries.to_dict("records")).items()
               if k not in run.summary}
        if new:
            summary = dict(run.summary, **new)
            summary["restamped"] = {"keys": sorted(new), "from": "timeseries", "git_commit": commit}
            write_json(os.path.join(d, "summary.json"), summary)
            n += 1
    print(f"study {name}{' (QUICK)' if quick else ''}: {n} row(s) restamped", file=stream)
    return n


# ------------------------------------------------------------------ figures and tables
def _load(name, quick):
    """The finished rows of a study: its row definition, and the run read back (load_run).
    A row whose directory is damaged (no run's params.json, an unreadable summary or time
    series) is left out of the figures and named in one line; the others are drawn."""
    from ..run.rundir import load_run
    base = out_dir(name, quick)
    runs = {}
    for rid, row in read_rows(name, quick).items():
        d = os.path.join(base, rid)
        if os.path.exists(os.path.join(d, "summary.json")):
            try:
                run = load_run(d)
            except ParameterError as exc:
                print(f"study {name}: row {rid} left out of the figures: {exc}", file=sys.stderr)
                continue
            bad = [p for p in run.problems if not p.startswith("no snapshots")]
            if bad:
                print(f"study {name}: row {rid} left out of the figures: {'; '.join(bad)}",
                      file=sys.stderr)
                continue
            runs[rid] = dict(row=row, summary=run.summary, meta=run.meta, ts=run.timeseries)
    return base, runs


def _smooth(y):
    from ..scenes.measures import running_mean
    return running_mean(y, causal=True)      # a figure never draws an effect before its cause


def _table(base, name, runs, extra=None):
    keys = ["peak_sigma_zz", "plateau_sigma_zz", "time_to_failure", "bridges_initial",
            "bridges_final", "bridges_formed", "bridges_ruptured", "final_runout",
            "final_height_over_H0", "peak_E_cx_over_Ep0", "peak_E_cz_over_Ep0",
            "final_E_k_over_Ep0", "final_n_off_bed", "settled_n_clusters", "settled_n_singles",
            "settled_largest_fragment", "fragments_settled", "final_time", "wall_s"]
    rows = []
    for rid, r in runs.items():
        rec = {"id": rid, "backend": r["meta"]["backend"], "model_version": _row_version(r),
               **r["row"]["liquid"],
               **r["row"]["scene_kwargs"]}
        rec.update({k: r["summary"].get(k) for k in keys if k in r["summary"]})
        rec.update((extra or {}).get(rid, {}))
        rows.append(rec)
    import pandas as pd
    df = pd.DataFrame(rows)
    write_table(df, os.path.join(base, f"{name}_summary.csv"))
    return df


def _save(fig, path):
    from ..run.plots import _save as save
    save(fig, path)


def _curves(base, fname, runs, ids, col, ylabel, title, xscale=1e3, xlabel="time (ms)", norm=None,
            label=None, xfun=None, smooth=None, xmax=None):
    """One curve a row of column col (or col(ts)); norm(ts, run) divides it, label(run) names
    the curve (default: the row's liquid), xfun(ts, run) gives the abscissa (default: time x
    xscale), smooth(ts, y) the drawn curve (default: the causal running mean over 1/25 of the
    run); xmax(run) the abscissa each row is drawn to (the axis ends at the largest)."""
    ids = [rid for rid in ids if rid in runs]
    if not ids:          # none of its rows has run yet: no empty figure
        return
    from ..run.plots import plt
    fig, ax = plt.subplots(figsize=(6, 4))
    for rid in ids:
        ts = runs[rid]["ts"]
        y = (col(ts) if callable(col) else ts[col]) / (norm(ts, runs[rid]) if norm else 1.0)
        lab = label(runs[rid]) if label else _liquid_label(runs[rid]["row"]["liquid"])
        x = xfun(ts, runs[rid]) if xfun else ts["time"] * xscale
        ax.plot(x, smooth(ts, y) if smooth else _smooth(y),
                label=lab if label else f"{lab} ({runs[rid]['meta']['backend']})")
    if xmax:
        ax.set_xlim(left=0.0, right=max(xmax(runs[rid]) for rid in ids))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    _save(fig, os.path.join(base, fname))   # atomic: temporary name, then rename


def held(curves):
    """Curves of runs that ended at different times, as one array to the longest's end, each
    held at its last value. A scene ends a run early once it is at rest (a column's E_k below
    1e-5 E_p0, an impact's fragments settled), and there it stays; or at its own duration,
    which differs between packings only where it scales with the packing (a column's
    12 sqrt(H0/g): 0.3 % between the committed seeds), so a few rows are held there."""
    import numpy as np
    y = np.empty((len(curves), max(len(c) for c in curves)))
    for i, c in enumerate(curves):
        y[i, :len(c)] = c
        y[i, len(c):] = c[-1]
    return y


def _seed_bands(base, fname, runs, ids, col, ylabel, title, label=None):
    """One curve per row of `ids` and its seed twins (<id>_s1, <id>_s2, ...): the mean over
    the packings, over a band from their lowest to their highest, each curve over E_p0. A run
    that ended early is held at rest (`held`), so that "mean of 3 packings" is that all along
    (a column that fails late beside two that stand: their mean is a third of its curve, not
    the curve itself). label(run) names a curve (default: the row's liquid)."""
    import numpy as np
    if not ids:
        return
    from ..run.plots import plt
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for k, rid in enumerate(ids):
        group = [rid] + sorted(r for r in runs if re.fullmatch(re.escape(rid) + r"_s\d+", r)
                               and runs[r]["row"]["backend"] is None)
        curves = [np.asarray(runs[r]["ts"][col] / runs[r]["ts"]["E_p"].iloc[0]) for r in group]
        longest = max(group, key=lambda r: len(runs[r]["ts"]))
        t = np.asarray(runs[longest]["ts"]["time"])
        y = held(curves)
        what = label(runs[rid]) if label else _liquid_label(runs[rid]["row"]["liquid"])
        lab = f"{what} ({_engine_label(runs[rid])})"
        mean = y.mean(axis=0)
        ax.plot(t, mean, color=f"C{k}", lw=1.2,
                label=f"{lab}: mean of {len(group)} packings" if len(group) > 1 else f"{lab}: one packing")
        if len(group) > 1:
            ax.fill_between(t, y.min(axis=0), y.max(axis=0), color=f"C{k}", alpha=0.25, lw=0)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title + "\nbands: lowest to highest packing", fontsize=9)
    ax.legend(fontsize=7)
    _save(fig, os.path.join(base, fname))


def _row_version(run):
    """The model version a finished row ran at (its stamp)."""
    return (run["summary"].get("row_stamp") or {}).get("model_version")


def _engine_label(run):
    """The engine a row ran on, and its model version where that is not the current one (a
    stale row that a figure still draws until it is re-run)."""
    from .. import MODEL_VERSION
    v = _row_version(run)
    return run["meta"]["backend"] + ("" if v == MODEL_VERSION else f", version {v}, stale")


def _liquid_label(liquid):
    """A row's liquid in words, with units (empty cells: the default liquid, water)."""
    if liquid.get("gamma_s") == 0 and liquid.get("eta") == 0:
        return "dry"
    parts = [f"gamma_s = {liquid['gamma_s']:g} N/m"] if "gamma_s" in liquid else []
    if "eta" in liquid:
        parts.append(f"eta = {liquid['eta']:g} Pa s")
    return ", ".join(parts) or "water (default liquid)"


def _engine_twins(base, name, runs, col, ylabel, **curve_kw):
    """Each row pinned to another engine (`backend_override`) against its twin on the study's
    engine (the same id without its last `_suffix`): the relative L2 difference of one curve,
    for the summary table, and one figure of the twins side by side."""
    import numpy as np
    extra, groups = {}, {}
    for rid, r in runs.items():
        twin = rid.rsplit("_", 1)[0]
        if r["row"]["backend"] and twin in runs and runs[twin]["row"]["backend"] is None:
            a, b = runs[twin]["ts"], r["ts"]
            n = min(len(a), len(b))
            ya, yb = np.asarray(_smooth(a[col][:n]), float), np.asarray(_smooth(b[col][:n]), float)
            ok = np.isfinite(ya) & np.isfinite(yb)     # a row without a stress (none at t = 0)
            diff = float(np.linalg.norm(yb[ok] - ya[ok]) / max(np.linalg.norm(ya[ok]), 1e-300))
            extra[rid] = {"twin": twin, "rel_L2_vs_twin": diff}
            groups.setdefault(twin, []).append(rid)
    for twin, ids in groups.items():
        diffs = ", ".join(f"{runs[r]['meta']['backend']} {extra[r]['rel_L2_vs_twin']:.2%}" for r in ids)
        fname = f"{name}_backends.png" if len(groups) == 1 else f"{name}_backends_{twin}.png"
        _curves(base, fname, runs, [twin] + ids, col, ylabel,
                f"{_liquid_label(runs[twin]['row']['liquid'])}: engines side by side; "
                f"rel. L2 difference to {runs[twin]['meta']['backend']}: {diffs}", **curve_kw)
    return extra


def figure(name, quick):
    base, runs = _load(name, quick)
    if not runs:
        print(f"no finished rows in {base}", file=sys.stderr)
        return 1
    FIGURES[name](base, name, quick, runs)
    print(f"figures and tables in {base}")
    return 0


def _default_rows(runs):
    """The rows run on the study's engine (not pinned to another: those are the twins)."""
    return [r for r in runs if runs[r]["row"]["backend"] is None]


def _tension_rows(runs, suffix=""):
    """The paper's five surface tensions (dry to water), as finished default rows."""
    gam = _default_rows(runs)
    return [r + suffix for r in ("dry", "g010", "g025", "g050", "g072") if r + suffix in gam]


def compression_figures(base, name, quick, runs):
    ids = _tension_rows(runs)
    _curves(base, "fig2_compression_stress.png", runs, ids, "sigma_zz",
            "mean vertical stress sigma_zz (Pa), running mean",
            "Fig. 2: diametrical compression, for each surface tension")
    extra = {}
    dry_peak = runs["dry"]["summary"]["peak_sigma_zz"] if "dry" in runs else 0.0
    for rid in _default_rows(runs):
        s = runs[rid]["summary"]
        sr = runs[rid]["meta"]["derived"]["scene"]["rumpf_stress"]
        # the dry row of the same packing (seed suffix): its peak is inertial (no cohesion),
        # and the wet excess over it is what cohesion adds, what Rumpf's estimate is about
        seed = re.search(r"_s\d+$", rid)
        dry = runs.get("dry" + (seed.group(0) if seed else ""))
        if sr > 0 and dry is not None:
            extra[rid] = {"rumpf_stress": sr, "peak_over_rumpf": s["peak_sigma_zz"] / sr,
                          "plateau_over_rumpf": s["plateau_sigma_zz"] / sr,
                          "excess_peak_over_rumpf": (s["peak_sigma_zz"] - dry["summary"]["peak_sigma_zz"]) / sr}
    _rumpf_plot(base, runs, ids, dry_peak)
    _ensemble(base, name, runs, "peak_sigma_zz", "peak sigma_zz (Pa), running mean",
              "compression: peak stress over packings (seeds)")
    extra.update(_engine_twins(base, name, runs, "sigma_zz", "sigma_zz (Pa), running mean"))
    _table(base, name, runs, extra)


from ..scenes.measures import IMPACT_WINDOW_S  # noqa: E402


def impact_figures(base, name, quick, runs):
    from ..scenes.measures import impact_curve, impact_series
    gam = _default_rows(runs)
    ids = _tension_rows(runs, "_v1")
    # the stress hump as measured: a trailing mean over IMPACT_WINDOW_S, the same for every
    # speed, without the touchdown spike (its peak is in the tables: touchdown_spike_sigma_zz),
    # of the interval means where the rows carry them (impact_series)
    stress = lambda ts: impact_series(ts)[0]  # noqa: E731
    hump = lambda ts, y: impact_curve(ts["time"], y, impact_series(ts)[1])  # noqa: E731
    window = f"trailing mean over {IMPACT_WINDOW_S * 1e3:g} ms, touchdown spike left out"
    # the runs go on until their fragments settle (tens of D / v): the figures show the impact,
    # touchdown + 2 D / v (the runs' former fixed end)
    speed = lambda r: r["row"]["scene_kwargs"]["speed"]  # noqa: E731
    D = lambda r: r["meta"]["derived"]["scene"]["diameter"]  # noqa: E731
    shown = lambda r: r["summary"]["touchdown_time"] + 2 * D(r) / speed(r)  # noqa: E731
    _curves(base, "fig4_impact_stress.png", runs, ids, stress,
            "mean vertical stress sigma_zz (Pa)",
            f"Fig. 4: impact at 1 m/s, for each surface tension, to touchdown + 2 D/v\n({window})",
            smooth=hump, xmax=lambda r: shown(r) * 1e3)
    # the inertial scale rho v^2 and the time in units of D / v: curves of all speeds
    # overlay where the impact is inertial, and part where cohesion matters (slow impacts)
    _curves(base, "impact_speed_stress.png", runs,
            [r for r in ("g072_v05", "g072_v1", "g072_v2", "g072_v4") if r in gam], stress,
            "sigma_zz / (rho v^2) (-)",
            f"impact of a water-wet aggregate at 0.5-4 m/s, in inertial units\n({window})",
            smooth=hump,
            norm=lambda ts, r: r["meta"]["params"]["material"]["rho"] * speed(r) ** 2,
            label=lambda r: f"v = {speed(r):g} m/s ({r['meta']['backend']})",
            xfun=lambda ts, r: ts["time"] * speed(r) / D(r), xmax=lambda r: shown(r) * speed(r) / D(r),
            xlabel="time x v / D (-)")
    extra = _engine_twins(base, name, runs, "sigma_zz", "sigma_zz (Pa), running mean")
    # the hump first (drawn), then its sensitivity to the window and to the sampling (the
    # snapshot's hump), the spike apart, and the centred-filter peak the committed summaries
    # were first measured with (table only)
    _ensemble(base, name, runs, ("hump_sigma_zz", "hump_sigma_zz_half_window",
                                 "hump_sigma_zz_twice_window", "hump_sigma_zz_snapshot",
                                 "touchdown_spike_sigma_zz", "peak_sigma_zz"),
              f"stress hump (Pa), {IMPACT_WINDOW_S * 1e3:g} ms trailing mean",
              "impact at 1 m/s: the stress hump over packings (seeds)")
    _fragment_figure(base, runs)
    _table(base, name, runs, extra)


FRAGMENT_MEASURES = ("settled_largest_fragment", "settled_n_singles", "settled_n_clusters")


def _fragment_figure(base, runs):
    """impact_fragments.png: the settled fragments against gamma_s (at 1 m/s) and against the
    speed (water), the mean over packings with its min-max band and each run as a dot; the
    numbers in impact_fragments.csv (singles as a share of the grains)."""
    import numpy as np
    import pandas as pd
    from ..run.plots import _save, plt
    from ..run.rundir import write_table
    from ..physics.params import Liquid
    groups = {}
    for rid, r in runs.items():
        if r["row"]["backend"] is not None or "settled_n_singles" not in r["summary"]:
            continue
        g, v = Liquid(**r["row"]["liquid"]).gamma_s, r["row"]["scene_kwargs"]["speed"]
        groups.setdefault((g, v), []).append(dict(r, id=rid))
    if not groups:
        return
    labels = {"settled_largest_fragment": "largest fragment (share of the mass)",
              "settled_n_singles": "single grains (share of the grains)",
              "settled_n_clusters": "clusters of 2 grains or more"}
    fig, axes = plt.subplots(3, 2, figsize=(9, 8.5), sharey="row")
    table = []
    sweeps = ((0, "surface tension gamma_s (N/m), impact at 1 m/s", lambda g, v: v == 1.0, 0),
              (1, "impact speed (m/s), water (0.072 N/m)", lambda g, v: g == 0.072, 1))
    for col, xlabel, keep, xi in sweeps:
        keys = sorted(k for k in groups if keep(*k))
        for row, m in enumerate(FRAGMENT_MEASURES):
            ax = axes[row, col]
            x, mean, lo, hi = [], [], [], []
            for k in keys:
                y = np.array([r["summary"][m] / (r["meta"]["derived"]["scene"]["n_primary"]
                                                 if m == "settled_n_singles" else 1.0)
                              for r in groups[k]])
                ax.plot(np.full(len(y), k[xi]), y, ".", color="0.5", ms=4)
                x.append(k[xi]); mean.append(y.mean()); lo.append(y.min()); hi.append(y.max())
                if col == 0 or k[0] != 0.072 or k[1] != 1.0:       # the shared point once
                    table.append({"gamma_s": k[0], "speed": k[1], "measure": m,
                                  "mean": y.mean(), "std": y.std(ddof=1) if len(y) > 1 else np.nan,
                                  "min": y.min(), "max": y.max(), "n_packings": len(y),
                                  "settled": sum(r["summary"]["fragments_settled"] for r in groups[k]),
                                  "rows": " ".join(r["id"] for r in groups[k])})
            line, = ax.plot(x, mean, "o-", label="mean over packings (band: min to max)")
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
            ax.set_ylabel(labels[m], fontsize=8)
            if col == 1:
                from matplotlib.ticker import NullFormatter, ScalarFormatter
                ax.set_xscale("log", base=2)
                ax.set_xticks(x)
                ax.xaxis.set_major_formatter(ScalarFormatter())
                ax.xaxis.set_minor_formatter(NullFormatter())
            if row == 2:
                ax.set_xlabel(xlabel)
    axes[0, 0].legend(fontsize=7)
    counts = sorted({len(g) for g in groups.values()})
    packings = f"{counts[0]}" if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
    fig.suptitle("impact on a rigid plane: the fragments once settled (clusters held by contacts "
                 f"or bridges;\nmedian over the last D / v), {packings} packings a point", fontsize=9)
    _save(fig, os.path.join(base, "impact_fragments.png"))
    write_table(pd.DataFrame(table), os.path.join(base, "impact_fragments.csv"))


def collapse_figures(base, name, quick, runs):
    gam = _default_rows(runs)
    from ..physics.params import Liquid
    ids = _tension_rows(runs, "_a2")
    ep0 = lambda ts, r: ts["E_p"].iloc[0]
    for fname, col, what in (("fig6a_collapse_Ecx.png", "E_cx", "horizontal"),
                             ("fig6b_collapse_Ecz.png", "E_cz", "vertical")):
        _seed_bands(base, fname, runs, ids, col, f"{col} / E_p0 (-)",
                    f"Fig. 6{fname[4]}: {what} kinetic energy, column a = 2")
    _ensemble(base, name, runs, ("final_runout", "final_height_over_H0", "peak_E_cx_over_Ep0",
                                 "peak_E_cz_over_Ep0"),
              "runout (L_inf - L0) / L0 (-), 99th-percentile front",
              "column a = 2: runout over packings (seeds)", ids=ids)
    # the viscosity sweep at 0.01 N/m: E_cx over packings, and the runout against eta
    viscous = [r for r in ("g010_a2", "g010_a2_eta01", "g010_a2_eta1") if r in gam]
    _seed_bands(base, "collapse_viscosity_Ecx.png", runs, viscous, "E_cx", "E_cx / E_p0 (-)",
                "collapse with gamma_s = 0.01 N/m: liquid viscosity",
                label=lambda r: f"eta = {Liquid(**r['row']['liquid']).eta:g} Pa s")
    _ensemble(base, name, runs, ("final_runout", "peak_E_cx_over_Ep0", "final_height_over_H0",
                                 "final_E_k_over_Ep0"),      # E_k: still creeping at the cap?
              "runout (L_inf - L0) / L0 (-), 99th-percentile front",
              "column a = 2, gamma_s = 0.01 N/m: runout against viscosity", ids=viscous,
              x="eta", stem="collapse_viscosity")
    comparison = lube_comparison(runs)       # once: every runout figure and the table use it
    _lube_plot(base, comparison, runs.get("dry_a2"))
    _runout_fronts_plot(base, comparison)
    _final_height_plot(base, comparison)
    _write_lube_table(base, comparison)
    _cohesion_plot(base, {quick: runs, not quick: _load(name, not quick)[1]})
    extra = _engine_twins(base, name, runs, "E_cx", "E_cx / E_p0 (-)", xscale=1,
                          xlabel="time (s)", norm=ep0)
    _table(base, name, runs, extra)


def _strain(ts, r):
    """The aggregate's nominal strain at each row: the top plate's travel over D (it
    accelerates uniformly over the ramp time, then moves at the wall speed)."""
    import numpy as np
    a = r["meta"]["scene_arguments"]
    D = r["meta"]["derived"]["scene"]["diameter"]
    v = a["wall_speed"]
    t_ramp = a["ramp"] * a["strain"] * D / v
    t = np.asarray(ts["time"])
    travel = np.where(t < t_ramp, 0.5 * v * t ** 2 / max(t_ramp, 1e-300), v * (t - 0.5 * t_ramp))
    return travel / D


def strength_figures(base, name, quick, runs):
    """The wet strength over Rumpf's sigma_R against the aggregate's size (seeds as error
    bars), and a quasi-static compression beside the 0.05 m/s one."""
    import numpy as np
    import pandas as pd
    key = lambda r: (r["row"]["scene_kwargs"]["n"], r["row"]["scene_kwargs"]["wall_speed"])
    seed = lambda r: r["row"]["scene_kwargs"].get("seed", 0)
    is_dry = lambda r: r["row"]["liquid"].get("gamma_s") == 0
    # the dry peak of each size, speed and packing: the inertial part the wet peak holds too.
    # Each wet row's excess is over the dry row of its own packing, so that the excess's spread
    # over packings carries both spreads (the dry peak varies 15 % between packings); a size
    # without that dry row takes the mean dry peak of its packings (dry_paired False)
    dry_of = {(*key(r), seed(r)): r["summary"]["peak_sigma_zz"] for r in runs.values() if is_dry(r)}
    dry_peaks = {}
    for (n, v, _), peak in dry_of.items():
        dry_peaks.setdefault((n, v), []).append(peak)
    dry = {k: float(np.mean(p)) for k, p in dry_peaks.items()}
    extra = {}
    for rid, r in runs.items():
        sr = r["meta"]["derived"]["scene"]["rumpf_stress"]
        if is_dry(r) or not sr > 0:
            continue
        s = r["summary"]
        extra[rid] = {"rumpf_stress": sr, "peak_over_rumpf": s["peak_sigma_zz"] / sr,
                      "plateau_over_rumpf": s["plateau_sigma_zz"] / sr,
                      "excess_peak_over_rumpf": (s["peak_sigma_zz"] - dry_of.get(
                          (*key(r), seed(r)), dry.get(key(r), np.nan))) / sr,
                      "dry_paired": (*key(r), seed(r)) in dry_of,
                      "inertial_number": r["meta"]["derived"]["scene"]["inertial_number"],
                      "diameter": r["meta"]["derived"]["scene"]["diameter"]}
    _table(base, name, runs, extra)
    if not extra:
        return
    groups = {}
    for rid in extra:
        groups.setdefault(key(runs[rid]), []).append(rid)
    stats = []
    sd = lambda y: float(np.std(y, ddof=1)) if len(y) > 1 else float("nan")
    for (n, v), ids in sorted(groups.items()):
        row = {"n": n, "wall_speed": v, "n_packings": len(ids), "rows": " ".join(ids),
               "inertial_number": float(np.mean([extra[i]["inertial_number"] for i in ids])),
               "dry_peak": dry.get((n, v), np.nan),
               "dry_peak_std": sd(dry_peaks.get((n, v), [])), "n_dry_packings": len(dry_peaks.get((n, v), [])),
               "excess_paired_by_packing": all(extra[i]["dry_paired"] for i in ids)}
        for m in ("peak_over_rumpf", "plateau_over_rumpf", "excess_peak_over_rumpf"):
            y = np.array([extra[i][m] for i in ids])
            row[f"{m}_mean"], row[f"{m}_std"] = float(y.mean()), sd(y)
        row["peak_sigma_zz_mean"] = float(np.mean([runs[i]["summary"]["peak_sigma_zz"] for i in ids]))
        stats.append(row)
    df = pd.DataFrame(stats)
    write_table(df, os.path.join(base, "strength_by_size_and_rate.csv"))
    from ..run.plots import plt
    v_main = paper_study(name, quick).base["scene_kwargs"]["wall_speed"]
    main = df[df["wall_speed"] == v_main]
    if len(main) >= 2:
        fig, ax = plt.subplots(figsize=(5.8, 4.2))
        for m, fmt, text in (("peak_over_rumpf", "o-", "peak / sigma_R"),
                             ("excess_peak_over_rumpf", "s--", "(peak - dry peak) / sigma_R")):
            ax.errorbar(main["n"], main[f"{m}_mean"], yerr=main[f"{m}_std"].fillna(0), fmt=fmt,
                        capsize=3, label=f"{text}, {v_main:g} m/s")
        slow = df[df["wall_speed"] != v_main]
        for _, r in slow.iterrows():
            ax.errorbar(r["n"] * 1.04, r["excess_peak_over_rumpf_mean"],
                        yerr=0 if np.isnan(r["excess_peak_over_rumpf_std"]) else r["excess_peak_over_rumpf_std"],
                        fmt="D", mfc="none", capsize=3, color="C3",
                        label=f"(peak - dry peak) / sigma_R, {r['wall_speed']:g} m/s (I = {r['inertial_number']:.1e})")
        ax.set_xscale("log")
        from matplotlib.ticker import NullFormatter, ScalarFormatter
        ax.set_xticks(sorted(main["n"]))
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("primary particles in the aggregate N (-)")
        ax.set_ylabel("compression strength / Rumpf's sigma_R (-)")
        ax.set_title("water-wet aggregate: strength against size, mean +- 1 std over packings\n"
                     "(the excess over the dry peak of each packing's own dry row)", fontsize=8)
        ax.legend(fontsize=7)
        _save(fig, os.path.join(base, "strength_vs_size.png"))
    _rate_plot(base, runs, extra, key, v_main)


def _rate_plot(base, runs, extra, key, v_main):
    """sigma_zz / sigma_R against strain, each speed at the size of the slow rows (seeds as
    thin lines): is the curve rate-independent below I = 1e-3?"""
    import numpy as np
    slow_n = {key(runs[r])[0] for r in extra if key(runs[r])[1] != v_main}
    if not slow_n:
        return
    n = min(slow_n)
    from ..run.plots import plt
    fig, ax = plt.subplots(figsize=(6, 4.2))
    speeds = sorted({key(runs[r])[1] for r in extra if key(runs[r])[0] == n}, reverse=True)
    for k, v in enumerate(speeds):
        ids = sorted(r for r in extra if key(runs[r]) == (n, v))
        for j, rid in enumerate(ids):
            ts = runs[rid]["ts"]
            ax.plot(_strain(ts, runs[rid]), _smooth(ts["sigma_zz"]) / extra[rid]["rumpf_stress"],
                    color=f"C{k}", lw=1.2 if j == 0 else 0.6, alpha=1 if j == 0 else 0.6,
                    label=f"{v:g} m/s, I = {extra[rid]['inertial_number']:.1e} ({len(ids)} packings)"
                    if j == 0 else None)
    ax.set_xlabel("nominal strain, plate travel / D (-)")
    ax.set_ylabel("sigma_zz / sigma_R (-), running mean")
    ax.set_title(f"water-wet aggregate of {n} grains: compression rate", fontsize=9)
    ax.legend(fontsize=7)
    _save(fig, os.path.join(base, "strength_rate.png"))


# each study's figures and tables, drawn from its finished rows
FIGURES = {"compression": compression_figures, "impact": impact_figures,
           "collapse": collapse_figures, "strength": strength_figures}


_ENSEMBLE_AXES = {"gamma_s": ("surface tension gamma_s (N/m)", "linear"),
                  "eta": ("liquid viscosity eta (Pa s)", "log")}


def _ensemble(base, name, runs, measures, ylabel, title, ids=None, x="gamma_s", stem=None):
    """Rows that differ by their packing's seed only (same liquid, same scene arguments, the
    study's engine): the mean, spread and range of each summary measure in `measures`, as a
    table (<stem>.csv, default <name>_ensemble), and the first against the liquid's `x`
    (gamma_s or eta) with error bars (one standard deviation) and each packing's value. `ids`,
    where given, names the rows whose seed twins (<id>_s1, ...) are grouped; other rows (a
    study's other sweeps) stay out."""
    import numpy as np
    import pandas as pd
    from ..physics.params import Liquid
    stem = stem or f"{name}_ensemble"
    xlabel, xscale = _ENSEMBLE_AXES[x]
    measures = (measures,) if isinstance(measures, str) else tuple(measures)
    measure = measures[0]                 # the one drawn, and the one rel_spread is of
    groups = {}
    for rid, r in runs.items():
        if r["row"]["backend"] is not None or any(m not in r["summary"] for m in measures):
            continue
        if ids is not None and re.sub(r"_s\d+$", "", rid) not in ids:
            continue
        kw = {k: v for k, v in r["row"]["scene_kwargs"].items() if k != "seed"}
        # never mix engines, model versions or an impact's stress sampling (a stale row run on
        # another engine stays apart; interval means and snapshots are two measures)
        stamp = r["summary"].get("row_stamp", {})
        key = json.dumps({"liquid": r["row"]["liquid"], "scene": kw, "engine": r["meta"]["backend"],
                          "model": stamp.get("model_version"),
                          "sampling": r["summary"].get("impact_stress_sampling")}, sort_keys=True)
        groups.setdefault(key, []).append(rid)
    rows = []
    for key, members in groups.items():
        if len(members) < 2:
            continue
        liq = runs[members[0]]["row"]["liquid"]
        full = Liquid(**liq)            # an empty cell is the default liquid's value
        row = {"gamma_s": full.gamma_s, "eta": full.eta, "liquid": _liquid_label(liq),
               "rows": " ".join(members), "n_packings": len(members)}
        for m in measures:
            y = np.array([runs[r]["summary"][m] for r in members])
            row.update({f"{m}_mean": y.mean(), f"{m}_std": y.std(ddof=1), f"{m}_min": y.min(),
                        f"{m}_max": y.max()})
        mean, std = row[f"{measure}_mean"], row[f"{measure}_std"]
        row["rel_spread"] = std / abs(mean) if mean else np.nan    # of the first measure
        # a runout still growing when the run met its cap is a lower bound: by how much, at the
        # most, over the runs still moving there (E_k above the column's rest threshold; a run
        # stopped at rest is final, its last sqrt(H0/g) is its coming to rest)
        if all("runout" in runs[r].get("ts", {}) for r in members):
            row["max_runout_drift_at_cap"] = max(
                (_runout_drift(runs[r]) for r in members if _moving_at_cap(runs[r]["summary"])),
                default=0.0)
        rows.append(row)
    if not rows:
        return
    df = pd.DataFrame(rows).sort_values(x)
    write_table(df, os.path.join(base, f"{stem}.csv"))
    from ..run.plots import plt
    fig, ax = plt.subplots(figsize=(5, 4))
    lo, hi = int(df["n_packings"].min()), int(df["n_packings"].max())
    ax.errorbar(df[x], df[f"{measure}_mean"], yerr=df[f"{measure}_std"], fmt="o-", capsize=4,
                label=f"mean +- 1 std over {lo if lo == hi else f'{lo}-{hi}'} packings (seeds)")
    # each packing too: with three, a split group (one column fails, two stand) shows as one
    members = [(v, r) for v, rs in zip(df[x], df["rows"]) for r in rs.split()]
    ax.plot([v for v, _ in members], [runs[r]["summary"][measure] for _, r in members], ".",
            color="0.35", ms=5, label="each packing")
    if measure == "final_runout" and "max_runout_drift_at_cap" in df:
        moving = df[df["max_runout_drift_at_cap"] > RUNOUT_DRIFT_FINAL]
        if len(moving):
            ax.plot(moving[x], moving[f"{measure}_mean"], "^", ms=12, mfc="none", color="C3",
                    label=f"still growing at the cap (> {100 * RUNOUT_DRIFT_FINAL:g} % over\n"
                          "the last sqrt(H0/g)): a lower bound")
    ax.set_xscale(xscale)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    _save(fig, os.path.join(base, f"{stem}.png"))


def _rumpf_plot(base, runs, ids, dry_peak):
    """Peak stress against surface tension beside Rumpf's estimate (plus the dry peak)."""
    from ..run.plots import plt
    g = [runs[r]["row"]["liquid"].get("gamma_s", 0.072) for r in ids]
    peak = [runs[r]["summary"]["peak_sigma_zz"] for r in ids]
    sr = [runs[r]["meta"]["derived"]["scene"]["rumpf_stress"] for r in ids]
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(g, peak, "o-", label="peak sigma_zz (running mean), this model")
    ax.plot(g, [dry_peak + s for s in sr], "k--", label="dry peak + Rumpf sigma_R = phi Z xi d / (2 pi d^2)")
    ax.set_xlabel("surface tension gamma_s (N/m)")
    ax.set_ylabel("peak vertical stress (Pa)")
    ax.set_title("compression strength against Rumpf's estimate", fontsize=9)
    ax.legend(fontsize=7)
    _save(fig, os.path.join(base, "compression_peak_vs_rumpf.png"))   # atomic: temporary name, then rename


RUNOUT_ROWS = "runout_a"        # the dry runout rows: L0 = 10.5 d at every a (QUICK: 200 grains)


def _dry_runouts(runs):
    """The dry runout rows on the study's engine, seeds included."""
    return [r for rid, r in runs.items() if rid.startswith(RUNOUT_ROWS) and r["row"]["backend"] is None]


def _measured(r):
    """One runout row's aimed and measured a, its runouts (three fronts), final height / L0."""
    from ..scenes.measures import FRONT_PERCENTILES
    sc, s = r["meta"]["derived"]["scene"], r["summary"]
    out = {"aim": r["row"]["scene_kwargs"]["aspect"], "a": sc["aspect_ratio"],
           "height_over_L0": s["final_height_over_H0"] * sc["H0"] / sc["L0"],
           "L0_over_d": sc["L0"] / r["meta"]["derived"]["d_mean"],
           "at_rest": bool(s.get("stopped_at_rest")),
           "runout_drift": _runout_drift(r)}
    for q in FRONT_PERCENTILES:
        out[f"runout_{q}"] = s.get(f"final_runout_{q}", s["final_runout"] if q == 99 else float("nan"))
    return out


RUNOUT_DRIFT_FINAL = 0.01     # a capped run's runout moving less than this is final


def _moving_at_cap(summary):
    """A column run that met its time cap with its grains still moving (a viscous row, which
    runs its whole time, can be at rest at its end all the same)."""
    from ..scenes import REST_THRESHOLD
    return (not summary.get("stopped_at_rest")
            and summary.get("final_E_k_deposit_over_Ep0", math.inf) > REST_THRESHOLD)


def _runout_drift(r):
    """How much the 99th-percentile runout still moved over the run's last sqrt(H0/g),
    relative to it: a run that ended on its cap, not at rest, is final to this."""
    import numpy as np
    ts, H0 = r["ts"], r["meta"]["derived"]["scene"]["H0"]
    t, y = np.asarray(ts["time"]), np.asarray(ts["runout"])
    k = int(np.searchsorted(t, t[-1] - math.sqrt(H0 / 9.81)))
    return float(np.max(np.abs(y[k:] - y[-1])) / max(abs(y[-1]), 1e-300))


def lube_comparison(runs):
    """Per aimed aspect ratio: mean measured a, the runout's mean, spread and range at each
    front percentile, the final height, Lube's value and the deviation; and, per front, the
    exponent fitted above a = 2.8 (every packing a point); and the points."""
    import numpy as np
    from ..scenes.measures import FRONT_PERCENTILES
    from .laws import LUBE_2005, lube_regime, lube_runout
    pts = [_measured(r) for r in _dry_runouts(runs)]
    groups = {}
    for m in pts:
        groups.setdefault(m["aim"], []).append(m)
    sd = lambda y: float(np.std(y, ddof=1)) if len(y) > 1 else float("nan")
    table = []
    for aim, g in sorted(groups.items()):
        a = np.array([m["a"] for m in g])
        y = np.array([m["runout_99"] for m in g])
        h = np.array([m["height_over_L0"] for m in g])
        law = float(lube_runout(a.mean()))
        row = {"aspect_aimed": aim, "a_mean": float(a.mean()), "n_packings": len(g),
               "L0_over_d": float(np.mean([m["L0_over_d"] for m in g])),
               "all_at_rest": all(m["at_rest"] for m in g),
               "max_runout_drift": max(m["runout_drift"] for m in g),
               "runout_mean": float(y.mean()), "runout_std": sd(y), "runout_min": float(y.min()),
               "runout_max": float(y.max()), "lube_regime": lube_regime(a.mean()), "lube_runout": law,
               "mean_vs_lube": float(y.mean() / law - 1) if np.isfinite(law) else float("nan"),
               "height_over_L0_mean": float(h.mean()), "height_over_L0_std": sd(h)}
        for q in FRONT_PERCENTILES:
            yq = np.array([m[f"runout_{q}"] for m in g])
            row[f"runout_{q}_mean"], row[f"runout_{q}_std"] = float(yq.mean()), sd(yq)
        table.append(row)
    fits = {}
    for q in FRONT_PERCENTILES:
        fits[q] = exponent_fit([(m["aim"], m["a"], m[f"runout_{q}"]) for m in pts
                                if m["a"] >= LUBE_2005["high_a_min"]
                                and np.isfinite(m[f"runout_{q}"])])
    return table, fits, pts


def exponent_fit(points):
    """The power law through (aimed a, measured a, runout) points, or None where the points
    cannot fix a slope: fewer than 3, or all from one aimed aspect ratio (the seeds' measured a
    scatter by a percent, and a slope through that scatter is noise, not an exponent)."""
    import numpy as np
    from .laws import fit_power_law
    if len(points) < 3 or len({aim for aim, _, _ in points}) < 2:
        return None
    _, a, y = np.array(points, dtype=float).T
    return fit_power_law(a, y)


def _fit_label(fit):
    return f"exponent {fit['b']:.2f} (95 %: {fit['b_lo']:.2f} to {fit['b_hi']:.2f}, {fit['n']} runs)"


def _lube_plot(base, comparison, other_size=None):
    """Dry runout against aspect ratio beside Lube et al. (2005), both published branches,
    and Balmforth & Kerswell's (2005) exponents as slopes; other_size: the dry a = 2 row of
    figure 6 (another L0 / d), drawn apart."""
    import numpy as np
    from ..run.plots import plt
    from .laws import BALMFORTH_KERSWELL_2005 as BK, LUBE_2005 as L, lube_runout
    table, fits, pts = comparison
    if len(table) < 2:
        return
    fit = fits[99]
    n_rest = sum(m["at_rest"] for m in pts)
    drift = max(m["runout_drift"] for m in pts if not m["at_rest"]) if n_rest < len(pts) else 0.0
    rest = (f"all {len(pts)} at rest, E_k / E_p0 < 1e-5" if n_rest == len(pts) else
            f"{n_rest} of {len(pts)} at rest; the others ended on their cap with the runout "
            f"moving < {100 * drift:.1f} % over the last sqrt(H0/g)")
    fig, ax = plt.subplots(figsize=(6, 4.6))
    a_max = max(t["a_mean"] for t in table) * 1.1
    a_lo = np.linspace(0.3, L["low_a_max"], 50)
    a_hi = np.linspace(L["high_a_min"], max(a_max, 4.0), 50)
    ax.plot(a_lo, lube_runout(a_lo), "k--", label=f"Lube et al. 2005: {L['low_coefficient']} a")
    ax.plot(a_hi, lube_runout(a_hi), "k-.", label=f"Lube et al. 2005: {L['high_coefficient']} a^(2/3)")
    ax.axvspan(L["low_a_max"], L["high_a_min"], color="0.92", label="transition (no published law)")
    # Balmforth & Kerswell: slopes only, through the fit (or Lube's law) at a = 2.8
    y0 = fit["c"] * L["high_a_min"] ** fit["b"] if fit else float(lube_runout(L["high_a_min"]))
    for key, ls, text in (("narrow", (0, (1, 1)), "narrow slot"), ("wide", (0, (5, 1)), "wide channel")):
        b = BK[f"{key}_exponent"]
        ax.plot(a_hi, y0 * (a_hi / L["high_a_min"]) ** b, color="0.5", ls=ls, lw=1,
                label=f"Balmforth & Kerswell 2005, {text}: slope a^{b:g} +- {BK[f'{key}_error']:g}")
    ax.plot([m["a"] for m in pts], [m["runout_99"] for m in pts], ".", color="C0", alpha=0.4,
            label="one packing (seed)")
    L0s = [t["L0_over_d"] for t in table]
    L0_text = f"{min(L0s):.1f}" if max(L0s) < 1.05 * min(L0s) else f"{min(L0s):.1f} to {max(L0s):.1f}"
    for i, t in enumerate(table):
        m, e = t["runout_mean"], t["runout_std"]
        ax.errorbar(t["a_mean"], m, yerr=e if np.isfinite(e) else None, fmt="o", color="C0", capsize=3,
                    label=f"this model, dry, L0 = {L0_text} d: mean +- 1 std over seeds"
                    if i == 0 else None)
    o = _measured(other_size) if other_size is not None else None
    near = [t for t in table if abs(t["aspect_aimed"] - o["aim"]) < 1e-9] if o else []
    if o and not (near and abs(near[0]["L0_over_d"] / o["L0_over_d"] - 1) < 0.1):
        ax.plot(o["a"], o["runout_99"], "s", mfc="none", color="C3",
                label=f"dry, L0 = {o['L0_over_d']:.1f} d (fig. 6 column), one packing")
    if fit is not None:
        ax.plot(a_hi, fit["c"] * a_hi ** fit["b"], "C1:", lw=2, label=f"fit above a = 2.8: {_fit_label(fit)}")
    _aspect_axes(ax, "runout (L - L0) / L0 (-), front: 99th percentile",
                 f"dry column collapse, periodic in y, against published laws\n(deposits: {rest})")
    ax.legend(fontsize=6, loc="lower right")
    _save(fig, os.path.join(base, "collapse_runout_scaling.png"))   # atomic: temporary name, then rename


def _aspect_axes(ax, ylabel, title):
    """Log-log axes against the aspect ratio (power laws are lines), plain-number ticks."""
    from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks([0.5, 1, 2, 3, 5, 8])
    ax.yaxis.set_major_locator(LogLocator(subs=(1, 2, 5)))
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(FormatStrFormatter("%g"))
        axis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("aspect ratio a = H0 / L0 (-)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=8)


def _runout_fronts_plot(base, comparison):
    """How the runout depends on the front's definition: three percentiles of x + R."""
    import numpy as np
    from ..run.plots import plt
    from ..scenes.measures import FRONT_PERCENTILES
    table, fits, _ = comparison
    if len(table) < 2:
        return
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    a = [t["a_mean"] for t in table]
    for k, q in enumerate(FRONT_PERCENTILES):
        name = "foremost grain" if q == 100 else f"{q}th percentile"
        fit = fits[q]
        ax.errorbar(a, [t[f"runout_{q}_mean"] for t in table],
                    yerr=[t[f"runout_{q}_std"] if np.isfinite(t[f"runout_{q}_std"]) else 0 for t in table],
                    fmt="os^"[k] + "-", capsize=3, color=f"C{k}",
                    label=f"front = {name}" + (f"; above a = 2.8: {_fit_label(fit)}" if fit else ""))
    _aspect_axes(ax, "runout (L - L0) / L0 (-), mean +- 1 std over seeds",
                 "dry runout: the front's definition (percentile of the grains' x + R)")
    ax.legend(fontsize=6)
    _save(fig, os.path.join(base, "collapse_runout_fronts.png"))


def _final_height_plot(base, comparison):
    """The deposit's final height over L0 against a (the column's own height H0 / L0 = a
    as the line of no collapse)."""
    import numpy as np
    from ..run.plots import plt
    table = comparison[0]
    if len(table) < 2:
        return
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    a = np.array([t["a_mean"] for t in table])
    e = [t["height_over_L0_std"] if np.isfinite(t["height_over_L0_std"]) else 0 for t in table]
    ax.errorbar(a, [t["height_over_L0_mean"] for t in table], yerr=e, fmt="o-", capsize=3,
                label="this model, dry: mean +- 1 std over seeds")
    aa = np.linspace(0.8 * a.min(), 1.1 * a.max(), 50)
    ax.plot(aa, aa, "k:", label="H = H0 (no collapse)")
    _aspect_axes(ax, "final height H_inf / L0 (-)", "dry column collapse: the deposit's height")
    ax.legend(fontsize=7)
    _save(fig, os.path.join(base, "collapse_final_height.png"))


def _write_lube_table(base, comparison):
    import pandas as pd
    table, fits, _ = comparison
    if not table:
        return
    df = pd.DataFrame(table)
    for q, fit in fits.items():
        for k, v in (fit or {}).items():
            df[f"fit_above_2p8_front{q}_{k}"] = v
    write_table(df, os.path.join(base, "collapse_lube_comparison.csv"))


def _cohesion_plot(base, runs_by_quick):
    """Wet runout over the dry runout of the same column against H0 / l, both sizes.

    l = gamma_s cos(theta) / (rho g d): Rumpf's cohesion phi Z xi / (2 pi d) over the weight
    per unit height rho phi g is the cohesive length Z l (Z the wet coordination, 5-6), so
    H0 / l is the column's height over its cohesive length up to Z. A column with small
    H0 / l stands, one with large H0 / l collapses as if dry. Both sizes on one plot: if
    H0 / l orders them, the size dependence is this one number."""
    import math
    import numpy as np
    from ..run.plots import plt
    fig, ax = plt.subplots(figsize=(5.5, 4))
    drawn = False
    for quick, runs in sorted(runs_by_quick.items()):
        dry = runs.get("dry_a2")
        wet = [r for rid, r in runs.items() if rid in ("g010_a2", "g025_a2", "g050_a2", "g072_a2")]
        if dry is None or not wet:
            continue
        x, y, moving = [], [], []
        for r in wet:
            der, rho = r["meta"]["derived"], r["meta"]["params"]["material"]["rho"]
            # xi = 2 pi gamma_s cos(theta); the column scene's g is 9.81 m/s^2
            ell = der["xi"] / (2 * math.pi * rho * 9.81 * der["d_mean"])
            x.append(der["scene"]["H0"] / ell)
            y.append(r["summary"]["final_runout"] / dry["summary"]["final_runout"])
            # still moving at the end: the runout is a lower bound
            moving.append(r["ts"]["E_k"].iloc[-1] / r["ts"]["E_p"].iloc[0] > 1e-4)
        x, y, moving = map(np.array, (x, y, moving))
        n = dry["meta"]["derived"]["n_particles"]      # mobile grains (the bed is fixed)
        c, lab = ("C1", "QUICK") if quick else ("C0", "study size")
        ax.plot(x[~moving], y[~moving], "o", color=c, label=f"{lab}: {n} grains, at rest")
        if moving.any():
            ax.plot(x[moving], y[moving], "o", mfc="none", color=c,
                    label=f"{lab}: still moving at the end (lower bound)")
        drawn = True
    if not drawn:
        plt.close(fig)
        return
    ax.set_xscale("log")
    from matplotlib.ticker import LogLocator, ScalarFormatter
    ax.xaxis.set_major_locator(LogLocator(subs=(1, 2, 5)))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.axhline(1.0, color="k", ls=":", lw=0.8, label="dry runout")
    ax.set_xlabel("H0 / l, l = gamma_s cos(theta) / (rho g d) (-)")
    ax.set_ylabel("runout / dry runout of the same column (-)")
    ax.set_title("wet column, a = 2: collapse or stand, both sizes", fontsize=9)
    ax.legend(fontsize=7)
    _save(fig, os.path.join(base, "collapse_cohesion.png"))   # atomic: temporary name, then rename


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python3 -m wetlib.drivers.study", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cmd", choices=["todo", "status", "run", "figure", "submit", "restamp"])
    ap.add_argument("name", choices=sorted(STUDIES))
    ap.add_argument("row", nargs="?")
    from ..engines import backends
    ap.add_argument("--backend", default=DEFAULT_BACKEND, choices=backends.names())
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--stale", action="store_true", help="todo: re-run stale rows too")
    ap.add_argument("--threads", type=int, default=1,
                    help="run, submit: the fast engine's threads (same result for every count)")
    ap.add_argument("--partition", help="submit: the Slurm partition")
    ap.add_argument("--account", help="submit: the Slurm account")
    ap.add_argument("--dry-run", action="store_true", help="submit: print the scripts only")
    ap.add_argument("--again", action="store_true", help="run: a row that is done too")
    a = ap.parse_args(argv)
    # scancel and Slurm's time limit send SIGTERM: the row stops cleanly (exit 143)
    from ..cli import exit_status
    return exit_status(lambda: _command(a, ap), kept="this row wrote nothing (an earlier result is kept)")


def _command(a, ap):
    if a.cmd == "todo":
        print(" ".join(todo(a.name, a.quick, a.backend, a.stale)))
        return 0
    if a.cmd == "status":            # make's view, plus Slurm's where rows were submitted
        from .slurm import status as slurm_status
        slurm_status(paper_study(a.name, a.quick), a.backend)
        return 0
    if a.cmd == "submit":
        from .slurm import submit
        submit(paper_study(a.name, a.quick), a.backend, a.threads, a.partition, a.account, a.dry_run)
        return 0
    if a.cmd == "run":
        if not a.row:
            ap.error("run needs a row id")
        rows = read_rows(a.name, a.quick)
        if a.row not in rows:
            raise ParameterError(f"row = {a.row!r} is not in studies/{a.name}.csv")
        row_dir = os.path.join(out_dir(a.name, a.quick), a.row)
        if not a.again and run_state(row_dir, rows[a.row], a.backend)[0] == "done":
            print(done_line(a.name, a.row), file=sys.stderr)
            return 0
        from .same_run import copy_twin
        if not a.again and copy_twin(rows[a.row], a.backend, a.quick, row_dir):
            return 0
        from ..cli import set_threads
        set_threads(rows[a.row]["backend"] or a.backend, a.threads)
        run(a.name, a.row, a.backend, a.quick, rows)
        return 0
    if a.cmd == "restamp":
        restamp(a.name, a.quick)
        return 0
    return figure(a.name, a.quick)


if __name__ == "__main__":
    sys.exit(main())
