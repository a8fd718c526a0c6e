"""The scenes' cost factors beside the bench's aggregate (drivers/scene_costs.py), measured on
the committed study rows: up to date, applied where they were measured, and an improvement."""
import csv
import io

import numpy as np

from wetlib.drivers import scene_costs, study_commands


def test_the_committed_cost_factors_are_written_from_the_committed_rows():
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=scene_costs.COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(scene_costs.table())
    with open(scene_costs.CSV) as f:
        assert f.read() == out.getvalue(), "./wetdem report writes results/bench/scene_costs.csv again"


def test_a_large_row_takes_its_kinds_factor_and_a_small_one_none():
    parts = ("normal", "tangential")
    measured = {(r["scene"], r["backend"], r["wet"], r["parts"]): float(r["factor"])
                for r in scene_costs.table()}
    f = scene_costs.factor("column", "fast", False, parts, 3000)
    assert f == measured[("column", "fast", 0, "-")] and f > 1.5   # a dense, flowing pile
    assert scene_costs.factor("column", "fast", False, parts, 20) == 1.0
    # a kind of fewer than MIN_ROWS rows (one paused row would set it) and a part no committed
    # row has: the cost of the kind without the extra part
    assert scene_costs.factor("column", "fast", False, parts + ("no_such_part",), 3000) == f
    assert scene_costs.factor("no_such_scene", "fast", False, parts, 3000) == 1.0
    few = [r for r in scene_costs.table() if r["rows"] < scene_costs.MIN_ROWS and r["parts"] != "-"]
    for r in few:
        extra = tuple(r["parts"].split("+"))
        base = [float(b["factor"]) for b in scene_costs.table()
                if (b["scene"], b["backend"], b["wet"], b["parts"]) == (r["scene"], r["backend"], r["wet"], "-")
                and b["rows"] >= scene_costs.MIN_ROWS]
        base = base[0] if base else None
        assert scene_costs.factor(r["scene"], r["backend"], bool(r["wet"]), parts + extra, 3000) \
            == (base if base is not None else 1.0)
    plain = study_commands.estimate_s(3000, 1000, "fast", False)
    assert study_commands.estimate_s(3000, 1000, "fast", False, factor=f) == f * plain


def test_the_factor_predicts_a_new_row_better_than_the_bench_rate_alone():
    """Each row's loop predicted with the factor of the other rows of its kind (leave one out)
    against the bench-rate model alone: the median error in log, for every kind whose rows
    run far from the bench's rate."""
    for k, r in scene_costs.row_ratios().items():
        r = np.asarray(r, float)
        if len(r) < 3 or abs(np.log(np.median(r))) < np.log(1.5):
            continue
        alone = np.median(np.abs(np.log(r)))
        corrected = np.median([abs(np.log(x / np.median(np.delete(r, i)))) for i, x in enumerate(r)])
        assert corrected < 0.5 * alone, (k, corrected, alone)
