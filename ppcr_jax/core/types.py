"""The data types of a closed-loop rollout (no MuJoCo import).

Static vs dynamic: ``Config`` (a frozen, hashable dataclass) holds what changes the
program — number of steps, substeps, controller, transform kind, what is recorded.
``Params`` (a NamedTuple of float arrays) holds everything a user may sweep or
differentiate — gains, K_v, impact force and pulse, wall, trajectory, gravity scale.
Functions that take them are unbatched; batch with ``jax.vmap`` over ``Params`` (or
``broadcast`` + ``rollout_batch``) at the call site.

Conventions: e = p_e − p_d [m] (the paper's); forces in N; torques in N·m; the external
end-effector force F enters the plant as ``qfrc_applied = Jᵀ F``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..names import CONTROLLERS, FEEDFORWARDS, MAX_JOINT_SPEED, TASKS
from . import checks, law
from .plant import Plant, PlantSummary
from .strategy import STRATEGIES, Strategy

__all__ = [
    "AXES",
    "GAIN_PATHS",
    "CONTROLLERS",
    "MODE_AXES",
    "FEEDFORWARDS",
    "ENGINES",
    "JDOTS",
    "MAX_DELAY",
    "MAX_JOINT_SPEED",
    "SINGULAR_INV_COND",
    "TASKS",
    "Config",
    "Impact",
    "Impedance",
    "Obs",
    "Params",
    "Posture",
    "ROT_GAIN_PATHS",
    "Rotation",
    "Rollout",
    "Summary",
    "Task",
    "Wall",
    "broadcast",
    "replace",
    "validate_pose",
]

# The user-facing gain names (CLI flags, sweep axes, tuner variables) → their ``Params``
# path. ``kv`` is a scale on the robot's K_v pattern (K_v = kv·pattern), so it is not a
# path: callers expand it with the robot's pattern.
GAIN_PATHS = {
    "k": "gains.k",
    "ks": "gains.k_s",
    "rho0": "gains.rho0",
    "rho_inf": "gains.rho_inf",
    "l": "gains.l",
}
# The rotation axes' gains (task "pose", ``Params.rot.gains``): the same names, in rad.
ROT_GAIN_PATHS = {
    "k_rot": "rot.gains.k",
    "ks_rot": "rot.gains.k_s",
    "rho0_rot": "rot.gains.rho0",
    "rho_inf_rot": "rot.gains.rho_inf",
    "l_rot": "rot.gains.l",
}
# Named task axes (unit vectors in the world frame).
AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
# How a rollout's mode is read: "axis" = |ξ| on the disturbance axis only (the paper's
# Fig. 6, arm3), "any" = any |ξ_i| (the LWR4+, whose y-pushes leave the funnel through x).
MODE_AXES = ("axis", "any")
# The controllers an engine provides (``engine.controllers.REGISTRY`` implements them) and
# the proposed law's feed-forwards: written once in ``ppcr_jax.names`` (CONTROLLERS,
# FEEDFORWARDS), which the numpy controller and the oracle validate against too.
# How J̇·v is computed: "mjx" = ``mjx.jac_dot`` from the velocity stage's cdof_dot (equals
# mj_jacDot; the default, cheapest); "jvp" = ``jax.jvp`` of q ↦ J(q)v along q̇ (a second
# kinematics pass per step; kept as an independent check).
JDOTS = ("mjx", "jvp")
# Engines: "mjx" (MuJoCo MJX, the reference), "chain" (structure-of-arrays, fixed-base
# trees of hinges), "auto" (chain where the model allows it, else mjx).
ENGINES = ("auto", "mjx", "chain")
# A rollout is flagged diverged when the state is non-finite or a joint speed exceeds
# MAX_JOINT_SPEED [rad/s] (``ppcr_jax.names``): no arm of the paper moves faster than a few.
# The Jacobian counts as singular when its inverse condition number σ_min/σ_max falls
# below this. Theorem 2 assumes "motion away from singular positions"; the paper's arm
# starts at ≈ 0.2 and J⁺ amplifies errors by 1/σ_min, so 1e-2 (cond > 100) is flagged.
SINGULAR_INV_COND = 1.0e-2
# The longest control delay a program may hold [control periods] (the delay buffer is
# carried per rollout: D·nv numbers; a 1 kHz arm two periods late is the case).
MAX_DELAY = 16


class Task(NamedTuple):
    """Desired end-effector trajectory: the paper's quintic p_d(t) from p0 to pf.

    Attributes: p0, pf: (3,) [m]; duration: () [s] (p_d = pf after it; p0 = pf holds).
    """

    p0: jax.Array
    pf: jax.Array
    duration: jax.Array


class Impact(NamedTuple):
    """End-effector force pulse F(t) = (F_E/2)(tanh(s(t − t_on)) − tanh(s(t − t_off)))·n.

    Attributes: amplitude F_E () [N]; direction n (3,) unit; t_on, t_off () [s];
    steepness s () [1/s]. The paper: t_on = 0.95, t_off = 1.05, s = 100, n = x.
    Optional (None: today's force at the site, today's program):
      point (3,) [m]: where the force acts, as an offset from the hand site IN THE SITE
        FRAME (world offset r = R_e·point; a tool tip);
      torque (3,) [N·m]: a torque vector (world frame) with the same tanh profile.
    With them the wrench at the site is F = F_E·profile·n, τ = r × F + profile·torque, and
    the plant gets J_pᵀF + J_rᵀτ.
    """

    amplitude: jax.Array
    direction: jax.Array
    t_on: jax.Array
    t_off: jax.Array
    steepness: jax.Array
    point: jax.Array | None = None
    torque: jax.Array | None = None


class Wall(NamedTuple):
    """A spring environment: the half-space behind a plane, present for t ∈ [t_on, t_off).

    The plane passes through ``point`` with unit ``normal`` pointing into free space (towards
    the robot). The surface may move away along −normal by s(t) ≥ 0: with penetration
    δ = max(0, (point − s·normal − p_e)·normal) it pushes F = stiffness·δ·normal on the
    robot and −F on a body of effective ``mass`` behind it (m s̈ = stiffness·δ; mass = 0:
    a fixed wall). From ``retreat_delay`` after the first contact on, the body walks away
    at ``retreat_speed`` (ṡ = retreat_speed; a person who moves away once they notice the
    contact). ``stiffness = 0`` switches it off.

    Attributes: stiffness () [N/m]; point, normal (3,) [m]; t_on, t_off () [s];
    mass () [kg]; retreat_delay () [s] (inf: never); retreat_speed () [m/s].
    The paper's 3-DOF wall: 1000 N/m, mass 0. A person's back (ISO/TS 15066 Table A.3):
    35,000 N/m, 40 kg.
    """

    stiffness: jax.Array
    point: jax.Array
    normal: jax.Array
    t_on: jax.Array
    t_off: jax.Array
    mass: jax.Array
    retreat_delay: jax.Array
    retreat_speed: jax.Array


class Impedance(NamedTuple):
    """Gains of the force-free impedance baselines (closed loop M_d ë + K_d ė + K_p e =
    M_d J M⁻¹ τ_d, with M_d = Λ(q) the arm's own operational-space inertia, so a static
    end-effector force F gives e = F/K_p: K_p *is* the apparent stiffness).

    Attributes: kp_high () [N/m] (the constant impedance's stiffness and the switched
    one's before the switch); kp_low () [N/m] (after the switch); delay () [s] from the
    first contact to the switch; zeta () damping ratio (K_d = 2ζ Λ^½ K_p^½);
    contact_threshold () [N]: "contact begins" when ‖F_ext‖ first exceeds it (an ideal
    detector; a tanh pulse is never exactly zero, so a strictly positive threshold is
    needed to make the instant well defined — 0.01 N by default).
    """

    kp_high: jax.Array
    kp_low: jax.Array
    delay: jax.Array
    zeta: jax.Array
    contact_threshold: jax.Array


class Rotation(NamedTuple):
    """The rotation axes of the pose task (``Config.task == "pose"``).

    Attributes:
      gains: ``law.Gains`` of the rotation axes, leaves () or (3,) per axis
        (ρ0, ρ∞ [rad], l [1/s], k [rad/s], k_s [1/s]).
      rd: R_d (3, 3), the fixed desired orientation of the hand site (world frame);
        ω_d = 0.
    """

    gains: law.Gains
    rd: jax.Array


class Posture(NamedTuple):
    """The null-space posture term q̇_r += (I − J⁺J)·k_n·(q_n − q) (both task kinds).

    Attributes: k_n () [1/s] (0: no pull, but still the posture program); q_n (nv,) [rad].
    """

    k_n: jax.Array
    q_n: jax.Array


class Params(NamedTuple):
    """All dynamic inputs of a rollout (float array leaves; vmap over any of them).

    Attributes:
      gains: ``law.Gains`` of (27), leaves () or (3,) per task axis.
      kv: K_v, (nv,) [N·m·s/rad].
      g_scale: the controller's gravity model is g_scale·G(q) () (plant: G).
      q0: initial configuration (nq,) [rad]; the arm starts at rest.
      task: ``Task``; impact: ``Impact``; wall: ``Wall``; impedance: ``Impedance``.
      damping: λ of the damped pseudo-inverse J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ () [m] (0: exact).
      plant: ``core.plant.Plant`` — how the plant differs from the controller's model
        (payload, friction, limits, delay, noise); None (the default): the plant is the
        model, the paper's case (a separate program: the ideal loop is not touched).
      strategy: ``core.strategy.Strategy`` — Remark 5's post-impact strategy's leaves
        (t_p, t_s, d_r, t_r, t_n), read when ``Config.strategy`` is not "none"; None (the
        default) otherwise.
      rot: ``Rotation`` — the rotation axes' gains and R_d; required when ``Config.task``
        is "pose", None (the default) otherwise.
      posture: ``Posture`` — the null-space posture term; None (the default): no term,
        the program and its numbers as without it (a separate trace, like ``plant``).
    """

    gains: law.Gains
    kv: jax.Array
    g_scale: jax.Array
    q0: jax.Array
    task: Task
    impact: Impact
    wall: Wall
    impedance: Impedance
    damping: jax.Array
    plant: Plant | None = None
    strategy: Strategy | None = None
    rot: Rotation | None = None
    posture: Posture | None = None


@dataclasses.dataclass(frozen=True)
class Config:
    """Static configuration (changing it recompiles).

    Attributes:
      n_steps: control periods to simulate.
      substeps: physics steps per control period (the physics step is the model's
        ``opt.timestep``; the control period is ``substeps·timestep``).
      controller: one of ``CONTROLLERS``.
      feedforward: "full" = law (28); "gravity" = the paper's experimental variant
        u = −K_v s_q + g_scale·G (inertia and Coriolis terms left out).
      kind: transformation kind of h (``law.KINDS``).
      record: "full" returns every step's ``Obs``; "summary" only the running ``Summary``.
      site: name of the end-effector site.
      jdot: how J̇·v is computed by the mjx engine, one of ``JDOTS`` (the chain engine
        has one closed form).
      engine: which engine simulates the arm, one of ``ENGINES`` (``engine.backends``).
      max_delay: D, the longest control delay (in control periods) a perturbed plant
        (``Params.plant``) may have; the delay itself is data in 0..D.
      strategy: Remark 5's post-impact strategy, one of ``STRATEGIES`` ("none": the
        paper's law; "stop", "retract": ``core.strategy``, with ``Params.strategy``).
      task: one of ``TASKS``: "position" (the paper's 3-D law, every number unchanged) or
        "pose" (6-D: position and orientation, with ``Params.rot``).
    """

    n_steps: int
    substeps: int = 1
    controller: str = "proposed"
    feedforward: str = "full"
    kind: str = "sine"
    record: str = "full"
    site: str = "ee"
    jdot: str = "mjx"
    engine: str = "auto"
    max_delay: int = 0
    strategy: str = "none"
    task: str = "position"

    def __post_init__(self):
        checks.require(
            isinstance(self.n_steps, int) and self.n_steps > 0,
            "n_steps",
            "an int > 0",
            self.n_steps,
        )
        checks.require(
            isinstance(self.substeps, int) and self.substeps > 0,
            "substeps",
            "an int > 0",
            self.substeps,
        )
        checks.require(
            isinstance(self.max_delay, int) and 0 <= self.max_delay <= MAX_DELAY,
            "max_delay",
            f"an int in 0..{MAX_DELAY} (control periods)",
            self.max_delay,
        )
        for name, allowed in (
            ("controller", CONTROLLERS),
            ("feedforward", FEEDFORWARDS),
            ("kind", law.KINDS),
            ("record", ("full", "summary")),
            ("jdot", JDOTS),
            ("engine", ENGINES),
            ("strategy", STRATEGIES),
            ("task", TASKS),
        ):
            val = getattr(self, name)
            if val not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {val!r}")


class Obs(NamedTuple):
    """What a control period records (at its start). Shapes for one rollout, per step.

    t () [s]; p, pd, e, xi (3,) [m, m, m, –]; rho (3,) [m]; force (3,) external force
    at the end-effector [N]; u (nv,) commanded torque [N·m]; q (nq,) [rad]; qd (nv,)
    [rad/s]; inv_cond () inverse condition number σ_min/σ_max of J; surface () how
    far the wall's surface has moved away, s [m].
    """

    t: jax.Array
    p: jax.Array
    pd: jax.Array
    e: jax.Array
    xi: jax.Array
    rho: jax.Array
    force: jax.Array
    u: jax.Array
    q: jax.Array
    qd: jax.Array
    inv_cond: jax.Array
    surface: jax.Array


class Summary(NamedTuple):
    """Running reductions over a rollout (the ``record="summary"`` output).

    The "axis" is the impact direction if the impact is on (amplitude ≠ 0), else the wall
    normal; "after" means t ≥ t_on of that disturbance.

    max_abs_e () [m], max_abs_xi (): max |e·n|, |ξ·n| after onset (ξ on the axis of n).
    max_abs_xi_all (): max over axes and all times of |ξ_i|.
    max_abs_e_all () [m]: max over all times of ‖e‖∞.
    peak_force () [N], t_peak_force () [s]: max ‖F‖ and when.
    reaction_time () [s]: time spent with any |ξ_i| ≥ 1.
    last_reaction_t () [s]: last time with any |ξ_i| ≥ 1 (−1 if never).
    min_inv_cond (): min σ_min/σ_max of J (a singular Jacobian → 0).
    max_abs_u () [N·m]: max |u_j|.
    singular (): bool, σ_min/σ_max < SINGULAR_INV_COND at some step.
    diverged (): bool, state went non-finite or |q̇| > MAX_JOINT_SPEED (then frozen).
    """

    max_abs_e: jax.Array
    max_abs_xi: jax.Array
    max_abs_xi_all: jax.Array
    max_abs_e_all: jax.Array
    peak_force: jax.Array
    t_peak_force: jax.Array
    reaction_time: jax.Array
    last_reaction_t: jax.Array
    min_inv_cond: jax.Array
    max_abs_u: jax.Array
    singular: jax.Array
    diverged: jax.Array


class Rollout(NamedTuple):
    """Result of ``rollout``: ``obs`` (stacked ``Obs``, leading axis n_steps, or None
    when ``record="summary"``), ``summary`` (``Summary``) and, for a perturbed plant
    (``Params.plant``), ``plant`` (``core.plant.PlantSummary``; None otherwise)."""

    obs: Obs | None
    summary: Summary
    plant: PlantSummary | None = None


def broadcast(params: Params, n: int) -> Params:
    """Give every leaf of ``params`` a leading batch axis of length ``n`` (a copy)."""
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), params)


def replace(params: Params, **paths) -> Params:
    """Replace nested fields by dotted path, e.g. ``replace(p, **{"impact.amplitude": F})``;
    values are cast to the dtype of the field they replace."""
    for path, value in paths.items():
        head, *rest = path.split(".")
        if not hasattr(params, head):
            raise ValueError(f"unknown parameter {path!r}")
        sub = getattr(params, head)
        if sub is None:
            raise ValueError(f"parameter {path!r}: params.{head} is None (set it first)")
        if rest:
            new = replace(sub, **{".".join(rest): value})
        else:
            new = jnp.asarray(value, jnp.asarray(sub).dtype)
        params = params._replace(**{head: new})
    return params


def _finite(name: str, x, shape=None) -> np.ndarray:
    """``x`` as a float array; ValueError naming ``name`` if not finite or not ``shape``."""
    a = np.asarray(x, dtype=float)
    if shape is not None and a.shape[-len(shape) :] != shape:
        want = ", ".join(map(str, shape))
        raise ValueError(f"{name} must have shape (..., {want}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a}")
    return a


def validate_pose(params: Params, cfg: Config, nv: int) -> None:
    """Host-side check of the pose task and posture leaves (concrete values).

    ``Params.rot`` is required for task "pose" and must be None otherwise; the pose task
    needs nv ≥ 6 (a 6-D task on an arm of rank < 6 cannot be held); R_d a rotation
    (RᵀR = I, det R = +1 to 1e-6); the rotation gains as ``law.validate_gains``;
    ``Params.posture``: k_n ≥ 0, q_n (nv,); ``Impact.point``/``torque`` (3,), finite.
    Raises ``ValueError`` naming the parameter; returns None.
    """
    if cfg.task == "pose":
        if params.rot is None:
            raise ValueError(
                "Params.rot is required when Config.task == 'pose' "
                "(rotation gains law.Gains and the desired orientation rd (3, 3))"
            )
        if cfg.controller != "proposed":
            raise ValueError(
                f"Config.task = 'pose' runs the proposed law only, got controller "
                f"{cfg.controller!r} (the impedance baselines are position-only)"
            )
        if nv < 6:
            raise ValueError(
                f"Config.task = 'pose' needs an arm with at least 6 dof (a 6-D task), "
                f"this arm has {nv}: use task 'position'"
            )
    elif params.rot is not None:
        raise ValueError(
            f"Params.rot must be None with Config.task = {cfg.task!r} "
            "(rotation gains are read by the pose task only)"
        )
    if params.rot is not None:
        try:
            law.validate_gains(params.rot.gains)
        except ValueError as err:
            raise ValueError(f"Params.rot.gains: {err}") from None
        rd = _finite("Params.rot.rd", params.rot.rd, (3, 3))
        ortho = np.abs(np.swapaxes(rd, -1, -2) @ rd - np.eye(3)).max()
        if ortho > 1e-6 or np.any(np.linalg.det(rd) <= 0):
            raise ValueError("Params.rot.rd must be a rotation matrix (RᵀR = I, det R = +1)")
    if params.posture is not None:
        k_n = _finite("Params.posture.k_n", params.posture.k_n)
        if np.any(k_n < 0):
            raise ValueError(f"Params.posture.k_n must be >= 0 [1/s], got {k_n}")
        _finite("Params.posture.q_n", params.posture.q_n, (nv,))
    for name in ("point", "torque"):
        val = getattr(params.impact, name)
        if val is not None:
            _finite(f"Params.impact.{name}", val, (3,))
