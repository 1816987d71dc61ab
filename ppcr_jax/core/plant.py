"""The plant that differs from the controller's model: payload, link inertials, friction,
torque and rate limits, control delay, encoder quantisation and noise (pure jnp).

The controller keeps its nominal model (the robot file, plus the payload where it is
known); the plant gets the perturbations below as ``Plant`` leaves of ``Params.plant``.
They are data, not program: a sweep or a tuner over them never recompiles, and gradients
flow through the continuous ones. ``Params.plant = None`` (the default) is the ideal plant
of the paper and runs the very same program as before; any ``Plant`` (even ``ideal``)
runs the perturbed loop, whose only static addition is ``Config.max_delay`` (D).

One control period i (t = i·dt) of the perturbed loop, in this order (both JAX engines and
the MuJoCo C oracle implement exactly this):

1. **Measure** (``measure``): n = ``noise(seed, i)`` (2, nv) standard normal;
   q_m = Q(q + σ_q n₀) with Q(x) = δ·round(x/δ) the encoder quantum δ = ``q_step`` (none
   when δ = 0). q̇_m = q̇ + σ_q̇ n₁ when ``qd_filter_hz`` = 0, else the first-order low-pass
   filtered finite difference v_i = a·v_{i−1} + (1 − a)(q_m,i − q_m,i−1)/dt,
   a = exp(−2π f_c dt), with v_{−1} = 0 and q_m,−1 = q_m,0 (the arm starts at rest).
2. **Control**: the controller computes u_cmd from (t, q_m, q̇_m) with its model.
3. **Actuate** (``actuate``): u_del = u_cmd,i−d for the delay d = ``delay`` ∈ {0..D}
   control periods (commands before the first one equal the first: the arm was held by it);
   the rate limit u_r = clip(u_del, u_prev − ρ̇ dt, u_prev + ρ̇ dt) (ρ̇ = ``tau_rate``; none
   at i = 0), then saturation u = clip(u_r, −τ_max, τ_max); u_prev ← u.
4. **Plant**: each physics step of the period, M_p(q) q̈ = u − τ_f(q̇) − b_p(q, q̇) + Jᵀ F
   with the plant's own inertia M_p and bias b_p (payload, link scales, armature added)
   at the *true* state, and the friction (``friction``)
   τ_f = viscous·q̇ + coulomb·tanh(q̇/w), w = ``friction_width`` (a smooth Coulomb
   model, so that the loop stays differentiable; tanh(q̇/w) is within 1 % of sign(q̇) for
   |q̇| > 2.65 w). Friction is *linearly implicit*: with its slope
   D_f = ∂τ_f/∂q̇ = viscous + (coulomb/w)·(1 − tanh²(q̇/w)) (``friction_slope``) at the
   start of the step, (M_p + h·diag(D_f)) q̈ = u − τ_f(q̇) − b_p + JᵀF, q̇' = q̇ + h q̈
   (MuJoCo's implicit damping, applied to the friction's local slope). Explicit, a joint
   whose h·D_f/M_jj exceeds 2 oscillates from step to step around q̇ = 0 (the LWR4+'s
   last link at w = 0.02 rad/s: h·c/(w·M₇₇) ≈ 12); implicit it sticks, as the real joint
   does. The robot file's own joint damping stays explicit (``robots.contract``).
5. **Flag**: a joint speed |q̇_j| > ``speed_limit_j`` at any period sets
   ``PlantSummary.over_speed``; time with any |u_r,j| > τ_max,j is the saturation time.

Units: kg, m, s, N·m, rad. The payload's centre of mass and principal axes are in the
frame of the end-effector site (``Config.site``, "the flange").
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "FIELDS_PER_JOINT",
    "Plant",
    "PlantSummary",
    "actuate",
    "friction",
    "friction_slope",
    "ideal",
    "measure",
    "noise",
    "noise_table",
    "quantise",
    "validate",
]


class Plant(NamedTuple):
    """How the plant differs from the controller's model (float leaves; vmap over any).

    Attributes (nv = number of joints):
      payload_mass () [kg]: a rigid payload fixed to the end-effector site.
      payload_com (3,) [m]: its centre of mass in the site frame.
      payload_inertia (3,) [kg·m²]: its principal moments about its com, axes along the
        site frame's (0: a point mass).
      payload_known () ∈ [0, 1]: the fraction of the payload the controller's model
        includes (0: unknown to the controller, the default; 1: known).
      link_scale (nv,): scale of link j's mass and rotational inertia (com unchanged;
        link j is the body that joint j moves, with its welded children).
      armature (nv,) [kg·m²]: rotor inertia added to the plant's M diagonal.
      viscous (nv,) [N·m·s/rad]; coulomb (nv,) [N·m]; friction_width () [rad/s].
      tau_max (nv,) [N·m] (inf: no limit); tau_rate (nv,) [N·m/s] (inf: no limit).
      speed_limit (nv,) [rad/s] (inf: no limit; exceeding it is flagged, not enforced).
      delay () control periods, an integer-valued float in 0..``Config.max_delay``.
      q_step () [rad]: encoder quantum δ (2π/counts per turn; 0: no quantisation).
      q_noise () [rad], qd_noise () [rad/s]: σ of white noise on q and on q̇.
      qd_filter_hz () [Hz]: 0 = q̇ measured (true q̇ + noise); > 0 = q̇ from the filtered
        finite difference of the measured q with this cut-off.
      seed () integer-valued float: the noise stream of this rollout (reproducible).
    """

    payload_mass: jax.Array
    payload_com: jax.Array
    payload_inertia: jax.Array
    payload_known: jax.Array
    link_scale: jax.Array
    armature: jax.Array
    viscous: jax.Array
    coulomb: jax.Array
    friction_width: jax.Array
    tau_max: jax.Array
    tau_rate: jax.Array
    speed_limit: jax.Array
    delay: jax.Array
    q_step: jax.Array
    q_noise: jax.Array
    qd_noise: jax.Array
    qd_filter_hz: jax.Array
    seed: jax.Array


# The leaves with one entry per joint (the rest are scalars, payload_com/inertia (3,)).
FIELDS_PER_JOINT = (
    "link_scale",
    "armature",
    "viscous",
    "coulomb",
    "tau_max",
    "tau_rate",
    "speed_limit",
)
# Default width of the smooth Coulomb model [rad/s]: tanh(q̇/w) reaches 99 % of the
# Coulomb torque at 0.053 rad/s, well below the joint speeds of a task (0.1–1 rad/s). Its
# slope coulomb/w near rest is integrated implicitly (step 4 above), so a narrower width
# stays stable too; it only makes the loop's derivatives steeper.
FRICTION_WIDTH = 0.02


class PlantSummary(NamedTuple):
    """Reductions over a perturbed rollout (``Rollout.plant``).

    saturation_time () [s]: time with any joint's (rate-limited) command beyond τ_max.
    rate_limited_time () [s]: time with any joint's command changed by the rate limit.
    max_speed_ratio (): max over time and joints of |q̇_j| / speed_limit_j (0: no limits).
    over_speed (): bool, max_speed_ratio > 1.
    max_abs_u_cmd () [N·m]: max |u_cmd,j| the controller asked for (before the limits).
    max_abs_e_settled () [m]: max ‖e‖∞ after the funnel's transient and before the pulse,
      t ∈ [``SETTLE_RHO_TAU``/l, t_on) (the tracking error of normal operation; 0 if that
      window is empty).
    max_abs_xi_before (): max |ξ_i| before the pulse, t < t_on (≥ 1: the plant leaves
      the funnel with no impact at all — no nominal mode left).
    """

    saturation_time: jax.Array
    rate_limited_time: jax.Array
    max_speed_ratio: jax.Array
    over_speed: jax.Array
    max_abs_u_cmd: jax.Array
    max_abs_e_settled: jax.Array
    max_abs_xi_before: jax.Array


# "After the funnel's transient": t ≥ 5/l, where ρ(t) − ρ∞ has fallen to e⁻⁵ < 0.7 % of
# ρ0 − ρ∞.
SETTLE_RHO_TAU = 5.0


def ideal(nv: int, dtype=None, **overrides) -> Plant:
    """The plant equal to the model (no payload, scales 1, no friction, no limits, no delay,
    no noise), with ``overrides`` of any field (broadcast to its shape)."""
    dtype = jnp.dtype(dtype or jnp.result_type(float))
    inf = np.full(nv, np.inf)
    base = dict(
        payload_mass=0.0,
        payload_com=np.zeros(3),
        payload_inertia=np.zeros(3),
        payload_known=0.0,
        link_scale=np.ones(nv),
        armature=np.zeros(nv),
        viscous=np.zeros(nv),
        coulomb=np.zeros(nv),
        friction_width=FRICTION_WIDTH,
        tau_max=inf,
        tau_rate=inf,
        speed_limit=inf,
        delay=0.0,
        q_step=0.0,
        q_noise=0.0,
        qd_noise=0.0,
        qd_filter_hz=0.0,
        seed=0.0,
    )
    unknown = set(overrides) - set(base)
    if unknown:
        raise ValueError(f"unknown plant field(s) {sorted(unknown)}; known: {list(Plant._fields)}")
    base.update(overrides)
    shapes = {f: np.shape(v) for f, v in base.items()}
    return Plant(
        **{
            f: jnp.asarray(np.broadcast_to(np.asarray(v, float), shapes[f]), dtype)
            for f, v in base.items()
        }
    )


def validate(plant: Plant, nv: int, max_delay: int, dt: float | None = None) -> None:
    """Host-side check of a concrete ``Plant`` (any leading batch axes): ``ValueError``
    naming the field and what is allowed. ``dt``: the control period [s], for the
    delay/filter checks."""
    P = {f: np.asarray(getattr(plant, f), dtype=float) for f in Plant._fields}
    for f in FIELDS_PER_JOINT:
        if P[f].shape[-1:] != (nv,):
            raise ValueError(f"plant.{f} must have {nv} entries (one per joint), got {P[f].shape}")
    for f in ("payload_com", "payload_inertia"):
        if P[f].shape[-1:] != (3,):
            raise ValueError(f"plant.{f} must have 3 entries, got shape {P[f].shape}")

    def need(cond, field, allowed):
        if not np.all(cond):
            bad = P[field][~np.broadcast_to(cond, P[field].shape)]
            raise ValueError(f"plant.{field} must be {allowed}, got {bad.ravel()[:3].tolist()}")

    finite = ("payload_mass", "payload_com", "payload_inertia", "link_scale", "armature")
    for f in finite + ("viscous", "coulomb", "q_step", "q_noise", "qd_noise", "seed"):
        need(np.isfinite(P[f]), f, "finite")
    for f in ("payload_mass", "payload_inertia", "armature", "viscous", "coulomb"):
        need(P[f] >= 0, f, ">= 0")
    for f in ("q_step", "q_noise", "qd_noise", "qd_filter_hz"):
        need(P[f] >= 0, f, ">= 0")
    need(P["link_scale"] > 0, "link_scale", "> 0")
    need((P["payload_known"] >= 0) & (P["payload_known"] <= 1), "payload_known", "in [0, 1]")
    need(P["friction_width"] > 0, "friction_width", "> 0 [rad/s]")
    for f in ("tau_max", "tau_rate", "speed_limit"):
        need(P[f] > 0, f, "> 0 (inf: no limit)")
    need(P["delay"] == np.round(P["delay"]), "delay", "a whole number of control periods")
    need(
        (P["delay"] >= 0) & (P["delay"] <= max_delay),
        "delay",
        f"in 0..{max_delay} control periods (Config.max_delay = {max_delay}; raise it for "
        "longer delays)",
    )
    need(P["seed"] == np.round(P["seed"]), "seed", "a whole number")
    need((P["seed"] >= 0) & (P["seed"] < 2**24), "seed", "in [0, 2**24)")
    I = P["payload_inertia"]
    tri = (I[..., 0] + I[..., 1] >= I[..., 2]) & (I[..., 1] + I[..., 2] >= I[..., 0])
    tri &= I[..., 0] + I[..., 2] >= I[..., 1]
    if not np.all(tri):
        raise ValueError(
            "plant.payload_inertia must satisfy the triangle inequality of principal moments "
            f"(I1 + I2 >= I3, ...), got {I.reshape(-1, 3)[~tri.ravel()][0].tolist()}"
        )


def friction(plant: Plant, qd):
    """Joint friction torque τ_f = viscous·q̇ + coulomb·tanh(q̇/w) (nv,) [N·m], opposing
    the motion (the plant's equation subtracts it). qd (nv,) [rad/s]."""
    return plant.viscous * qd + plant.coulomb * jnp.tanh(qd / plant.friction_width)


def friction_slope(plant: Plant, qd):
    """D_f = ∂τ_f/∂q̇ = viscous + (coulomb/w)·(1 − tanh²(q̇/w)) (nv,) [N·m·s/rad], ≥ 0:
    the diagonal that each physics step integrates implicitly (module docstring, step 4)."""
    w = plant.friction_width
    th = jnp.tanh(qd / w)
    return plant.viscous + plant.coulomb / w * (1.0 - th * th)


def quantise(x, step):
    """δ·round(x/δ) where δ = ``step`` > 0, x where δ = 0 (no quantisation)."""
    safe = jnp.where(step > 0, step, 1.0)
    return jnp.where(step > 0, safe * jnp.round(x / safe), x)


def _key(seed, i):
    k = jax.random.key(jnp.asarray(seed).astype(jnp.uint32))
    return jax.random.fold_in(k, jnp.asarray(i).astype(jnp.uint32))


def noise(seed, i, nv: int, dtype):
    """The standard-normal draws of control period i of the stream ``seed``: (2, nv)
    (row 0 for q, row 1 for q̇). The same numbers whatever the batch or the engine."""
    return jax.random.normal(_key(seed, i), (2, nv), dtype)


def noise_table(seed: int, n_steps: int, nv: int, dtype=np.float64) -> np.ndarray:
    """``noise(seed, i)`` for i = 0..n_steps−1 as numpy, (n_steps, 2, nv) (the oracle's
    copy of the engine's draws)."""
    dt = jnp.dtype(dtype)
    fn = jax.jit(jax.vmap(lambda i: noise(float(seed), i, nv, dt)))
    return np.asarray(fn(jnp.arange(n_steps)), dtype=dtype)


def measure(plant: Plant, q, qd, n, prev, i, dt):
    """What the controller measures at period i. q (nq,) [rad], qd (nv,) [rad/s]: the true
    state; n (2, nv): ``noise(seed, i)``; prev = (q_m,i−1 (nq,), v_{i−1} (nv,)) from the
    previous call (anything at i = 0); dt: the control period [s].
    Returns ((q_m, q̇_m), prev') with prev' = (q_m, v_i)."""
    q_m = quantise(q + plant.q_noise * n[0], plant.q_step)
    q_prev, v_prev = prev
    first = i == 0
    raw = jnp.where(first, jnp.zeros_like(q_m), (q_m - jnp.where(first, q_m, q_prev)) / dt)
    a = jnp.exp(-2.0 * jnp.pi * plant.qd_filter_hz * dt)
    v = a * jnp.where(first, jnp.zeros_like(v_prev), v_prev) + (1.0 - a) * raw
    qd_m = jnp.where(plant.qd_filter_hz > 0, v, qd + plant.qd_noise * n[1])
    return (q_m, qd_m), (q_m, v)


def actuate(plant: Plant, u_cmd, buf, u_prev, i, dt):
    """Delay, rate-limit and saturate the controller's command. u_cmd (nv,) [N·m]; buf
    (D, nv): the last D commands, newest first (anything at i = 0); u_prev (nv,): the
    torque applied in the previous period (anything at i = 0).
    Returns (u (nv,), buf' (D, nv), rate_limited (), saturated ())."""
    first = i == 0
    D = buf.shape[0]
    if D:
        buf = jnp.where(first, jnp.broadcast_to(u_cmd, buf.shape), buf)
        cand = jnp.concatenate([u_cmd[None], buf], axis=0)  # (D + 1, nv): u_i, u_i−1, ...
        d = jnp.clip(jnp.round(plant.delay), 0, D).astype(jnp.int32)
        onehot = (jnp.arange(D + 1) == d).astype(u_cmd.dtype)
        u_del = jnp.sum(onehot[:, None] * cand, axis=0)
        buf = cand[:-1]
    else:
        u_del = u_cmd
    u_prev = jnp.where(first, u_del, u_prev)
    step = plant.tau_rate * dt
    u_r = jnp.clip(u_del, u_prev - step, u_prev + step)
    u = jnp.clip(u_r, -plant.tau_max, plant.tau_max)
    rate_limited = jnp.any(u_r != u_del)
    saturated = jnp.any(jnp.abs(u_r) > plant.tau_max)
    return u, buf, rate_limited, saturated
