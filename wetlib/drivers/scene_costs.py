"""What a scene's step costs beside the bench's aggregate, measured on the committed study rows.

`plan` estimates a row's loop from the engine's bench rate (results/bench/bench.csv: the
1000-grain aggregate). The scenes differ from it: a settled column touches at every grain
where the dry aggregate's grains barely touch (`contacts_per_grain`), it flows, so its
neighbour list is built again often, and a rolling spring adds its work to every contact.
Each committed row records its measured loop (summary wall_s) and its steps: the cost factor
of a kind of row is the median, over the committed rows of that kind, of the measured loop
over the bench-rate model on the row's own steps (study_commands.estimate_s, factor 1). A kind
is the scene, the engine, wet or dry and the law's parts beyond the paper's; a kind takes its
own factor from MIN_ROWS rows on (before, its kind without the extra parts'). Only rows of
MIN_GRAINS grains or more are measured, and only such rows take a factor: below, the per-step
and per-row overheads that study_commands measured at 20 grains dominate, and the bench's
rate is not what is off.

`results/bench/scene_costs.csv` holds, a kind a line: its rows, the factor, the quartiles, and
the median error of the corrected model on each row with the factor taken from the others
(leave one out: the error a new row of that kind can expect). `./wetdem report` writes it
again with the report, and a test requires it up to date. The rows ran on this 2-core machine,
mostly beside another row; a row paused meanwhile counts its pause (the median keeps such
rows from moving the factor). Copied rows (same_run.py), rows of an engine the estimate does
not know and rows whose parameters no longer validate are left out.
"""
from __future__ import annotations

import csv
import json
import os

import numpy as np

from . import study_file
from ..engines.backends import CLASSICAL     # the paper's parts: a kind names only the others

CSV = os.path.join(study_file.ROOT, "results", "bench", "scene_costs.csv")
COLUMNS = ("scene", "backend", "wet", "parts", "rows", "factor", "q25", "q75",
           "median_abs_error_leave_one_out")
MIN_GRAINS = 1000           # the bench aggregate's size
MIN_ROWS = 3                # a median of fewer rows is one row's accident (a pause, a busy core)


def kind(scene, backend, wet, parts):
    """The kind of a row (module docstring): parts beyond the paper's, joined by '+'."""
    extra = "+".join(p for p in parts if p not in CLASSICAL) or "-"
    return scene, backend, bool(wet), extra


def row_ratios(results=None):
    """{kind: [measured loop / bench-rate model]} over the committed study rows."""
    from . import study_commands as sc
    from ..physics import law
    from ..physics.params import Params
    base = results or os.path.join(study_file.PACKAGE_RESULTS, "studies")
    out = {}
    for path in sorted(os.listdir(base)):
        folder = os.path.join(base, path)
        for rid in sorted(os.listdir(folder)) if os.path.isdir(folder) else ():
            d = os.path.join(folder, rid)
            try:
                with open(os.path.join(d, "summary.json")) as f:
                    s = json.load(f)
                with open(os.path.join(d, "params.json")) as f:
                    m = json.load(f)
                params = Params.from_dict(m["params"])
                grains = m["derived"]["n_particles"] + m["derived"]["n_fixed"]
                wall, steps, be = float(s["wall_s"]), int(s["n_steps"]), m["backend"]
            except (OSError, ValueError, KeyError, TypeError):
                continue
            if ("same_run_as" in s or wall <= 0 or steps <= 0 or be not in sc.STEP_S
                    or grains < MIN_GRAINS):
                continue
            wet = not params.liquid.is_dry
            model = sc.estimate_s(grains, steps, be, wet, params.numerics.bridge_every,
                                  factor=1.0)
            k = kind(m["scene"], be, wet, law.needed(params))
            out.setdefault(k, []).append(wall / model)
    return out


def table(results=None):
    """The lines of scene_costs.csv (module docstring), sorted by kind."""
    lines = []
    for k, r in sorted(row_ratios(results).items()):
        r = np.asarray(r, float)
        loo = [abs(np.log(x / np.median(np.delete(r, i)))) for i, x in enumerate(r)] if len(r) > 1 else []
        lines.append(dict(zip(COLUMNS, (*k[:2], int(k[2]), k[3], len(r), _g(np.median(r)),
                                        _g(np.quantile(r, 0.25)), _g(np.quantile(r, 0.75)),
                                        _g(np.expm1(np.median(loo))) if loo else ""))))
    return lines


def _g(x):
    return f"{x:.3g}"


def write(path=CSV, results=None):
    from ..run import atomic
    with atomic.replacing(path) as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(table(results))
    return path


def factor(scene, backend, wet, parts, grains, path=CSV):
    """The cost factor of this kind of row: 1 below MIN_GRAINS; a kind with extra parts and
    fewer than MIN_ROWS committed rows takes its kind without them (an extra part adds work: the
    lower bound), and 1 where neither has that many rows."""
    if grains < MIN_GRAINS:
        return 1.0
    want = kind(scene, backend, wet, parts)
    try:
        with open(path, newline="") as f:
            known = {(r["scene"], r["backend"], bool(int(r["wet"])), r["parts"]): float(r["factor"])
                     for r in csv.DictReader(f) if int(r["rows"]) >= MIN_ROWS}
    except (OSError, KeyError, ValueError):
        return 1.0
    return known.get(want, known.get(want[:3] + ("-",), 1.0))
