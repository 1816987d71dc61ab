"""Issue 28 on the numpy side: the pose task and the posture term of the one numpy
controller (``control.NumpyController``, ``control.pose``, ``control.so3``), the MuJoCo C
oracle around it (``oracle.mjc.rollout(task="pose")``, a push off the hand's centre) and
the deployed controller, against their definitions and against the JAX engines.

* q̈_r is the exact total derivative of the controller's own q̇_r(q, t) along (q̇, 1): a
  central difference in (q, t), Panda and LWR4+, pose + posture (and position + posture).
* The log map against MuJoCo C (mju_mat2Quat + mju_quat2Vel); J_l against the definition
  ω = J_l(φ)φ̇ by a central difference of exp; J_l⁻¹ and J̇_l.
* The position task without posture: the torque with the new keyword arguments at their
  defaults is the torque without them (array_equal), and ``params_arguments`` of a Params
  without ``rot``/``posture`` gives those defaults.
* The oracle's off-centre wrench against MuJoCo C's mj_applyFT.
* The oracle against chain and MJX (pose + posture, a 1.5 s push 0.1 m off the hand's
  centre) and the deployed controller against the JAX rollout.
* Bad input: task "pose" on arm3 (nv = 3 < 6), one clear ValueError.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from ppcr_jax import robots
from ppcr_jax.control import NumpyController, params_arguments, so3
from ppcr_jax.oracle import mjc

# Central differences of q̇_r, Richardson-extrapolated from steps H and H/2 (a plain one
# has truncation ~H²·|d³q̇_r|, large here: ρ_p ≈ 1.5 mm, and the UR5 state is near a
# wrist singularity: 3e-5 of |q̈_r| at H = 1e-5); measured ≤ 3e-10 of |q̈_r| at
# H = 1e-5 (round-off ~1e-16·|q̇_r|/H). A missing term of the exact derivative (the
# damped pinv's derivative, J̇_l, the posture's −k_n q̇) moves q̈_r by ≥ 6e-3 of it.
FD_STEP = 1e-5
FD_REL_TOL = 1e-8
# The log map against MuJoCo's quaternion route: both float64, accurate to a few ulp of θ.
LOG_TOL_RAD = 1e-12
# J_l by a central difference of exp (step 1e-5 rad: truncation ~1e-10).
JL_TOL = 1e-8
# The bounds: engines vs the MuJoCo C oracle; deployed controller vs JAX rollout.
ORACLE_TOL = 1e-6  # m and rad
DEPLOY_TOL = 1e-9  # m and rad
# The rotation gains of the oracle cases (k: the discretisation limit k·π²·dt/(4ρ∞) ≤ 1
# at dt = 1 ms, ρ∞ = 2 mrad allows k ≤ 0.81 rad/s) and the posture gain.
ROT = dict(k=0.5, ks=6.0, rho0=0.02, rho_inf=0.002, l=20.0)
K_N = 1.0
POINT = (0.0, 0.0, 0.1)  # the push's point: 0.1 m along the site's z (a tool tip)
# The push's amplitude: both groups in reaction mode (Panda: max|ξ_p| ≈ 70, max|θ| 8.4°;
# LWR4+: 17, 6.5°), so h(ξ) = 0 and the funnels' edges are crossed in both directions.
FORCE_N = 40.0


def _exp(phi) -> np.ndarray:
    """exp([φ]×) (3, 3) by MuJoCo C (axis-angle quaternion)."""
    phi = np.asarray(phi, float)
    th = np.linalg.norm(phi)
    quat = np.zeros(4)
    if th == 0:
        return np.eye(3)
    mujoco.mju_axisAngle2Quat(quat, phi / th, th)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, quat)
    return R.reshape(3, 3)


def _site(rb, q):
    """(p (3,), R_e (3, 3)) of the robot's site at q by MuJoCo C."""
    m = rb.load()
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    return d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3).copy()


# ------------------------------------------------------------------ q̈_r, exact


def _controller_at_a_state(name, pose=True, posture=True):
    """A controller, a non-trivial state (q, q̇, t) and the controller's funnels there:
    the quintic moving, every |ξ_i| ≈ 0.4 (h' ≠ 0), φ ≈ 3 mrad, q ≠ q_n."""
    rb = robots.get(name)
    rng = np.random.default_rng(28)
    nv = len(rb.q0)
    q0 = np.asarray(rb.q0, float)
    q = q0 + 0.05 * rng.standard_normal(nv)
    dq = 0.3 * rng.standard_normal(nv)
    t, T = 0.3, 1.0
    g = rb.params().gains
    gains = dict(k=float(g.k), ks=float(g.k_s), rho0=float(g.rho0), rho_inf=float(g.rho_inf))
    gains["l"] = 3.0  # slow enough that ρ(t) is far from ρ∞ at t (α̇ ≠ 0)
    rho_p = (gains["rho0"] - gains["rho_inf"]) * math.exp(-gains["l"] * t) + gains["rho_inf"]
    p, R = _site(rb, q)
    dp = np.array([0.1, -0.05, 0.05])
    s = 10 * (t / T) ** 3 - 15 * (t / T) ** 4 + 6 * (t / T) ** 5
    e = 0.4 * rho_p * np.array([1.0, -0.8, 0.6])
    p0 = p - e - dp * s
    kw = {}
    if pose:
        rot = dict(ROT, l=3.0)
        phi = np.array([3e-3, -2e-3, 2.5e-3])  # |φ_i| < ρ_o(t) ≈ 8 mrad
        kw.update(task_kind="pose", rot_gains=rot, rd=_exp(-phi) @ R)
    if posture:
        kw.update(k_n=2.0, q_n=q0)
    ctrl = NumpyController(
        rb.load(), rb.site, gains, rb.kv_vector(), (p0, p0 + dp, T), 1e-3, damping=0.05, **kw
    )
    return ctrl, q, dq, t


def _qr(ctrl, t, q, dq):
    ctrl.step(t, q, dq)
    return ctrl.qr.copy()


def _central(ctrl, t, q, dq, h):
    """(q̇_r(q + hq̇, t + h) − q̇_r(q − hq̇, t − h))/2h."""
    return (_qr(ctrl, t + h, q + h * dq, dq) - _qr(ctrl, t - h, q - h * dq, dq)) / (2 * h)


@pytest.mark.parametrize(
    "name,pose", [("panda", True), ("lwr4plus", True), ("ur5", True), ("panda", False)], ids=str
)
def test_qrdd_is_the_total_derivative_of_qr(name, pose):
    """q̈_r against the central difference of the controller's own q̇_r along (q̇, 1)
    (``_central``, Richardson-extrapolated), with the posture term (pose=False: the
    position task with posture); the UR5: a square 6×6 J. Fails for the paper's
    J⁺(v̇_r − J̇q̇_r), a J̇_l left out, or ż = −k_n q̇ left out."""
    ctrl, q, dq, t = _controller_at_a_state(name, pose=pose)
    ctrl.step(t, q, dq)
    qrdd = ctrl.qrdd.copy()
    xi = np.abs(ctrl.xi)
    assert ctrl.xi.shape == ((6,) if pose else (3,))
    assert 0.1 < xi.min() and xi.max() < 0.9  # inside every funnel, h' ≠ 0
    if pose:
        assert 1e-3 < np.linalg.norm(ctrl.e[3:]) < 1e-2  # φ as set: ≈ 4.6 mrad
    h = FD_STEP
    fd = (4.0 * _central(ctrl, t, q, dq, h / 2) - _central(ctrl, t, q, dq, h)) / 3.0
    scale = np.abs(qrdd).max()
    assert scale > 0.1
    np.testing.assert_allclose(qrdd, fd, rtol=0, atol=FD_REL_TOL * scale)


# ------------------------------------------------------------------ SO(3)


@pytest.mark.parametrize("theta", [0.0, 1e-7, 1e-4, 5e-3, 1e-2, 0.3, 1.5, 2.8])
def test_log_map_equals_mujoco_c(theta):
    rng = np.random.default_rng(int(theta * 1e7) % 1000)
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    R = _exp(theta * axis)
    quat, vel = np.zeros(4), np.zeros(3)
    mujoco.mju_mat2Quat(quat, R.ravel())
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    phi = so3.log_map(R)
    np.testing.assert_allclose(phi, vel, rtol=0, atol=LOG_TOL_RAD)
    np.testing.assert_allclose(np.linalg.norm(phi), theta, rtol=0, atol=LOG_TOL_RAD)


@pytest.mark.parametrize("theta", [0.0, 3e-3, 1e-2, 0.4, 2.0])
def test_left_jacobian_by_its_definition(theta):
    """ω = J_l(φ)φ̇ (world-frame ω of exp(φ)): log(exp(φ + hv) exp(φ − hv)ᵀ)/2h → J_l v;
    J_l⁻¹ its inverse; J̇_l v against a central difference of J_l along φ̇."""
    rng = np.random.default_rng(7)
    phi = theta * np.array([0.6, -0.48, 0.64])
    v, phid = rng.standard_normal(3), rng.standard_normal(3)
    h = 1e-5
    omega = so3.log_map(_exp(phi + h * v) @ _exp(phi - h * v).T) / (2 * h)
    Jl = so3.left_jacobian(phi)
    np.testing.assert_allclose(Jl @ v, omega, rtol=0, atol=JL_TOL)
    np.testing.assert_allclose(so3.left_jacobian_inv(phi) @ Jl, np.eye(3), rtol=0, atol=1e-13)
    co = so3.coefficients(float(np.linalg.norm(phi)))
    np.testing.assert_allclose(so3.jl_apply(tuple(phi), tuple(v), co), Jl @ v, atol=1e-15)
    dJ = (so3.left_jacobian(phi + h * phid) - so3.left_jacobian(phi - h * phid)) / (2 * h)
    got = so3.jl_dot_apply(tuple(phi), tuple(phid), tuple(v), co)
    np.testing.assert_allclose(got, dJ @ v, rtol=0, atol=JL_TOL)


# ------------------------------------------------------------------ the position task


def test_position_task_without_posture_is_unchanged():
    """The defaults of the new arguments are the paper's program: the same torques
    (array_equal) over a closed loop, and params_arguments of a Params without rot and
    posture gives them."""
    rb = robots.get("panda")
    P = rb.params()
    args = params_arguments(P)
    assert args["task_kind"] == "position" and args["rot_gains"] is None
    assert args["k_n"] is None and args["q_n"] is None and args["rd"] is None
    base = {
        k: v for k, v in args.items() if k not in ("task_kind", "rot_gains", "rd", "k_n", "q_n")
    }
    a = NumpyController(rb.load(), rb.site, dt=1e-3, **base)
    b = NumpyController(rb.load(), rb.site, dt=1e-3, **args)
    assert a.ref is None and b.ref is None and a.e.shape == (3,)
    m = rb.load()
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(P.q0, float)
    for i in range(200):
        ua = a.step(i * 1e-3, d.qpos, d.qvel).copy()
        ub = b.step(i * 1e-3, d.qpos, d.qvel)
        np.testing.assert_array_equal(ua, ub)
        d.ctrl[:] = ua
        d.qfrc_applied[:] = 5.0 * np.sin(3e-2 * i)  # something moves the arm
        mujoco.mj_step(m, d)


# ------------------------------------------------------------------ bad input


def test_pose_on_arm3_is_one_clear_value_error():
    rb = robots.get("arm3")
    args = params_arguments(rb.params())
    args.update(task_kind="pose", rot_gains=ROT, rd=np.eye(3))
    with pytest.raises(
        ValueError, match=r"task 'pose' needs an arm with at least 6 joints.*nv = 3"
    ):
        NumpyController(rb.load(), rb.site, dt=1e-3, **args)
    with pytest.raises(ValueError, match="Params.rot is required"):
        mjc.rollout(rb.load(), rb.params(), 10, task="pose")


# ------------------------------------------------------------------ the oracle's wrench


def test_oracle_wrench_is_the_force_at_the_point_plus_the_torque():
    """The oracle's joint torque of an off-centre pulse with a torque, J_pᵀF + J_rᵀτ
    (τ = r × F + profile·torque, r = R_e·point), equals MuJoCo C's mj_applyFT of F and
    profile·torque at the world point p_e + r. Fails for r in the world frame instead of
    the site's, r × F left out or the torque without the pulse's profile."""
    import jax.numpy as jnp

    from ppcr_jax.core.types import replace

    rb = robots.get("panda")
    params = replace(rb.params(), **{"impact.amplitude": 40.0})
    t = float(params.impact.t_off) + 0.004  # on the falling edge (profile ≈ 0.3)
    f64 = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731
    params = params._replace(
        q0=params.q0 + 0.1,
        impact=params.impact._replace(point=f64((0.03, -0.02, 0.1)), torque=f64((0.3, -0.2, 0.5))),
    )
    P = mjc._np_params(params)
    plant = mjc._Plant(rb.load(), P, rb.site, 1, 1)
    _, _, p, J = plant.state()
    F = mjc._external_force(t, p, P)
    got = plant._applied(t, J, F)
    imp = P.impact
    s = float(imp.steepness)
    prof = 0.5 * (math.tanh(s * (t - float(imp.t_on))) - math.tanh(s * (t - float(imp.t_off))))
    assert 0.05 < prof < 0.95 and np.linalg.norm(F) > 2.0
    m, d = plant.orc.model, plant.orc.data
    want = np.zeros(m.nv)
    point = p + plant.R @ imp.point
    mujoco.mj_applyFT(m, d, F, prof * imp.torque, point, plant.orc.bid, want)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


# ------------------------------------------------------------------ against the engines


CASES = ("panda", "lwr4plus")
PUSH_S = 1.5


def _pose_push(name):
    """The robot's push scenario, 1.5 s, 40 N, task "pose" holding R_e(q0), posture
    k_n = 1 toward q0, the pulse at 0.1 m along the site's z (``Impact.point``)."""
    import jax.numpy as jnp

    from ppcr_jax import analysis
    from ppcr_jax.core import law
    from ppcr_jax.core.types import Posture, Rotation, replace

    su = analysis.setup(name, "push")
    rb = su.robot
    p = replace(su.params, **{"impact.amplitude": FORCE_N})
    if float(p.impact.t_off) > PUSH_S - 0.3:  # the push and its recovery inside 1.5 s
        p = replace(p, **{"impact.t_on": 0.5, "impact.t_off": 0.8})
    _, R0 = _site(rb, np.asarray(p.q0, float))
    f64 = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731
    gains = law.Gains(
        k=f64(ROT["k"]), k_s=f64(ROT["ks"]), rho0=f64(ROT["rho0"]),
        rho_inf=f64(ROT["rho_inf"]), l=f64(ROT["l"]),
    )  # fmt: skip
    p = p._replace(
        rot=Rotation(gains=gains, rd=f64(R0)),
        posture=Posture(k_n=f64(K_N), q_n=f64(p.q0)),
        impact=p.impact._replace(point=f64(POINT)),
    )
    return su, p, int(round(PUSH_S / su.dt))


# The LWR4+ case compiles two more 7-DOF programs (~15 s on CI): slow (CI runs it too).
@pytest.mark.parametrize("name", ["panda", pytest.param("lwr4plus", marks=pytest.mark.slow)])
def test_oracle_pose_push_off_centre_equals_chain_and_mjx(name):
    from ppcr_jax import engine
    from ppcr_jax.core.types import Config

    su, p, n = _pose_push(name)
    rb = su.robot
    ref = mjc.rollout(rb.load(), p, n, site=rb.site, feedforward=su.feedforward, task="pose")
    assert not ref["diverged"] and ref["e"].shape == (n, 6)
    assert np.abs(ref["e"][:, 3:]).max() > 1e-3  # the off-centre push rotated the hand
    for eng in ("chain", "mjx"):
        cfg = Config(n_steps=n, site=rb.site, feedforward=su.feedforward, engine=eng, task="pose")
        obs = engine.rollout(su.m, p, cfg).obs
        np.testing.assert_allclose(np.asarray(obs.p), ref["p"], rtol=0, atol=ORACLE_TOL)
        np.testing.assert_allclose(np.asarray(obs.e), ref["e"], rtol=0, atol=ORACLE_TOL)


def _wrench(t, p, R, imp):
    """(F (3,), τ (3,)) of the off-centre pulse at t: F = F_E·profile·n, τ = (R·point) × F."""
    s = float(imp.steepness)
    prof = 0.5 * (math.tanh(s * (t - float(imp.t_on))) - math.tanh(s * (t - float(imp.t_off))))
    F = float(imp.amplitude) * prof * np.asarray(imp.direction, float)
    return F, np.cross(R @ np.asarray(imp.point, float), F)


@pytest.mark.parametrize("name", CASES)
def test_deployed_pose_controller_equals_the_jax_rollout(name):
    """``deploy.Controller.from_params`` (task "pose" from ``Params.rot``, the posture
    term) in a MuJoCo C closed loop with the off-centre wrench J_pᵀF + J_rᵀτ, against the
    default engine's rollout: ≤ 1e-9 m and rad."""
    from ppcr_jax import engine
    from ppcr_jax.core.types import Config
    from ppcr_jax.deploy import Controller

    su, p, n = _pose_push(name)
    rb = su.robot
    cfg = Config(n_steps=n, site=rb.site, feedforward=su.feedforward, task="pose")
    obs = engine.rollout(su.m, p, cfg).obs
    ctrl = Controller.from_params(rb, p, su.dt, su.feedforward, limits=False)
    assert ctrl.pose and ctrl.ref.posture
    m = rb.load()
    m.opt.timestep = su.dt
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(p.q0, float)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    Jp, Jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    pos, e = np.zeros((n, 3)), np.zeros((n, 6))
    for i in range(n):
        t = i * su.dt
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, Jp, Jr, sid)
        pos[i] = d.site_xpos[sid]
        F, tau = _wrench(t, pos[i], d.site_xmat[sid].reshape(3, 3), p.impact)
        d.ctrl[:] = ctrl.step(t, d.qpos, d.qvel, F)
        e[i] = ctrl.e
        d.qfrc_applied[:] = Jp.T @ F + Jr.T @ tau
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(pos, np.asarray(obs.p), rtol=0, atol=DEPLOY_TOL)
    np.testing.assert_allclose(e, np.asarray(obs.e), rtol=0, atol=DEPLOY_TOL)


def test_oracle_pose_with_the_retract_strategy_equals_chain():
    """Remark 5's timer on all six axes (reaction mode: any |ξ_i| ≥ 1, ‖e‖² over m and
    rad, as the engines'): the Panda's off-centre push on a moving path (0.1 m in x,
    0.05 m in z over 2 s), "retract", 2.5 s, against the chain engine. Fails for a timer
    that reads the position axes only (the stop comes later)."""
    import jax.numpy as jnp

    from ppcr_jax import engine
    from ppcr_jax.core import strategy as strategy_core
    from ppcr_jax.core.types import Config

    su, p, _ = _pose_push("panda")
    rb, n = su.robot, 2500
    leaves = {k: jnp.asarray(v, jnp.float64) for k, v in strategy_core.DEFAULTS.items()}
    task = p.task._replace(pf=p.task.p0 + jnp.asarray([0.1, 0.0, 0.05]), duration=2.0)
    p = p._replace(task=task, strategy=strategy_core.Strategy(**leaves))
    kw = dict(site=rb.site, feedforward=su.feedforward, task="pose", strategy="retract")
    ref = mjc.rollout(rb.load(), p, n, **kw)
    obs = engine.rollout(su.m, p, Config(n_steps=n, engine="chain", **kw)).obs
    assert np.abs(ref["pd"][-1] - ref["pd"][0]).max() < 0.05  # stopped and retracted
    np.testing.assert_allclose(np.asarray(obs.p), ref["p"], rtol=0, atol=ORACLE_TOL)
    np.testing.assert_allclose(np.asarray(obs.e), ref["e"], rtol=0, atol=ORACLE_TOL)
