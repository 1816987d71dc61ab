"""``Robot``: everything the package knows about one arm, and the registry of robots.

A robot module builds one ``Robot`` and the package registers it (``register``); a user's
own robot is registered the same way from their script or test, and every command then
accepts its name. Nothing about a robot lives outside its ``Robot`` value.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import pathlib
from collections.abc import Callable

import mujoco
import numpy as np

from ..core import law
from ..core.registry import Registry
from ..core.types import AXES, MODE_AXES, Impact, Impedance, Params, Task, Wall

__all__ = [
    "Robot",
    "StiffnessTest",
    "check_q0",
    "get",
    "load_xml",
    "names",
    "register",
    "register_factory",
    "unregister",
]


@dataclasses.dataclass(frozen=True)
class StiffnessTest:
    """Defaults of a robot's stiffness test (``ppcr stiffness``, the ``pulse`` scenario).

    Attributes:
      forces: pulse amplitudes, ``start:stop:step`` (stop exclusive) or a comma list [N].
      axis: "x" | "y" | "z", the pulse's direction.
      duration: simulated time [s] (> t_off).
      t_on, t_off: the pulse's rise and fall instants [s]; steepness [1/s] of its tanh edges.
      feedforward: "full" (law (28)) or "gravity" (u = −K_v s_q + G).
      mode_axes: "axis" (reaction when |ξ| on the force axis reaches 1) or "any" (any |ξ_i|).
      amplitude: the default pulse amplitude of ``Robot.params`` [N].
    """

    forces: str
    axis: str
    duration: float
    t_on: float
    t_off: float
    steepness: float
    feedforward: str = "full"
    mode_axes: str = "axis"
    amplitude: float = 10.0


@dataclasses.dataclass(frozen=True)
class Robot:
    """One arm: its asset and every default the package uses for it.

    Attributes:
      name: registry key (``ppcr ... --robot NAME``).
      description: one line for humans.
      mjcf: path of the MJCF file, the MJCF text itself (a string containing "<mujoco"),
        or a zero-argument callable that returns the ``mujoco.MjModel`` (the URDF and MJCF
        loaders build the model in memory, at full precision, this way).
      site: end-effector site (the task point p_e).
      q0: start configuration [rad], (nq,); the arm starts at rest.
      gains: the outer-loop gains of (27) as a dict k [m/s], k_s [1/s], rho0 [m],
        rho_inf [m], l [1/s].
      kv_pattern: the shape of K_v, (nv,) [N·m·s/rad per unit scale]; K_v = kv·pattern.
      kv: the default scale of ``kv_pattern`` (so the default K_v = kv·kv_pattern).
      task: nominal task (p0 [m] (3,) or None = hold p_e(q0), pf [m] (3,) or None = p0,
        duration [s]).
      stiffness: ``StiffnessTest`` defaults.
      impedance_kp: (K_p before, K_p after the switch) of the impedance baselines [N/m].
      damping: λ of the damped pseudo-inverse J⁺ [m] (0: exact inverse; > 0 for arms
        with more joints than task axes near singularities).
      source: where the numbers come from (one line).
      notes: lines for the user: defaults the package derived (with their reasons) and
        what the model has that the law ignores (damping, armature, friction).
      limits: the joint limits a real plant applies (the closed loop never clips), or
        None: a dict with keys ``tau_max`` [N·m], ``tau_rate`` [N·m/s] and
        ``speed_limit`` [rad/s] (N, N/s, m/s for slide joints), each a tuple of one
        value > 0 per joint (inf: that joint has no figure) or None (unknown), and
        ``source`` (str, where the given ones come from). ``robots.limits(robot)`` reads
        it first and falls back to the model's torque ranges (``limits.py``).
    """

    name: str
    description: str
    mjcf: str | pathlib.Path | Callable[[], mujoco.MjModel]
    site: str
    q0: tuple
    gains: dict
    kv_pattern: tuple
    stiffness: StiffnessTest
    kv: float = 1.0
    task: tuple = (None, None, 1.0)
    impedance_kp: tuple = (28000.0, 600.0)
    damping: float = 0.0
    source: str = ""
    notes: tuple = ()
    limits: dict | None = None

    def __post_init__(self):
        missing = set(law.Gains._fields) - set(self.gains)
        if missing:
            raise ValueError(f"robot {self.name!r}: gains lacks {sorted(missing)}")
        law.validate_gains(law.Gains(**{f: self.gains[f] for f in law.Gains._fields}))
        if len(self.kv_pattern) != len(self.q0):
            raise ValueError(
                f"robot {self.name!r}: kv_pattern has {len(self.kv_pattern)} entries, q0 has "
                f"{len(self.q0)}; one per joint is needed"
            )
        if not np.all(np.asarray(self.kv_pattern, dtype=float) > 0) or not self.kv > 0:
            raise ValueError(f"robot {self.name!r}: kv and kv_pattern must be > 0")
        if self.stiffness.axis not in AXES:
            raise ValueError(f"robot {self.name!r}: stiffness.axis must be one of x, y, z")
        if self.stiffness.mode_axes not in MODE_AXES:
            raise ValueError(f"robot {self.name!r}: stiffness.mode_axes must be one of {MODE_AXES}")
        from .limits import validate

        validate(self.limits, len(self.kv_pattern), self.name)

    # -- the asset
    def load(self) -> mujoco.MjModel:
        """The MuJoCo C model (``mujoco.MjModel``), checked against the asset contract
        (``check_contract``). Pass it to ``engine.make_model`` for MJX. Each call returns
        its own copy of the (cached) parsed model, so changing it changes nothing else."""
        model = copy.copy(_load_checked(self.mjcf, self.site, self.name))
        if model.nq != len(self.q0):
            raise ValueError(f"robot {self.name!r}: q0 has {len(self.q0)} entries, nq = {model.nq}")
        check_q0(model, self.q0, self.name)
        return model

    # -- derived defaults
    def kv_vector(self, scale: float | None = None) -> np.ndarray:
        """K_v's diagonal = scale·kv_pattern [N·m·s/rad], (nv,); scale defaults to ``kv``."""
        s = self.kv if scale is None else float(scale)
        return s * np.asarray(self.kv_pattern, dtype=float)

    def hold_point(self, q=None) -> np.ndarray:
        """p_e(q) [m], (3,), by MuJoCo C kinematics (q defaults to ``q0``)."""
        from .ik import site_position

        return site_position(self.load(), self.site, np.asarray(self.q0 if q is None else q))

    def impedance_defaults(self) -> dict:
        """The impedance baselines' gains ``params()`` uses, as plain floats (what the
        deployed controller takes without JAX): K_p before/after the switch =
        ``impedance_kp`` [N/m], the switch 0.2 s after the first contact, ζ = 1, contact at
        ‖F‖ > 0.01 N."""
        kp_high, kp_low = (float(v) for v in self.impedance_kp)
        return dict(kp_high=kp_high, kp_low=kp_low, delay=0.2, zeta=1.0, contact_threshold=0.01)

    def params(self, dtype=None, **overrides) -> Params:
        """The robot's default ``Params`` (float ``dtype`` leaves): its gains, K_v, q0,
        nominal task, a ``stiffness.amplitude`` pulse along ``stiffness.axis`` at the
        stiffness test's timing, no wall, impedance ``impedance_kp`` with a 0.2 s switch
        delay. Keyword ``overrides`` replace top-level fields of ``Params``."""
        import jax
        import jax.numpy as jnp

        dtype = jnp.dtype(dtype or jnp.result_type(float))
        p0, pf, duration = self.task
        p0 = self.hold_point() if p0 is None else np.asarray(p0, dtype=float)
        pf = p0 if pf is None else np.asarray(pf, dtype=float)
        st = self.stiffness
        x = np.array([1.0, 0.0, 0.0])
        params = Params(
            gains=law.Gains(**{f: float(self.gains[f]) for f in law.Gains._fields}),
            kv=self.kv_vector(),
            g_scale=1.0,
            q0=np.asarray(self.q0, dtype=float),
            task=Task(p0=p0, pf=pf, duration=float(duration)),
            impact=Impact(
                amplitude=st.amplitude,
                direction=np.asarray(AXES[st.axis]),
                t_on=st.t_on,
                t_off=st.t_off,
                steepness=st.steepness,
            ),
            wall=Wall(
                stiffness=0.0,
                point=np.zeros(3),
                normal=x,
                t_on=0.0,
                t_off=0.0,
                mass=0.0,
                retreat_delay=np.inf,
                retreat_speed=0.0,
            ),
            impedance=Impedance(**self.impedance_defaults()),
            damping=float(self.damping),
        )
        params = params._replace(**overrides)
        return jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), params)

    def inertia(self, q) -> np.ndarray:
        """Joint-space inertia M(q) [kg·m²], (nv, nv), by MuJoCo C (``mj_fullM``)."""
        model = self.load()
        d = mujoco.MjData(model)
        d.qpos[:] = np.asarray(q, dtype=float)
        mujoco.mj_forward(model, d)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, d, M)
        return M


# ------------------------------------------------------------------------------ registry

_REGISTRY: Registry[Robot] = Registry("robot", Robot)
register = _REGISTRY.register
register_factory = _REGISTRY.register_factory
unregister = _REGISTRY.unregister
names = _REGISTRY.names
get = _REGISTRY.get


@functools.lru_cache(maxsize=32)
def _load_checked(mjcf, site: str, name: str) -> mujoco.MjModel:
    """Load and contract-check once per (asset, site); callers must not modify the model
    (``engine.make_model`` copies it before changing the timestep)."""
    from .contract import check_contract

    model = mjcf() if callable(mjcf) else load_xml(mjcf, site=site)
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) < 0:
        raise ValueError(f"robot {name!r}: the model has no site named {site!r}")
    check_contract(model, name)
    return model


def load_xml(mjcf: str | pathlib.Path, site: str | None = None) -> mujoco.MjModel:
    """Load an MJCF file (or MJCF text); ``ValueError`` (not a MuJoCo traceback) if it
    cannot be read, or if ``site`` is given and the model has no site of that name."""
    text = isinstance(mjcf, str) and "<mujoco" in mjcf
    where = "MJCF text" if text else f"MJCF {mjcf}"
    if not text:
        path = pathlib.Path(mjcf)
        if not path.is_file():
            raise ValueError(f"MJCF file not found: {path}")
    try:
        if text:
            model = mujoco.MjModel.from_xml_string(mjcf)
        else:
            model = mujoco.MjModel.from_xml_path(str(mjcf))
    except Exception as exc:  # mujoco raises ValueError with the XML parser's message
        raise ValueError(f"cannot load {where}: {exc}") from None
    if site is not None and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) < 0:
        raise ValueError(f"{where} has no site named {site!r}")
    return model


def check_q0(model: mujoco.MjModel, q0, name: str = "robot") -> None:
    """Refuse a start configuration outside a joint's range (``ValueError`` naming the
    joint, its range and the value; deg for hinge joints, m for slide joints). Ranges are
    not enforced in simulation (constraints are off), so a q0 beyond one would start the
    arm where the real one cannot be."""
    q0 = np.asarray(q0, dtype=float)
    for j in range(model.njnt):
        lo, hi = model.jnt_range[j]
        v = q0[model.jnt_qposadr[j]]
        if model.jnt_limited[j] and not lo <= v <= hi:
            hinge = int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE)
            f, unit = (np.rad2deg, "deg") if hinge else ((lambda x: x), "m")
            jn = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            raise ValueError(
                f"robot {name!r}: q0 of joint {jn!r} = {f(v):.4g} {unit} is outside its range "
                f"[{f(lo):.4g}, {f(hi):.4g}] {unit}; give a q0 inside the joint ranges "
                "(ppcr ... --q0 DEG,DEG,...)"
            )
