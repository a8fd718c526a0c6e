"""The bench's peak-memory measure: what a case allocates after the mark, whatever came before."""
import numpy as np

from wetlib.drivers import bench

MB = 1024 * 1024


def test_a_transient_peak_before_the_mark_does_not_hide_what_follows():
    big = np.ones(160 * MB // 8)          # touched: resident, then freed (the earlier peak)
    del big
    mark = bench._memory_mark()
    after = np.ones(80 * MB // 8)         # what the "engine" allocates after the mark
    grown_kb = bench._peak_kb() - mark
    assert after[-1] == 1.0
    # with a plain high-water mark (ru_maxrss) this reads about 0: 80 MB hide under 160 MB
    assert 0.9 * 80 * 1024 < grown_kb < 1.5 * 80 * 1024
