"""Oracle tests of the MJX closed loop (ppcr_jax/engine) against MuJoCo C and Pinocchio.

1. Model terms: at random states (q, q̇, v) of arm3 and of the LWR4+, ``engine.dynamics_terms``
   (MJX, one compiled call per robot) agrees with MuJoCo C (``mjc.Oracle``:
   mj_jacSite, mj_fullM, mj_rne polarisation, mj_jacDot) and with Pinocchio (CRBA,
   Christoffel Coriolis matrix, RNEA gravity, frame Jacobian and its time variation).
   v is drawn independently of q̇, so C(q, q̇)·v is tested off the diagonal q̇ = v, where a
   non-Christoffel factorisation would differ.
2. Closed loop: whole rollouts of ``engine.rollout`` agree step by step with
   ``mjc.rollout`` (MuJoCo C stepping the same loop from a numpy controller): arm3 with the
   proposed law at F_E = 10 N (nominal) and 40 N (reaction mode) over the paper's 3 s, the
   impedance baseline over 1.5 s, and an LWR4+ hold-and-push (0.05 s by default, the
   0.5 s case with ``-m slow``).

Compilation dominates: each compiled MJX function is built once in a module-scoped
fixture (the F_E sweep is one vmapped call).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pinocchio as pin
import pytest
from pinocchio_terms import pinocchio_terms

from ppcr_jax import engine, robots
from ppcr_jax.core import types
from ppcr_jax.oracle import mjc

# ------------------------------------------------------------------------- tolerances

# Model terms: three float64 implementations of the same rigid-body algorithms
# (MJX, MuJoCo C, Pinocchio's CRBA/RNEA/Christoffel C); they agree to ~1e-14 in practice,
# entries are O(1e-3..30) in SI units, so 1e-9 leaves 4 orders of magnitude of margin
# and still catches any modelling difference (a wrong inertia/axis is >> 1e-6).
TERMS_TOL = 1e-9
# Closed loop: the end-effector position of MJX and MuJoCo C at every control period [m].
# Both integrate the same semi-implicit Euler with the same control; round-off (~1e-15 m
# per step) is the only difference and the loop is contracting, so 1e-6 m (1/1000 of
# rho_inf of arm3) would flag any difference of law, timing (one step late = ~1e-4 m)
# or force application.
CLOSED_LOOP_TOL_M = 1e-6
# Same, for the joint angles [rad] (link lengths are 0.4-0.5 m, so ~2e-6 m at the tip).
CLOSED_LOOP_TOL_RAD = 1e-6

N_STATES = 24  # random states per robot (>= 20)
QD_MAX = 2.0  # |q̇|, |v| drawn up to this [rad/s] (the arms move at < 1 rad/s)

ARM3_FORCES = (10.0, 40.0)  # N: below and above the paper's ~12 N mode threshold
ARM3_STEPS = 3000  # 3 s at dt = 1 ms: the paper's whole trajectory
IMPEDANCE_FORCE = 40.0  # N
IMPEDANCE_STEPS = 1500  # 1.5 s: impact at 0.95-1.05 s and 0.45 s of recovery
LWR_FORCE = 20.0  # N along y
LWR_DAMPING = 1e-3  # lambda of J+ [m] (J is 3x7: exact J+ is fine, a small lambda too)
# (n_steps at dt = 1 ms, pulse t_on, t_off [s]). The brief's case is 0.5 s with the push at
# 0.2-0.3 s; it is marked slow because engine.rollout runs the LWR4+ at ~0.2 s per control
# period on this CPU (the MJX model is a traced jit argument: ~400x slower per step than
# with the model closed over, an engine performance issue). The default run keeps a
# 0.05 s loop with the whole push (0.015-0.035 s, rise time ~0.01 s) inside it.
LWR_CASES = [
    pytest.param(50, 0.015, 0.035, id="0.05s"),
    pytest.param(500, 0.2, 0.3, id="0.5s", marks=pytest.mark.slow),
]

ROBOT_SITES = {"arm3": "ee", "lwr4plus": "flange"}


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def mj_models():
    return {name: robots.get(name).load() for name in ROBOT_SITES}


def random_states(mj_model: mujoco.MjModel, n: int, seed: int):
    """(q, q̇, v), each (n, nv): q in the joint ranges (±π when unlimited), q̇, v uniform."""
    rng = np.random.default_rng(seed)
    lo = np.where(mj_model.jnt_limited, mj_model.jnt_range[:, 0], -np.pi)
    hi = np.where(mj_model.jnt_limited, mj_model.jnt_range[:, 1], np.pi)
    q = rng.uniform(lo, hi, size=(n, mj_model.nq))
    qd = rng.uniform(-QD_MAX, QD_MAX, size=(n, mj_model.nv))
    v = rng.uniform(-QD_MAX, QD_MAX, size=(n, mj_model.nv))
    return q, qd, v


@pytest.fixture(scope="module", params=list(ROBOT_SITES))
def terms(request, mj_models):
    """Model terms of one robot at N_STATES random states from MJX, MuJoCo C, Pinocchio."""
    name = request.param
    site = ROBOT_SITES[name]
    mjm = mj_models[name]
    q, qd, v = random_states(mjm, N_STATES, seed=1 + len(name))

    m = engine.make_model(mjm, jnp.float64)
    # One compiled call over all states. lax.map, not vmap: XLA compiles the batched
    # LWR4+ terms ~2x slower than the unbatched body, and run time is negligible here.
    fn = jax.jit(
        lambda a, b, c: jax.lax.map(lambda x: engine.dynamics_terms(m, *x, site), (a, b, c))
    )
    mjx_terms = {k: np.asarray(x) for k, x in fn(q, qd, v)._asdict().items()}
    # The rollout's default J̇v is mjx.jac_dot; the jax.jvp variant is checked too.
    fn_jvp = jax.jit(
        lambda a, b, c: jax.lax.map(
            lambda x: engine.dynamics_terms(m, *x, site, "jvp").jdot_v, (a, b, c)
        )
    )
    jdot_jvp = np.asarray(fn_jvp(q, qd, v))
    # The structure-of-arrays engine (engine.chain) at the same states.
    fn_chain = jax.jit(
        lambda a, b, c: jax.lax.map(
            lambda x: engine.dynamics_terms(m, *x, site, engine="chain"), (a, b, c)
        )
    )
    chain_terms = {k: np.asarray(x) for k, x in fn_chain(q, qd, v)._asdict().items()}
    chain_terms["jdot_v_jvp"] = chain_terms["jdot_v"]

    orc = mjc.Oracle(mjm, site)
    per_state = [orc.terms(*x) for x in zip(q, qd, v, strict=True)]
    mjc_terms = {k: np.stack([t[k] for t in per_state]) for k in per_state[0]}

    pm = pin.buildModelFromMJCF(str(robots.get(name).mjcf))
    pin_terms = pinocchio_terms(pm, site, q, qd, v)
    mjx_terms["jdot_v_jvp"] = jdot_jvp
    mjc_terms["jdot_v_jvp"] = mjc_terms["jdot_v"]
    pin_terms["jdot_v_jvp"] = pin_terms["jdot_v"]
    return dict(
        name=name,
        mjm=mjm,
        pin_model=pm,
        mjx=mjx_terms,
        chain=chain_terms,
        mjc=mjc_terms,
        pin=pin_terms,
    )


def _batched(params_list):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *params_list)


def arm3_params(force: float, **overrides) -> types.Params:
    """The paper's arm3 case with an x-pulse of ``force`` N at 0.95-1.05 s."""
    p = robots.get("arm3").params(jnp.float64, **overrides)
    return p._replace(impact=p.impact._replace(amplitude=jnp.asarray(force)))


@pytest.fixture(scope="module")
def arm3_proposed(mj_models):
    """MJX obs (numpy, leading axis = ARM3_FORCES) of the proposed law, one vmapped call."""
    m = engine.make_model(mj_models["arm3"], jnp.float64)
    cfg = types.Config(n_steps=ARM3_STEPS)
    plist = [arm3_params(f) for f in ARM3_FORCES]
    obs = jax.vmap(lambda p: engine.rollout(m, p, cfg).obs)(_batched(plist))
    return plist, jax.tree_util.tree_map(np.asarray, obs)


def lwr_params(mjm: mujoco.MjModel, t_on: float = 0.2, t_off: float = 0.3) -> types.Params:
    """LWR4+ holding the flange at FK(q0) (MuJoCo C), 20 N y-pulse at t_on-t_off [s]."""
    p = robots.get("lwr4plus").params(jnp.float64)
    d = mujoco.MjData(mjm)
    d.qpos[:] = np.asarray(p.q0)
    mujoco.mj_kinematics(mjm, d)
    sid = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_SITE, ROBOT_SITES["lwr4plus"])
    p_hold = jnp.asarray(d.site_xpos[sid].copy())
    y = jnp.array([0.0, 1.0, 0.0])
    return p._replace(
        task=p.task._replace(p0=p_hold, pf=p_hold),
        impact=p.impact._replace(
            amplitude=jnp.asarray(LWR_FORCE),
            direction=y,
            t_on=jnp.asarray(t_on),
            t_off=jnp.asarray(t_off),
        ),
        damping=jnp.asarray(LWR_DAMPING),
    )


def _max_diff(obs, ref, key, index=None):
    a = getattr(obs, key) if index is None else getattr(obs, key)[index]
    return float(np.max(np.abs(np.asarray(a) - ref[key])))


# ------------------------------------------------------------------------- 1. terms


def test_pinocchio_gravity_matches_model(mj_models):
    """Pinocchio ignores MJCF <option gravity>; its default must equal the model's."""
    for name, mjm in mj_models.items():
        pm = pin.buildModelFromMJCF(str(robots.get(name).mjcf))
        np.testing.assert_array_equal(pm.gravity.linear, mjm.opt.gravity)
        assert (pm.nq, pm.nv) == (mjm.nq, mjm.nv)


@pytest.mark.parametrize("eng", ["mjx", "chain"])
@pytest.mark.parametrize("key", ["p", "J", "M", "c_qr", "G", "jdot_v", "jdot_v_jvp"])
def test_terms_vs_mujoco_c(terms, key, eng):
    err = np.max(np.abs(terms[eng][key] - terms["mjc"][key]))
    assert err <= TERMS_TOL, f"{terms['name']} {key}: {eng} vs MuJoCo C max |diff| = {err:.3g}"


@pytest.mark.parametrize("eng", ["mjx", "chain"])
@pytest.mark.parametrize("key", ["p", "J", "M", "c_qr", "G", "jdot_v", "jdot_v_jvp"])
def test_terms_vs_pinocchio(terms, key, eng):
    err = np.max(np.abs(terms[eng][key] - terms["pin"][key]))
    assert err <= TERMS_TOL, f"{terms['name']} {key}: {eng} vs Pinocchio max |diff| = {err:.3g}"


@pytest.mark.parametrize("key", ["p", "J", "M", "c_qr", "G", "jdot_v"])
def test_terms_mujoco_c_vs_pinocchio(terms, key):
    err = np.max(np.abs(terms["mjc"][key] - terms["pin"][key]))
    assert err <= TERMS_TOL, f"{terms['name']} {key}: MuJoCo C vs Pinocchio = {err:.3g}"


def test_terms_are_not_trivial(terms):
    """The random states exercise every term (a vanishing term would test nothing)."""
    for key in ("J", "M", "c_qr", "G", "jdot_v"):
        assert np.max(np.abs(terms["mjc"][key])) > 1e-2, key


# ------------------------------------------------------------------- 2. closed loop


@pytest.mark.parametrize("i", range(len(ARM3_FORCES)), ids=[f"{f:g}N" for f in ARM3_FORCES])
def test_closed_loop_arm3_proposed(mj_models, arm3_proposed, i):
    plist, obs = arm3_proposed
    ref = mjc.rollout(mj_models["arm3"], plist[i], ARM3_STEPS)
    assert not ref["diverged"]
    np.testing.assert_allclose(obs.t[i], ref["t"], rtol=0, atol=1e-12)
    dp = _max_diff(obs, ref, "p", i)
    dq = _max_diff(obs, ref, "q", i)
    print(f"arm3 proposed F_E = {ARM3_FORCES[i]:g} N: max |dp| = {dp:.3g} m, |dq| = {dq:.3g}")
    assert dp <= CLOSED_LOOP_TOL_M
    assert dq <= CLOSED_LOOP_TOL_RAD
    # The two forces exercise both modes: nominal below the threshold, reaction above it.
    reaction = np.max(np.abs(ref["xi"])) >= 1.0
    assert reaction == (ARM3_FORCES[i] > 12.0)


def test_closed_loop_arm3_impedance(mj_models):
    mjm = mj_models["arm3"]
    p = arm3_params(IMPEDANCE_FORCE)
    assert float(p.impedance.kp_high) == 28000.0
    m = engine.make_model(mjm, jnp.float64)
    obs = engine.rollout(m, p, types.Config(n_steps=IMPEDANCE_STEPS, controller="impedance")).obs
    ref = mjc.rollout(mjm, p, IMPEDANCE_STEPS, controller="impedance")
    assert not ref["diverged"]
    dp, dq = _max_diff(obs, ref, "p"), _max_diff(obs, ref, "q")
    print(f"arm3 impedance F_E = {IMPEDANCE_FORCE:g} N: max |dp| = {dp:.3g} m, |dq| = {dq:.3g}")
    assert dp <= CLOSED_LOOP_TOL_M
    assert dq <= CLOSED_LOOP_TOL_RAD
    # The impact really moved the arm (the apparent stiffness ~ F/max|e_x| is ~28 kN/m).
    assert np.max(np.abs(ref["e"][:, 0])) > 0.5 * IMPEDANCE_FORCE / 28000.0


@pytest.mark.parametrize("n_steps, t_on, t_off", LWR_CASES)
def test_closed_loop_lwr4plus_hold_and_push(mj_models, n_steps, t_on, t_off):
    mjm = mj_models["lwr4plus"]
    p = lwr_params(mjm, t_on, t_off)
    site = ROBOT_SITES["lwr4plus"]
    m = engine.make_model(mjm, jnp.float64)
    obs = engine.rollout(m, p, types.Config(n_steps=n_steps, site=site)).obs
    ref = mjc.rollout(mjm, p, n_steps, site=site)
    assert not ref["diverged"]
    dp, dq = _max_diff(obs, ref, "p"), _max_diff(obs, ref, "q")
    print(
        f"lwr4plus {n_steps} steps, {LWR_FORCE:g} N y-push: max |dp| = {dp:.3g} m, |dq| = {dq:.3g}"
    )
    assert dp <= CLOSED_LOOP_TOL_M
    assert dq <= CLOSED_LOOP_TOL_RAD
    # Starts on the target, the push moves the flange along y, and the loop is nominal
    # before it (|xi| small: the arm really holds its position under gravity).
    assert np.max(np.abs(ref["e"][0])) < 1e-12
    assert np.max(np.abs(ref["e"][:, 1])) > 1e-4
    before = ref["t"] < t_on - 0.05
    if before.any():
        assert np.max(np.abs(ref["xi"][before])) < 0.1


# The moving contact (section 4.2): the LWR4+ runs into a person's back, a spring-mass body
# that is pushed away and walks off after the contact. 1.5 s covers the first contact
# (≈ 0.95 s), the push of the mass and the retreat.
MOVING_STEPS = 1500
# Contact force: same round-off as the positions; relative to the peak force (≈ 150 N).
FORCE_REL_TOL = 1e-6


def test_closed_loop_lwr4plus_moving_contact(mj_models):
    from ppcr_jax import scenarios

    mjm = mj_models["lwr4plus"]
    p = scenarios.params("moving_contact", "lwr4plus", jnp.float64)
    site = ROBOT_SITES["lwr4plus"]
    m = engine.make_model(mjm, jnp.float64)
    obs = engine.rollout(m, p, types.Config(n_steps=MOVING_STEPS, site=site)).obs
    ref = mjc.rollout(mjm, p, MOVING_STEPS, site=site)
    assert not ref["diverged"]
    dp = _max_diff(obs, ref, "p")
    f_peak = float(np.max(np.linalg.norm(ref["force"], axis=1)))
    df = _max_diff(obs, ref, "force") / f_peak
    ds = _max_diff(obs, ref, "surface")
    print(
        f"lwr4plus moving contact: max |dp| = {dp:.3g} m, |dF|/F_peak = {df:.3g}, |ds| = {ds:.3g}"
    )
    assert dp <= CLOSED_LOOP_TOL_M
    assert df <= FORCE_REL_TOL
    assert ds <= CLOSED_LOOP_TOL_M
    # The contact happened, pushed the body and the body walked away (the surface moved).
    assert f_peak > 10.0 and np.max(ref["surface"]) > 1e-3
