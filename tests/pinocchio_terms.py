"""Pinocchio's model terms at given states — the independent oracle the MJX engine's
``dynamics_terms`` is compared with (CRBA, Christoffel Coriolis matrix, RNEA gravity,
frame Jacobian and its time variation, all in float64)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin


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
