"""The closed loop's program variants against MuJoCo C (``oracle.mjc``), in the default run.

``tests/test_oracles.py`` checks the default engine (chain) closed loop and both engines'
terms; here: one MJX closed-loop rollout per robot kind (the 3-DOF MJCF arm, the 7-DOF
MJCF LWR4+, the URDF-imported Panda), and, on arm3, the gravity-only feed-forward, the
switched impedance at the wall and two physics substeps per control period. (The cubic
transform h has no MuJoCo C re-implementation; ``tests/test_law.py`` checks it against
its closed form.)"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from ppcr_jax import analysis, engine, robots, scenarios
from ppcr_jax.core.types import Config, replace
from ppcr_jax.oracle import mjc

# Same bounds as tests/test_oracles.py: float64 closed loops of two independent codes on
# the same model agree to ~1e-12 m; 1e-6 m flags any modelling difference (a missing term
# moves the tip by ≥ 1e-4 m within these horizons).
CLOSED_LOOP_TOL_M = 1e-6
FORCE_REL_TOL = 1e-6
# MJX compiles a 7-DOF program in ~15-20 s: its rollouts here are short (0.3 s, the
# pulse at 0.1-0.2 s); arm3's covers its whole 3 s task.
SHORT_S = 0.3
MJX_CASES = {"arm3": ("pulse", 3.0), "lwr4plus": ("push", SHORT_S), "panda": ("pulse", SHORT_S)}


@pytest.mark.parametrize("name", list(MJX_CASES))
def test_mjx_closed_loop_equals_mujoco_c(name):
    sc, duration = MJX_CASES[name]
    su = analysis.setup(name, sc)
    rb = su.robot
    p = replace(su.params, **{"impact.amplitude": 40.0})
    if duration < 1.0:  # move the pulse into the short horizon
        p = replace(p, **{"impact.t_on": 0.1, "impact.t_off": 0.2})
    n = int(round(duration / su.dt))
    cfg = Config(n_steps=n, site=rb.site, feedforward=su.feedforward, engine="mjx")
    obs = engine.rollout(su.m, p, cfg).obs
    ref = mjc.rollout(rb.load(), p, n, site=rb.site, feedforward=su.feedforward)
    assert not ref["diverged"]
    np.testing.assert_allclose(np.asarray(obs.p), ref["p"], rtol=0, atol=CLOSED_LOOP_TOL_M)
    np.testing.assert_allclose(
        np.asarray(obs.u), ref["u"], rtol=0, atol=1e-6 * np.abs(ref["u"]).max()
    )
    assert np.abs(ref["e"]).max() > 1e-4  # the pulse moved the arm


def _arm3(force=40.0):
    su = analysis.setup("arm3", "pulse")
    return su, replace(su.params, **{"impact.amplitude": force})


def test_gravity_feedforward_equals_mujoco_c():
    su, p = _arm3()
    obs = engine.rollout(su.m, p, Config(n_steps=3000, feedforward="gravity")).obs
    ref = mjc.rollout(robots.get("arm3").load(), p, 3000, feedforward="gravity")
    np.testing.assert_allclose(np.asarray(obs.p), ref["p"], rtol=0, atol=CLOSED_LOOP_TOL_M)
    # the variant differs from the full law (else this would test nothing new)
    full = mjc.rollout(robots.get("arm3").load(), p, 3000)
    assert np.abs(full["p"] - ref["p"]).max() > 1e-4


def test_switched_impedance_at_the_wall_equals_mujoco_c():
    mjm = robots.get("arm3").load()
    m = engine.make_model(mjm, jnp.float64)
    p = scenarios.params("wall", "arm3", jnp.float64)
    p = replace(p, **{"impedance.kp_high": 28000.0, "impedance.delay": 0.2})
    obs = engine.rollout(m, p, Config(n_steps=3000, controller="switched")).obs
    ref = mjc.rollout(mjm, p, 3000, controller="switched")
    np.testing.assert_allclose(np.asarray(obs.p), ref["p"], rtol=0, atol=CLOSED_LOOP_TOL_M)
    F = np.linalg.norm(ref["force"], axis=-1)
    assert F.max() > 10.0
    np.testing.assert_allclose(
        np.linalg.norm(np.asarray(obs.force), axis=-1), F, rtol=0, atol=FORCE_REL_TOL * F.max()
    )


def test_two_substeps_equal_mujoco_c():
    mjm = robots.get("arm3").load()
    m = engine.make_model(mjm, jnp.float64, dt=1e-3, substeps=2)  # physics step 0.5 ms
    _, p = _arm3()
    obs = engine.rollout(m, p, Config(n_steps=3000, substeps=2)).obs
    ref = mjc.rollout(mjm, p, 3000, substeps=2, dt=1e-3)
    np.testing.assert_allclose(np.asarray(obs.t), ref["t"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(obs.p), ref["p"], rtol=0, atol=CLOSED_LOOP_TOL_M)
