"""The spec's model error as a joint disturbance, and the K_v pattern it asks for
(``tune_robust``'s first stages).

The law's model is the nominal robot, so the plant's model error (an unknown payload's
weight, link-mass errors, friction) is a joint disturbance τ_d — the same channel as an
impact (docs/plants.md). Theorem 1 then needs Δ = F·δ(K_v) + Δ_model < h_M·k with
Δ_model = max_t |nᵀ J K_v⁻¹ τ_d| (the static model, worst sign per joint), i.e. the model
error takes Δ_model/δ newtons of the threshold (``model_error``). ``shaped`` moves the K_v
pattern towards diag(M) where that lowers this share.

Units: N, m, s, rad.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from ..core.theorem1 import inner_loop_ratio
from .problem import Problem, make_problem

__all__ = ["model_error", "shaped"]


def model_error(problem: Problem, bounds: dict, kv_vec=None) -> dict:
    """The worst joint disturbance the spec's model error adds along the nominal path, and
    what it costs in Theorem 1.

    Args:
      problem: a ``Problem`` (its path over the pulse window, ``path_q``).
      bounds: ``PlantSpec.bounds()`` (payload, payload_com radius, link_mass scale,
        coulomb, viscous).
      kv_vec: K_v (nv,) [N·m·s/rad] (default: the problem's default kv·pattern).
    Returns a dict: tau_d_max_Nm (nv,) the worst |τ_d,j| over the path [N·m] — payload
    weight at the worst com in the ball (the 6 axis points and the centre), link-mass
    errors on each body's own weight, Coulomb + viscous friction at the path's joint
    speeds; delta_model_m_per_s Δ_model on the impact axis n; delta_model_axes_m_per_s on
    x, y, z; delta_per_N_m_per_s δ (static, the pulse's peak); threshold_share_N: what the
    nominal threshold goal must add to F_t so that k covers both — F·δ ≥ F_t·δ + Δ_n and
    F·δ ≥ max_i Δ_i (an unforced axis must keep its funnel under the model error alone).
    """
    rb = problem.robot
    mjm = rb.load()
    d = mujoco.MjData(mjm)
    sid = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    bid = int(mjm.site_bodyid[sid])
    nv = mjm.nv
    qs = np.asarray(problem.path_q)
    jtn = np.asarray(problem.spec.jtn)
    kv_vec = (
        float(problem.robot.kv) * np.asarray(problem.spec.kv_pattern)
        if kv_vec is None
        else np.asarray(kv_vec, float)
    )
    mp = float(bounds.get("payload", (0.0, 0.0))[1])
    r = float(bounds.get("payload_com", (0.0, 0.0))[1])
    f_link = float(bounds.get("link_mass", (1.0, 1.0))[1]) - 1.0
    coul = float(bounds.get("coulomb", (0.0, 0.0))[1])
    visc = float(bounds.get("viscous", (0.0, 0.0))[1])
    g = np.array(mjm.opt.gravity, float)  # [m/s²] the model's own (as ``ident`` reads it)
    pts = [np.zeros(3)] + [s * r * e for e in np.eye(3) for s in (1.0, -1.0)]
    qdot = np.gradient(qs, problem.dt, axis=0) if len(qs) > 1 else np.zeros_like(qs)
    jacp = np.zeros((3, nv))
    tau = np.zeros((len(qs), nv))
    Js = np.zeros((len(qs), 3, nv))
    for t, q in enumerate(qs):
        d.qpos[:] = q
        mujoco.mj_forward(mjm, d)
        mujoco.mj_jacSite(mjm, d, Js[t], None, sid)
        worst = np.zeros(nv)
        for c in pts:
            x = d.site_xpos[sid] + d.site_xmat[sid].reshape(3, 3) @ c
            mujoco.mj_jac(mjm, d, jacp, None, x, bid)
            worst = np.maximum(worst, np.abs(jacp.T @ (mp * g)))
        links = np.zeros(nv)
        for b in range(1, mjm.nbody):
            mujoco.mj_jac(mjm, d, jacp, None, d.xipos[b], b)
            links += np.abs(jacp.T @ (mjm.body_mass[b] * g))
        tau[t] = worst + f_link * links + coul + visc * np.abs(qdot[t])
    pulse = np.asarray(problem.spec.pulse)
    # Δ_model on the impact axis n and on each task axis e_i (Theorem 1 holds per axis:
    # with the "any" mode reading an axis without force must keep its funnel too).
    delta_m = float(np.max(np.sum(np.abs(jtn) * tau / kv_vec, axis=1)))
    delta_axes = np.max(np.sum(np.abs(Js) * tau[:, None, :] / kv_vec, axis=2), axis=0)
    delta_u = float(np.max(pulse * np.sum(jtn**2 / kv_vec, axis=1)))
    # Nominal threshold goal: F·δ ≥ max(F_t·δ + Δ_n, max_i Δ_i) (the k Theorem 1 needs)
    share = max(delta_m, float(np.max(delta_axes)) - problem.threshold_N * delta_u) / delta_u
    return {
        "tau_d_max_Nm": tau.max(axis=0).tolist(),
        "delta_model_m_per_s": delta_m,
        "delta_model_axes_m_per_s": delta_axes.tolist(),
        "delta_per_N_m_per_s": delta_u,
        "threshold_share_N": max(share, 0.0),
        "kv": kv_vec.tolist(),
    }


def shaped(problem: Problem, spec, say) -> Problem:
    """``problem`` on a K_v pattern ∝ diag(M) (the path's mean over the pulse window) with
    the old pattern's inner-loop ratio dt·λ_max(M⁻¹K_v), when that lowers the threshold
    share of the spec's model error. A fixed pattern may starve a joint the model error
    loads (the LWR4+'s paper pattern gives its wrist 0.25 and 0.025 N·m·s/rad); where the
    inner loop already binds on that joint, nothing can be gained and the pattern stays.
    The kv scale and its inner-loop box are then the tuner's, on the new pattern
    (``make_problem`` again, same targets and limits)."""

    if "kv" not in problem.tune:
        return problem  # the pattern's scale is fixed: moving the pattern would move K_v
    P = np.asarray(problem.robot.kv_pattern, float)
    Ms = np.linalg.inv(np.asarray(problem.spec.minv))
    Mdiag = np.mean(np.diagonal(Ms, axis1=1, axis2=2), 0)
    dt = problem.dt
    r_old = inner_loop_ratio(P, Ms, dt)
    new = Mdiag * (r_old / inner_loop_ratio(Mdiag, Ms, dt))  # same inner-loop ratio
    kv = float(problem.robot.kv)
    b = spec.bounds()
    old_share = model_error(problem, b, kv * P)["threshold_share_N"]
    new_share = model_error(problem, b, kv * new)["threshold_share_N"]
    if not new_share < old_share:
        return problem
    say(
        f"K_v pattern shaped to diag(M): {np.round(P, 4).tolist()} -> {np.round(new, 4).tolist()} "
        f"(model error's threshold share {old_share:.2f} -> {new_share:.2f} N at kv = {kv:g})"
    )
    rb = dataclasses.replace(problem.robot, kv_pattern=tuple(float(v) for v in new))
    return make_problem(
        problem.threshold_N,
        problem.stiffness_N_per_m,
        tune=problem.tune,
        f_ref=problem.f_ref_N,
        scenario=problem.scenario,
        robot=rb,
        dt=problem.dt,
        theorem1=problem.theorem1,
        axis=problem.axis,
        max_delay=problem.max_delay,
    )
