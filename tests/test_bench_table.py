"""results/bench/bench.md, which the docs point to for the benchmark table, is what its
bench.csv and bench.json give today (no number in it typed by hand, none stale)."""
import os

from wetlib.drivers import bench_table

OUT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results", "bench")


def test_the_committed_bench_table_is_its_csv():
    with open(os.path.join(OUT, "bench.md")) as f:
        assert f.read() == bench_table.table(OUT)


def test_every_bench_row_is_in_the_table():
    import csv
    text = bench_table.table(OUT)
    with open(os.path.join(OUT, "bench.csv"), newline="") as f:
        for r in csv.DictReader(f):
            assert f"| {r['case']} | {r['backend']} |" in text
