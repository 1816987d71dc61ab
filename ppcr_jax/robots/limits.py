"""A robot's joint limits: torque [N·m], torque rate [N·m/s], joint speed [rad/s].

The closed loop never clips the law's torques (the asset contract refuses limited
motors); these figures are for a simulated real plant, which saturates and rate-limits
the command and flags rollouts whose joint speeds exceed the limits. ``limits(robot)``
takes each quantity from, in this order:

1. ``Robot.limits`` (explicit; ``from_urdf`` puts the URDF's ``<limit effort velocity>``
   there, ``from_mjcf`` the MJCF's torque ranges, a robot module its datasheet figures);
2. the MuJoCo model (torque only), per joint the tightest of ``jnt_actfrcrange``
   (MJCF ``actuatorfrcrange``; MuJoCo's URDF import stores ``<limit effort>`` there even
   with the limit off), the joint's actuator ``forcerange`` (when ``forcelimited``) and
   its ``ctrlrange`` times the gear (when ``ctrllimited``), each as the symmetric bound
   max(|lo|, |hi|); a zero range is no figure;
3. otherwise unknown (``None``).

Slide joints take N, N/s and m/s in place of N·m, N·m/s and rad/s.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

__all__ = ["FIELDS", "JointLimits", "label", "limits", "merge", "model_torque_limits", "validate"]

FIELDS = ("tau_max", "tau_rate", "speed_limit")


class JointLimits(NamedTuple):
    """One robot's joint limits, each (nv,) float in joint order, or ``None`` when no
    joint has a figure; a joint without one (when others have) holds ``inf``.

    Attributes:
      tau_max: torque limit |τ_j| ≤ tau_max_j [N·m].
      tau_rate: torque-rate limit |dτ_j/dt| ≤ tau_rate_j [N·m/s].
      speed_limit: joint speed limit |q̇_j| ≤ speed_limit_j [rad/s].
      source: where each came from, "FIELD[, FIELD]: where; ..." (one line).
    """

    tau_max: np.ndarray | None
    tau_rate: np.ndarray | None
    speed_limit: np.ndarray | None
    source: str


def _vector(values, n: int, what: str) -> np.ndarray:
    v = np.asarray(values, dtype=float).reshape(-1)
    if v.size != n:
        raise ValueError(f"{what} has {v.size} entries; one per joint ({n}) is needed")
    if np.any(np.isnan(v)) or not np.all(v > 0):
        raise ValueError(f"{what} must be > 0 per joint (inf: no figure), got {v.tolist()}")
    return v


def validate(lim: dict | None, n: int, name: str = "robot") -> None:
    """Refuse a malformed ``Robot.limits`` (``ValueError`` naming the key): keys among
    ``FIELDS`` and ``source``; each present field None or n values > 0 (inf allowed);
    a non-empty ``source`` string when any field is given."""
    if lim is None:
        return
    where = f"robot {name!r}: limits"
    if not isinstance(lim, dict):
        raise ValueError(f"{where} must be a dict or None, got {type(lim).__name__}")
    unknown = set(lim) - set(FIELDS) - {"source"}
    if unknown:
        raise ValueError(f"{where} has unknown key(s) {sorted(unknown)}; allowed: {FIELDS}, source")
    given = [f for f in FIELDS if lim.get(f) is not None]
    for f in given:
        _vector(lim[f], n, f"{where}[{f!r}]")
    src = lim.get("source")
    if given and not (isinstance(src, str) and src.strip()):
        raise ValueError(f"{where} gives {', '.join(given)} but no 'source' string")


def label(fields, source: str) -> str:
    """``source`` as "FIELD[, FIELD]: source", unless it names each of ``fields`` already
    (a source written as "tau_max: ...; speed_limit: ..." is kept as it is)."""
    if all(f in source for f in fields):
        return source
    return f"{', '.join(fields)}: {source}"


def merge(*layers) -> dict | None:
    """One ``Robot.limits`` dict from ``layers`` (dicts as ``Robot.limits``, or None), later
    ones overriding earlier ones field by field; the source names where each field that
    remains came from. None when no field is given."""
    out, parts = {}, []
    owner = {}
    for i, lay in enumerate(layers):
        for f in FIELDS:
            if lay and lay.get(f) is not None:
                out[f] = tuple(float(x) for x in np.asarray(lay[f], dtype=float).reshape(-1))
                owner[f] = i
    if not out:
        return None
    for i, lay in enumerate(layers):
        mine = [f for f in FIELDS if owner.get(f) == i]
        if mine:
            parts.append(label(mine, lay.get("source") or "unknown"))
    return {**{f: out.get(f) for f in FIELDS}, "source": "; ".join(parts)}


def _sym(rng) -> float:
    lo, hi = (float(x) for x in rng)
    return max(abs(lo), abs(hi))


def model_torque_limits(model: mujoco.MjModel) -> tuple[np.ndarray | None, str]:
    """The model's torque limit per joint [N·m] (see the module docstring, item 2) and
    which fields gave it; (None, "") when no joint has a figure."""
    tau = np.full(model.njnt, np.inf)
    used = []

    def take(j, bound, field):
        if bound > 0:
            tau[j] = min(tau[j], bound)
            if field not in used:
                used.append(field)

    for j in range(model.njnt):
        take(j, _sym(model.jnt_actfrcrange[j]), "jnt_actfrcrange")
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
            continue
        j = int(model.actuator_trnid[a, 0])
        if model.actuator_forcelimited[a]:
            take(j, _sym(model.actuator_forcerange[a]), "actuator_forcerange")
        if model.actuator_ctrllimited[a]:
            gear = abs(float(model.actuator_gear[a, 0]))
            take(j, gear * _sym(model.actuator_ctrlrange[a]), "actuator_ctrlrange×gear")
    if not np.any(np.isfinite(tau)):
        return None, ""
    # nv = njnt for the hinge/slide chains the contract allows; dof j is joint j.
    return tau, ", ".join(used)


def limits(robot) -> JointLimits:
    """The joint limits of ``robot`` (a ``Robot``): ``Robot.limits`` first, then the
    MuJoCo model's torque ranges, else ``None`` (see the module docstring)."""
    model = robot.load()
    n = model.nv
    lim = robot.limits or {}
    validate(robot.limits, n, robot.name)
    out, parts = {}, []
    explicit = [f for f in FIELDS if lim.get(f) is not None]
    for f in explicit:
        out[f] = _vector(lim[f], n, f)
    if explicit:
        parts.append(label(explicit, lim["source"]))
    if "tau_max" not in out:
        tau, fields = model_torque_limits(model)
        if tau is not None:
            out["tau_max"] = tau
            parts.append(f"tau_max: the MuJoCo model ({fields})")
    unknown = [f for f in FIELDS if f not in out]
    if unknown:
        parts.append(f"{', '.join(unknown)}: unknown")
    return JointLimits(**{f: out.get(f) for f in FIELDS}, source="; ".join(parts))
