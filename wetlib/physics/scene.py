"""What a scene is, as data: its bodies, walls, loads and its own measures.

It lives below the engines (which build from it and import no scene) and below the scenes
(`wetlib/scenes/`, which make one from a packing and the parameters).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .params import Params


@dataclass
class WallSpec:
    point: tuple
    normal: tuple       # unit, axis-aligned (YADE's Wall), pointing into the domain
    velocity: tuple = (0.0, 0.0, 0.0)
    name: str = "wall"


@dataclass
class SceneSpec:
    name: str
    pos: np.ndarray
    radii: np.ndarray
    params: Params
    duration: float                     # simulated time, s
    output_dt: float                    # time between output rows, s
    fixed: np.ndarray = None            # fixed spheres (rough bed)
    vel: np.ndarray = None
    walls: list = field(default_factory=list)
    gravity: tuple = (0.0, 0.0, 0.0)
    period_y: float = None
    z_ref: float = 0.0                  # potential energy datum (the bed's top)
    stress_volume: str = "hull"         # V of eq. 5: convex hull of the mobile grains
    # rows also carry sigma_zz and the wall forces as means over their interval, not only the
    # snapshot of its last step (the impact: a grain's collision is shorter than an interval)
    interval_stress: bool = False
    focus_time: float = None            # a snapshot is taken here too (force-chain picture)
    wall_ramp_time: float = 0.0         # moving walls reach their speed linearly over this time
    info: dict = field(default_factory=dict)   # scene-level derived numbers for params.json
    arguments: dict = field(default_factory=dict)   # what the scene was built from (n, seed, speed, ...)
    # the scene's own measures: (spec, frame) -> dict per output row, (spec, rows) -> dict
    # for the summary; the runner knows no scene by name
    row_measures: tuple = ()
    summarize: object = None
    at_rest: object = None      # (spec, rows) -> True: the run may stop here (it has come to rest)

    def __post_init__(self):
        n = len(self.pos)
        if self.fixed is None:
            self.fixed = np.zeros(n, dtype=bool)
        if self.vel is None:
            self.vel = np.zeros((n, 3))

    @property
    def n_mobile(self) -> int:
        return int((~self.fixed).sum())

    @property
    def wet(self) -> bool:
        return not self.params.liquid.is_dry
