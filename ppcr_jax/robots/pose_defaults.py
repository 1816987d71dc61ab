"""The pose task's defaults for any robot: the rotation axes' gains and the hand's R_d.

A robot's rotation gains are derived here, not stored on ``Robot``, because the one that
matters most, k_rot, depends on the control period dt, which a robot does not carry (the
command gives it): theorem1's discretisation limit r = k·π²·dt/(4ρ∞) ≤
``theorem1.DISCRETISATION_LIMIT`` = 1 holds for the rotation funnels as for the position
ones (stage 1: k = 1 rad/s with ρ∞ = 2 mrad at 1 kHz, r = 1.23, rings on the Panda).

``rot_gains(robot, dt)``, in the per-axis units of ``law.Gains`` [rad]:
  ρ0 = 20 mrad (1.15°: a tool that must stay level), ρ∞ = 2 mrad (0.11°) — the issue's
  feasibility values; l = the robot's position l [1/s] (both groups' funnels close
  together); k_s = 6 /s (the issue's: the rotation's compliant return is fast, it is the
  posture of the tool, not the yield to a push); k [rad/s] = the largest multiple of
  0.05 rad/s with r ≤ 0.99 of the limit, at most 1 rad/s (the issue's value): 0.80 rad/s
  at dt = 1 ms.
``site_rotation(robot, q)``: R_e(q) (3, 3) of the robot's site by MuJoCo C
  (``mj_kinematics``; the site frame, its own quat offset included) — R_d = R_e(q0) holds
  the start orientation, so e_o(0) = 0.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from ..core import theorem1
from .base import Robot
from .base import get as get_robot

__all__ = [
    "KS_ROT",
    "K_ROT_MAX",
    "K_ROT_STEP",
    "RHO0_ROT",
    "RHO_INF_ROT",
    "rot_gains",
    "site_rotation",
]

RHO0_ROT = 0.02  # [rad]
RHO_INF_ROT = 0.002  # [rad]
KS_ROT = 6.0  # [1/s]
K_ROT_MAX = 1.0  # [rad/s]
K_ROT_STEP = 0.05  # [rad/s]: k_rot is rounded down to a multiple of it
_MARGIN = 0.99  # of theorem1.DISCRETISATION_LIMIT


def rot_gains(robot: Robot | str, dt: float) -> dict:
    """The robot's default rotation gains at control period ``dt`` [s]: {"k" [rad/s],
    "k_s" [1/s], "rho0" [rad], "rho_inf" [rad], "l" [1/s]} (``law.Gains`` fields; the
    derivation is in the module docstring)."""
    rb = get_robot(robot)
    if not dt > 0:
        raise ValueError(f"dt must be > 0 s, got {dt}")
    r_per_k = float(theorem1.discretisation_ratio(1.0, RHO_INF_ROT, dt))  # r at k = 1 rad/s
    k_lim = _MARGIN * theorem1.DISCRETISATION_LIMIT / r_per_k
    k = round(min(K_ROT_MAX, math.floor(round(k_lim / K_ROT_STEP, 9)) * K_ROT_STEP), 6)
    if k <= 0:  # a very slow loop (k_lim < 0.05 rad/s): the limit itself, with the margin
        k = k_lim
    return {
        "k": k,
        "k_s": KS_ROT,
        "rho0": RHO0_ROT,
        "rho_inf": RHO_INF_ROT,
        "l": float(rb.gains["l"]),
    }


def site_rotation(robot: Robot | str, q=None) -> np.ndarray:
    """R_e(q) (3, 3) of the robot's site by MuJoCo C (q defaults to the robot's q0)."""
    rb = get_robot(robot)
    model = rb.load()
    data = mujoco.MjData(model)
    data.qpos[:] = np.asarray(rb.q0 if q is None else q, dtype=float)
    mujoco.mj_kinematics(model, data)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    return data.site_xmat[sid].reshape(3, 3).copy()
