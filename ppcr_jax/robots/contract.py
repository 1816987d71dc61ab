"""The asset contract: what an MJCF must be for the closed loop to simulate it as it is.

One fixed-base serial chain of hinge/slide joints, one torque motor per joint (gear 1 on
that joint, no limits on its control), MuJoCo's semi-implicit Euler integrator, contacts
and constraints disabled (the loop integrates the unconstrained acceleration), no
tendons, no equality constraints. ``check_contract`` raises ``ValueError`` with one line
naming the offending element and what is allowed.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["check_contract"]

_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)


def _name(model, obj, i) -> str:
    return mujoco.mj_id2name(model, obj, i) or f"#{i}"


def check_contract(model: mujoco.MjModel, name: str = "robot") -> None:
    """Refuse a model the closed loop cannot simulate faithfully (``ValueError``)."""
    J = mujoco.mjtObj.mjOBJ_JOINT
    where = f"robot {name!r}"
    if model.njnt == 0:
        raise ValueError(
            f"{where}: the model has no joints; a serial chain of hinge/slide joints is needed"
        )
    for j in range(model.njnt):
        if int(model.jnt_type[j]) not in (_HINGE, _SLIDE):
            kind = mujoco.mjtJoint(int(model.jnt_type[j])).name.removeprefix("mjJNT_").lower()
            raise ValueError(
                f"{where}: joint {_name(model, J, j)!r} is a {kind} joint; only hinge and slide "
                f"joints (a fixed-base serial chain) are allowed"
            )
    # Serial chain: each joint's body is a descendant of the previous joint's body, and no
    # body carries two joints.
    bodies = np.asarray(model.jnt_bodyid)
    if len(set(bodies.tolist())) != len(bodies):
        raise ValueError(
            f"{where}: a body carries more than one joint; one joint per link is allowed"
        )
    for j in range(1, model.njnt):
        b, prev = int(bodies[j]), int(bodies[j - 1])
        anc = b
        while anc not in (prev, 0):
            anc = int(model.body_parentid[anc])
        if anc != prev:
            raise ValueError(
                f"{where}: joint {_name(model, J, j)!r} is not on the chain after "
                f"{_name(model, J, j - 1)!r}; a single serial chain is allowed (no branches)"
            )
    if model.ntendon:
        tn = _name(model, mujoco.mjtObj.mjOBJ_TENDON, 0)
        raise ValueError(f"{where}: tendon {tn!r}: tendons are not allowed (a serial chain only)")
    if model.neq:
        en = _name(model, mujoco.mjtObj.mjOBJ_EQUALITY, 0)
        raise ValueError(
            f"{where}: equality constraint {en!r}: equality constraints are not allowed"
        )
    if model.opt.integrator != mujoco.mjtIntegrator.mjINT_EULER:
        raise ValueError(
            f'{where}: integrator must be Euler (<option integrator="Euler"/>), got '
            f"{mujoco.mjtIntegrator(int(model.opt.integrator)).name}"
        )
    if not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT:
        raise ValueError(
            f'{where}: constraints must be disabled (<flag constraint="disable"/>): the closed '
            "loop integrates the unconstrained acceleration"
        )
    # One motor per joint, in joint order, gear 1, on that joint.
    A = mujoco.mjtObj.mjOBJ_ACTUATOR
    driven = {
        int(model.actuator_trnid[a, 0])
        for a in range(model.nu)
        if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)
    }
    for j in range(model.njnt):
        if j not in driven:
            raise ValueError(
                f"{where}: joint {_name(model, J, j)!r} has no motor and is not locked; add "
                f'<motor joint="{_name(model, J, j)}"/> or lock it (lock=[...], --lock)'
            )
    if model.nu != model.njnt:
        raise ValueError(
            f"{where}: {model.nu} actuator(s) for {model.njnt} joint(s); exactly one motor per "
            "joint is allowed"
        )
    for a in range(model.nu):
        an = _name(model, A, a)
        if int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
            raise ValueError(
                f"{where}: actuator {an!r} does not act on a joint; motors on joints only"
            )
        if int(model.actuator_trnid[a, 0]) != a:
            raise ValueError(
                f"{where}: actuator {an!r} drives joint "
                f"{_name(model, J, int(model.actuator_trnid[a, 0]))!r}; actuator i must drive "
                f"joint i ({_name(model, J, a)!r})"
            )
        if not np.allclose(model.actuator_gear[a], [1, 0, 0, 0, 0, 0]):
            raise ValueError(
                f"{where}: actuator {an!r} has gear {model.actuator_gear[a, 0]:g}; gear 1 is needed"
            )
        if int(model.actuator_gaintype[a]) != 0 or int(model.actuator_biastype[a]) != 0:
            raise ValueError(f"{where}: actuator {an!r} is not a torque motor (<motor .../>)")
        if model.actuator_ctrllimited[a]:
            raise ValueError(
                f"{where}: actuator {an!r} limits its control; torque motors must be unlimited"
            )
    for j in range(model.njnt):
        if model.jnt_actfrclimited[j]:
            raise ValueError(
                f"{where}: joint {_name(model, J, j)!r} limits its actuator force "
                "(actuatorfrcrange); the law's torques must not be clipped"
            )
    if (
        np.any(np.asarray(model.dof_damping) > 0)
        and not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    ):
        raise ValueError(
            f"{where}: joints have damping, so eulerdamp must be disabled "
            '(<flag eulerdamp="disable"/>): the engine integrates damping explicitly, as '
            "MuJoCo does with the flag off"
        )
