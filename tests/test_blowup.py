"""Blow-up detection: no false alarm on small stable runs, a true divergence caught everywhere.

The false alarms were measured before this guard: 2 and 10 dry grains in compression stopped as
"diverged, reduce dt" at 0.16-0.24 x the critical step, because the wall's work was sampled only
at output rows. The true one: YADE at dt = 4 x critical ran 2 grains up to ~900 m/s and exited 0.
"""
import math

import pytest

from wetlib.engines import backends
from wetlib import scenes
from wetlib.errors import BlowUp
from wetlib.physics.params import Liquid, Numerics, Params
from wetlib.run.runner import simulate

ENGINES = backends.available()
LIQUIDS = {"dry": dict(gamma_s=0.0, eta=0.0), "water": dict(gamma_s=0.072),
           "theta_near_pi_over_2": dict(gamma_s=0.072, theta=1.5707)}


@pytest.mark.parametrize("backend", ENGINES)
@pytest.mark.parametrize("liquid", list(LIQUIDS))
@pytest.mark.parametrize("n", [2, 10, 30])
def test_no_false_blowup_on_small_stable_runs(n, liquid, backend):
    # plates touching the grains from t = 0, 1 % strain: the case that raised false alarms
    spec = scenes.compression(Params(liquid=Liquid(**LIQUIDS[liquid])), n=n, strain=0.01)
    be = backends.make_backend(spec, backend)
    rows, _, _ = simulate(spec, be)            # raises BlowUp on a (false) alarm
    assert math.isfinite(rows[-1]["E_k"]) and len(rows) > 10
    be.close()


@pytest.mark.parametrize("backend", ENGINES)
def test_no_false_blowup_two_dry_grains_at_1_m_per_s(backend):
    spec = scenes.impact(Params(liquid=Liquid(gamma_s=0.0, eta=0.0)), n=2, speed=1.0)
    be = backends.make_backend(spec, backend)
    simulate(spec, be)
    be.close()


@pytest.mark.parametrize("backend", ENGINES)
def test_a_true_blowup_is_caught_on_every_engine(backend):
    p = Params(liquid=Liquid(gamma_s=0.0, eta=0.0),
               numerics=Numerics(dt=2e-6, allow_unsafe_dt=True))      # ~4 x the critical step
    spec = scenes.compression(p, n=2)
    be = backends.make_backend(spec, backend)
    with pytest.raises(BlowUp, match=r"reduce dt"):
        simulate(spec, be)
    be.close()
