"""`make bench-ab FASTMATH=1`: the fast-math copy flags every compiled kernel, and only the copy."""
import os

from wetlib.drivers import bench_ab


def test_fastmath_copy_flags_every_kernel_and_leaves_the_tree_alone(tmp_path):
    original = os.path.join(bench_ab.ROOT, "wetlib", "engines", "fast_kernels.py")
    with open(original) as f:
        before = f.read()
    bench_ab._fastmath(str(tmp_path))
    with open(tmp_path / "wetlib" / "engines" / "fast_kernels.py") as f:
        flagged = f.read()
    # every compiled function: the decorated kernels and the portable exp compiled by a call
    kernels = flagged.count("njit(")
    # a kernel left exact would make fast-math look cheaper or dearer than it is
    assert kernels > 10 and flagged.count("fastmath=" + bench_ab.FASTMATH) == kernels
    assert "fastmath" not in before
    with open(original) as f:
        assert f.read() == before
