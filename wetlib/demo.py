"""`make demo`: one small run of each scene (a few minutes in all), with its pictures."""
from __future__ import annotations

import os
import time

from . import scenes
from .params import Liquid, Numerics, Params
from .plots import plot_run
from .runner import run_scene

# small but complete: aggregates of 80 grains with water (Table 1 dt), and a 200-grain column
# with a weak liquid (water would hold a column this small, SPEC section 7) at dt = 1.5e-7 s,
# the largest step the safety check accepts for these grains (tangential term)
DEMO = [
    ("compression", 0.072, 8e-8, dict(n=80, wall_speed=0.1, strain=0.2)),
    ("impact", 0.072, 8e-8, dict(n=80, speed=1.0)),
    ("column", 0.01, 1.5e-7, dict(n=200, aspect=2.0, duration=0.04)),
]


def demo(out, backend="reference"):
    t0 = time.time()
    for scene, gamma_s, dt, kw in DEMO:
        params = Params(liquid=Liquid(gamma_s=gamma_s), numerics=Numerics(dt=dt))
        spec = scenes.SCENES[scene](params, **kw)
        d = os.path.join(out, scene)
        s = run_scene(spec, backend, d)
        plot_run(d)
        print(f"{scene}: {d} ({s['wall_s']:.0f} s wall, {s['n_steps']} steps)")
    print(f"demo done in {time.time() - t0:.0f} s: figures in {out}/*/*.png")
    return 0
