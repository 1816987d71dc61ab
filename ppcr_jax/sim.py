"""MJX closed loop: the controller (27)-(28) and its baselines on an MJCF robot.

One control period = ``substeps`` physics steps of MuJoCo's semi-implicit Euler. At the
start of a period the engine's position and velocity stages run once (kinematics, com,
composite inertia, com velocities, RNE bias); the controller reads the quantities of
that state — site position, ``mjx.jac``, ``mjx.jac_dot``, ``full_m``, RNE biases at other
velocities — and the same pass is then finished (actuation, acceleration, integration).
There is no second forward pass per step (DESIGN.md §4).

G(q) is computed in closed form from the subtree masses and coms (``_gravity``), and the
two RNE biases of the polarisation identity run as one vmapped pass.

Small dense linear algebra (M = LLᵀ and its solve, JJᵀ + λ²I, the eigenvalues of the
3 × 3 JJᵀ) is unrolled into elementwise arithmetic (``_cholesky``, ``_cho_solve``,
``_sym3_eigvalsh``) instead of LAPACK calls: a batched LAPACK call per step does not
fuse and, on CPU, runs as a per-matrix loop (measured on arm3, batch 4096, float32:
replacing MJX's own ``cho_factor``/``cho_solve``, ``linalg.solve`` and ``eigvalsh`` and
J̇q̇_r by ``mjx.jac_dot`` instead of ``jax.jvp`` gave 5.8× the env-steps/s; see
``benchmarks/README.md``). MJX's ``fwd_position`` is therefore run without its
``factor_m`` stage, and ``qacc`` is solved with the unrolled factor.

Static vs dynamic (DESIGN.md §3): ``Config`` (a frozen, hashable dataclass) holds what
changes the program — number of steps, substeps, controller, transform kind, what is
recorded. ``Params`` (a NamedTuple of float arrays) holds everything a user may sweep or
differentiate — gains, K_v, impact force and pulse, wall, trajectory, gravity scale.
Functions here are unbatched; batch with ``jax.vmap`` over ``Params`` at the call site.

Conventions: e = p_e − p_d [m] (the paper's); forces in N; torques in N·m; the external
end-effector force F enters the plant as ``qfrc_applied = Jᵀ F``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from . import _checks, law, robots
from ._mjx import mjx

__all__ = [
    "CONTROLLERS",
    "Config",
    "Impact",
    "Impedance",
    "Obs",
    "Params",
    "Rollout",
    "Summary",
    "Task",
    "Wall",
    "Terms",
    "check_discretisation",
    "clear_cache",
    "dynamics_terms",
    "external_force",
    "default_params",
    "make_model",
    "quintic",
    "rollout",
    "rollout_batch",
    "broadcast",
    "replace",
]

CONTROLLERS = ("proposed", "impedance", "switched")
FEEDFORWARDS = ("full", "gravity")
# How J̇·v is computed: "mjx" = ``mjx.jac_dot`` from the velocity stage's cdof_dot (equals
# mj_jacDot; the default, cheapest); "jvp" = ``jax.jvp`` of q ↦ J(q)v along q̇ (a second
# kinematics pass per step; kept as an independent check).
JDOTS = ("mjx", "jvp")
# Largest admissible k·π²·dt/(4ρ∞): explicit Euler on the outer loop's slope kπ²/(4ρ) is
# stable below 2; we require a factor-2 margin so the discrete loop does not ring
# (DESIGN.md §4). The tuner uses the same constant as a hard constraint.
DISCRETISATION_LIMIT = 1.0
# A rollout is flagged diverged when the state is non-finite or a joint speed exceeds
# this [rad/s]: no arm of the paper moves faster than a few rad/s.
MAX_JOINT_SPEED = 1.0e3
# The Jacobian counts as singular when its inverse condition number σ_min/σ_max falls
# below this. Theorem 2 assumes "motion away from singular positions"; the paper's arm
# starts at ≈ 0.2 and J⁺ amplifies errors by 1/σ_min, so 1e-2 (cond > 100) is flagged.
SINGULAR_INV_COND = 1.0e-2


# --------------------------------------------------------------------------- data types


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
    """

    amplitude: jax.Array
    direction: jax.Array
    t_on: jax.Array
    t_off: jax.Array
    steepness: jax.Array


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


class Params(NamedTuple):
    """All dynamic inputs of a rollout (float array leaves; vmap over any of them).

    Attributes:
      gains: ``law.Gains`` of (27), leaves () or (3,) per task axis.
      kv: K_v, (nv,) [N·m·s/rad].
      g_scale: the controller's gravity model is g_scale·G(q) () (plant: G).
      q0: initial configuration (nq,) [rad]; the arm starts at rest.
      task: ``Task``; impact: ``Impact``; wall: ``Wall``; impedance: ``Impedance``.
      damping: λ of the damped pseudo-inverse J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ () [m] (0: exact).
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
      jdot: how J̇·v is computed, one of ``JDOTS``.
    """

    n_steps: int
    substeps: int = 1
    controller: str = "proposed"
    feedforward: str = "full"
    kind: str = "sine"
    record: str = "full"
    site: str = "ee"
    jdot: str = "mjx"

    def __post_init__(self):
        _checks.require(
            isinstance(self.n_steps, int) and self.n_steps > 0,
            "n_steps",
            "an int > 0",
            self.n_steps,
        )
        _checks.require(
            isinstance(self.substeps, int) and self.substeps > 0,
            "substeps",
            "an int > 0",
            self.substeps,
        )
        for name, allowed in (
            ("controller", CONTROLLERS),
            ("feedforward", FEEDFORWARDS),
            ("kind", law.KINDS),
            ("record", ("full", "summary")),
            ("jdot", JDOTS),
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
    when ``record="summary"``) and ``summary`` (``Summary``)."""

    obs: Obs | None
    summary: Summary


# ------------------------------------------------------------------------------ helpers


def make_model(
    mj_model: mujoco.MjModel, dtype=None, dt: float | None = None, substeps=1, device=None
):
    """``mjx.put_model`` with float leaves cast to ``dtype`` (default: JAX's default float).

    Args:
      mj_model: MuJoCo C model (e.g. ``robots.load("arm3")``); not modified.
      dtype: jnp.float32 or jnp.float64 (the latter needs x64 enabled).
      dt: control period [s]; sets ``opt.timestep = dt/substeps`` if given.
      device: where the model's arrays live (default: ``jax.devices()[0]``; in a
        multi-process run pass one of this process's ``jax.local_devices()``).
    """
    if not mj_model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT:
        raise ValueError(
            'mj_model must disable constraints (<option><flag constraint="disable"/>): '
            "the closed loop integrates the unconstrained acceleration qacc_smooth"
        )
    if dt is not None:
        _checks.positive("dt", dt)
        mj_model = _copy_model(mj_model)
        mj_model.opt.timestep = float(dt) / int(substeps)
    m = mjx.put_model(mj_model, device=device)
    dtype = jnp.dtype(dtype or jnp.result_type(float))

    def cast(x):
        if isinstance(x, jax.Array | np.ndarray) and jnp.issubdtype(x.dtype, jnp.floating):
            x = x.astype(dtype) if isinstance(x, jax.Array) else np.asarray(x, dtype)
            return jax.device_put(x, device) if device is not None else jnp.asarray(x)
        return x

    return jax.tree_util.tree_map(cast, m)


def _copy_model(mj_model):
    import copy

    return copy.copy(mj_model)


def quintic(t, task: Task):
    """p_d, ṗ_d, p̈_d of the paper's quintic p0 + (pf − p0)(10s³ − 15s⁴ + 6s⁵), s = t/T."""
    T = jnp.maximum(task.duration, 1e-12)
    s = jnp.clip(t / T, 0.0, 1.0)
    inside = (t >= 0) & (t <= T)
    dp = task.pf - task.p0
    pos = 10 * s**3 - 15 * s**4 + 6 * s**5
    vel = jnp.where(inside, (30 * s**2 - 60 * s**3 + 30 * s**4) / T, 0.0)
    acc = jnp.where(inside, (60 * s - 180 * s**2 + 120 * s**3) / T**2, 0.0)
    return task.p0 + dp * pos, dp * vel, dp * acc


def _impact_force(t, imp: Impact):
    s = imp.steepness
    mag = 0.5 * imp.amplitude * (jnp.tanh(s * (t - imp.t_on)) - jnp.tanh(s * (t - imp.t_off)))
    return mag * imp.direction


def _wall_force(t, p, wall: Wall, s=0.0):
    depth = jnp.maximum(jnp.dot(wall.point - s * wall.normal - p, wall.normal), 0.0)
    active = (t >= wall.t_on) & (t < wall.t_off)
    return jnp.where(active, wall.stiffness * depth, 0.0) * wall.normal


def external_force(t, p, params: Params, s=0.0):
    """Total external end-effector force at time t, position p [N], shape (3,); ``s`` [m]
    is how far the wall's surface has moved away (see ``Wall``)."""
    return _impact_force(t, params.impact) + _wall_force(t, p, params.wall, s)


def _surface_step(env, F, t, t_contact, wall: Wall, h):
    """Advance the wall's surface state (s, ṡ) over one physics step h (semi-implicit)."""
    s, sd = env
    push = jnp.dot(F, wall.normal)  # ≥ 0: the force the robot exerts on the body
    acc = jnp.where(wall.mass > 0, push / jnp.where(wall.mass > 0, wall.mass, 1.0), 0.0)
    retreat = t >= t_contact + wall.retreat_delay
    sd = jnp.where(retreat, wall.retreat_speed, sd + h * acc)
    return s + h * sd, sd


def _site_jac(m, d, sid, bid):
    p = d.site_xpos[sid]
    jacp, _ = mjx.jac(m, d, p, bid)
    return p, jacp.T  # (3,), (3, nv)


def _bias(m, d, qvel):
    """RNE bias b(q, v) = C(q, v)v + G(q) at the current q and an arbitrary velocity v."""
    from mujoco.mjx._src import smooth

    dv = d.replace(qvel=qvel)
    dv = smooth.com_vel(m, dv)
    return smooth.rne(m, dv).qfrc_bias


def _gravity(m, d):
    """G(q) = b(q, 0) in closed form from the position stage (no RNE pass): the gravity
    wrench of the subtree of each dof's body, taken about the point its cdof refers to
    (the subtree com of the body's root), paired with cdof = [ω; v]:
    G_i = −cdof_i · [(c_i − o_i) × M_i g; M_i g] with M_i, c_i the subtree mass and com.
    Equals ``_bias(m, d, 0)`` to round-off (oracle-tested against mj_rne). -> (nv,)"""
    b = np.asarray(m.dof_bodyid)
    root = np.asarray(m.body_rootid)[b]
    f = m.body_subtreemass[b][:, None] * m.opt.gravity  # (nv, 3) [N]
    tau = jnp.cross(d.subtree_com[b] - d.subtree_com[root], f)  # (nv, 3) [N·m]
    return -(jnp.sum(d.cdof[:, :3] * tau, axis=1) + jnp.sum(d.cdof[:, 3:] * f, axis=1))


def _coriolis_times(m, d, v):
    """C(q, q̇)v by polarisation of the RNE bias, ¼[b(q, q̇ + v) − b(q, q̇ − v)] (gravity
    cancels; the Christoffel C, for which Ṁ − 2C is skew). Both biases in one vmapped
    RNE pass. v (nv,) -> (nv,)"""
    b = jax.vmap(lambda w: _bias(m, d, w))(jnp.stack([d.qvel + v, d.qvel - v]))
    return 0.25 * (b[0] - b[1])


def _jac_times(m, d, sid, bid, q, v):
    """J(q)·v for an arbitrary configuration q (kinematics + com only)."""
    from mujoco.mjx._src import smooth

    dq = d.replace(qpos=q)
    dq = smooth.kinematics(m, dq)
    dq = smooth.com_pos(m, dq)
    return _site_jac(m, dq, sid, bid)[1] @ v


def _jdot_times(m, d, sid, bid, v, how: str):
    """J̇(q, q̇)·v at the current state (nv,) -> (3,); ``how`` one of ``JDOTS``."""
    if how == "mjx":
        from mujoco.mjx._src import support

        return support.jac_dot(m, d, d.site_xpos[sid], bid)[0].T @ v
    return jax.jvp(lambda q: _jac_times(m, d, sid, bid, q, v), (d.qpos,), (d.qvel,))[1]


def _cholesky(A):
    """Lower Cholesky factor L of a small SPD matrix, A = LLᵀ, unrolled over its static
    size n (n ≤ ~10: n³/6 scalar operations that XLA fuses). A (n, n) -> L (n, n)."""
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        d = A[j, j] - sum((L[j][k] * L[j][k] for k in range(j)), jnp.zeros((), A.dtype))
        L[j][j] = jnp.sqrt(d)
        for i in range(j + 1, n):
            r = A[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), jnp.zeros((), A.dtype))
            L[i][j] = r / L[j][j]
    zero = jnp.zeros((), A.dtype)
    return jnp.stack([jnp.stack([L[i][j] if j <= i else zero for j in range(n)]) for i in range(n)])


def _cho_solve(L, B):
    """Solve LLᵀX = B by unrolled forward and back substitution. L (n, n); B (n,) or
    (n, k) -> X of B's shape."""
    n = L.shape[0]
    y = []
    for i in range(n):
        y.append((B[i] - sum((L[i, k] * y[k] for k in range(i)), jnp.zeros_like(B[i]))) / L[i, i])
    x = [None] * n
    for i in reversed(range(n)):
        r = y[i] - sum((L[k, i] * x[k] for k in range(i + 1, n)), jnp.zeros_like(B[i]))
        x[i] = r / L[i, i]
    return jnp.stack(x)


def _sym3_eigvalsh(A):
    """(smallest, largest) eigenvalue of a symmetric 3 × 3 matrix in closed form
    (trigonometric solution of the characteristic cubic). Absolute error ~ eps·‖A‖, which
    resolves σ_min/σ_max = sqrt(λ_min/λ_max) down to ~sqrt(eps) (3e-4 in float32) — enough
    for the SINGULAR_INV_COND = 1e-2 flag. A (3, 3) -> ((), ())."""
    q = jnp.trace(A) / 3.0
    off = A[0, 1] ** 2 + A[0, 2] ** 2 + A[1, 2] ** 2
    p2 = (A[0, 0] - q) ** 2 + (A[1, 1] - q) ** 2 + (A[2, 2] - q) ** 2 + 2.0 * off
    p = jnp.sqrt(p2 / 6.0)
    iso = p <= jnp.finfo(A.dtype).tiny ** 0.5  # λ1 = λ2 = λ3 = q
    B = (A - q * jnp.eye(3, dtype=A.dtype)) / jnp.where(iso, 1.0, p)
    r = jnp.clip(jnp.linalg.det(B) / 2.0, -1.0, 1.0)
    phi = jnp.arccos(r) / 3.0
    lmax = q + 2.0 * p * jnp.cos(phi)
    lmin = q + 2.0 * p * jnp.cos(phi + 2.0 * jnp.pi / 3.0)
    return jnp.where(iso, q, lmin), jnp.where(iso, q, lmax)


def _inv_cond(J):
    """σ_min/σ_max of the (3, nv) site Jacobian (a diagnostic: no gradient flows)."""
    A = jax.lax.stop_gradient(J @ J.T)
    if A.shape == (3, 3):
        lo, hi = _sym3_eigvalsh(A)
    else:
        sv = jnp.linalg.eigvalsh(A)
        lo, hi = sv[0], sv[-1]
    return jnp.sqrt(jnp.maximum(lo, 0.0) / hi)


def _pinv(J, lam):
    """Damped pseudo-inverse J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ (= J⁻¹ for square J and λ = 0).
    J (m, n) -> (n, m)."""
    A = J @ J.T + (lam**2) * jnp.eye(J.shape[0], dtype=J.dtype)
    return _cho_solve(_cholesky(A), J).T


# --------------------------------------------------------------------------- controllers


class _State(NamedTuple):
    """Controller-side quantities of the current state (computed once per period)."""

    t: jax.Array
    p: jax.Array
    J: jax.Array
    M: jax.Array
    L: jax.Array  # Cholesky factor of M (M = LLᵀ)
    bias: jax.Array  # b(q, q̇) = C(q, q̇)q̇ + G, the plant's own RNE bias
    q: jax.Array
    qd: jax.Array


def _proposed(m, d, st: _State, params: Params, cfg: Config, sid, bid):
    g = params.gains
    pd, pd_dot, _ = quintic(st.t, params.task)
    e = st.p - pd
    rho = law.performance(st.t, g.rho0, g.rho_inf, g.l)

    def vr_fn(t, e_):
        return law.reference_velocity(t, e_, quintic(t, params.task)[1], g, cfg.kind)

    Jp = _pinv(st.J, params.damping)
    e_dot = st.J @ st.qd - pd_dot
    vr, vr_dot = jax.jvp(vr_fn, (st.t, e), (jnp.ones_like(st.t), e_dot.astype(e.dtype)))
    qr = Jp @ vr
    s = st.qd - qr
    G = _gravity(m, d)
    u = -params.kv * s + params.g_scale * G
    if cfg.feedforward == "full":
        jdot_qr = _jdot_times(m, d, sid, bid, qr, cfg.jdot)
        qr_ddot = Jp @ (vr_dot - jdot_qr)
        c_qr = _coriolis_times(m, d, qr)
        u = u + st.M @ qr_ddot + c_qr
    return u, e, e / rho, rho


def _impedance(m, d, st: _State, params: Params, cfg: Config, sid, bid, kp):
    imp = params.impedance
    pd, pd_dot, pd_ddot = quintic(st.t, params.task)
    e = st.p - pd  # reported with the paper's sign
    err, err_dot = -e, pd_dot - st.J @ st.qd  # the impedance's x̃ = p_d − p
    Minv_JT = _cho_solve(st.L, st.J.T)
    lam_inv = st.J @ Minv_JT
    w, V = jnp.linalg.eigh(0.5 * (lam_inv + lam_inv.T))
    Lam = (V / w) @ V.T
    Lam_half = (V / jnp.sqrt(w)) @ V.T
    Kd = 2.0 * imp.zeta * jnp.sqrt(kp) * Lam_half
    jdot_qd = _jdot_times(m, d, sid, bid, st.qd, cfg.jdot)
    f = Lam @ (pd_ddot - jdot_qd) + Kd @ err_dot + kp * err
    G = _gravity(m, d)
    u = st.J.T @ f + st.bias - (1.0 - params.g_scale) * G
    # Null-space damping (redundant arms only; zero for a square J).
    Jbar = Minv_JT @ Lam  # dynamically consistent generalised inverse
    null = jnp.eye(st.J.shape[1], dtype=st.J.dtype) - st.J.T @ Jbar.T
    u = u - null @ (params.kv * st.qd)
    g = params.gains
    rho = law.performance(st.t, g.rho0, g.rho_inf, g.l)
    return u, e, e / rho, rho


# ------------------------------------------------------------------------------ rollout


def _stages(m, d):
    """The stages of MJX's ``fwd_position`` that a contact-free, camera-free arm needs
    (kinematics, com, [tendons], composite inertia, transmission — not ``factor_m``: M is
    factorised by ``_cholesky``; not collision/constraint: the closed loop integrates
    ``qacc_smooth``, and the assets disable contacts and constraints), then
    ``fwd_velocity``. Skipping the no-op stages measured 1.4× the env-steps/s (arm3)."""
    from mujoco.mjx._src import smooth

    d = smooth.kinematics(m, d)
    d = smooth.com_pos(m, d)
    if m.ntendon:
        d = smooth.tendon(m, d)
    d = smooth.crb(m, d)
    if m.ntendon:
        d = smooth.tendon_armature(m, d)
    d = smooth.transmission(m, d)
    return mjx.fwd_velocity(m, d)


def _finish(m, d, u, F, J, L):
    """Actuate, apply F at the site (qfrc_applied = JᵀF), solve M q̈ = f with M = LLᵀ,
    and integrate one semi-implicit Euler step (MJX's ``fwd_actuation``, ``euler``)."""
    d = d.replace(ctrl=u, qfrc_applied=J.T @ F)
    d = mjx.fwd_actuation(m, d)
    f = d.qfrc_passive - d.qfrc_bias + d.qfrc_actuator + d.qfrc_applied  # no xfrc
    d = d.replace(qfrc_smooth=f, qacc_smooth=_cho_solve(L, f))
    d = d.replace(qacc=d.qacc_smooth)
    return mjx.euler(m, d)


def _summary_init(dtype):
    z = jnp.zeros((), dtype)
    return Summary(
        max_abs_e=z,
        max_abs_xi=z,
        max_abs_xi_all=z,
        max_abs_e_all=z,
        peak_force=z,
        t_peak_force=z,
        reaction_time=z,
        last_reaction_t=-jnp.ones((), dtype),
        min_inv_cond=jnp.ones((), dtype),
        max_abs_u=z,
        singular=jnp.zeros((), bool),
        diverged=jnp.zeros((), bool),
    )


def _axis(params: Params):
    """(unit axis, onset time) that the summary's axis metrics refer to."""
    imp_on = params.impact.amplitude != 0
    n = jnp.where(imp_on, params.impact.direction, params.wall.normal)
    t0 = jnp.where(imp_on, params.impact.t_on, params.wall.t_on)
    return n, t0


def _summary_update(s: Summary, o: Obs, params: Params, dt, diverged):
    n, t0 = _axis(params)
    after = o.t >= t0
    e_ax = jnp.abs(jnp.dot(o.e, n))
    xi_ax = jnp.abs(jnp.dot(o.xi, n))
    fmag = jnp.linalg.norm(o.force)
    react = jnp.any(jnp.abs(o.xi) >= 1.0)
    better = fmag > s.peak_force
    return Summary(
        max_abs_e=jnp.maximum(s.max_abs_e, jnp.where(after, e_ax, 0.0)),
        max_abs_xi=jnp.maximum(s.max_abs_xi, jnp.where(after, xi_ax, 0.0)),
        max_abs_xi_all=jnp.maximum(s.max_abs_xi_all, jnp.max(jnp.abs(o.xi))),
        max_abs_e_all=jnp.maximum(s.max_abs_e_all, jnp.max(jnp.abs(o.e))),
        peak_force=jnp.where(better, fmag, s.peak_force),
        t_peak_force=jnp.where(better, o.t, s.t_peak_force),
        reaction_time=s.reaction_time + jnp.where(react, dt, 0.0),
        last_reaction_t=jnp.where(react, o.t, s.last_reaction_t),
        min_inv_cond=jnp.minimum(s.min_inv_cond, o.inv_cond),
        max_abs_u=jnp.maximum(s.max_abs_u, jnp.max(jnp.abs(o.u))),
        singular=s.singular | (o.inv_cond < SINGULAR_INV_COND),
        diverged=s.diverged | diverged,
    )


def _rollout(m, params: Params, cfg: Config):
    sid = _site_id(m, cfg.site)
    bid = int(np.asarray(m.site_bodyid)[sid])
    h = m.opt.timestep
    dt = h * cfg.substeps
    dtype = h.dtype
    d0 = mjx.make_data(m)
    d0 = jax.tree_util.tree_map(
        lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, d0
    )
    # The scan carries only the state (q, q̇): every other Data field is recomputed from it
    # each step (carrying and freezing the whole Data measured ≈ 4 % slower on arm3).
    x0 = (params.q0.astype(dtype), jnp.zeros(m.nv, dtype))

    def state(x):
        return d0.replace(qpos=x[0], qvel=x[1])

    def period(carry, i):
        x, summ, t_contact, env = carry
        t = i.astype(dtype) * dt
        d = _stages(m, state(x))
        p, J = _site_jac(m, d, sid, bid)
        M = mjx.full_m(m, d)
        L = _cholesky(M)
        st = _State(t=t, p=p, J=J, M=M, L=L, bias=d.qfrc_bias, q=d.qpos, qd=d.qvel)
        F = external_force(t, p, params, env[0])
        touched = jnp.linalg.norm(F) > params.impedance.contact_threshold
        t_contact = jnp.where((t_contact == jnp.inf) & touched, t, t_contact)
        if cfg.controller == "proposed":
            u, e, xi, rho = _proposed(m, d, st, params, cfg, sid, bid)
        else:
            imp = params.impedance
            if cfg.controller == "impedance":
                kp = imp.kp_high
            else:
                kp = jnp.where(t >= t_contact + imp.delay, imp.kp_low, imp.kp_high)
            u, e, xi, rho = _impedance(m, d, st, params, cfg, sid, bid, kp)
        pd = p - e
        inv_cond = _inv_cond(J)
        obs = Obs(
            t=t,
            p=p,
            pd=pd,
            e=e,
            xi=xi,
            rho=rho * jnp.ones(3, dtype),
            force=F,
            u=u,
            q=d.qpos,
            qd=d.qvel,
            inv_cond=inv_cond,
            surface=env[0],
        )
        d_new = _finish(m, d, u, F, J, L)
        env_new = _surface_step(env, F, t, t_contact, params.wall, h)

        def sub(c, j):
            xc, ec = c
            tj = t + j.astype(dtype) * h
            dc = _stages(m, state(xc))
            pj, Jj = _site_jac(m, dc, sid, bid)
            Fj = external_force(tj, pj, params, ec[0])
            ec = _surface_step(ec, Fj, tj, t_contact, params.wall, h)
            dn = _finish(m, dc, u, Fj, Jj, _cholesky(mjx.full_m(m, dc)))
            return ((dn.qpos, dn.qvel), ec), None

        x_new = (d_new.qpos, d_new.qvel)
        if cfg.substeps > 1:
            (x_new, env_new), _ = jax.lax.scan(sub, (x_new, env_new), jnp.arange(1, cfg.substeps))
        ok = (
            jnp.all(jnp.isfinite(x_new[0]))
            & jnp.all(jnp.isfinite(x_new[1]))
            & jnp.all(jnp.abs(x_new[1]) < MAX_JOINT_SPEED)
            & ~summ.diverged
        )
        # A diverged rollout is frozen at its last good state: flagged, never NaN.
        x_next = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), x_new, x)
        summ = _summary_update(summ, obs, params, dt, ~ok)
        out = obs if cfg.record == "full" else None
        # Keep the carry's dtypes: with x64 on, MJX's own constants are float64 and would
        # promote a float32 model's state (for true float32 arithmetic run without x64).
        carry_new = (x_next, summ, t_contact, env_new)
        carry_new = jax.tree_util.tree_map(lambda n, o: n.astype(o.dtype), carry_new, carry)
        if out is not None:
            out = jax.tree_util.tree_map(
                lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, out
            )
        return carry_new, out

    zero = jnp.zeros((), dtype)
    carry0 = (x0, _summary_init(dtype), jnp.asarray(jnp.inf, dtype), (zero, zero))
    (_, summ, _, _), obs = jax.lax.scan(period, carry0, jnp.arange(cfg.n_steps))
    return Rollout(obs=obs, summary=summ)


def _site_id(m, name: str) -> int:
    from mujoco.mjx._src import support

    sid = support.name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
    if sid < 0:
        raise ValueError(f"site {name!r} not found in the model")
    return sid


# ------------------------------------------------------------------------- public API

# Compiled rollouts, one per (model, cfg, batched). The model is closed over rather than
# traced: MJX's tree scans index the model's arrays, and as compile-time constants they
# fold away (measured: 1.7x faster on arm3, ~100x on the LWR4+ than a traced model).
# Params stay traced, so new gain values never recompile. The cache holds a reference to
# each model so that its id is never reused; ``clear_cache()`` empties it.
_COMPILED: dict = {}


def _compiled(m, cfg: Config, batched: bool):
    key = (id(m), cfg, batched)
    hit = _COMPILED.get(key)
    if hit is None or hit[0] is not m:

        def one(params):
            return _rollout(m, params, cfg)

        hit = (m, jax.jit(jax.vmap(one) if batched else one))
        _COMPILED[key] = hit
    return hit[1]


def clear_cache() -> None:
    """Forget every compiled rollout (and the models they hold)."""
    _COMPILED.clear()


def check_discretisation(k, rho_inf, dt, limit: float = DISCRETISATION_LIMIT) -> None:
    """Refuse a control period too coarse for the funnel (DESIGN.md §4).

    Inside the funnel the outer loop's slope is k·π²/(4ρ); a control period dt resolves
    it only while r = k·π²·dt/(4ρ∞) ≤ ``limit``. Raises ``ValueError`` saying which dt
    would do. Host-side; k, rho_inf broadcast.
    """
    k = np.asarray(k, dtype=float)
    rho_inf = np.asarray(rho_inf, dtype=float)
    r = k * np.pi**2 * dt / (4.0 * rho_inf)
    if np.any(r > limit):
        worst = np.unravel_index(np.argmax(r), r.shape) if r.ndim else ()
        kw = np.broadcast_to(k, r.shape)[worst]
        rw = np.broadcast_to(rho_inf, r.shape)[worst]
        dt_ok = limit * 4.0 * rw / (kw * np.pi**2)
        raise ValueError(
            f"dt = {dt:g} s is too coarse for k = {kw:g}, rho_inf = {rw:g}: "
            f"k*pi^2*dt/(4*rho_inf) = {np.max(r):.3g} > {limit:g}; "
            f"use dt <= {dt_ok:.3g} s (or physics substeps / a larger rho_inf)"
        )


def rollout(m, params: Params, cfg: Config) -> Rollout:
    """Simulate one closed-loop rollout (jitted; vmap over ``params`` for batches).

    Args:
      m: ``mjx.Model`` from ``make_model`` (its ``opt.timestep`` is the physics step).
      params: ``Params`` (unbatched leaves; see ``default_params``).
      cfg: ``Config`` (static).
    Returns:
      ``Rollout``: ``obs`` stacked over ``cfg.n_steps`` control periods (or None) and
      the ``Summary``.
    Raises:
      ValueError: on concrete bad input — gains (``law.validate_gains``), K_v ≤ 0, a
        control period too coarse for k and ρ∞ (``check_discretisation``), unknown site.
    """
    if _checks.is_concrete(params):
        _validate(m, params, cfg)
    return _compiled(m, cfg, batched=False)(params)


# The LWR4+ push test's start: the IK configuration at p_d = [-0.431, 0.6, 0.5] m
# closest to the paper's stated q (which does not reach p_d), = ``lwr.Q_PUSH`` [rad].
_LWR_Q_PUSH = (
    -0.8249655007733552,
    0.7904062172518136,
    -0.2278720545633772,
    -0.9677630366353934,
    -0.16534460314373392,
    0.16587831378621493,
    -0.15690509975429023,
)


def default_params(robot: str = "arm3", dtype=None, **overrides) -> Params:
    """The paper's reference case for ``robot`` as ``Params`` (float ``dtype`` leaves).

    arm3 (section 4.1): ρ0 = 0.02, ρ∞ = 1e-3, l = 20, k_s = 5, k = 0.3, K_v = 15 I,
    q(0) = [45, 53, −35.4] deg, the quintic from 0.549·1 to 0.249·1 m in 3 s, and the
    F_E = 10 N x-pulse at 0.95–1.05 s; no wall; impedance 28,000 → 600 N/m.
    lwr4plus (section 4.2): the stationary push test (see ``ppcr_jax.lwr``): the paper's
    gains ρ0 = 0.01, ρ∞ = 0.005, l = 20, k_s = 3, k = 0.4, K_v = diag(25, 50, 25, 25,
    2.5, 0.25, 0.025); p_d = [−0.431, 0.6, 0.5] m held from the IK configuration
    (e(0) = 0, so Remark 2 holds for any ρ0); a 10 N y-push from 0.5 s to 0.8 s with
    ~70 ms edges; λ = 0 (σ_min/σ_max of J = 0.21 there); impedance 10,073 → 204 N/m.
    Keyword ``overrides`` replace top-level fields of ``Params``.
    """
    dtype = jnp.dtype(dtype or jnp.result_type(float))
    spec = robots.spec(robot)
    x = np.array([1.0, 0.0, 0.0])
    if robot == "arm3":
        gains = law.Gains(k=0.3, k_s=5.0, rho0=0.02, rho_inf=1e-3, l=20.0)
        kv, q0 = np.full(3, 15.0), spec.q0
        task = Task(p0=np.full(3, 0.549), pf=np.full(3, 0.249), duration=3.0)
        impact = Impact(amplitude=10.0, direction=x, t_on=0.95, t_off=1.05, steepness=100.0)
        kp = (28000.0, 600.0)
    else:
        gains = law.Gains(k=0.4, k_s=3.0, rho0=0.01, rho_inf=0.005, l=20.0)
        kv, q0 = np.array([25.0, 50.0, 25.0, 25.0, 2.5, 0.25, 0.025]), np.array(_LWR_Q_PUSH)
        p = np.array([-0.431, 0.6, 0.5])
        task = Task(p0=p, pf=p, duration=1.0)
        y = np.array([0.0, 1.0, 0.0])
        impact = Impact(amplitude=10.0, direction=y, t_on=0.5, t_off=0.8, steepness=30.0)
        kp = (10073.0, 204.0)
    params = Params(
        gains=gains,
        kv=kv,
        g_scale=1.0,
        q0=q0,
        task=task,
        impact=impact,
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
        impedance=Impedance(
            kp_high=kp[0], kp_low=kp[1], delay=0.2, zeta=1.0, contact_threshold=0.01
        ),
        damping=0.0,
    )
    params = params._replace(**overrides)
    return jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), params)


class Terms(NamedTuple):
    """Model terms of (26)/(28) at one state, computed the way the controller does.

    p (3,) site position [m]; J (3, nv) translational site Jacobian; M (nv, nv);
    c_qr (nv,) = C(q, q̇)·v by polarisation ¼[b(q, q̇ + v) − b(q, q̇ − v)] [N·m];
    G (nv,) = b(q, 0) [N·m] in closed form (``_gravity``); jdot_v (3,) = J̇(q, q̇)·v
    (``mjx.jac_dot``, or ``jax.jvp`` of q ↦ J(q)v along q̇ with ``jdot="jvp"``).
    """

    p: jax.Array
    J: jax.Array
    M: jax.Array
    c_qr: jax.Array
    G: jax.Array
    jdot_v: jax.Array


def dynamics_terms(m, q, qd, v, site: str = "ee", jdot: str = "mjx") -> Terms:
    """The controller's engine quantities at state (q, q̇) for a velocity v (e.g. q̇_r).

    Exposed for oracle tests against MuJoCo C and Pinocchio; the rollout uses the same
    helpers. Args: m ``mjx.Model``; q (nq,), qd (nv,), v (nv,); jdot one of ``JDOTS``.
    Returns ``Terms``.
    """
    sid = _site_id(m, site)
    bid = int(np.asarray(m.site_bodyid)[sid])
    d = mjx.make_data(m).replace(qpos=q, qvel=qd)
    d = _stages(m, d)
    p, J = _site_jac(m, d, sid, bid)
    c = _coriolis_times(m, d, v)
    G = _gravity(m, d)
    if jdot not in JDOTS:
        raise ValueError(f"jdot must be one of {JDOTS}, got {jdot!r}")
    jd = _jdot_times(m, d, sid, bid, v, jdot)
    return Terms(p=p, J=J, M=mjx.full_m(m, d), c_qr=c, G=G, jdot_v=jd)


def _validate(m, params: Params, cfg: Config) -> None:
    law.validate_gains(params.gains)
    _checks.positive("kv", params.kv)
    if cfg.controller == "proposed":
        dt = float(np.asarray(m.opt.timestep)) * cfg.substeps
        check_discretisation(params.gains.k, params.gains.rho_inf, dt)
    nq = int(m.nq)
    if np.shape(params.q0)[-1:] != (nq,):
        raise ValueError(f"q0 must have shape (..., {nq}), got {np.shape(params.q0)}")
    _site_id(m, cfg.site)


def rollout_batch(m, params: Params, cfg: Config) -> Rollout:
    """``rollout`` vmapped over a leading batch axis of every ``params`` leaf (jitted once
    per batch size and ``cfg``; new values never recompile). Use ``broadcast`` to build
    the batch. Raises ``ValueError`` on concrete bad input, like ``rollout``."""
    if _checks.is_concrete(params):
        _validate(m, params, cfg)
    return _compiled(m, cfg, batched=True)(params)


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
        if rest:
            new = replace(sub, **{".".join(rest): value})
        else:
            new = jnp.asarray(value, jnp.asarray(sub).dtype)
        params = params._replace(**{head: new})
    return params
