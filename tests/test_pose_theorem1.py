"""Issue 28: Theorem 1 on the rotation axes of the pose task (``core.theorem1.torque_bound``,
``analysis.rotation``).

* The simulated torque threshold (largest torque about the hand's axis that keeps every
  rotation axis inside its funnel, bisected) lies at or above Theorem 1's bound τ_bound,
  where the rotation rows of J K_v⁻¹ J_rᵀ τ reach h_M·k_rot (and at or above the sharper
  k·b(k_s·ρ∞/k) that keeps the −k_s·ξ term) — the mirror of the force test in
  tests/test_tuning.py (``thr + bracket ≥ theorem1_predicted_threshold_N``).
* The bound's gradient in (k_rot, k_s,rot, ρ∞,rot, K_v, q) against central differences in
  float64.
* Below the threshold every rotation axis stays inside its funnel (|e_o,i| < ρ_i at every
  period, and within Theorem 1's invariant set |ξ_i| ≤ ζ2 below the bound); above it the
  reaction-mode rotational stiffness K_rot = τ/max|θ| is no smaller than the reaction
  mode's steady state k_s/(aᵀJ_rK_v⁻¹J_rᵀa).
* ``wrench_disturbance``'s rows for a pure torque.

Panda at 1 kHz, the stage-2 pose gains (k_rot = 0.8 rad/s, k_s,rot = 6 /s, ρ0,rot =
20 mrad, ρ∞,rot = 2 mrad, posture k_n = 1 /s toward q0, R_d = R_e(q0)), a 0.3 s torque
pulse about the hand's z axis (one compiled batch of 6 rollouts of 0.6 s, ~10 s here).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ppcr_jax import engine, robots
from ppcr_jax.analysis import rotation
from ppcr_jax.core import law, theorem1, types

DT = 1e-3  # control period [s]
ROT_GAINS = dict(k=0.8, k_s=6.0, rho0=0.02, rho_inf=0.002)  # [rad/s, 1/s, rad, rad]
T_ON, T_OFF = 0.15, 0.45  # the torque pulse [s]: 0.3 s, its tanh profile ≈ 0 at t = 0
DURATION = 0.6  # [s]: the peak |ξ| is reached before t_off + 0.1 s
# Grid of the torque curve as multiples of the plain bound: two nominal points (one at a
# quarter, one just below the bound) and four reaction ones; τ_ref = the last.
GRID = (0.25, 0.9, 1.5, 2.0, 3.0, 4.0)
# The threshold's bisection resolution [N·m] (bound ≈ 0.53 N·m about the hand's z axis).
# Measured: threshold 0.53662 N·m, k_s-bound 0.53540, plain bound 0.53033 (the static
# Δ model is 0.2 % conservative: the 0.3 s pulse is long against ρ∞/k = 2.5 ms, so the
# loop reaches Δ's steady state). A bound with h_M = 1 instead of π/4 (27 % higher), or
# Δ from K_v instead of K_v⁻¹, lies far above the simulated threshold.
THRESHOLD_TOL = 1e-4
# The bound predicts the threshold, not only bounds it: within 2 % (measured 0.23 %).
PREDICTIVE_REL = 0.02
# Central differences in float64: step 1e-6 relative; the bound is smooth there (the min
# over axes is attained by the z axis alone, the arccos away from its ends); truncation
# ~h², round-off ~1e-16/h ⇒ ~1e-9 relative.
FD_REL_STEP = 1e-6
GRAD_RTOL = 1e-6


def _site_rotation(r, q):
    mj = r.load()
    d = mujoco.MjData(mj)
    d.qpos[:] = q
    mujoco.mj_kinematics(mj, d)
    sid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, r.site)
    return d.site_xmat[sid].reshape(3, 3).copy()


@pytest.fixture(scope="module")
def panda():
    r = robots.get("panda")
    m = engine.make_model(r.load(), jnp.float64, dt=DT)
    p = r.params(jnp.float64)
    q0 = np.asarray(r.q0, float)
    p = p._replace(
        rot=types.Rotation(
            gains=law.Gains(**ROT_GAINS, l=float(p.gains.l)), rd=_site_rotation(r, q0)
        ),
        posture=types.Posture(k_n=1.0, q_n=q0),
        impact=p.impact._replace(t_on=T_ON, t_off=T_OFF),
    )
    p = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), p)
    return r, m, p


@pytest.fixture(scope="module")
def curve(panda):
    """Bounds and the bisected torque curve about the hand's z axis (one compiled batch)."""
    r, m, p = panda
    a = rotation.hand_axis(p, 2)
    g = p.rot.gains
    plain = float(rotation.torque_bound(m, r.site, p.q0, p.kv, g, a))
    ks = float(rotation.torque_bound(m, r.site, p.q0, p.kv, g, a, keep_ks=True))
    res = rotation.torque_curve(
        m, p, plain * np.asarray(GRID), a, duration=DURATION, site=r.site, tol=THRESHOLD_TOL
    )
    return a, plain, ks, res


def test_torque_threshold_at_or_above_theorem1_bound(curve):
    a, plain, ks, res = curve
    assert not res.diverged.any()
    lo, hi = res.threshold_bracket
    assert hi - lo <= THRESHOLD_TOL
    # Theorem 1 is sufficient: no torque below the bound leaves the funnel, so the first
    # reaction torque is above it; the −k_s·ξ form is never weaker than (17).
    assert plain <= ks
    assert hi >= ks, (lo, hi, ks)
    assert lo >= plain, (lo, plain)
    # ... and the static Δ = J_r K_v⁻¹ J_rᵀ τ model predicts it.
    assert lo <= ks * (1.0 + PREDICTIVE_REL), (lo, ks)
    # the grid: nominal below the bound, reaction from 1.5 bounds on
    assert res.modes == ["nominal"] * 2 + ["reaction"] * 4, res.modes


def test_below_threshold_inside_funnel_and_reaction_stiffness(panda, curve):
    """Below the threshold every rotation axis stays inside its funnel (read from e and ρ)
    and, below the bound, inside Theorem 1's invariant set |ξ_i| ≤ ζ2(Δ_i); above it the
    reaction-mode K_rot = τ/max|θ| at τ_ref is no smaller than the reaction mode's
    steady state k_s/δ_a (ė = −k_s·e + d outside the funnel, d ≤ τ·δ_a: a first-order lag
    from rest does not overshoot)."""
    r, m, p = panda
    a, plain, _, res = curve
    nominal = res.torques < res.threshold_Nm
    assert nominal.sum() == 2
    assert res.inside[nominal].all() and not res.inside[~nominal].any()
    assert (res.max_abs_xi_rot[nominal] < 1.0).all()
    # Theorem 1's D0 per axis at Δ_i = τ·|δ_rot,i| (static model)
    Jr = rotation.site_rotation_jacobian(m, r.site, p.q0)
    delta = np.abs(np.asarray(theorem1.torque_disturbance(Jr, p.kv, jnp.asarray(a))))
    k = float(p.rot.gains.k)
    for tau, xi in zip(res.torques[nominal], res.max_abs_xi_rot[nominal], strict=True):
        _, z2 = theorem1.invariant_set(tau * delta, k)
        assert (xi <= z2).all(), (tau, xi, z2)
    # reaction-mode stiffness at the reference torque (the grid's last)
    tau_ref = float(res.torques[-1])
    K_rot = res.stiffness_at(tau_ref)
    assert K_rot == pytest.approx(tau_ref / res.max_abs_theta[-1], rel=1e-15)
    K_ss = float(p.rot.gains.k_s) / float(a @ np.asarray(theorem1.torque_disturbance(Jr, p.kv, a)))
    assert K_ss <= K_rot <= 2.0 * K_ss, (K_rot, K_ss)
    # a reaction plateau, far below the nominal mode's stiffness
    react = res.stiffness[~nominal]
    assert react.max() <= 1.2 * react.min(), react
    assert res.stiffness[nominal].min() >= 20.0 * react.max(), res.stiffness


def _fd(f, x, h):
    return (f(x + h) - f(x - h)) / (2.0 * h)


def test_torque_bound_gradient_matches_central_differences(panda):
    """d τ_bound (the −k_s·ξ form) / d (k_rot, k_s,rot, ρ∞,rot, K_v, q) by ``jax.grad``
    against central differences in float64."""
    r, m, p = panda
    a = rotation.hand_axis(p, 2)
    g0 = p.rot.gains

    def bound(k, ks, rho_inf, kv, q):
        g = g0._replace(k=k, k_s=ks, rho_inf=rho_inf)
        return rotation.torque_bound(m, r.site, q, kv, g, a, keep_ks=True)

    args = (g0.k, g0.k_s, g0.rho_inf, p.kv, p.q0)
    f = jax.jit(bound)
    grads = jax.jit(jax.grad(bound, argnums=tuple(range(5))))(*args)
    # a stiffer axis, a wider ρ∞ (k_s form), a larger K_v: a larger bound (to round-off)
    assert float(grads[0]) > 0 and float(grads[2]) > 0
    assert np.all(np.asarray(grads[3]) >= -1e-15), grads[3]
    for i, (x, gx) in enumerate(zip(args, grads, strict=True)):
        x = np.asarray(x, float)
        gx = np.asarray(gx)
        flat = np.atleast_1d(x)
        for j in range(flat.size):
            h = FD_REL_STEP * max(abs(flat[j]), 1.0)

            def fj(v, i=i, j=j, flat=flat, shape=x.shape):
                xs = list(args)
                y = flat.copy()
                y[j] = v
                xs[i] = jnp.asarray(y.reshape(shape))
                return float(f(*xs))

            fd = _fd(fj, flat[j], h)
            scale = max(abs(fd), 1e-3 * abs(float(f(*args))))
            assert abs(np.atleast_1d(gx)[j] - fd) <= GRAD_RTOL * scale, (i, j, gx, fd)


def test_wrench_disturbance_rows(panda):
    """``wrench_disturbance`` of [0; τ·a] has the rotation rows τ·``torque_disturbance`` and
    the position rows τ·J_p K_v⁻¹ J_rᵀ a (a torque at the hand also moves its centre)."""
    r, m, p = panda
    eng = engine.backends.make(m, types.Config(n_steps=1, task="pose", site=r.site))
    d = eng.stages(*eng.state(p.q0, jnp.zeros_like(p.q0)))
    _, _, Jp, Jr = eng.site_pose(d)
    a, tau = jnp.asarray(rotation.hand_axis(p, 0)), 1.7
    w = jnp.concatenate([jnp.zeros(3), tau * a])
    out = np.asarray(theorem1.wrench_disturbance(jnp.concatenate([Jp, Jr]), p.kv, w))
    rot = tau * np.asarray(theorem1.torque_disturbance(Jr, p.kv, a))
    pos = tau * np.asarray(Jp @ ((Jr.T @ a) / p.kv))
    np.testing.assert_allclose(out, np.concatenate([pos, rot]), rtol=1e-14, atol=1e-15)
