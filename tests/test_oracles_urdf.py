"""Oracle tests of arms loaded from URDF (the Franka Panda and the UR5 of
``example-robot-data``): the MJX model terms against MuJoCo C and against Pinocchio built
from the *same URDF* (independent parsers of the same file), and the MJX closed loop
against the MuJoCo C loop (``oracle.mjc``) over 1 s with the stiffness-test push.

The Panda's fingers are locked by the loader (off the chain to ``panda_hand``); Pinocchio
locks the same joints at 0 with ``buildReducedModel``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pinocchio_terms import URDF_ROBOTS, pinocchio_model, pinocchio_terms

from ppcr_jax import engine, robots
from ppcr_jax.core import types
from ppcr_jax.oracle import mjc

# Three float64 implementations of the same rigid-body algorithms agree to ~1e-13 here;
# 1e-9 (the bar) still catches any modelling difference (a wrong axis, inertia
# frame or locked joint moves terms by >> 1e-6).
TERMS_TOL = 1e-9
# Closed loop: same semi-implicit Euler, same control, round-off only (~1e-15 m/step).
CLOSED_LOOP_TOL_M = 1e-6
N_STATES = 50  # random configurations per robot (the 50)
QD_MAX = 2.0  # |q̇|, |v| up to this [rad/s]
LOOP_STEPS = 1000  # 1 s at dt = 1 ms: the whole push (0.5-0.8 s) and 0.2 s after it
PUSH_N = 30.0  # [N]: above the derived ~20 N design threshold, so the reaction mode runs


def _states(mjm, n, seed):
    rng = np.random.default_rng(seed)
    lo = np.where(mjm.jnt_limited, mjm.jnt_range[:, 0], -np.pi)
    hi = np.where(mjm.jnt_limited, mjm.jnt_range[:, 1], np.pi)
    return (
        rng.uniform(lo, hi, size=(n, mjm.nq)),
        rng.uniform(-QD_MAX, QD_MAX, size=(n, mjm.nv)),
        rng.uniform(-QD_MAX, QD_MAX, size=(n, mjm.nv)),
    )


@pytest.fixture(scope="module", params=list(URDF_ROBOTS))
def terms(request):
    name = request.param
    robot = robots.get(name)
    mjm = robot.load()
    q, qd, v = _states(mjm, N_STATES, seed=len(name))
    m = engine.make_model(mjm, jnp.float64)
    fn = jax.jit(
        lambda a, b, c: jax.lax.map(lambda x: engine.dynamics_terms(m, *x, robot.site), (a, b, c))
    )
    mjx_t = {k: np.asarray(x) for k, x in fn(q, qd, v)._asdict().items()}
    fn_chain = jax.jit(
        lambda a, b, c: jax.lax.map(
            lambda x: engine.dynamics_terms(m, *x, robot.site, engine="chain"), (a, b, c)
        )
    )
    chain_t = {k: np.asarray(x) for k, x in fn_chain(q, qd, v)._asdict().items()}
    orc = mjc.Oracle(mjm, robot.site)
    per = [orc.terms(*x) for x in zip(q, qd, v, strict=True)]
    mjc_t = {k: np.stack([t[k] for t in per]) for k in per[0]}
    pm = pinocchio_model(name)
    pin_t = pinocchio_terms(pm, robot.site, q, qd, v)
    return dict(name=name, mjm=mjm, pm=pm, mjx=mjx_t, chain=chain_t, mjc=mjc_t, pin=pin_t)


def test_same_chain_as_pinocchio(terms):
    mjm, pm = terms["mjm"], terms["pm"]
    assert (pm.nq, pm.nv) == (mjm.nq, mjm.nv)
    np.testing.assert_array_equal(pm.gravity.linear, mjm.opt.gravity)
    # Same total mass (welded links and the locked fingers included; Pinocchio keeps the
    # base link's inertia on the universe joint 0).
    pin_mass = sum(pm.inertias[i].mass for i in range(pm.njoints))
    assert abs(pin_mass - float(mjm.body_mass[1:].sum())) < TERMS_TOL


@pytest.mark.parametrize("eng", ["mjx", "chain"])
@pytest.mark.parametrize("key", ["p", "J", "M", "c_qr", "G", "jdot_v"])
def test_terms_vs_pinocchio(terms, key, eng):
    err = np.max(np.abs(terms[eng][key] - terms["pin"][key]))
    print(f"{terms['name']} {key}: {eng} vs Pinocchio max |diff| = {err:.3g}")
    assert err <= TERMS_TOL, f"{terms['name']} {key}: {eng} vs Pinocchio max |diff| = {err:.3g}"


@pytest.mark.parametrize("eng", ["mjx", "chain"])
@pytest.mark.parametrize("key", ["p", "J", "M", "c_qr", "G", "jdot_v"])
def test_terms_vs_mujoco_c(terms, key, eng):
    err = np.max(np.abs(terms[eng][key] - terms["mjc"][key]))
    assert err <= TERMS_TOL, f"{terms['name']} {key}: {eng} vs MuJoCo C max |diff| = {err:.3g}"


def test_terms_are_not_trivial(terms):
    for key in ("J", "M", "c_qr", "G", "jdot_v"):
        assert np.max(np.abs(terms["pin"][key])) > 1e-2, key


@pytest.mark.parametrize("name", list(URDF_ROBOTS))
def test_closed_loop_vs_mujoco_c(name):
    robot = robots.get(name)
    mjm = robot.load()
    p = types.replace(robot.params(jnp.float64), **{"impact.amplitude": PUSH_N})
    m = engine.make_model(mjm, jnp.float64)
    cfg = types.Config(n_steps=LOOP_STEPS, site=robot.site)
    obs = engine.rollout(m, p, cfg).obs
    ref = mjc.rollout(mjm, p, LOOP_STEPS, site=robot.site)
    assert not ref["diverged"]
    dp = float(np.max(np.abs(np.asarray(obs.p) - ref["p"])))
    print(f"{name}: 1 s closed loop, {PUSH_N:g} N push: max |dp| = {dp:.3g} m")
    assert dp <= CLOSED_LOOP_TOL_M
    # The push took the arm out of its funnel (the reaction mode was exercised).
    assert np.max(np.abs(ref["xi"])) >= 1.0
