"""Logs to practise on: a MuJoCo C plant that is not the model, driven along an exciting
trajectory, recorded as a torque-controlled arm records itself.

The plant is ``oracle.plant``'s (payload merged into the site's body, link scales,
armature; friction τ_f = viscous·q̇ + coulomb·tanh(q̇/w) applied as a joint force, its slope
implicit (``oracle.plant.Friction``); the
command delayed by ``delay`` periods and limited by ``oracle.plant.Actuator``; q measured
with ``q_noise`` white noise and quantised by ``q_step``). The controller knows only the
nominal model: computed-torque feed-forward on the reference (``mj_inverse`` of the
nominal model at q_ref, q̇_ref, q̈_ref) plus joint PD on the measurement. The log holds t,
the measured q, the measured q̇ (the true q̇ plus ``qd_noise``) and the *commanded* τ.
"""

from __future__ import annotations

import numpy as np

__all__ = ["record"]

PD_OMEGA = 20.0  # [rad/s] the joint PD's bandwidth: K_p = ω²·m_j, K_d = 2ζω·m_j
PD_ZETA = 1.0
# m_j = max(M0_jj, this) [kg·m²]: the LWR4+'s last link has M0_77 ≈ 0 about its axis, so
# a PD scaled by the nominal inertia alone would leave that joint to its friction (and a
# payload's inertia about the last axis, which the controller does not know, is of this
# order: 1.7 kg at 3-4 cm off it is 0.002 kg·m²; much more and the delayed loop is unstable).
PD_MIN_INERTIA = 0.005


def record(robot, plant, duration: float = 20.0, dt: float = 1e-3, seed: int = 0, traj=None):
    """A ``logs.Log`` of ``duration`` [s] at period ``dt`` [s] of ``robot`` whose true
    plant is ``plant`` (a ``core.plant.Plant`` with numpy or JAX leaves, unbatched).
    ``traj``: (q, dq, ddq) (S, n) to follow (default: ``excite.fourier_trajectory``);
    ``seed``: the measurement noise."""
    import mujoco

    from .. import robots
    from ..oracle import plant as oplant
    from . import excite
    from .logs import Log

    rb = robots.get(robot)
    nominal = rb.load()
    nominal.opt.timestep = dt
    P = type(plant)(*(np.asarray(x, float) for x in plant))
    sid = mujoco.mj_name2id(nominal, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    _, pm = oplant.models(nominal, P, sid)
    pm.opt.timestep = dt
    n_steps = int(round(duration / dt))
    t = np.arange(n_steps) * dt
    q_ref, dq_ref, ddq_ref = traj if traj is not None else excite.fourier_trajectory(rb, t)
    dn, dp = mujoco.MjData(nominal), mujoco.MjData(pm)
    dp.qpos[:] = q_ref[0]
    dp.qvel[:] = dq_ref[0]
    dn.qpos[:] = q_ref[0]
    mujoco.mj_forward(nominal, dn)
    M0 = np.zeros((nominal.nv, nominal.nv))
    mujoco.mj_fullM(nominal, dn, M0)
    mj = np.maximum(np.diag(M0), PD_MIN_INERTIA)
    kp = PD_OMEGA**2 * mj
    kd = 2 * PD_ZETA * PD_OMEGA * mj
    act = oplant.Actuator(P, dt)
    friction = oplant.Friction(pm, P)
    rng = np.random.default_rng(seed)
    nv = nominal.nv
    q_log, dq_log, tau_log = (np.zeros((n_steps, nv)) for _ in range(3))
    for i in range(n_steps):
        q_m = dp.qpos + float(P.q_noise) * rng.standard_normal(nv)
        if float(P.q_step) > 0:
            q_m = np.round(q_m / float(P.q_step)) * float(P.q_step)
        dq_m = dp.qvel + float(P.qd_noise) * rng.standard_normal(nv)
        dn.qpos[:], dn.qvel[:], dn.qacc[:] = q_ref[i], dq_ref[i], ddq_ref[i]
        mujoco.mj_inverse(nominal, dn)
        tau = dn.qfrc_inverse + kp * (q_ref[i] - q_m) + kd * (dq_ref[i] - dq_m)
        q_log[i], dq_log[i], tau_log[i] = q_m, dq_m, tau
        dp.ctrl[:] = act(tau)
        dp.qfrc_applied[:] = friction(dp.qvel)
        mujoco.mj_step(pm, dp)
    return Log(t, q_log, dq_log, tau_log, dt, f"recorded {rb.name}")
