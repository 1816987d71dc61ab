"""Position inverse kinematics of a MuJoCo site (numpy + MuJoCo C only; no JAX).

Used to find a consistent configuration for a task point given in a paper together with
a joint configuration that does not reach it (see ``tests/test_lwr4plus_model.py``).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

__all__ = ["IKResult", "ik_position", "site_position"]


@dataclasses.dataclass(frozen=True)
class IKResult:
    """Outcome of ``ik_position``.

    Attributes:
      q: configuration found [rad], shape (nq,).
      pos_err: ||p_site(q) - p_target|| [m] at ``q``.
      null_residual: ||N (q_rest - q)|| [rad], the part of the pull towards ``q_rest`` that
        is still feasible at first order (0 at a constrained minimum of ||q - q_rest||).
      iterations: number of iterations run.
      converged: both residuals are below their tolerances.
    """

    q: np.ndarray
    pos_err: float
    null_residual: float
    iterations: int
    converged: bool


def _site_id(model: mujoco.MjModel, site: str) -> int:
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        raise ValueError(f"model has no site named {site!r}")
    return sid


def site_position(model: mujoco.MjModel, site: str, q: np.ndarray) -> np.ndarray:
    """World position [m] of ``site`` at configuration ``q`` (``mj_kinematics``), shape (3,)."""
    data = mujoco.MjData(model)
    data.qpos[:] = np.asarray(q, dtype=float)
    mujoco.mj_kinematics(model, data)
    return data.site_xpos[_site_id(model, site)].copy()


def ik_position(
    model: mujoco.MjModel,
    site: str,
    p_target: np.ndarray,
    q_init: np.ndarray,
    q_rest: np.ndarray | None = None,
    *,
    pos_tol: float = 1e-11,
    null_tol: float = 1e-9,
    max_iter: int = 500,
    damping: float = 1e-3,
    max_step: float = 0.2,
) -> IKResult:
    """Place ``site`` at ``p_target`` with the configuration closest to ``q_rest``.

    Solves min ||q - q_rest|| subject to p_site(q) = p_target (position only, so a 7-DOF
    arm keeps 4 redundant directions) by iterating the solution of the linearised problem

        dq = J# e + (I - J# J) (q_rest - q),    e = p_target - p_site(q),

    with J the 3 x nv site position Jacobian (MuJoCo C ``mj_jacSite``) and J# its damped
    pseudo-inverse J^T (J J^T + lambda^2 I)^-1. The damping ``lambda`` shrinks with the
    error (lambda = damping * min(1, ||e||)) so that the last steps are undamped
    Gauss-Newton steps and the position converges to machine precision. Steps are
    limited to ``max_step`` [rad] (infinity norm) and ``q`` is clipped to ``jnt_range``
    of limited joints; check ``converged`` (a solution pinned on a limit does not
    reach ``null_tol``).

    Args:
      model: MuJoCo model with hinge/slide joints only (nq == nv).
      site: name of the site to place.
      p_target: desired world position [m], shape (3,).
      q_init: starting configuration [rad], shape (nq,).
      q_rest: configuration to stay close to [rad], shape (nq,); default ``q_init``.
      pos_tol: tolerance on ||e|| [m].
      null_tol: tolerance on the null-space residual ||(I - J# J)(q_rest - q)|| [rad].
      max_iter: iteration cap.
      damping: damping factor lambda at ||e|| >= 1 m [m].
      max_step: largest joint step per iteration [rad].
    """
    if model.nq != model.nv:
        raise ValueError("ik_position needs a model with nq == nv (no free/ball joints)")
    sid = _site_id(model, site)
    p_target = np.asarray(p_target, dtype=float).reshape(3)
    q = np.asarray(q_init, dtype=float).reshape(model.nq).copy()
    q_rest = q.copy() if q_rest is None else np.asarray(q_rest, dtype=float).reshape(model.nq)
    limited = model.jnt_limited.astype(bool)
    lo = np.where(limited, model.jnt_range[:, 0], -np.inf)
    hi = np.where(limited, model.jnt_range[:, 1], np.inf)
    data = mujoco.MjData(model)
    jacp = np.zeros((3, model.nv))
    eye = np.eye(model.nv)

    def residuals(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)  # cdof, needed by mj_jac
        mujoco.mj_jacSite(model, data, jacp, None, sid)
        e = p_target - data.site_xpos[sid]
        return e, jacp.copy()

    iterations = 0
    while iterations < max_iter:
        iterations += 1
        e, jac = residuals(q)
        err = float(np.linalg.norm(e))
        lam = damping * min(1.0, err)
        jpinv = jac.T @ np.linalg.inv(jac @ jac.T + lam**2 * np.eye(3))
        null = (eye - jpinv @ jac) @ (q_rest - q)
        if err < pos_tol and float(np.linalg.norm(null)) < null_tol:
            break
        dq = jpinv @ e + null
        scale = max(1.0, float(np.max(np.abs(dq))) / max_step)
        q = np.clip(q + dq / scale, lo, hi)
    e, jac = residuals(q)
    err = float(np.linalg.norm(e))
    null_res = float(np.linalg.norm((eye - np.linalg.pinv(jac) @ jac) @ (q_rest - q)))
    return IKResult(
        q=q,
        pos_err=err,
        null_residual=null_res,
        iterations=iterations,
        converged=err < pos_tol and null_res < null_tol,
    )
