"""The backend contract, the registry of engines, and what each engine can do.

Every engine implements `Backend`: it is built from a SceneSpec, `advance(n)` steps it, and
`frame()` returns one `Frame` per output row (state, pair forces split into their parts, wall
forces, bridges, energy budget). The runner, the studies, the bench and the tests learn the
engines from `REGISTRY`, never from a list of names of their own.

An engine refuses, before anything is built, a setting it would record but not apply
(`check_supported`): a run's params.json never claims a rule the engine did not use.
"""
from __future__ import annotations

import copy
import dataclasses
import importlib
from dataclasses import dataclass, field
from typing import Callable, Optional, Protocol

import numpy as np

from ..errors import Unsupported
from ..physics import law
from .neighbours import Walls
from ..physics.scene import SceneSpec


@dataclass
class Frame:
    """What the measures need at one output row (force convention: the force on j).

    pairs: dict of arrays i, j, branch (i -> j, or to the contact point for a wall),
    f_contact, contact (bool), and for a wet scene f_capillary, f_viscous, bridge (bool).
    Each row of `pairs` is one force carrier: a contact, a bridge, or both at once.
    """
    time: float
    step: int
    pos: np.ndarray
    vel: np.ndarray
    radii: np.ndarray
    fixed: np.ndarray
    pairs: Optional[dict]
    wall_forces: np.ndarray
    n_bridges: int
    bridge_pairs: Optional[tuple]
    energy_budget: Optional[dict] = None
    bridges_formed: int = 0
    bridges_ruptured: int = 0
    wall_points: Optional[np.ndarray] = None    # where each wall's plane passes now (m)
    liquid: Optional[dict] = None   # {V_bridges, V_films} where the liquid migrates (m^3)


class Backend(Protocol):
    name: str
    dt_report: object          # timestep.TimeStepReport
    delta0: float
    V_b0: Optional[float]

    def advance(self, n_steps: int) -> None: ...
    def frame(self) -> Frame: ...
    def set_wall_speed_factor(self, f: float) -> None: ...
    def close(self) -> None: ...
    # a resumable engine (EngineInfo.resumable) also has state() -> data (state_file.py),
    # state_classes (the classes of its objects) and
    # restore(state), which continues bit for bit (the checkpoints of long runs)


@dataclass(frozen=True)
class EngineInfo:
    """One engine: where it lives, what it applies, whether it can run here."""
    name: str
    module: str
    cls: str
    coulomb: tuple                 # Coulomb rules it applies; the first is its native rule
    clip_normal: tuple             # clip settings it applies
    multirate: bool                # applies numerics.bridge_every > 1
    resumable: bool                # has state() / restore(): a run can resume from a checkpoint
    available: Callable[[], bool] = field(default=lambda: True)
    threads: Optional[str] = None  # what --threads sets: "numba" (its compiled loops), "openmp"
    energy_switch: bool = False    # its energy budget can be switched off (engine.track_energy)
    versions: Callable[[], dict] = field(default=lambda: {})   # its own library versions
    parts: tuple = ()              # the law's optional parts it applies (physics/law/)
    interval_means: bool = False   # keeps sigma_zz and wall forces as means over a row's steps

    def load(self):
        return getattr(importlib.import_module(self.module, __package__), self.cls)


def _yade_available():
    from .yade_env import yade_available
    return yade_available()


def _numba_available():
    from .fast import available
    return available()


def _yade_versions():
    from .yade_env import yade_version
    return {"yade": yade_version()}


def _fast_versions():
    import numba
    from .fast import get_threads
    # the thread count is recorded; the result does not depend on it
    return {"numba": numba.__version__, "fast_threads": get_threads()}


# the paper's law, which every engine applies (physics/law/)
CLASSICAL = ("normal", "tangential", "capillary", "lubrication")

REGISTRY = {
    "reference": EngineInfo("reference", ".reference_backend", "ReferenceBackend",
                            coulomb=("trial", "elastic"), clip_normal=(True, False),
                            multirate=False, resumable=True, energy_switch=True,
                            parts=CLASSICAL + ("rolling", "willett", "migration"),
                            interval_means=True),
    "fast": EngineInfo("fast", ".fast_backend", "FastBackend", coulomb=("trial", "elastic"),
                       clip_normal=(True, False), multirate=False, resumable=True,
                       available=_numba_available, threads="numba", energy_switch=True,
                       versions=_fast_versions, parts=CLASSICAL + ("rolling", "willett", "migration"),
                       interval_means=True),
    "yade": EngineInfo("yade", ".yade_backend", "YadeBackend", coulomb=("elastic",),
                       clip_normal=(True,), multirate=True, resumable=False,
                       available=_yade_available, threads="openmp", versions=_yade_versions,
                       parts=CLASSICAL + ("willett",)),    # its liquid engine is ours (fast_kernels)
}


def set_threads(name, threads):
    """--threads for engine `name`: numba's loops in this process (the fast engine); YADE's
    OpenMP threads are fixed when its process starts (threads_env); others take one."""
    e = info(name)
    if e.threads == "numba":
        from .fast import set_threads as numba_threads
        numba_threads(threads)
    elif threads != 1:
        raise Unsupported(f"threads = {threads!r}: only the fast engine takes --threads "
                          f"(YADE's OpenMP threads: OMP_NUM_THREADS)")


def threads_env(name, threads):
    """OMP_NUM_THREADS for a new process of engine `name`: its thread count where its threads
    are OpenMP's, else one (the fast engine's are numba's, set inside the process)."""
    return str(threads) if info(name).threads == "openmp" else "1"


def names():
    return list(REGISTRY)


def available():
    """The engines that can run on this machine (the tests parametrise over these)."""
    return [n for n, e in REGISTRY.items() if e.available()]


def default():
    """The engine a run takes unless told: the compiled one, the reference where numba is
    missing (both validated against each other to round-off)."""
    return "fast" if REGISTRY["fast"].available() else "reference"


def info(name) -> EngineInfo:
    if name not in REGISTRY:
        raise Unsupported(f"backend = {name!r}: allowed values are {', '.join(map(repr, REGISTRY))}")
    return REGISTRY[name]


def resolve_numerics(params, name):
    """Fill the engine-chosen defaults (coulomb None -> the engine's native rule), in place."""
    num = params.numerics
    if num.coulomb is None:
        num.coulomb = info(name).coulomb[0]
    return params


def check_supported(params, name, wet: bool):
    """Refuse (Unsupported, one line) a setting the engine would record but not apply."""
    e = info(name)
    num = params.numerics

    def others(pred):
        return ", ".join(n for n, x in REGISTRY.items() if pred(x)) or "none"
    if num.coulomb is not None and num.coulomb not in e.coulomb:
        raise Unsupported(f"coulomb = {num.coulomb!r} is not applied by the {name} engine "
                          f"(it applies {', '.join(e.coulomb)}); engines with it: "
                          f"{others(lambda x: num.coulomb in x.coulomb)}")
    if num.clip_normal not in e.clip_normal:
        raise Unsupported(f"clip_normal = {num.clip_normal} (--no-clip-normal) is not applied by the "
                          f"{name} engine; engines with it: "
                          f"{others(lambda x: num.clip_normal in x.clip_normal)}")
    for part in law.needed(params):
        if part not in e.parts:
            raise Unsupported(f"{_part_switch(part, params)}: the {part} part of the law is not applied "
                              f"by the {name} engine; engines with it: "
                              f"{others(lambda x: part in x.parts)}")
    if num.bridge_every != 1:
        if not e.multirate:
            raise Unsupported(f"bridge_every = {num.bridge_every} is not applied by the {name} engine "
                              f"(it computes every force every step); engines with it: "
                              f"{others(lambda x: x.multirate)}")
        if not wet:
            raise Unsupported(f"bridge_every = {num.bridge_every}: a dry scene has no liquid forces "
                              "to compute every k steps (use 1)")


def _part_switch(name, params):
    """The parameters of part `name` as this run sets them (e.g. mu_r = 0.1, eta_r = 0.3)."""
    part = next(p for p in law.PARTS if p.NAME == name)
    return ", ".join(f"{q.name} = {getattr(getattr(params, q.group), q.name)!r}"
                     for q in part.PARAMETERS)


def make_backend(spec: SceneSpec, name: str) -> Backend:
    """Build engine `name` for the scene, after refusing what it does not apply."""
    e = info(name)
    check_supported(spec.params, name, spec.wet)
    if not e.available():
        raise Unsupported(f"backend = {name!r} is not installed here (run `make setup`)")
    # the engine gets its own copy of the parameters, its defaults filled in (a Params shared
    # between runs on two engines must not carry one engine's choice to the other)
    spec = dataclasses.replace(spec, params=resolve_numerics(copy.deepcopy(spec.params), name))
    return e.load()(spec)


def walls_of(spec: SceneSpec) -> Walls:
    return Walls.from_list([(w.point, w.normal, w.velocity) for w in spec.walls])
