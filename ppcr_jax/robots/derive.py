"""Defaults for an arm the paper gives no gains for, derived from its own model — each with
the reason, so ``ppcr stiffness`` can print them.

Given the MuJoCo model, the end-effector site, the start configuration q0, the control
period dt and a design threshold F_d (the force up to which the arm should keep its
prescribed performance):

- nominal task: hold p_e(q0) (e(0) = 0, so Remark 2 holds for any ρ0);
- K_v pattern: the diagonal of the joint-space inertia M(q0) (K_v,i ∝ M_ii, the joints
  that move more mass get more damping), scaled so that the explicit inner loop has
  dt·λ_max(M⁻¹K_v) = ``INNER_LOOP_TARGET`` (half its limit);
- k: Theorem 1 at F_d with a margin, Δ(F_d) = ``THEOREM1_MARGIN``·h_M·k, where Δ is the
  velocity-level disturbance of a steady push on the stiffness-test axis n,
  Δ = F·nᵀ J K_v⁻¹ Jᵀ n (the quasi-static inner loop q̇ − q̇_r = K_v⁻¹JᵀF; conservative
  for a short pulse, so the measured threshold lies above F_d);
- ρ∞: the discretisation limit at half its bound, k·π²·dt/(4ρ∞) = ``DISCRETISATION_TARGET``;
- ρ0 = ``RHO0_OVER_RHO_INF``·ρ∞; l = 20 1/s and k_s = 3 1/s, the paper's;
- impedance baselines: the law's own quasi-static stiffnesses on n,
  K = (k_s + kπ²/(4ρ∞))/(nᵀ J K_v⁻¹ Jᵀ n) nominal and k_s/(nᵀ J K_v⁻¹ Jᵀ n) reaction;
- a damped J⁺ (λ = ``PINV_DAMPING_M``) for arms with 6 or more joints.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..core import law, theorem1
from ..core.types import AXES

__all__ = ["DESIGN_THRESHOLD_N", "derive", "model_notes"]

DESIGN_THRESHOLD_N = 20.0  # default design threshold [N]
INNER_LOOP_TARGET = 0.5  # dt·λ_max(M⁻¹K_v) at q0: half of theorem1.INNER_LOOP_LIMIT
DISCRETISATION_TARGET = 0.5  # k·π²·dt/(4ρ∞): half of theorem1.DISCRETISATION_LIMIT
THEOREM1_MARGIN = 0.8  # Δ(F_d) = 0.8·h_M·k: Theorem 1 holds at F_d with 20 % to spare
RHO0_OVER_RHO_INF = 10.0  # ρ0/ρ∞: a funnel that shrinks by 10× from its start
L_PAPER = 20.0  # [1/s], the paper's l (both sections)
K_S_PAPER = 3.0  # [1/s], the paper's k_s on the LWR4+ (section 4.2)
PINV_DAMPING_M = 0.01  # λ of J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ for redundant arms [m]


def _m_and_j(model: mujoco.MjModel, site: str, q0) -> tuple[np.ndarray, np.ndarray]:
    d = mujoco.MjData(model)
    d.qpos[:] = np.asarray(q0, dtype=float)
    mujoco.mj_forward(model, d)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, M)
    J = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, d, J, None, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site))
    return M, J


def derive(
    model: mujoco.MjModel,
    site: str,
    q0,
    dt: float = 1e-3,
    design_threshold: float = DESIGN_THRESHOLD_N,
    axis: str = "x",
    max_delay: int = 0,
) -> tuple[dict, tuple[str, ...]]:
    """Derived ``Robot`` fields (gains, kv_pattern, kv, impedance_kp, damping) and the
    lines that explain them. ``ValueError`` for a non-positive design threshold or dt.

    ``max_delay``: the control delay [periods] the arm's loop has (0: none). Both
    sampled-loop targets are half of the limits for that delay
    (``core.theorem1.delay_limits``: ×0.5 for 1 period, ×0.309 for 2), so K_v is smaller
    and ρ∞ larger than without a delay; 0 gives the delay-free defaults exactly."""
    if not design_threshold > 0:
        raise ValueError(f"design_threshold must be > 0 N, got {design_threshold}")
    if not dt > 0:
        raise ValueError(f"dt must be > 0 s, got {dt}")
    if axis not in AXES:
        raise ValueError(f"axis must be one of x, y, z, got {axis!r}")
    if isinstance(max_delay, bool) or not isinstance(max_delay, int | np.integer) or max_delay < 0:
        raise ValueError(f"max_delay must be an int >= 0 (control periods), got {max_delay!r}")
    disc_limit, inner_limit = theorem1.delay_limits(int(max_delay))
    inner_target = INNER_LOOP_TARGET * inner_limit / theorem1.INNER_LOOP_LIMIT
    disc_target = DISCRETISATION_TARGET * disc_limit / theorem1.DISCRETISATION_LIMIT
    M, J = _m_and_j(model, site, q0)
    diag = np.diag(M)
    pattern = diag / np.max(diag)
    kv = inner_target / theorem1.inner_loop_ratio(pattern, M, dt)
    n = np.asarray(AXES[axis])
    mobility = float(n @ J @ np.diag(1.0 / (kv * pattern)) @ J.T @ n)  # [m/(N·s)]
    if not mobility > 0:
        raise ValueError(
            f"the end-effector cannot move along {axis} at q0 (J is singular there); give "
            "another q0 or axis"
        )
    h_m = law.h_max("sine")
    k = design_threshold * mobility / (THEOREM1_MARGIN * h_m)
    rho_inf = float(theorem1.discretisation_ratio(k, 1.0, dt)) / disc_target
    gains = {
        "k": k,
        "k_s": K_S_PAPER,
        "rho0": RHO0_OVER_RHO_INF * rho_inf,
        "rho_inf": rho_inf,
        "l": L_PAPER,
    }
    slope = float(theorem1.discretisation_ratio(k, rho_inf, 1.0))  # kπ²/(4ρ∞) [1/s]
    kp = ((K_S_PAPER + slope) / mobility, K_S_PAPER / mobility)
    damping = PINV_DAMPING_M if model.nv >= 6 else 0.0
    fmt = ", ".join(f"{v:.4g}" for v in kv * pattern)
    delay_note = f" for a delay of {int(max_delay)} period(s)" if max_delay else ""
    notes = (
        "derived defaults (the paper gives no gains for this arm):",
        "  task: hold p_e(q0) (e(0) = 0, Remark 2 holds for any rho0)",
        f"  K_v = diag({fmt}) N m s/rad: pattern diag(M(q0)) / max, scale {kv:.4g} so that "
        f"dt*lambda_max(M^-1 K_v) = {inner_target:.3g} (inner-loop limit "
        f"{inner_limit:.3g}{delay_note})",
        f"  k = {k:.4g} m/s: Theorem 1 at the design threshold F_d = {design_threshold:g} N on "
        f"{axis}, Delta(F_d) = F_d * n'J K_v^-1 J'n = {design_threshold * mobility:.4g} m/s = "
        f"{THEOREM1_MARGIN:g} * (pi/4) * k",
        f"  rho_inf = {rho_inf:.4g} m: k*pi^2*dt/(4*rho_inf) = {disc_target:.3g} "
        f"(discretisation limit {disc_limit:.3g}{delay_note}); rho0 = "
        f"{RHO0_OVER_RHO_INF:g}*rho_inf = {gains['rho0']:.4g} m",
        f"  k_s = {K_S_PAPER:g} 1/s, l = {L_PAPER:g} 1/s: the paper's",
        f"  quasi-static stiffness on {axis}: {kp[0]:,.0f} N/m nominal, {kp[1]:,.0f} N/m "
        "reaction (also the impedance baselines' K_p)",
    )
    if damping:
        notes += (f"  J+ damped with lambda = {damping:g} m ({model.nv} joints, 3 task axes)",)
    fields = {
        "gains": gains,
        "kv_pattern": tuple(pattern.tolist()),
        "kv": float(kv),
        "impedance_kp": kp,
        "damping": damping,
    }
    return fields, notes


def model_notes(model: mujoco.MjModel) -> tuple[str, ...]:
    """What the model has that the law's model (27)-(28) leaves out, one line each."""
    out = []
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    for attr, what, how in (
        ("dof_damping", "joint damping [N m s/rad]", "simulated in the plant, ignored by the law"),
        ("dof_armature", "armature [kg m^2]", "part of M, so the law includes it"),
        ("dof_frictionloss", "friction loss [N m]", "ignored: constraints are off"),
    ):
        v = np.asarray(getattr(model, attr))
        if np.any(v != 0):
            vals = ", ".join(f"{n}={x:g}" for n, x in zip(names, v, strict=True) if x)
            out.append(f"model has {what}: {vals} ({how})")
    return tuple(out)
