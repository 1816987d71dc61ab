"""Robust tuning (``tuning.robust``) on the paper's 3-DOF arm: the model-error bound against
MuJoCo C's own gravity of the perturbed plant, the delay-aware limits, and a small robust
tune whose gains meet the targets on fresh plants it never saw."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ppcr_jax.core import plant as plant_core
from ppcr_jax.core import plantspec, theorem1
from ppcr_jax.oracle import plant as oracle_plant
from ppcr_jax.tuning import make_problem, setup
from ppcr_jax.tuning.problem import delay_limits
from ppcr_jax.tuning.robust import model_error, tune_robust

# Gravity torques from two float64 implementations of the same rigid bodies: round-off.
GRAVITY_RTOL = 1e-9


@pytest.fixture(scope="module")
def problem():
    return make_problem(20.0, 650.0, tune="k,ks,rho_inf")


def test_payload_error_is_the_plants_own_gravity_difference(problem):
    """With a point payload at the site (radius 0), model_error's |τ_d| is max over the
    path of |G_plant(q) − G_model(q)|, G from MuJoCo C's RNE on the oracle's plant model
    (the payload merged into the site body by eigh + mj_setConst)."""
    mp = 0.4
    err = model_error(problem, {"payload": (0.0, mp)})
    rb = problem.robot
    mjm = rb.load()
    sid = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    P = jax.tree_util.tree_map(np.asarray, plant_core.ideal(3, jnp.float64, payload_mass=mp))
    _, plant_model = oracle_plant.models(mjm, P, sid)
    worst = np.zeros(3)
    for q in problem.path_q:
        G = []
        for mm in (mjm, plant_model):
            d = mujoco.MjData(mm)
            d.qpos[:] = q
            mujoco.mj_forward(mm, d)
            G.append(d.qfrc_bias.copy())  # at rest: the gravity torque
        worst = np.maximum(worst, np.abs(G[1] - G[0]))
    np.testing.assert_allclose(err["tau_d_max_Nm"], worst, rtol=GRAVITY_RTOL, atol=1e-12)
    assert err["threshold_share_N"] > 0


def test_delay_limits_keep_the_factor_two_margin():
    for d in range(4):
        disc, inner = delay_limits(d)
        r = theorem1.inner_loop_limit_delayed(d)
        assert inner == pytest.approx(r / 2) and disc == pytest.approx(r / 2)
    assert delay_limits(0) == (theorem1.DISCRETISATION_LIMIT, theorem1.INNER_LOOP_LIMIT)


def test_problem_for_a_delay_tightens_kv_box():
    p0 = make_problem(20.0, 650.0, tune="k,ks,rho_inf,kv")
    p2 = make_problem(20.0, 650.0, tune="k,ks,rho_inf,kv", max_delay=2)
    ratio = theorem1.inner_loop_limit_delayed(2) / theorem1.inner_loop_limit_delayed(0)
    assert float(p2.spec.kv_hi) == pytest.approx(float(p0.spec.kv_hi) * ratio, rel=1e-9)
    assert p2.inner_loop_limit == pytest.approx(ratio * theorem1.INNER_LOOP_LIMIT)


def test_robust_tune_meets_targets_on_fresh_plants(problem):
    spec = plantspec.parse("payload=0:0.3,payload_com=0.05,coulomb=0:0.05,seed=5")
    res = tune_robust(setup(), problem, spec, quantile=0.9, samples=6, validate=6)
    val = res.validation
    print(res.rounds[-1], val.stats()["threshold_N"], val.stats()["K_ref_N_per_m"])
    assert res.feasible, res.binding_constraint
    # the validation plants are new draws (another seed), not the tuning ones
    assert not np.allclose(val.plants.payload_mass, res.tuning.plants.payload_mass)
    assert np.mean(val.meets()) >= 0.9
    assert np.quantile(val.threshold_N, 0.1) >= 20.0 - 1.0
    assert res.to_dict()["validation_plants"]["n_plants"] == 6


def test_bad_quantile_and_delay_are_refused(problem):
    spec = plantspec.parse("delay=0:1")
    with pytest.raises(ValueError, match=r"--quantile must be in \(0, 1\]"):
        tune_robust(None, problem, spec, quantile=0.0)
    with pytest.raises(ValueError, match=r"delay reaches 1 periods.*max_delay=1"):
        tune_robust(None, problem, spec)
