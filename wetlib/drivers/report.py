"""`./wetdem report`: results/REPORT.md, the paper's studies in numbers, from the committed rows.

Every number is computed when the report is written, from each row's summary.json: the mean
over the packings of a row group (the rows that differ by their seed alone), the standard
deviation, the range and n. Nothing is typed by hand, so nothing can go stale: a test writes
the report again and requires it byte for byte equal to the committed one. The README and
docs quote their numbers from here. The report holds no date, host or commit: the same rows
always give the same file.
"""
from __future__ import annotations

import math
import os
import re

import numpy as np

from . import study, study_figures
from ..run import atomic

REPORT = os.path.join(study.ROOT, "results", "REPORT.md")
UNITS = {"peak_sigma_zz": "Pa", "plateau_sigma_zz": "Pa", "time_of_peak": "s",
         "final_runout": "L0", "final_height_over_H0": "-", "peak_E_cx_over_Ep0": "-",
         "final_E_k_over_Ep0": "-", "settled_largest_fragment": "share of the mass",
         "settled_n_singles": "grains", "settled_n_clusters": "-",
         "bridges_ruptured": "-", "max_energy_budget_error": "-",
         "touchdown_spike_sigma_zz": "Pa", "hump_sigma_zz": "Pa", "hump_sigma_zz_half_window": "Pa",
         "hump_sigma_zz_twice_window": "Pa", "hump_sigma_zz_snapshot": "Pa"}
SIZES = ((False, "study size"), (True, "QUICK size"))


def _cell(values):
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    if not len(x):
        return "-"
    if len(x) == 1:
        return f"{x[0]:.4g} (n = 1)"
    return (f"{x.mean():.4g} ± {x.std(ddof=1):.2g} [{x.min():.4g}, {x.max():.4g}] "
            f"(n = {len(x)})")


def package_studies():
    """The paper's four studies, then every other study file in studies/, by name."""
    from .study_file import PACKAGE_STUDIES
    others = sorted(f[:-5] for f in os.listdir(PACKAGE_STUDIES)
                    if f.endswith(".toml") and f[:-5] not in study.STUDIES)
    return list(study.STUDIES) + others


def _read(name, quick):
    from . import study_file
    if name in study.STUDIES:
        return study.paper_study(name, quick)
    return study_file.read(os.path.join(study_file.PACKAGE_STUDIES, f"{name}.toml"), quick)


def study_section(name, quick):
    """The markdown table of one study at one size: a line a row group."""
    st = _read(name, quick)
    table = study_figures.rows_table(st, study.DEFAULT_BACKEND)
    done = table[table.status == "done"]
    measures = [m for m in study_figures.SCENE_MEASURES[st.scene] + ["max_energy_budget_error"]
                if m in done and done[m].notna().any()]
    lines = [f"### {name}, {dict(SIZES)[quick]}: {len(done)} of {len(table)} rows done", ""]
    if done.empty:
        return lines + ["(no row is done)", ""]
    lines.append("| row group | engine | " + " | ".join(f"{m} ({UNITS.get(m, '-')})" for m in measures)
                 + " |")
    lines.append("| --- | --- |" + " --- |" * len(measures))
    for _, g in done.groupby("group", sort=False):
        label = re.sub(r"_s\d+$", "", g.iloc[0]["id"])
        cells = [_cell(g[m].astype(float)) for m in measures]
        lines.append(f"| {label} | {g.iloc[0]['engine']} | " + " | ".join(cells) + " |")
    return lines + [""]


def estimate_lines():
    """`plan`'s estimate of each row's loop (summary estimate_s) against its measured loop
    (wall_s), a line a study and size: the test of the estimate is a tiny study, and this is
    where the cost model stands at the sizes that are run. Copied rows (same_run.py) ran
    elsewhere and are left out; rows from before the estimate was recorded have none."""
    import json
    lines = ["## plan's estimates against the measured run time", "",
             "Each row's loop as `plan` estimated it (the engine's bench rate times its grains and",
             "steps, plus the measured overheads) against the loop's measured wall time, on the",
             "machine that ran it (two cores, the other one mostly running another row; a row",
             "paused meanwhile counts its pause).", "",
             "| study | size | rows | measured / estimated: median | min | max |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name in package_studies():
        for quick, size in SIZES:
            st = _read(name, quick)
            ratios = []
            for rid in st.rows:
                try:
                    with open(os.path.join(st.row_dir(rid), "summary.json")) as f:
                        s = json.load(f)
                except (OSError, ValueError):
                    continue
                if s.get("estimate_s") and s.get("wall_s") and "same_run_as" not in s:
                    ratios.append(s["wall_s"] / s["estimate_s"])
            if ratios:
                lines.append(f"| {name} | {size} | {len(ratios)} | {np.median(ratios):.2f} | "
                             f"{min(ratios):.2f} | {max(ratios):.2f} |")
    return lines + [""]


def text():
    out = ["# Results report", "",
           "Written by `./wetdem report` from the committed rows' summary.json files; do not edit",
           "(a test writes it again and requires it byte for byte equal). A row group is the rows",
           "of one definition on different packings (seeds). Each cell: mean ± sample std",
           "[min, max] (n). Definitions of the rows: `studies/*.toml` and `studies/*.csv`;",
           "what each measure is: docs/paper_studies.md. The paper's four studies come first,",
           "then the package's other study files.", ""]
    for name in package_studies():
        out.append(f"## {name}")
        out.append("")
        for quick, _ in SIZES:
            out += study_section(name, quick)
    out += estimate_lines()
    return "\n".join(out)


def write(path=REPORT):
    """REPORT.md, and results/bench/scene_costs.csv from the same rows (scene_costs.py)."""
    from . import scene_costs
    atomic.write_text(path, text())
    if path == REPORT:
        scene_costs.write()
    return path
