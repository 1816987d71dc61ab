"""The hand's rotation over a rollout: how far a touch leaves the tool rotated.

``rotation_angles(obs_e=...)`` for a pose-task rollout reads θ(t) = |e_o(t)| = |e[:, 3:]|
(e_o = log(R_e R_dᵀ)∨, the controller's own rotation error) [rad]; ``rotation_angles(
model=, site=, q=, rd=)`` for any rollout (a position-task run records no rotation in e)
computes R_e(q(t)) on the host by MuJoCo C (``mj_kinematics``, the site frame) and
θ(t) = |log(R_e R_dᵀ)∨| = atan2(|(R − Rᵀ)∨|/2, (tr R − 1)/2) (accurate at small and large
angles alike; θ < π). ``rotation_summary`` reduces θ(t) to the numbers ``ppcr stiffness``
prints: the largest angle, the angle at a given instant (1 s after the pulse) and at the
end [deg].
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["angle_of", "rotation_angles", "rotation_summary"]


def angle_of(R_err) -> np.ndarray:
    """θ = |log(R)∨| [rad] of rotation matrices ``R_err`` (..., 3, 3)."""
    R = np.asarray(R_err, dtype=float)
    vee = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    tr = np.trace(R, axis1=-2, axis2=-1)
    return np.arctan2(0.5 * np.linalg.norm(vee, axis=-1), 0.5 * (tr - 1.0))


def rotation_angles(*, obs_e=None, model=None, site=None, q=None, rd=None) -> np.ndarray:
    """The hand's rotation angle θ(t) [rad], shape (..., T).

    Either ``obs_e`` (..., T, 6): a pose-task rollout's e (θ = |e[..., 3:]|); or ``model``
    (``mujoco.MjModel``), ``site`` (name), ``q`` (..., T, nq) [rad] and ``rd`` (3, 3):
    θ = |log(R_e(q) R_dᵀ)∨| by MuJoCo C kinematics on the host."""
    if obs_e is not None:
        e = np.asarray(obs_e, dtype=float)
        if e.shape[-1] != 6:
            raise ValueError(f"obs_e must have 6 task axes (a pose-task rollout), got {e.shape}")
        return np.linalg.norm(e[..., 3:], axis=-1)
    if model is None or site is None or q is None or rd is None:
        raise ValueError("give obs_e, or model, site, q and rd")
    q = np.asarray(q, dtype=float)
    flat = q.reshape(-1, q.shape[-1])
    data = mujoco.MjData(model)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        raise ValueError(f"the model has no site named {site!r}")
    R = np.empty((flat.shape[0], 3, 3))
    for i, qi in enumerate(flat):
        data.qpos[:] = qi
        mujoco.mj_kinematics(model, data)
        R[i] = data.site_xmat[sid].reshape(3, 3)
    theta = angle_of(R @ np.asarray(rd, dtype=float).T)
    return theta.reshape(q.shape[:-1])


def rotation_summary(theta, t, t_after: float) -> dict:
    """{"max_deg", "after_deg", "end_deg", "t_after_s"} of θ(t) (..., T) [rad] at times
    ``t`` (T,) [s]: the largest angle, the angle at the first sample at or after
    ``t_after`` [s] (the last sample if the run ends before) and at the end, in degrees
    (floats for one rollout, lists for a batch)."""
    theta = np.asarray(theta, dtype=float)
    t = np.asarray(t, dtype=float)
    idx = int(np.searchsorted(t, t_after - 1e-9))
    idx = min(idx, t.size - 1)
    deg = np.degrees(theta)

    def out(x):
        return float(x) if np.ndim(x) == 0 else np.asarray(x).tolist()

    return {
        "max_deg": out(deg.max(axis=-1)),
        "after_deg": out(deg[..., idx]),
        "end_deg": out(deg[..., -1]),
        "t_after_s": float(t[idx]),
    }
