"""Pictures of a run: the grains drawn to scale (slab, true radii, one speed scale shared by
every panel) and the movie with one frame per snapshot."""
import numpy as np
import pytest

from wetlib.engines import backends
from wetlib.run import plots
from wetlib import scenes
from wetlib.physics.params import Liquid, Numerics, Params
from wetlib.run.rundir import is_run_dir, load_run
from wetlib.run.runner import run_scene


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = str(tmp_path_factory.mktemp("pictures") / "impact")
    p = Params(liquid=Liquid(gamma_s=0.072), numerics=Numerics(dt=8e-8))
    spec = scenes.impact(p, n=20, duration=4e-4)
    run_scene(spec, backends.default(), d, progress=False, n_snapshots=9)
    return d


def test_panels_show_the_slab_to_scale_on_one_speed_scale(run_dir):
    run = load_run(run_dir)
    snaps = run.snapshots.npz
    tags = plots._panel_tags(snaps)
    assert 2 <= len(tags) <= 7                      # at most 6 evenly spaced, and the focus time
    view = plots._grain_view(run.meta, snaps, tags)
    radii, fixed = snaps["radii"], snaps["fixed"]
    d = 2 * radii[~fixed].mean()
    y_mid = np.median(snaps[f"pos_{tags[0]}"][~fixed, 1])
    top = 0.0
    fig, ax = plots.plt.subplots()
    for t in tags:
        pos, vel = snaps[f"pos_{t}"], snaps[f"vel_{t}"]
        slab = np.abs(pos[:, 1] - y_mid) < d
        assert np.array_equal(view["slabs"][t], slab)
        moving = np.nonzero(slab & ~fixed)[0]
        top = max(top, np.linalg.norm(vel[moving], axis=1).max(initial=0.0))
        ax.clear()
        grains = plots._draw_grains(ax, snaps, t, view)
        # one circle a slab grain (the frame holds them all), of its true radius in mm,
        # coloured by its own speed
        assert len(grains.get_paths()) == len(moving)
        assert np.allclose(grains.get_array(), np.linalg.norm(vel[moving], axis=1))
        extent = [p.get_extents() for p in grains.get_paths()]
        widths = np.array([e.width for e in extent])
        assert np.allclose(widths, 2e3 * radii[moving], rtol=1e-6)
    plots.plt.close(fig)
    assert view["norm"].vmin == 0.0 and view["norm"].vmax == pytest.approx(top)


def test_movie_has_one_frame_per_snapshot(run_dir):
    from PIL import Image
    path = plots.grain_movie(run_dir, fps=5)
    n_snap = len(load_run(run_dir).snapshots.times)
    assert n_snap >= 9
    if path.endswith(".gif"):
        with Image.open(path) as im:
            assert im.n_frames == n_snap
    assert is_run_dir(run_dir)          # a movie does not make it look like a user's directory
