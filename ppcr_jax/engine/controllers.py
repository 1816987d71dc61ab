"""The controllers, as a registry: name → function of the current state.

Every controller has the signature ``f(eng, d, st, params, cfg) -> (u, e, ξ, ρ)``
(``eng`` an engine of ``backends``, ``d`` its stage at the state; u (nv,) [N·m]; e, ξ, ρ
(3,) for the report, (6,) for ``Config.task == "pose"``); the rollout looks its
``cfg.controller`` up in ``REGISTRY`` at trace time, so the scan holds no if-branches over
controllers.

``proposed``   law (27)-(28): q̇_r = J⁺v_r, s_q = q̇ − q̇_r,
               u = −K_v s_q + M q̈_r + C(q, q̇) q̇_r + G ("full") or −K_v s_q + G ("gravity").
               Task "position" without ``Params.posture``: the paper's
               q̈_r = J⁺(v̇_r − J̇q̇_r) (today's program, bit for bit).
               Task "pose" and/or a posture term (issue 28, docs/pose.md):
               e = [p_e − p_d; φ], φ = log(R_e R_dᵀ)∨ [rad] (``core.so3``), one funnel per
               axis (``Params.gains`` on x, y, z; ``Params.rot.gains`` on the rotation
               vector), w = [ν_r,p; J_l(φ)ν_r,o] with ν_r per axis from (27) (ω_d = 0), so
               that φ̇ = J_l(φ)⁻¹ω = ν_r,o when s_q = 0; J = [J_p; J_r] (6 × nv), and
               q̇_r = J⁺w + (I − J⁺J)·k_n(q_n − q) (the posture term, with the task's J, for
               either task kind). q̇_r is a function of (q, t) only, so
               q̈_r = ∂q̇_r/∂q·q̇ + ∂q̇_r/∂t exactly, with d(J⁺)/dt of the damped or
               redundant J⁺ that the paper's form drops: one ``jax.jvp`` of the
               post-kinematics q̇_r(p, R, J, q, t) at the stage's kinematics along
               (J_p q̇, [J_r q̇]×R, J̇, q̇, 1), J̇ from the engine (``reference_rates``); the
               jvp with the kinematics re-run inside (``reference_rates_jvp`` of
               ``reference_joint_velocity``(q, t)) is its check.
``impedance``  force-free impedance M_d ë + K_d ė + K_p e = M_d J M⁻¹ τ_d at K_p = kp_high.
``switched``   the same with K_p = kp_high → kp_low at ``delay`` after the first contact
               (an ideal collision detector).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core import law, so3
from ..core import strategy as strategy_core
from ..core.signals import quintic
from ..core.types import Config, Params
from . import linalg

__all__ = [
    "REGISTRY",
    "State",
    "desired",
    "reference_joint_velocity",
    "reference_rates",
    "reference_rates_jvp",
]


class State(NamedTuple):
    """Controller-side quantities of the current state (computed once per period)."""

    t: jax.Array
    p: jax.Array
    J: jax.Array
    M: jax.Array
    L: jax.Array  # Cholesky factor of M (M = LLᵀ)
    bias: jax.Array  # b(q, q̇) = C(q, q̇)q̇ + G, the plant's own RNE bias
    q: jax.Array
    qd: jax.Array
    t_contact: jax.Array  # first instant with ‖F‖ > contact_threshold (inf: none yet)
    traj: strategy_core.StrategyState | None = None  # Remark 5's timer (strategy != none)


def desired(t, params: Params, cfg: Config, st: State):
    """p_d, ṗ_d, p̈_d at t: the paper's quintic, or the strategy's time-scaled path."""
    if cfg.strategy == "none":
        return quintic(t, params.task)
    return strategy_core.desired(
        t, params.task, params.strategy, st.traj, cfg.strategy == "retract"
    )


def _proposed(eng, d, st: State, params: Params, cfg: Config):
    if cfg.task == "pose" or params.posture is not None:
        return _proposed_jvp(eng, d, st, params, cfg)
    g = params.gains
    pd, pd_dot, _ = desired(st.t, params, cfg, st)
    e = st.p - pd
    rho = law.performance(st.t, g.rho0, g.rho_inf, g.l)

    def vr_fn(t, e_):
        return law.reference_velocity(t, e_, desired(t, params, cfg, st)[1], g, cfg.kind)

    Jp = linalg.pinv(st.J, params.damping)
    e_dot = linalg.matvec(st.J, st.qd) - pd_dot
    vr, vr_dot = jax.jvp(vr_fn, (st.t, e), (jnp.ones_like(st.t), e_dot.astype(e.dtype)))
    qr = linalg.matvec(Jp, vr)
    s = st.qd - qr
    G = eng.gravity(d)
    u = -params.kv * s + params.g_scale * G
    if cfg.feedforward == "full":
        jdot_qr = eng.jdot_times(d, qr)
        qr_ddot = linalg.matvec(Jp, vr_dot - jdot_qr)
        c_qr = eng.coriolis_times(d, qr)
        u = u + linalg.matvec(st.M, qr_ddot) + c_qr
    return u, e, e / rho, rho


def _task_reference(eng, d, st: State, params: Params, cfg: Config, q, t):
    """The task's error e, funnel ρ, Jacobian J and reference twist w at (q, t), the
    kinematics evaluated at q (``_task_reference_at``). -> (e, ρ, J, w)"""
    return _task_reference_at(eng.kinematics_at(d, q), st, params, cfg, t)


def _task_reference_at(kin, st: State, params: Params, cfg: Config, t):
    """The task's error e, funnel ρ, Jacobian J and reference twist w from the site's
    kin = (p (3,), R (3, 3), J_p, J_r (3, nv)) at t.

    "position": e = p_e − p_d (3,) [m], J = J_p (3, nv), w = ν_r (27). "pose": e = [e_p; φ]
    (6,) [m, rad] with φ = log(R_e R_dᵀ)∨, J = [J_p; J_r] (6, nv), w = [ν_r,p; J_l(φ)ν_r,o]
    (ω_d = 0). ρ has e's shape. -> (e, ρ, J, w)
    """
    g = params.gains
    p, R, Jp, Jr = kin
    pd, pd_dot, _ = desired(t, params, cfg, st)
    e = p - pd
    ones = jnp.ones(3, e.dtype)
    rho = law.performance(t, g.rho0, g.rho_inf, g.l) * ones
    w = law.reference_velocity(t, e, pd_dot, g, cfg.kind)
    if cfg.task != "pose":
        return e, rho, Jp, w
    rg = params.rot.gains
    rd = params.rot.rd.astype(R.dtype)
    R_rel = jnp.stack([jnp.stack([linalg.dot(R[i], rd[k]) for k in range(3)]) for i in range(3)])
    phi = so3.log(R_rel)  # R_e R_dᵀ, unrolled
    rho_o = law.performance(t, rg.rho0, rg.rho_inf, rg.l) * ones
    nu_o = law.scalar_control(t, phi, rg, cfg.kind)  # (27) with ω_d = 0
    omega_r = linalg.matvec(so3.left_jacobian(phi), nu_o)
    return (
        jnp.concatenate([e, phi]),
        jnp.concatenate([rho, rho_o]),
        jnp.concatenate([Jp, Jr], axis=0),
        jnp.concatenate([w, omega_r]),
    )


def _joint_velocity(task, params: Params, q):
    """q̇_r = J⁺w (+ (I − J⁺J)z, z = k_n(q_n − q), with ``Params.posture``) from the task's
    (e, ρ, J, w), J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ applied without forming it: q̇_r = z + Jᵀy with
    (JJᵀ + λ²I)y = w − Jz (one right-hand side, not nv). -> (q̇_r (nv,), (e, ρ))"""
    e, rho, J, w = task
    A = linalg.gram(J) + (params.damping**2) * jnp.eye(J.shape[0], dtype=J.dtype)
    z = None
    if params.posture is not None:
        z = params.posture.k_n * (params.posture.q_n.astype(q.dtype) - q)
        w = w - linalg.matvec(J, z)
    qr = linalg.matvec(J.T, linalg.cho_solve(linalg.cholesky(A), w))
    return (qr if z is None else qr + z), (e, rho)


def reference_joint_velocity(eng, d, st: State, params: Params, cfg: Config, q, t):
    """q̇_r(q, t) = J⁺w (+ (I − J⁺J)·k_n(q_n − q) with ``Params.posture``), the kinematics
    evaluated at q inside (a pure function of (q, t) for ``jax.jvp``: the check of the
    controller's q̈_r, ``reference_rates_jvp``). -> (q̇_r (nv,), (e, ρ))"""
    return _joint_velocity(_task_reference(eng, d, st, params, cfg, q, t), params, q)


def reference_rates_jvp(eng, d, st: State, params: Params, cfg: Config):
    """(q̇_r, q̈_r, (e, ρ)) by ``jax.jvp`` of ``reference_joint_velocity`` along (q̇, 1): the
    kinematics re-run and differentiated inside (the reference for ``reference_rates``)."""

    def qr_fn(q, t):
        return reference_joint_velocity(eng, d, st, params, cfg, q, t)

    return jax.jvp(qr_fn, (st.q, st.t), (st.qd, jnp.ones_like(st.t)), has_aux=True)


def _skew_times(w, R):
    """[w]×R (3, 3) for w (3,), R (3, 3), unrolled (column k: w × R[:, k])."""
    cols = [
        jnp.stack(
            [
                w[1] * R[2, k] - w[2] * R[1, k],
                w[2] * R[0, k] - w[0] * R[2, k],
                w[0] * R[1, k] - w[1] * R[0, k],
            ]
        )
        for k in range(3)
    ]
    return jnp.stack(cols, axis=1)


def reference_rates(eng, d, st: State, params: Params, cfg: Config):
    """(q̇_r, q̈_r, (e, ρ)) from the stage's kinematics, without re-running them.

    The task twist w(p, R, t) and ẇ by one ``jax.jvp`` along (ṗ, Ṙ, 1), ṗ = J_p q̇,
    Ṙ = [ω]×R, ω = J_r q̇; with A = JJᵀ + λ²I = LLᵀ, z = k_n(q_n − q) (0 without posture):
    q̇_r = z + Jᵀy, Ay = w − Jz, and its total derivative in closed form with J̇ from the
    engine (``jac_dot``): Aẏ = ẇ − J̇z − Jż − (J̇Jᵀ + JJ̇ᵀ)y, q̈_r = ż + J̇ᵀy + Jᵀẏ, ż = −k_n q̇
    (the same derivative as ``reference_rates_jvp``, round-off apart)."""
    p, R, Jp, Jr = eng.site_pose(d)
    Jp_dot, Jr_dot = eng.jac_dot(d)
    qd = st.qd

    def twist(p_, R_, t_):
        e, rho, J, w = _task_reference_at((p_, R_, Jp, Jr), st, params, cfg, t_)
        return w, (e, rho, J)

    tangents = (linalg.matvec(Jp, qd), _skew_times(linalg.matvec(Jr, qd), R), jnp.ones_like(st.t))
    w, w_dot, (e, rho, J) = jax.jvp(twist, (p, R, st.t), tangents, has_aux=True)
    J_dot = jnp.concatenate([Jp_dot, Jr_dot], axis=0) if cfg.task == "pose" else Jp_dot
    A = linalg.gram(J) + (params.damping**2) * jnp.eye(J.shape[0], dtype=J.dtype)
    L = linalg.cholesky(A)
    if params.posture is not None:
        k_n = params.posture.k_n
        z = k_n * (params.posture.q_n.astype(qd.dtype) - st.q)
        z_dot = -k_n * qd
        w = w - linalg.matvec(J, z)
        w_dot = w_dot - linalg.matvec(J_dot, z) - linalg.matvec(J, z_dot)
    y = linalg.cho_solve(L, w)
    x = linalg.matvec(J.T, y)
    xd = linalg.matvec(J_dot.T, y)
    r = w_dot - linalg.matvec(J_dot, x) - linalg.matvec(J, xd)
    qr_ddot = xd + linalg.matvec(J.T, linalg.cho_solve(L, r))
    if params.posture is not None:
        x, qr_ddot = x + z, qr_ddot + z_dot
    return x, qr_ddot, (e, rho)


def _proposed_jvp(eng, d, st: State, params: Params, cfg: Config):
    """Law (27)-(28) for the pose task and/or the posture term: q̈_r is the exact total
    derivative of q̇_r(q, t) along (q̇, 1) (``reference_rates``, docs/pose.md)."""
    qr, qr_ddot, (e, rho) = reference_rates(eng, d, st, params, cfg)
    s = st.qd - qr
    G = eng.gravity(d)
    u = -params.kv * s + params.g_scale * G
    if cfg.feedforward == "full":
        u = u + linalg.matvec(st.M, qr_ddot) + eng.coriolis_times(d, qr)
    return u, e, e / rho, rho


def _impedance_law(eng, d, st: State, params: Params, cfg: Config, kp):
    imp = params.impedance
    pd, pd_dot, pd_ddot = desired(st.t, params, cfg, st)
    e = st.p - pd  # reported with the paper's sign
    err, err_dot = -e, pd_dot - st.J @ st.qd  # the impedance's x̃ = p_d − p
    Minv_JT = linalg.cho_solve(st.L, st.J.T)
    lam_inv = st.J @ Minv_JT
    w, V = jnp.linalg.eigh(0.5 * (lam_inv + lam_inv.T))
    Lam = (V / w) @ V.T
    Lam_half = (V / jnp.sqrt(w)) @ V.T
    Kd = 2.0 * imp.zeta * jnp.sqrt(kp) * Lam_half
    jdot_qd = eng.jdot_times(d, st.qd)
    f = Lam @ (pd_ddot - jdot_qd) + Kd @ err_dot + kp * err
    G = eng.gravity(d)
    u = st.J.T @ f + st.bias - (1.0 - params.g_scale) * G
    # Null-space damping (redundant arms only; zero for a square J).
    Jbar = Minv_JT @ Lam  # dynamically consistent generalised inverse
    null = jnp.eye(st.J.shape[1], dtype=st.J.dtype) - st.J.T @ Jbar.T
    u = u - null @ (params.kv * st.qd)
    g = params.gains
    rho = law.performance(st.t, g.rho0, g.rho_inf, g.l)
    return u, e, e / rho, rho


def _impedance(eng, d, st: State, params: Params, cfg: Config):
    return _impedance_law(eng, d, st, params, cfg, params.impedance.kp_high)


def _switched(eng, d, st: State, params: Params, cfg: Config):
    imp = params.impedance
    kp = jnp.where(st.t >= st.t_contact + imp.delay, imp.kp_low, imp.kp_high)
    return _impedance_law(eng, d, st, params, cfg, kp)


REGISTRY = {"proposed": _proposed, "impedance": _impedance, "switched": _switched}
