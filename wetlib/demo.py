"""`make demo`: one small run of each scene (a few minutes in all), with its pictures."""
from __future__ import annotations

import os
import time

from . import scenes
from .params import Liquid, Params
from .plots import plot_run
from .runner import run_scene

# small but complete: the aggregate of 100 grains, a 400-grain column
DEMO = [
    ("compression", dict(n=100, wall_speed=0.1, strain=0.2)),
    ("impact", dict(n=100, speed=1.0)),
    ("column", dict(n=400, aspect=2.0, duration=0.06)),
]


def demo(out, backend="reference"):
    t0 = time.time()
    for scene, kw in DEMO:
        spec = scenes.SCENES[scene](Params(liquid=Liquid(gamma_s=0.072)), **kw)
        d = os.path.join(out, scene)
        s = run_scene(spec, backend, d)
        plot_run(d)
        print(f"{scene}: {d} ({s['wall_s']:.0f} s wall, {s['n_steps']} steps)")
    print(f"demo done in {time.time() - t0:.0f} s: figures in {out}/*/*.png")
    return 0
