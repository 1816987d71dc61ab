"""``collision``: the arm's path runs into an ISO/TS 15066 Annex A body region.

Geometry (any robot). The contact point is where the robot's q0 puts its end-effector,
p_c = p_e(q0); the arm moves along d = −(its stiffness-test axis, or ``axis``), so the body pushes
back along that axis, the axis the force threshold and the reaction stiffness are tuned
on. The task path is a straight quintic from p_c − depth·d to p_c + depth·d: the body's
surface (a plane through p_c, normal −d) sits at the path's middle, where its speed peaks,
and the path asks for ``depth`` [m] of penetration past it. ``speed`` V [m/s] scales the
path in time, so that its peak speed is V: duration T = 3.75·depth/V (a quintic of length
L peaks at 1.875·L/T), first contact at ≈ T/2. The arm starts at rest on the path's start
(q from host IK), so e(0) = 0.

The body (Annex A's model, ``core.iso15066``): a spring K [N/m] in front of
  "clamped"  a rigid surface: the body cannot move (quasi-static contact, the worst case:
             the whole of the arm's momentum and the controller's push go into the
             spring). The person walks away ``HOLD_S`` after the first contact at
             ``RETREAT_SPEED``, so the return to nominal mode can be seen.
  "free"     an effective mass m_H that the arm pushes away (transient contact; Annex A's
             energy formula is this case: μ = (1/m_H + 1/m_R)⁻¹).

With the pose task (``Params.rot`` set, ``Config.task = "pose"``) the hand holds the
orientation it starts the path with: R_d = R_e(q_start), and a posture term (``Params.posture``)
pulls toward q_n = q_start, so e(0) = 0 on all six axes; the reaction mode is then any of
the six axes out of its funnel.

Measured per rollout (``analysis.safety.contact_metrics``): the peak force in the first
``TRANSIENT_S`` of contact (ISO's transient phase), the largest force after it
(quasi-static), and the time from the end of contact to the last reaction-mode sample.

    from ppcr_jax.scenarios import collision
    p = collision.collision_params("panda", "hand", speed=0.2)          # Params
    n = collision.n_steps(0.2, dt=1e-3)                                  # its horizon
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..core import iso15066
from ..core.types import AXES, replace
from ..robots import get as get_robot
from ..robots import ik, pose_defaults
from .base import Scenario

CONTACTS = ("clamped", "free")
DEFAULT_REGION = "hand"
DEFAULT_SPEED = 0.2  # [m/s]
DEFAULT_CONTACT = "clamped"
# The path runs this far before the surface and this far into the body [m]: 5 cm of
# commanded penetration is what a programmed path that did not expect a person asks for
# over a hand's width; the quasi-static force scales with it (the reaction stiffness
# times the depth), the transient peak does not.
DEPTH_M = 0.05
TRANSIENT_S = 0.5  # ISO/TS 15066: the transient phase is the first 0.5 s of contact
HOLD_S = 1.0  # the clamped body is released (walks away) this long after first contact [s]
RETREAT_SPEED = 0.5  # [m/s], faster than any return of the arm to its path end
AFTER_RELEASE_S = 1.0  # simulated after the release, for the return to nominal mode [s]
QUINTIC_PEAK = 1.875  # max_s d/ds(10s³ − 15s⁴ + 6s⁵)
# IK of the path's ends must land on them to this [m] (else the robot cannot run the path).
IK_TOL_M = 1e-6


@dataclasses.dataclass(frozen=True)
class Geometry:
    """Where the collision happens (host data, m and rad).

    p_contact (3,): the surface point p_c; direction (3,): unit d of the motion; p_start,
    p_end (3,): the path's ends; q_start (nq,): the arm's configuration at p_start;
    q_contact (nq,): at p_c (IK from q_start: the configuration at first contact).
    """

    p_contact: np.ndarray
    direction: np.ndarray
    p_start: np.ndarray
    p_end: np.ndarray
    q_start: np.ndarray
    q_contact: np.ndarray


def path_duration(speed: float, depth: float = DEPTH_M) -> float:
    """T = 3.75·depth/V [s]: the quintic over 2·depth whose peak speed is V [m/s]."""
    return QUINTIC_PEAK * 2.0 * depth / speed


def horizon(speed: float, contact: str = DEFAULT_CONTACT, depth: float = DEPTH_M) -> float:
    """Simulated time [s]: first contact (≈ T/2), the hold and ``AFTER_RELEASE_S``."""
    t_c = 0.5 * path_duration(speed, depth)
    tail = HOLD_S + AFTER_RELEASE_S if contact == "clamped" else TRANSIENT_S + AFTER_RELEASE_S
    return t_c + tail


def n_steps(speeds, dt: float, contact: str = DEFAULT_CONTACT, depth: float = DEPTH_M) -> int:
    """Control periods that cover the slowest of ``speeds`` [m/s] at period ``dt`` [s]."""
    v = float(np.min(np.atleast_1d(np.asarray(speeds, dtype=float))))
    return int(math.ceil(horizon(v, contact, depth) / dt))


def check_speed(speed) -> np.ndarray:
    """``speed`` as a float array; ``ValueError`` naming --speed unless every V is > 0."""
    v = np.atleast_1d(np.asarray(speed, dtype=float))
    if v.size == 0 or not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ValueError(f"--speed must be a finite speed > 0 m/s, got {speed}")
    return v


def check_contact(contact: str) -> str:
    if contact not in CONTACTS:
        raise ValueError(f"--contact must be one of {', '.join(CONTACTS)}, got {contact!r}")
    return contact


_GEOMETRY: dict = {}  # (id(robot), depth) → (robot, Geometry); the robot kept so ids stay


def _geometry(robot, depth: float, axis: str) -> Geometry:
    model = robot.load()
    q0 = np.asarray(robot.q0, dtype=float)
    pc = robot.hold_point(q0)
    d = -np.asarray(AXES[axis], dtype=float)
    ps, pe = pc - depth * d, pc + depth * d
    start = ik.ik_position(model, robot.site, ps, q0)
    contact = ik.ik_position(model, robot.site, pc, start.q)
    end = ik.ik_position(model, robot.site, pe, contact.q)
    for name, res in (("start", start), ("contact", contact), ("end", end)):
        if not res.pos_err < IK_TOL_M:
            raise ValueError(
                f"scenario 'collision': robot {robot.name!r} cannot reach the path's {name} "
                f"({depth:g} m along {'-+'[int(d.sum() > 0)]}{axis} from "
                f"p_e(q0)): IK error {res.pos_err:.3g} m"
            )
    return Geometry(pc, d, ps, pe, start.q, contact.q)


def geometry(robot, depth: float = DEPTH_M, axis: str | None = None) -> Geometry:
    """The collision's ``Geometry`` on ``robot`` (name or ``Robot``), moving along
    −``axis`` (default: the robot's stiffness axis); host IK, cached."""
    rb = get_robot(robot)
    axis = rb.stiffness.axis if axis is None else axis
    if axis not in AXES:
        raise ValueError(f"--axis must be one of x, y, z, got {axis!r}")
    key = (id(rb), float(depth), axis)
    hit = _GEOMETRY.get(key)
    if hit is None or hit[0] is not rb:
        hit = _GEOMETRY[key] = (rb, _geometry(rb, float(depth), axis))
    return hit[1]


def collision_params(
    robot,
    region: str = DEFAULT_REGION,
    speed: float = DEFAULT_SPEED,
    contact: str = DEFAULT_CONTACT,
    dtype=None,
    *,
    depth: float = DEPTH_M,
    base=None,
    axis: str | None = None,
    hold: float = HOLD_S,
):
    """``Params`` of one collision (unbatched).

    Args:
      robot: name or ``Robot``.
      region: an ``iso15066.REGIONS`` key (its K and m_H are the body's).
      speed: peak path speed V [m/s] (> 0), reached at the surface.
      contact: "clamped" or "free" (see the module docstring).
      dtype: float dtype of the leaves.
      depth: commanded penetration past the surface = distance of approach [m].
      base: ``Params`` whose gains, K_v, impedance... to keep (default: the robot's); its
        ``rot`` (pose task) gets R_d = R_e(q_start) and its ``posture`` q_n = q_start.
      axis: the body pushes back along +axis, the arm moves along −axis (default: the
        robot's stiffness axis).
      hold: a clamped body is released this long after the first contact [s].
    Raises:
      ValueError: unknown region/contact, speed ≤ 0, a path the robot cannot reach.
    """
    rb = get_robot(robot)
    reg = iso15066.region(region)
    (v,) = check_speed(speed)
    check_contact(contact)
    if not depth > 0:
        raise ValueError(f"depth must be > 0 m, got {depth}")
    g = geometry(rb, depth, axis)
    p = rb.params(dtype) if base is None else base
    clamped = contact == "clamped"
    start = {}
    if p.rot is not None:  # the pose task: hold the hand's orientation at the path start
        start["rot.rd"] = pose_defaults.site_rotation(rb, g.q_start)
    if p.posture is not None:
        start["posture.q_n"] = g.q_start
    return replace(
        p,
        **start,
        **{
            "q0": g.q_start,
            "task.p0": g.p_start,
            "task.pf": g.p_end,
            "task.duration": path_duration(float(v), depth),
            "impact.amplitude": 0.0,
            "wall.stiffness": reg.K,
            "wall.point": g.p_contact,
            "wall.normal": -g.direction,
            "wall.t_on": 0.0,
            "wall.t_off": np.inf,
            "wall.mass": 0.0 if clamped else reg.m_H,
            "wall.retreat_delay": hold if clamped else np.inf,
            "wall.retreat_speed": RETREAT_SPEED if clamped else 0.0,
        },
    )


def _build(robot, dtype, t_on=None, t_off=None):
    return collision_params(robot, dtype=dtype)


SCENARIO = Scenario(
    name="collision",
    description=f"path into an ISO/TS 15066 body region ({DEFAULT_REGION}, clamped, "
    f"{DEFAULT_SPEED:g} m/s; ppcr tune --region/--speed)",
    build=_build,
    duration=lambda robot: horizon(DEFAULT_SPEED),
    force=False,
    mode_axes=lambda robot: "any",
    # the clamped body is released HOLD_S after first contact (≈ T/2)
    end=lambda params, summary=None: 0.5 * float(np.max(np.asarray(params.task.duration))) + HOLD_S,
)
