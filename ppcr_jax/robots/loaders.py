"""Your own arm: ``from_urdf`` and ``from_mjcf`` build a ``Robot`` from a robot file.

A URDF goes through MuJoCo's own URDF import (``mujoco.MjSpec``): visuals and collision
geometry are stripped (the dynamics need none), fixed joints are kept as welded bodies, the
joints that are not on the chain from the root to the end-effector link (gripper fingers,
…) are locked, as are the joints named in ``lock``; then one torque motor per remaining
joint (unlimited, gear 1), semi-implicit Euler at the control period, contacts,
constraints and Euler damping off, and a site at the end-effector link's origin. An MJCF is
taken as it is, with the same options set; its joints must each have a motor or be
locked. The model is built in memory at full precision (nothing is re-printed to text).
The file's joint limits go into ``Robot.limits`` (``robots.limits``): a URDF's
``<limit effort velocity>`` per kept joint, an MJCF's torque ranges (``actuatorfrcrange``,
actuator ``forcerange`` / ``ctrlrange`` × gear), which are then switched off in the model
(the closed loop never clips the law's torques; a simulated plant applies them).
Gains the file does not have are derived (``derive``). Anything the closed loop cannot
simulate is refused with one line (``ValueError``) naming the element.
"""

from __future__ import annotations

import pathlib
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

from .base import Robot, StiffnessTest, check_q0
from .contract import check_contract
from .derive import DESIGN_THRESHOLD_N, derive, model_notes
from .limits import merge, model_torque_limits

__all__ = ["example_robot_data", "from_mjcf", "from_urdf"]

_ACTUATED = ("revolute", "continuous", "prismatic")
# Where the ``example-robot-data`` wheel puts its robots (no Python module of its own).
_ERD_ROOT = "cmeel.prefix/share/example-robot-data/robots"
ROBOTS_EXTRA = 'pip install -e ".[robots]"'


def example_robot_data(relpath: str) -> pathlib.Path:
    """Path of ``relpath`` inside the installed ``example-robot-data`` package (the
    Pinocchio ecosystem's robot descriptions with identified inertials; shipped in the
    wheel, nothing is downloaded). ``ValueError`` naming the extra if it is absent."""
    import importlib.metadata as md

    try:
        dist = md.distribution("example-robot-data")
    except md.PackageNotFoundError:
        raise ValueError(
            f"this robot comes from the package example-robot-data, which is not installed: "
            f"{ROBOTS_EXTRA}"
        ) from None
    path = pathlib.Path(dist.locate_file(f"{_ERD_ROOT}/{relpath}"))
    if not path.is_file():
        raise ValueError(f"example-robot-data has no {relpath} (looked in {path.parent})")
    return path


def _stiffness_test(axis: str) -> StiffnessTest:
    """The push test of section 4.2 along ``axis``: 5-60 N, 0.5-0.8 s, 1.5 s, mode from
    any axis (a redundant arm's push may leave the funnel through another axis first)."""
    return StiffnessTest(
        forces="5:61:5",
        axis=axis,
        duration=1.5,
        t_on=0.5,
        t_off=0.8,
        steepness=30.0,
        feedforward="full",
        mode_axes="any",
    )


def _read(path, what: str) -> tuple[pathlib.Path, str]:
    path = pathlib.Path(path)
    if not path.is_file():
        raise ValueError(f"{what} file not found: {path}")
    return path, path.read_text()


def _set_options(spec: mujoco.MjSpec, dt: float) -> None:
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.timestep = float(dt)
    spec.option.disableflags |= (
        mujoco.mjtDisableBit.mjDSBL_CONTACT
        | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
        | mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    )


def _one_line(exc: Exception) -> str:
    """MuJoCo's message on one line (its XML errors span several)."""
    return " ".join(str(exc).split()) or type(exc).__name__


def _compile(spec: mujoco.MjSpec, where: str) -> mujoco.MjModel:
    try:
        return spec.compile()
    except Exception as exc:  # MuJoCo's compiler error, one line
        msg = _one_line(exc)
        raise ValueError(f"cannot compile {where}: {msg}") from None


def _q0(model: mujoco.MjModel, q0, q0_deg) -> tuple[np.ndarray, tuple[str, ...]]:
    """The start configuration: given (q0 in rad/m, or q0_deg in deg for hinge joints and m
    for slide joints), else the zero pose with every joint whose range excludes 0 at its
    range's midpoint."""
    if q0 is not None and q0_deg is not None:
        raise ValueError("give q0 [rad] or q0_deg [deg], not both")
    if q0_deg is not None:
        q0 = np.asarray(q0_deg, dtype=float).reshape(-1)
        if q0.size != model.nq:
            raise ValueError(f"q0 needs {model.nq} values (one per joint), got {q0.size}")
        hinge = np.asarray(model.jnt_type) == int(mujoco.mjtJoint.mjJNT_HINGE)
        q0 = np.where(hinge, np.deg2rad(q0), q0)
    if q0 is not None:
        q0 = np.asarray(q0, dtype=float).reshape(-1)
        if q0.size != model.nq:
            raise ValueError(f"q0 needs {model.nq} values (one per joint), got {q0.size}")
        return q0, ()
    q = np.zeros(model.nq)
    moved = []
    for j in range(model.njnt):
        lo, hi = model.jnt_range[j]
        if model.jnt_limited[j] and not lo < 0.0 < hi:
            q[model.jnt_qposadr[j]] = 0.5 * (lo + hi)
            moved.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j))
    notes = ()
    if moved:
        notes = (
            f"q0: zero pose, with {', '.join(moved)} at the middle of its range (0 is outside)",
        )
    return q, notes


def _finish(
    model,
    kind: str,
    path,
    site: str,
    notes,
    *,
    name,
    description,
    q0,
    q0_deg,
    dt,
    design_threshold,
    axis,
    limits=None,
    max_delay=0,
) -> Robot:
    """The ``Robot`` of a loaded file (``kind`` "URDF" | "MJCF"): contract, q0, derived
    defaults, ``limits`` (a ``Robot.limits`` dict or None); name and description default
    to the file's."""
    name = name or path.stem
    description = description or f"{path.name} ({kind}, end-effector {site})"
    source = f"{kind} {path}"
    check_contract(model, name)
    q, q_notes = _q0(model, q0, q0_deg)
    check_q0(model, q, name)
    fields, d_notes = derive(model, site, q, dt, design_threshold, axis, max_delay)
    return Robot(
        name=name,
        description=description,
        mjcf=lambda: model,
        site=site,
        q0=tuple(q.tolist()),
        stiffness=_stiffness_test(axis),
        task=(None, None, 1.0),
        source=source,
        notes=tuple(notes) + q_notes + model_notes(model) + d_notes,
        limits=limits,
        **fields,
    )


def from_urdf(
    path,
    ee: str,
    *,
    name: str | None = None,
    lock=(),
    q0=None,
    q0_deg=None,
    dt: float = 1e-3,
    design_threshold: float = DESIGN_THRESHOLD_N,
    axis: str = "x",
    max_delay: int = 0,
    description: str | None = None,
    limits: dict | None = None,
) -> Robot:
    """A ``Robot`` from a URDF file (see the module docstring).

    Args:
      path: the URDF. ee: the end-effector link (its origin is the task point p_e).
      name: registry name (default: the file's stem). lock: joint names to lock at 0
        besides those off the root → ee chain. q0 [rad] / q0_deg [deg]: start
        configuration of the remaining joints (default: the zero pose, joints whose range
        excludes 0 at mid-range). dt: control period [s]. design_threshold [N], axis: the
        derived gains' design point (``derive``). max_delay: the control delay [periods]
        the derived K_v and ρ∞ must tolerate (``derive``; 0: none). description: one line.
      limits: a ``Robot.limits`` dict whose given fields override the file's
        (``<limit effort>`` → tau_max [N·m], ``<limit velocity>`` → speed_limit [rad/s],
        per kept joint in the model's joint order; a joint without one holds inf).
    Returns: the ``Robot`` (not registered; ``robots.register`` it to use it by name).
    Raises: ``ValueError`` naming the file, link or joint at fault.
    """
    path, text = _read(path, "URDF")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"cannot parse URDF {path}: {exc}") from None
    if root.tag != "robot":
        raise ValueError(f"URDF {path}: the root element must be <robot>, got <{root.tag}>")
    links = {lk.get("name") for lk in root.findall("link")}
    if ee not in links:
        raise ValueError(
            f"URDF {path} has no link named {ee!r} (links: {', '.join(sorted(links))})"
        )
    joints = {j.get("name"): j for j in root.findall("joint")}
    unknown = [n for n in lock if n not in joints]
    if unknown:
        raise ValueError(f"URDF {path}: lock names unknown joint(s) {', '.join(unknown)}")
    parent_of = {j.find("child").get("link"): j for j in joints.values()}
    chain, link = set(), ee
    while link in parent_of:  # walk from the ee up to the root
        j = parent_of[link]
        chain.add(j.get("name"))
        link = j.find("parent").get("link")
    for n in sorted(chain):
        if joints[n].get("type") in ("floating", "planar"):
            raise ValueError(
                f"URDF {path}: joint {n!r} is a {joints[n].get('type')} joint; a fixed-base "
                "serial chain of revolute/continuous/prismatic joints is needed"
            )
    auto = [n for n, j in joints.items() if j.get("type") in _ACTUATED and n not in chain]
    locked = sorted(set(auto) | set(lock))
    for n in locked:
        joints[n].set("type", "fixed")
    for lk in root.findall("link"):
        for tag in ("visual", "collision"):
            for el in lk.findall(tag):
                lk.remove(el)
    for old in root.findall("mujoco"):
        root.remove(old)
    ext = ET.SubElement(root, "mujoco")
    ET.SubElement(
        ext, "compiler", {"discardvisual": "true", "fusestatic": "false", "strippath": "true"}
    )
    try:
        spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    except Exception as exc:
        raise ValueError(f"cannot import URDF {path}: {_one_line(exc)}") from None
    _set_options(spec, dt)
    for jn in [j.name for j in spec.joints]:
        spec.joint(jn).actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act = spec.add_actuator(name=f"motor_{jn}", target=jn)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    spec.body(ee).add_site(name=ee, pos=[0.0, 0.0, 0.0])
    model = _compile(spec, f"URDF {path}")
    notes = (
        (f"locked at 0 (not on the chain to {ee} or asked): {', '.join(locked)}",) if locked else ()
    )
    file_limits = _urdf_limits(model, joints, path)
    return _finish(
        model,
        "URDF",
        path,
        ee,
        notes,
        name=name,
        description=description,
        q0=q0,
        q0_deg=q0_deg,
        dt=dt,
        design_threshold=design_threshold,
        axis=axis,
        max_delay=max_delay,
        limits=merge(file_limits, limits),
    )


def _urdf_limits(model: mujoco.MjModel, joints: dict, path) -> dict | None:
    """The URDF's ``<limit effort velocity>`` of the model's joints, in its joint order
    (MuJoCo's import keeps the URDF's joint names but drops the velocity); a joint
    without a figure (absent or 0) holds inf."""
    vals = {"tau_max": [], "speed_limit": []}
    for j in range(model.njnt):
        jn = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        lim = joints[jn].find("limit") if jn in joints else None
        for field, attr in (("tau_max", "effort"), ("speed_limit", "velocity")):
            text = None if lim is None else lim.get(attr)
            try:
                v = abs(float(text)) if text is not None else 0.0
            except ValueError:
                raise ValueError(
                    f"URDF {path}: joint {jn!r}: <limit {attr}={text!r}> is not a number"
                ) from None
            vals[field].append(v if v > 0 else np.inf)
    given = {f: tuple(v) for f, v in vals.items() if np.any(np.isfinite(v))}
    if not given:
        return None
    what = ", ".join(
        f"<limit {a}>"
        for f, a in (("tau_max", "effort"), ("speed_limit", "velocity"))
        if f in given
    )
    return {**given, "source": f"{', '.join(given)}: URDF {path} ({what})"}


def from_mjcf(
    path,
    site: str,
    *,
    name: str | None = None,
    lock=(),
    q0=None,
    q0_deg=None,
    dt: float = 1e-3,
    design_threshold: float = DESIGN_THRESHOLD_N,
    axis: str = "x",
    max_delay: int = 0,
    description: str | None = None,
    limits: dict | None = None,
) -> Robot:
    """A ``Robot`` from an MJCF file whose joints each have a motor (or are in ``lock``,
    which removes them at 0). Arguments as ``from_urdf``, with ``site`` the end-effector
    site. Integrator, timestep and the contact/constraint/Euler-damping flags are set as
    the closed loop needs them. The file's torque ranges (``robots.limits``'s model
    sources) become ``Robot.limits``'s tau_max and are switched off in the model; the
    ``limits`` argument overrides them field by field. Raises ``ValueError`` naming the
    element at fault."""
    path, _ = _read(path, "MJCF")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:
        raise ValueError(f"cannot load MJCF {path}: {_one_line(exc)}") from None
    names = [j.name for j in spec.joints]
    unknown = [n for n in lock if n not in names]
    if unknown:
        raise ValueError(f"MJCF {path}: lock names unknown joint(s) {', '.join(unknown)}")
    for n in lock:
        for a in list(spec.actuators):
            if a.target == n:
                spec.delete(a)
        spec.delete(spec.joint(n))
    if site not in [s.name for s in spec.sites]:
        have = ", ".join(s.name for s in spec.sites) or "none"
        raise ValueError(f"MJCF {path} has no site named {site!r} (sites: {have})")
    _set_options(spec, dt)
    model = _compile(spec, f"MJCF {path}")
    notes = (f"locked (removed at 0): {', '.join(lock)}",) if lock else ()
    tau, fields = model_torque_limits(model)
    file_limits = (
        None
        if tau is None
        else {
            "tau_max": tuple(tau.tolist()),
            "source": f"tau_max: MJCF {path} ({fields})",
        }
    )
    if (
        np.any(model.jnt_actfrclimited)
        or np.any(model.actuator_forcelimited)
        or np.any(model.actuator_ctrllimited)
    ):
        off = mujoco.mjtLimited.mjLIMITED_FALSE
        for j in spec.joints:
            j.actfrclimited = off
        for a in spec.actuators:
            a.ctrllimited = off
            a.forcelimited = off
        model = _compile(spec, f"MJCF {path}")
        notes += (
            f"torque limits of the file ({fields or 'zero ranges'}) switched off in the model "
            "(the closed loop does not clip the law's torques); robots.limits keeps them",
        )
    return _finish(
        model,
        "MJCF",
        path,
        site,
        notes,
        name=name,
        description=description,
        q0=q0,
        q0_deg=q0_deg,
        dt=dt,
        design_threshold=design_threshold,
        axis=axis,
        max_delay=max_delay,
        limits=merge(file_limits, limits),
    )
