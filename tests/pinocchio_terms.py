"""Pinocchio's model terms at given states — the independent oracle the MJX engine's
``dynamics_terms`` is compared with (CRBA, Christoffel Coriolis matrix, RNEA gravity,
frame Jacobian and its time variation, all in float64)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ppcr_jax import robots

# The built-in URDF robots: (file in example-robot-data, joints locked at 0) — the same
# files the package loads through MuJoCo's URDF import.
URDF_ROBOTS = {
    "panda": ("panda_description/urdf/panda.urdf", ("panda_finger_joint1", "panda_finger_joint2")),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", ()),
}


def pinocchio_model(name: str):
    """Pinocchio's model of the built-in robot ``name``, from the same URDF (fingers
    reduced at 0) or MJCF the package loads; its end-effector frame is the robot's site."""
    if name not in URDF_ROBOTS:
        return pin.buildModelFromMJCF(str(robots.get(name).mjcf))
    rel, locked = URDF_ROBOTS[name]
    full = pin.buildModelFromUrdf(str(robots.example_robot_data(rel)))
    if not locked:
        return full
    ids = [full.getJointId(j) for j in locked]
    return pin.buildReducedModel(full, ids, pin.neutral(full))


def pinocchio_terms(pm, frame: str, q, qd, v) -> dict:
    """{p, J, M, c_qr, G, jdot_v} stacked over the states (q, q̇, v), each (n, ·), at the
    frame ``frame`` (J, J̇ in LOCAL_WORLD_ALIGNED, translational rows)."""
    pd = pm.createData()
    fid = pm.getFrameId(frame)
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    out = {k: [] for k in ("p", "J", "M", "c_qr", "G", "jdot_v")}
    for qi, qdi, vi in zip(q, qd, v, strict=True):
        Mp = pin.crba(pm, pd, qi)
        out["M"].append(np.triu(Mp) + np.triu(Mp, 1).T)  # Pinocchio fills the upper triangle
        out["c_qr"].append(pin.computeCoriolisMatrix(pm, pd, qi, qdi) @ vi)
        out["G"].append(pin.computeGeneralizedGravity(pm, pd, qi).copy())
        pin.forwardKinematics(pm, pd, qi, qdi)
        pin.computeJointJacobians(pm, pd, qi)
        pin.computeJointJacobiansTimeVariation(pm, pd, qi, qdi)
        pin.updateFramePlacements(pm, pd)
        out["p"].append(pd.oMf[fid].translation.copy())
        out["J"].append(pin.getFrameJacobian(pm, pd, fid, lwa)[:3].copy())
        out["jdot_v"].append(pin.getFrameJacobianTimeVariation(pm, pd, fid, lwa)[:3] @ vi)
    return {k: np.stack(x) for k, x in out.items()}
