"""The VTK snapshots, read back by a real reader: VTK's own vtkPolyDataReader with every
scalar array loaded (ReadAllScalarsOn), as ParaView opens them."""
import numpy as np
import pytest

from wetlib.run.vtk import write_points

vtk = pytest.importorskip("vtk", reason="python3-vtk9 is not installed (make setup installs it)")
from vtk.util.numpy_support import vtk_to_numpy  # noqa: E402


def test_vtk_reader_reads_every_array_we_write(tmp_path):
    rng = np.random.default_rng(3)
    n = 57
    pos = rng.normal(size=(n, 3)) * 1e-3
    radii = rng.uniform(4e-4, 6e-4, n)
    vel = rng.normal(size=(n, 3))
    fixed = rng.random(n) < 0.3
    path = str(tmp_path / "snap.vtk")
    write_points(path, pos, radii, vel, fixed, time=1.25e-3)

    reader = vtk.vtkPolyDataReader()
    reader.SetFileName(path)
    reader.ReadAllScalarsOn()
    reader.ReadAllVectorsOn()
    reader.Update()
    assert reader.IsFilePolyData()
    poly = reader.GetOutput()
    assert poly.GetNumberOfPoints() == n and poly.GetNumberOfVerts() == n
    # 9 significant digits written: equal to 1e-8 relative
    np.testing.assert_allclose(vtk_to_numpy(poly.GetPoints().GetData()), pos, rtol=1e-8, atol=0)
    pd = poly.GetPointData()
    np.testing.assert_allclose(vtk_to_numpy(pd.GetArray("radius")), radii, rtol=1e-8)
    np.testing.assert_allclose(vtk_to_numpy(pd.GetArray("speed")), np.linalg.norm(vel, axis=1), rtol=1e-8)
    np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("fixed")), fixed.astype(int))
    np.testing.assert_allclose(vtk_to_numpy(pd.GetArray("velocity")), vel, rtol=1e-8, atol=1e-12)
    assert "1.250000000e-03" in reader.GetHeader()


def test_the_demo_snapshots_open_in_vtk():
    """The committed demo's files (written by the runs, not by this test) open whole."""
    import glob
    import os
    import wetlib
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results", "demo")
    for scene in ("compression", "impact", "column"):
        run = wetlib.load_run(os.path.join(root, scene))
        assert run.vtk_files == sorted(glob.glob(os.path.join(root, scene, "vtk", "*.vtk")))
        reader = vtk.vtkPolyDataReader()
        reader.SetFileName(run.vtk_files[-1])
        reader.ReadAllScalarsOn()
        reader.Update()
        radius = vtk_to_numpy(reader.GetOutput().GetPointData().GetArray("radius"))
        np.testing.assert_allclose(radius, run.snapshots.radii, rtol=1e-8)
