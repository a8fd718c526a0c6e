"""The SPEC's critical step against the observed stability limit of a closed contact.

Leapfrog on a linear spring-dashpot that never opens is stable exactly below
(2/w)(sqrt(1 + z^2) - z); for a grain on a wall the tangential mode (k_t, 2/7 m) is the first
to go. The bisection brackets the observed limit within 3 % (the answer is the bracket's
geometric middle, so +-1.5 %), and a growth just above the limit is slow, so the finite test
window can only push the observed limit up, by a few per cent: hence [0.97, 1.06].
"""
import pytest

from wetlib.engines import backends
from wetlib.drivers.stability import CASES, case_params, observed_limit, override_outcome
from wetlib.physics.timestep import critical_timesteps

PERSISTENT = {c[0]: c for c in CASES if c[5] == "persistent"}
BACKENDS = backends.available()


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", ["table1_persistent", "kn_x100_persistent"])
def test_persistent_contact_goes_unstable_at_the_predicted_step(case, backend):
    name, mat, liq, R, v, test = PERSISTENT[case]
    p = case_params(mat, liq, 8e-8)
    rep = critical_timesteps([R], p.material, p.liquid, p.numerics, 1e-5, has_walls=True)
    assert rep.limiting == "tangential"
    dt_obs, note = observed_limit(mat, liq, R, v, test, backend, rep.critical)
    assert dt_obs is not None, note
    assert 0.97 < dt_obs / rep.critical < 1.06


def test_override_past_the_limit_stops_with_a_clear_error():
    # k_n x 1e4: dt = 8e-8 s is 5.8 x the critical step; the run must stop itself, naming the
    # step, the time and the limiting term, instead of returning garbage
    name, mat, liq, R, v, test = PERSISTENT["kn_x1e4_persistent"]
    msg = override_outcome(mat, liq, R, v, test, "reference", 8e-8, 4000 * 8e-8)
    assert msg.startswith("stopped: kinetic energy")
    assert "at step" in msg and "'tangential' term" in msg and "reduce dt" in msg


@pytest.mark.skipif("yade" not in BACKENDS, reason="YADE not installed")
def test_multirate_lubrication_is_checked_at_k_dt():
    # YADE's liquid engine holds its force for k steps: for the explicit lubrication update
    # the step is k dt. eta = 1 Pa s, R = 0.5 mm: 2 m*/c_lub = 1.2e-6 s, so k = 1 is accepted
    # at dt = 8e-8 s (tangential limit 5.4e-7 s) and k = 10 must be refused (1.2e-7 s / 10 x
    # safety 0.5 < 8e-8 s), naming the held term.
    import numpy as np
    from wetlib.physics.params import Liquid, Numerics, Params
    from wetlib.run.runner import make_backend
    from wetlib.scenes import SceneSpec
    from wetlib.physics.timestep import UnsafeTimeStep

    def spec(k):
        p = Params(liquid=Liquid(eta=1.0, V_b=1e-12), numerics=Numerics(dt=8e-8, bridge_every=k))
        return SceneSpec("pair", np.array([[0.0, 0, 0], [1e-3, 0, 0]]), np.array([5e-4, 5e-4]), p,
                         duration=1e-6, output_dt=1e-7)
    be = make_backend(spec(1), "yade")
    assert be.dt_report.limiting == "tangential"
    be.close()
    with pytest.raises(UnsafeTimeStep, match="'lubrication held 10 steps' term"):
        make_backend(spec(10), "yade")
