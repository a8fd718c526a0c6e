"""The speed-up figure's pieces (wetlib/drivers/speedup.py): the Amdahl fit recovers a known
serial fraction, the figure is drawn from a table, and --threads above the free cores warns in
one line. (The speeds themselves are measured by `make bench-speedup`, not here.)"""
import json

import pytest

from wetlib import cli
from wetlib.drivers import speedup


def amdahl(f, p):
    return 1.0 / (f + (1.0 - f) / p)


@pytest.mark.parametrize("f", [0.0, 0.07, 0.3])
def test_amdahl_fit_recovers_the_serial_fraction(f):
    pts = [(p, amdahl(f, p)) for p in (1, 2, 4, 8, 16)]
    assert speedup.amdahl_fraction(pts) == pytest.approx(f, abs=1e-12)
    # a single point (a two-core machine) fixes f exactly
    assert speedup.amdahl_fraction([(2, amdahl(f, 2))]) == pytest.approx(f, abs=1e-12)
    assert speedup.amdahl_fraction([(1, 1.0)]) is None


def test_busy_cores_is_a_share_of_the_cores():
    b = speedup.busy_cores(0.05)
    assert b is None or -1e-9 <= b <= (__import__("os").cpu_count() or 1) + 1e-9


def test_figure_and_busy_cost_from_a_table(tmp_path):
    rows = []
    for n, f in ((20000, 0.05), (100000, 0.02)):
        for p in (1, 2):
            s = amdahl(f, p)
            rows.append({"grains": n, "threads": p, "busy_cores": 0, "others_load": 0.0,
                         "wall_s": 1.0 / s, "n_steps": 100, "particle_steps_per_s": n * 100 * s,
                         "speedup": s, "speedup_min": s * 0.98, "speedup_max": s * 1.02,
                         "efficiency": s / p, "repeats": 3})
    rows.append(dict(rows[1], busy_cores=1, speedup=0.74, speedup_min=0.7, speedup_max=0.8))
    with open(tmp_path / "speedup.csv", "w") as fh:
        fh.write(",".join(speedup.COLUMNS) + "\n")
        for r in rows:
            fh.write(",".join(str(r[c]) for c in speedup.COLUMNS) + "\n")
    (tmp_path / "speedup.json").write_text(json.dumps(
        {"serial_fraction_amdahl": {"20000": 0.05, "100000": 0.02}, "cores": 2,
         "git_commit": "0123456789"}))
    speedup.figure(str(tmp_path))
    assert (tmp_path / "speedup.png").stat().st_size > 10000
    assert speedup.busy_cost(str(tmp_path)) == (2, 1, 0.74)
    assert speedup.busy_cost(str(tmp_path / "missing")) is None


def test_the_committed_table_is_its_csv():
    """results/bench/speedup.md, which the docs link to, is what its csv gives today."""
    import os
    out = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results",
                       "bench")
    with open(os.path.join(out, "speedup.md")) as f:
        assert f.read() == speedup.table(out)


def test_threads_above_the_free_cores_warn_in_one_line(monkeypatch, capsys):
    from wetlib.engines.fast import max_threads, set_threads
    if max_threads() < 2:
        pytest.skip("one core: --threads 2 is refused before any warning")
    monkeypatch.setattr(speedup, "free_cores", lambda sample_s=0.25: 0.4)
    monkeypatch.setattr(speedup, "busy_cost", lambda out=None: (2, 1, 0.74))
    try:
        cli.set_threads("fast", 2)
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("warning: --threads 2 with about 0.4 of")
        assert "ran 0.74x one thread" in err[0]
        monkeypatch.setattr(speedup, "free_cores", lambda sample_s=0.25: 2.0)
        cli.set_threads("fast", 2)
        assert capsys.readouterr().err == ""
    finally:
        set_threads(1)
