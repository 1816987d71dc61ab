"""Issue 28 stage 1 on the JAX side: the pose task (orientation funnels) and the posture term.

* ``core.so3`` against MuJoCo C (log, exp) and against its own definitions (J_l by
  central differences of the log, J_l·J_l⁻¹ = I), finite derivatives at θ = 0;
* q̈_r of the pose + posture law (``jax.jvp`` of q̇_r(q, t) along (q̇, 1)) against a
  central difference on the Panda, both engines; on a square arm with λ = 0 the jvp path
  equals today's J⁺(v̇_r − J̇q̇_r) (then exact);
* chain vs MJX: a pose-task rollout with posture and a force 0.1 m off the hand;
* vmap over the rotation gains = a stack of single calls; new gain values never recompile;
* bad input refused with one-line errors;
* the demonstration (slow): the hand's rotation after 5 … 60 N pulses, position vs pose.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ppcr_jax import engine, robots
from ppcr_jax.core import law, so3, types
from ppcr_jax.core import plant as plant_core
from ppcr_jax.engine import backends, controllers

# float64 log/exp against MuJoCo C's quaternion route: both are a few ulp of θ (the atan2
# forms; arccos would lose √eps ≈ 1e-8 at tiny angles).
SO3_ATOL = 1e-13
# Central differences with step H_FD: truncation ~H²·|f'''| ≈ 1e-12, round-off
# ~eps·|f|/H ≈ 1e-10 relative; a wrong Jacobian (e.g. J_l for J_l⁻¹, a sign) is O(θ) off.
H_FD = 1e-6
FD_RTOL = 1e-7
# J_l·J_l⁻¹ = I in float64 (series and closed forms each to ~1e-16 relative).
INV_ATOL = 1e-13
# Task rates at s_q = 0 against (27): J J⁺ = I₆ to the round-off of a 6 × 6 Cholesky solve
# at cond(JJᵀ) ~ 1e2 (~1e-13 relative of rates ~0.1); a missing J_l is ~5e-3 off.
RATE_ATOL = 1e-11
# Chain vs MJX (float64, ≤ 300 periods, the same arithmetic up to round-off): the
# issue's bar 1e-9 m / rad (a modelling difference — a missing J_rᵀτ, the site's rotation
# offset — is ≥ 1e-6).
ENGINE_ATOL = 1e-9
# The jvp path against today's closed form on arm3 with λ = 0 (J square: q̈_r is then the
# same quantity computed two ways), relative to max |u|.
PATH_RTOL = 1e-9
# The wrench's joint torques against mj_applyFT: sums of products of O(10 N)·O(1 m) in
# float64, ~1e-14 N·m; a missing r × F or torque term is O(1 N·m).
WRENCH_ATOL = 1e-11
DT = 1e-3  # control period of every rollout here [s]
# k of the rotation axes [rad/s]: the feasibility value 1 rad/s with ρ∞ = 2 mrad
# has r = kπ²dt/(4ρ∞) = 1.23 at 1 kHz, above theorem1.DISCRETISATION_LIMIT = 1 (and rings:
# a period-2 limit cycle after a 14 N pulse); 0.8 rad/s (r = 0.99) is refused by nothing.
ROT_K = 0.8
ANGLES = (0.0, 1e-9, 1e-6, 9.9e-5, 1.01e-4, 1e-3, 0.049, 0.051, 0.3, 1.0, 2.0, 3.0)  # [rad]


def _axis(rng):
    a = rng.normal(size=3)
    return a / np.linalg.norm(a)


def _mjc_rotation(phi):
    """exp(φ) by MuJoCo C (axis-angle → quaternion → matrix)."""
    th = np.linalg.norm(phi)
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    if th > 0:
        mujoco.mju_axisAngle2Quat(quat, phi / th, th)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def _mjc_log(R):
    """log(R)∨ by MuJoCo C (mju_mat2Quat, then mju_quat2Vel over dt = 1)."""
    quat, res = np.zeros(4), np.zeros(3)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R).reshape(9))
    mujoco.mju_quat2Vel(res, quat, 1.0)
    return res


def test_so3_log_and_exp_match_mujoco():
    rng = np.random.default_rng(28)
    log, exp = jax.jit(so3.log), jax.jit(so3.exp)
    for th in ANGLES:
        for _ in range(3):
            phi = th * _axis(rng)
            R = _mjc_rotation(phi)
            np.testing.assert_allclose(np.asarray(log(R)), _mjc_log(R), rtol=0, atol=SO3_ATOL)
            np.testing.assert_allclose(np.asarray(log(R)), phi, rtol=0, atol=SO3_ATOL)
            np.testing.assert_allclose(np.asarray(exp(phi)), R, rtol=0, atol=SO3_ATOL)


def test_left_jacobian_is_the_derivative_of_the_log():
    """log(exp(hδ)·R) = φ + h·J_l(φ)⁻¹δ + O(h²) (a world-frame rotation δ), and
    J_l(φ)·J_l(φ)⁻¹ = I, at every angle of ANGLES (series and closed forms)."""
    rng = np.random.default_rng(1)
    log, exp = jax.jit(so3.log), jax.jit(so3.exp)
    jl, jl_inv = jax.jit(so3.left_jacobian), jax.jit(so3.left_jacobian_inv)
    for th in ANGLES:
        phi = th * _axis(rng)
        R = np.asarray(exp(phi))
        cols = []
        for k in range(3):
            d = np.zeros(3)
            d[k] = H_FD
            fwd = np.asarray(log(np.asarray(exp(d)) @ R))
            bwd = np.asarray(log(np.asarray(exp(-d)) @ R))
            cols.append((fwd - bwd) / (2 * H_FD))
        fd = np.stack(cols, axis=1)
        np.testing.assert_allclose(np.asarray(jl_inv(phi)), fd, rtol=0, atol=FD_RTOL)
        prod = np.asarray(jl(phi)) @ np.asarray(jl_inv(phi))
        np.testing.assert_allclose(prod, np.eye(3), rtol=0, atol=INV_ATOL)


# float32 against float64 at the same rotation: a few float32 ulp of O(1) values.
F32_ATOL = 2e-6


def test_so3_float32():
    rng = np.random.default_rng(3)
    fns = (so3.exp, so3.left_jacobian, so3.left_jacobian_inv)
    for th in ANGLES:
        phi = th * _axis(rng)
        for f in fns:
            lo = np.asarray(jax.jit(f)(jnp.asarray(phi, jnp.float32)))
            assert lo.dtype == np.float32
            np.testing.assert_allclose(lo, np.asarray(f(jnp.asarray(phi))), rtol=0, atol=F32_ATOL)
        R = _mjc_rotation(phi)
        lo = np.asarray(jax.jit(so3.log)(jnp.asarray(R, jnp.float32)))
        assert lo.dtype == np.float32
        np.testing.assert_allclose(lo, phi, rtol=0, atol=F32_ATOL)
        jac = jax.jacfwd(so3.left_jacobian)(jnp.asarray(phi, jnp.float32))
        assert np.all(np.isfinite(np.asarray(jac)))


def test_so3_derivatives_are_finite_at_zero():
    z = jnp.zeros(3)
    for f in (so3.left_jacobian, so3.left_jacobian_inv, so3.exp):
        for jac in (jax.jacfwd(f), jax.jacrev(f)):
            assert np.all(np.isfinite(np.asarray(jac(z)))), f.__name__
    eye = jnp.eye(3)
    for jac in (jax.jacfwd(so3.log), jax.jacrev(so3.log)):
        g = np.asarray(jac(eye))
        assert np.all(np.isfinite(g))
    # d log(exp(φ))/dφ = I at φ = 0 (through the series branches)
    d = np.asarray(jax.jacfwd(lambda p: so3.log(so3.exp(p)))(z))
    np.testing.assert_allclose(d, np.eye(3), rtol=0, atol=INV_ATOL)


# ------------------------------------------------------------------ the Panda, pose law


@pytest.fixture(scope="module")
def panda():
    r = robots.get("panda")
    m = engine.make_model(r.load(), jnp.float64, dt=DT)
    return r, m


def _site_rotation(r, q):
    """R_e(q) (3, 3) by MuJoCo C (the site frame)."""
    mj = r.load()
    d = mujoco.MjData(mj)
    d.qpos[:] = q
    mujoco.mj_kinematics(mj, d)
    sid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, r.site)
    return d.site_xmat[sid].reshape(3, 3).copy()


def pose_params(r, k_n=1.0, rot=None, dtype=jnp.float64, **impact):
    """The robot's Params with the pose task's rotation gains (the issue's feasibility
    values but k = ROT_K, unless ``rot`` is given), R_d = R_e(q0) and the posture q_n = q0
    with ``k_n``."""
    p = r.params(dtype)
    g = p.gains
    rot = rot or dict(k=ROT_K, k_s=6.0, rho0=0.02, rho_inf=0.002, l=float(g.l))
    q0 = np.asarray(r.q0, float)
    p = p._replace(
        rot=types.Rotation(gains=law.Gains(**rot), rd=_site_rotation(r, q0)),
        posture=types.Posture(k_n=k_n, q_n=q0),
    )
    if impact:
        p = p._replace(impact=p.impact._replace(**impact))
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), p)


# A site frame rotated against its body (unit quaternion, w x y z): exercises the site's
# own rotation offset (the built-in arms' sites have none).
SITE_QUAT = np.array([0.9, 0.3, -0.2, 0.25]) / np.linalg.norm([0.9, 0.3, -0.2, 0.25])


@pytest.mark.parametrize("rotated", [False, True], ids=["site", "rotated-site"])
@pytest.mark.parametrize("eng_name", ["chain", "mjx"])
def test_site_pose_and_wrench_match_mujoco_c(panda, eng_name, rotated):
    """R_e (site_xmat), J_p, J_r (mj_jacSite) at random states, and the joint torque of a
    force 0.1 m off the hand plus a torque (``Impact.point``/``torque``) against
    mj_applyFT at the world point p_e + R_e·point; also with a rotated site frame."""
    r, m = panda
    mj = r.load()
    sid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, r.site)
    if rotated:
        mj.site_quat[sid] = SITE_QUAT
        mj.site_sameframe[sid] = 0  # else MuJoCo C copies the body frame (the compiled flag)
        m = engine.make_model(mj, jnp.float64, dt=DT)
    cfg = types.Config(n_steps=1, task="pose", engine=eng_name, site=r.site)
    eng = backends.make(m, cfg)
    params = pose_params(r, **_pulse(t_on=0.0, t_off=1.0))
    t = jnp.asarray(0.4)

    @jax.jit
    def pose(q):
        d = eng.stages(*eng.state(q, jnp.zeros_like(q)))
        p, R, Jp, Jr = eng.site_pose(d)
        F = engine.loop.external_force(t, p, params)
        return p, R, Jp, Jr, F, engine.loop._applied(eng, d, t, F, Jp, params)

    dm = mujoco.MjData(mj)
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = np.asarray(r.q0) + 0.3 * rng.normal(size=mj.nv)
        p, R, Jp, Jr, F, qfrc = (np.asarray(a) for a in pose(jnp.asarray(q)))
        dm.qpos[:] = q
        mujoco.mj_forward(mj, dm)
        jacp, jacr = np.zeros((3, mj.nv)), np.zeros((3, mj.nv))
        mujoco.mj_jacSite(mj, dm, jacp, jacr, sid)
        R_c = dm.site_xmat[sid].reshape(3, 3)
        for a, b in ((p, dm.site_xpos[sid]), (R, R_c), (Jp, jacp), (Jr, jacr)):
            np.testing.assert_allclose(a, b, rtol=0, atol=SO3_ATOL)
        prof = float(np.asarray(engine.loop.pulse(t, 1.0, 0.0, 1.0, params.impact.steepness)))
        point = dm.site_xpos[sid] + R_c @ np.asarray(params.impact.point)
        out = np.zeros(mj.nv)
        torque = prof * np.asarray(params.impact.torque)
        body = mj.site_bodyid[sid]
        mujoco.mj_applyFT(mj, dm, F, torque, point, body, out)
        np.testing.assert_allclose(qfrc, out, rtol=0, atol=WRENCH_ATOL)


# The MJX variant compiles its own 7-DOF program (~23 s on CI): slow; the default run keeps
# chain's, and MJX's pose law is compared with chain's by test_pose_rollout_chain_equals_mjx.
@pytest.mark.parametrize("eng_name", ["chain", pytest.param("mjx", marks=pytest.mark.slow)])
def test_qr_ddot_is_the_total_derivative(panda, eng_name):
    """The controller's u (28), whose q̈_r is ``jax.jvp``'s, equals u with q̈_r the central
    difference of q̇_r(q + h q̇, t + h) at a state off the task (|φ| ≈ 0.1 rad, |e_p| of
    cm), pose + posture (k_n = 1 /s)."""
    r, m = panda
    big = dict(k=0.1, k_s=2.0, rho0=1.0, rho_inf=0.002, l=5.0)  # |ξ| < 1 there: h smooth
    params = pose_params(r, rot=big)
    params = params._replace(gains=law.Gains(**big))
    cfg = types.Config(n_steps=1, task="pose", engine=eng_name, site=r.site)
    eng = backends.make(m, cfg)
    rng = np.random.default_rng(5)
    q = jnp.asarray(np.asarray(r.q0) + 0.05 * rng.normal(size=m.nv))
    qd = jnp.asarray(0.5 * rng.normal(size=m.nv))
    t = jnp.asarray(0.3)

    @jax.jit
    def both(q, qd, t):
        d = eng.stages(*eng.state(q, qd))
        p, J = eng.site(d)
        M = eng.mass(d)
        st = controllers.State(
            t=t, p=p, J=J, M=M, L=None, bias=eng.bias(d), q=q, qd=qd, t_contact=jnp.inf
        )

        def f(q_, t_):
            return controllers.reference_joint_velocity(eng, d, st, params, cfg, q_, t_)

        qr, (e, _) = f(q, t)
        fd = (f(q + H_FD * qd, t + H_FD)[0] - f(q - H_FD * qd, t - H_FD)[0]) / (2 * H_FD)
        # (28) with the central-difference q̈_r, against the controller's own u
        u_fd = -params.kv * (qd - qr) + eng.gravity(d) + M @ fd + eng.coriolis_times(d, qr)
        u, e_ctrl, _, _ = controllers.REGISTRY["proposed"](eng, d, st, params, cfg)
        return u, u_fd, e, e_ctrl

    u, u_fd, e, e_ctrl = (np.asarray(a) for a in both(q, qd, t))
    assert e.shape == (6,) and 0.02 < np.linalg.norm(e[3:]) < 0.5, e
    np.testing.assert_array_equal(e_ctrl, e)
    scale = np.max(np.abs(u))
    np.testing.assert_allclose(u, u_fd, rtol=0, atol=FD_RTOL * max(scale, 1.0))


# The fast q̈_r (the stage's kinematics and the engine's J̇) against the jvp through the
# kinematics: the same derivative, float64 round-off apart (~1e-13 relative); a wrong J̇_r
# column, Ṙ's sign or a dropped J̇ is O(|q̇|) relative off. (e and ρ: MJX's stage and its
# re-run kinematics differ by an ulp.)
RATES_RTOL = 1e-10


@pytest.mark.parametrize(
    "eng_name,task,rotated",
    [
        ("chain", "pose", True),
        ("chain", "position", False),
        pytest.param("mjx", "pose", True, marks=pytest.mark.slow),
    ],
    ids=["chain-pose-rotated-site", "chain-position-posture", "mjx-pose-rotated-site"],
)
def test_fast_qr_ddot_equals_jvp_through_kinematics(panda, eng_name, task, rotated):
    """``controllers.reference_rates`` (jvp of the post-kinematics q̇_r along
    (J_p q̇, [J_r q̇]×R, J̇, q̇, 1), J̇ from ``eng.jac_dot``) equals ``reference_rates_jvp``
    (the kinematics re-run inside the jvp) at 4 random states off the task, posture k_n = 1:
    q̇_r, q̈_r, e, ρ."""
    r, m = panda
    if rotated:
        mj = r.load()
        sid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, r.site)
        mj.site_quat[sid] = SITE_QUAT
        mj.site_sameframe[sid] = 0
        m = engine.make_model(mj, jnp.float64, dt=DT)
    big = dict(k=0.1, k_s=2.0, rho0=1.0, rho_inf=0.002, l=5.0)
    params = pose_params(r, rot=big)._replace(gains=law.Gains(**big))
    cfg = types.Config(n_steps=1, task=task, engine=eng_name, site=r.site)
    eng = backends.make(m, cfg)
    rng = np.random.default_rng(11)
    qs = jnp.asarray(np.asarray(r.q0) + 0.3 * rng.normal(size=(4, m.nv)))
    qds = jnp.asarray(rng.normal(size=(4, m.nv)))
    ts = jnp.asarray([0.05, 0.3, 0.7, 1.5])

    @jax.jit
    @jax.vmap
    def both(q, qd, t):
        d = eng.stages(*eng.state(q, qd))
        st = controllers.State(
            t=t, p=None, J=None, M=None, L=None, bias=None, q=q, qd=qd, t_contact=jnp.inf
        )
        return (
            controllers.reference_rates(eng, d, st, params, cfg),
            controllers.reference_rates_jvp(eng, d, st, params, cfg),
        )

    fast, ref = both(qs, qds, ts)
    (qr, qdd, (e, rho)), (qr_j, qdd_j, (e_j, rho_j)) = fast, ref
    assert e.shape == (4, 6 if task == "pose" else 3)
    for a, b in ((e, e_j), (rho, rho_j), (qr, qr_j), (qdd, qdd_j)):
        b = np.asarray(b)
        np.testing.assert_allclose(np.asarray(a), b, rtol=0, atol=RATES_RTOL * np.max(np.abs(b)))


def test_reference_twist_makes_each_axis_the_scalar_system(panda):
    """With λ = 0 (J J⁺ = I₆ on the Panda's full-rank 6 × 7 J) and s_q = 0 (q̇ = q̇_r):
    ṗ_e = J_p q̇_r = ν_r,p and φ̇ = J_l(φ)⁻¹ J_r q̇_r = ν_r,o (27) per axis (docs/pose.md),
    the posture term invisible to the task; at |φ| ≈ 0.1 rad, where J_l ≠ I by ~5 %."""
    r, m = panda
    big = dict(k=0.1, k_s=2.0, rho0=1.0, rho_inf=0.002, l=5.0)
    params = pose_params(r, rot=big)._replace(gains=law.Gains(**big), damping=jnp.asarray(0.0))
    cfg = types.Config(n_steps=1, task="pose", engine="chain", site=r.site)
    eng = backends.make(m, cfg)
    rng = np.random.default_rng(5)
    q = jnp.asarray(np.asarray(r.q0) + 0.05 * rng.normal(size=m.nv))
    t = jnp.asarray(0.3)

    @jax.jit
    def rates(q, t):
        d = eng.stages(*eng.state(q, jnp.zeros_like(q)))
        st = controllers.State(
            t=t, p=None, J=None, M=None, L=None, bias=None, q=q, qd=q, t_contact=jnp.inf
        )
        qr, (e, _) = controllers.reference_joint_velocity(eng, d, st, params, cfg, q, t)
        _, _, Jp, Jr = eng.site_pose(d)
        phi_dot = so3.left_jacobian_inv(e[3:]) @ (Jr @ qr)
        _, pd_dot, _ = controllers.desired(t, params, cfg, st)
        nu_p = law.reference_velocity(t, e[:3], pd_dot, params.gains, cfg.kind)
        nu_o = law.scalar_control(t, e[3:], params.rot.gains, cfg.kind)
        return Jp @ qr, nu_p, phi_dot, nu_o

    pdot, nu_p, phi_dot, nu_o = (np.asarray(a) for a in rates(q, t))
    np.testing.assert_allclose(pdot, nu_p, rtol=0, atol=RATE_ATOL)
    np.testing.assert_allclose(phi_dot, nu_o, rtol=0, atol=RATE_ATOL)


def test_jvp_path_equals_closed_form_on_square_arm():
    """arm3 (J square), λ = 0, posture with k_n = 0: the jvp path computes the same q̈_r as
    today's J⁻¹(v̇_r − J̇q̇_r) (exact when J⁺ = J⁻¹), so the two rollouts agree."""
    r = robots.get("arm3")
    m = engine.make_model(r.load(), jnp.float64, dt=DT)
    p = r.params(jnp.float64)._replace(damping=jnp.asarray(0.0))
    p = types.replace(p, **{"impact.amplitude": 30.0})
    post = p._replace(posture=types.Posture(k_n=jnp.asarray(0.0), q_n=jnp.asarray(r.q0)))
    cfg = types.Config(n_steps=1500, site=r.site, record="full")
    a, b = engine.rollout(m, p, cfg), engine.rollout(m, post, cfg)
    scale = float(np.max(np.abs(np.asarray(a.obs.u))))
    np.testing.assert_allclose(
        np.asarray(b.obs.u), np.asarray(a.obs.u), rtol=0, atol=PATH_RTOL * scale
    )
    assert float(a.summary.max_abs_xi) >= 1.0  # the reaction mode was exercised


def _pulse(t_on=0.1, t_off=0.2, amplitude=40.0, point=(0.0, 0.0, 0.1), torque=(0.5, 0.0, 0.0)):
    return dict(
        amplitude=amplitude,
        t_on=t_on,
        t_off=t_off,
        point=np.asarray(point),
        torque=np.asarray(torque),
    )


POSE_STEPS = 300  # periods of the engine comparison (0.3 s; the pulse inside)


# Slow (each arm compiles a 7-DOF MJX program, ~22 s on CI): the default run compares
# both engines' pose law with the MuJoCo C oracle on the Panda (test_pose_numpy.py).
@pytest.mark.slow
@pytest.mark.parametrize("robot", ["panda", "lwr4plus"])
def test_pose_rollout_chain_equals_mjx(robot, panda):
    r = robots.get(robot)
    m = panda[1] if robot == "panda" else engine.make_model(r.load(), jnp.float64, dt=DT)
    params = pose_params(r, **_pulse())
    out = {}
    for name in ("chain", "mjx"):
        cfg = types.Config(n_steps=POSE_STEPS, task="pose", engine=name, site=r.site)
        out[name] = jax.tree_util.tree_map(np.asarray, engine.rollout(m, params, cfg))
    a, b = out["chain"].obs, out["mjx"].obs
    assert a.e.shape == (POSE_STEPS, 6) and a.xi.shape == a.rho.shape == a.e.shape
    for field in ("q", "e", "xi"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=0, atol=ENGINE_ATOL)
    assert np.max(np.abs(a.e[:, 3:])) > 1e-4  # the off-centre push rotated the hand


# Each variant compiles its own perturbed-plant 7-DOF programs (chain ~19 s, MJX ~30 s on
# CI): both slow (the default run checks the ideal pose loop and the position task's plant).
@pytest.mark.slow
@pytest.mark.parametrize("eng_name", ["chain", "mjx"])
def test_pose_with_a_payload_plant(panda, eng_name):
    """The perturbed-plant loop runs the pose law (its controller engine's kinematics): an
    ideal ``Plant`` gives the ideal loop's rollout; a 1 kg payload the controller does not
    know changes the hand's rotation, the torques stay finite."""
    r, m = panda
    params = pose_params(r, **_pulse())
    cfg = types.Config(n_steps=POSE_STEPS, task="pose", engine=eng_name, site=r.site)
    a = engine.rollout(m, params, cfg)
    ideal = params._replace(plant=plant_core.ideal(m.nv, jnp.float64))
    b = engine.rollout(m, ideal, cfg)
    np.testing.assert_allclose(np.asarray(b.obs.q), np.asarray(a.obs.q), rtol=0, atol=ENGINE_ATOL)
    heavy = ideal._replace(plant=ideal.plant._replace(payload_mass=jnp.asarray(1.0)))
    c = engine.rollout(m, heavy, cfg)
    assert np.all(np.isfinite(np.asarray(c.obs.u)))
    assert np.max(np.abs(np.asarray(c.obs.e[:, 3:]) - np.asarray(a.obs.e[:, 3:]))) > 1e-6


# The hand's rotation at the end of a UR5 rollout after a 20 N off-centre pulse [deg].
UR5_END_ROT_DEG = 1e-3


@pytest.mark.parametrize("wrist", [None, 0.0], ids=["ready", "wrist-singular"])
def test_ur5_square_jacobian_holds_the_pose(wrist):
    """UR5 (6 joints: J is 6 × 6, the damped inverse): the pose task at its ready pose and
    started at the wrist singularity (q5 = 0, joints 4 and 6 aligned), a 20 N pulse 0.1 m
    off the hand: finite torques, not diverged, the rotation back at the end."""
    r = robots.get("ur5")
    m = engine.make_model(r.load(), jnp.float64, dt=DT)
    q0 = np.asarray(r.q0, float).copy()
    if wrist is not None:
        q0[4] = wrist
    params = pose_params(r, **_pulse(amplitude=20.0))
    hold = jnp.asarray(r.hold_point(q0))
    params = params._replace(
        q0=jnp.asarray(q0),
        task=params.task._replace(p0=hold, pf=hold),
        rot=params.rot._replace(rd=jnp.asarray(_site_rotation(r, q0))),
        posture=params.posture._replace(q_n=jnp.asarray(q0)),
    )
    cfg = types.Config(n_steps=2 * POSE_STEPS, task="pose", engine="chain", site=r.site)
    out = engine.rollout(m, params, cfg)
    assert np.all(np.isfinite(np.asarray(out.obs.u))) and not bool(out.summary.diverged)
    end = float(np.degrees(np.linalg.norm(np.asarray(out.obs.e[-1, 3:]))))
    assert end <= UR5_END_ROT_DEG, end


def test_rot_gains_vmap_and_no_recompile(panda):
    r, m = panda
    cfg = types.Config(n_steps=POSE_STEPS, task="pose", engine="chain", site=r.site)
    params = pose_params(r, **_pulse())
    ks = np.array([ROT_K, 0.5])
    batch = types.replace(
        types.broadcast(params, 2), **{"rot.gains.k": ks, "posture.k_n": np.array([1.0, 0.5])}
    )
    out = engine.rollout_batch(m, batch, cfg)
    for i in range(2):
        one = jax.tree_util.tree_map(lambda x, i=i: x[i], batch)
        single = engine.rollout(m, one, cfg)
        np.testing.assert_allclose(
            np.asarray(out.obs.q[i]), np.asarray(single.obs.q), rtol=0, atol=ENGINE_ATOL
        )
    prog = engine.loop._compiled(m, cfg, batched=True)
    before = prog._cache_size()
    other = types.replace(
        batch,
        **{
            "rot.gains.k": np.array([0.7, 0.6]),
            "rot.gains.rho_inf": np.full(2, 3e-3),
            "posture.k_n": np.array([2.0, 0.0]),
            "rot.rd": np.broadcast_to(np.eye(3), (2, 3, 3)),
        },
    )
    engine.rollout_batch(m, other, cfg)
    assert prog._cache_size() == before == 1, "new rotation gains / k_n compiled a program"


def test_bad_input_is_refused(panda):
    r, m = panda
    pose = types.Config(n_steps=10, task="pose", site=r.site)
    with pytest.raises(ValueError, match=r"Params\.rot is required"):
        engine.rollout(m, r.params(jnp.float64), pose)
    with pytest.raises(ValueError, match=r"Params\.rot must be None"):
        engine.rollout(m, pose_params(r), types.Config(n_steps=10, site=r.site))
    with pytest.raises(ValueError, match=r"task must be one of"):
        types.Config(n_steps=10, task="orientation")
    bad_rd = pose_params(r)
    bad_rd = bad_rd._replace(rot=bad_rd.rot._replace(rd=2.0 * bad_rd.rot.rd))
    with pytest.raises(ValueError, match=r"Params\.rot\.rd must be a rotation"):
        engine.rollout(m, bad_rd, pose)
    bad_kn = pose_params(r, k_n=-1.0)
    with pytest.raises(ValueError, match=r"Params\.posture\.k_n must be >= 0"):
        engine.rollout(m, bad_kn, pose)
    ringing = pose_params(r, rot=dict(k=1.0, k_s=6.0, rho0=0.02, rho_inf=0.002, l=1.0))
    with pytest.raises(ValueError, match=r"Params\.rot\.gains: dt = 0\.001 s is too coarse"):
        engine.rollout(m, ringing, pose)
    arm3 = robots.get("arm3")
    m3 = engine.make_model(arm3.load(), jnp.float64, dt=DT)
    p3 = arm3.params(jnp.float64)
    p3 = p3._replace(rot=types.Rotation(gains=p3.gains, rd=jnp.eye(3)))
    with pytest.raises(ValueError, match=r"Config\.task = 'pose'.*has 3"):
        engine.rollout(m3, p3, types.Config(n_steps=10, task="pose", site=arm3.site))


# ---------------------------------------------------------------- the demonstration

DEMO_FORCES = (5.0, 14.0, 40.0, 60.0)  # [N], 0.3 s pulses along x at the hand
# The acceptance: the hand's rotation 1 s after the pulse [deg].
DEMO_MAX_ROT_DEG = 0.05
# No ringing 1 s after the pulse: max |q̇| over the last 0.2 s [rad/s]. A ringing loop
# (r > 1) keeps ~0.5 rad/s; a settled one ~1e-5 after 5/14 N, and ~2e-2 after 40/60 N,
# where the position is still on its slow compliant return (as with the position task).
DEMO_REST_QD = 0.1


def _rotation_after(r, q, rd):
    """|log(R_e(q) R_dᵀ)| [deg] by MuJoCo C."""
    return float(np.degrees(np.linalg.norm(_mjc_log(_site_rotation(r, q) @ rd.T))))


@pytest.mark.slow
def test_demonstration_pose_keeps_the_tool_orientation(panda, capsys):
    """The Panda's nominal gains, rotation gains k = ROT_K, k_s = 6 /s, ρ0 = 20 mrad, ρ∞ =
    2 mrad, l as the position's, posture k_n = 1 /s to q0, R_d = R_e(q0): after 0.3 s pulses
    of DEMO_FORCES along x, the hand's rotation 1 s after the pulse, position vs pose."""
    r, m = panda
    t_on = float(r.stiffness.t_on)
    t_off = t_on + 0.3
    n = int(round((t_off + 1.0) / DT)) + 1
    params = pose_params(r, amplitude=10.0, t_on=t_on, t_off=t_off)
    rd = np.asarray(params.rot.rd)
    batch = types.replace(types.broadcast(params, 4), **{"impact.amplitude": np.array(DEMO_FORCES)})
    plain = batch._replace(rot=None, posture=None)
    report, peak, rest = {}, {}, {}
    for task, p in (("position", plain), ("pose", batch)):
        cfg = types.Config(n_steps=n, task=task, site=r.site, engine="chain", record="full")
        obs = engine.rollout_batch(m, p, cfg).obs
        q = np.asarray(obs.q)
        report[task] = [_rotation_after(r, q[i, -1], rd) for i in range(4)]
        peak[task] = [
            max(_rotation_after(r, q[i, k], rd) for k in range(0, n, 10)) for i in range(4)
        ]
        rest[task] = np.abs(np.asarray(obs.qd)[:, -int(0.2 / DT) :]).max(axis=(1, 2))
    with capsys.disabled():
        for task, vals in report.items():
            txt = ", ".join(
                f"{f:g} N: {v:.4f} deg (peak {pk:.2f}, |qd| {qd:.1e} rad/s)"
                for f, v, pk, qd in zip(DEMO_FORCES, vals, peak[task], rest[task], strict=True)
            )
            print(f"\n[issue 28 demo] {task}: hand rotation 1 s after the pulse: {txt}")
    assert max(report["pose"]) <= DEMO_MAX_ROT_DEG
    assert np.max(rest["pose"]) <= DEMO_REST_QD
