"""Theorem-1 and discretisation algebra of the tuner (host and traced, float64).

Theorem 1 (17): Δ(F_target) < h_M·k, Δ(F) = F·δ(kv) the velocity-level disturbance of
(38)-(40) on the impact axis (see ``THEOREM1_MODELS``), so k > k_min(kv) = F_target·δ(kv)/h_M;
with the −k_s·ξ term of (16) kept (the default "dynamic-ks"), k > k_min(kv, k_s) =
F_target·δ(kv)/b(k_s·c), ρ∞ ≥ c·k the discretisation bound (``_b_ks``). The discretisation
limit of the outer loop is ``core.theorem1.discretisation_ratio(k, ρ∞, dt)`` ≤
``DISCRETISATION_LIMIT``; h_M is ``core.law.h_max(KIND)``. The tuner's rollouts use the sine
transformation (``KIND``; ``_b_ks`` is its closed form).

Units: N, m, s; k [m/s], k_s [1/s], ρ∞ [m], kv [a scale on the robot's K_v pattern], δ [m/s
per N].
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from .. import engine
from ..core import law
from ..core.theorem1 import discretisation_ratio

# How Δ(F) = F·δ(kv), the axis component of the velocity-level disturbance J d_p of (40),
# is computed along the nominal path (arm at the IK of p_d(t)) for the scenario's pulse:
#   "static"  the paper's steady state d_p ≈ K_v⁻¹ Jᵀ F(t) of (38)-(40):
#             δ = max_t |F(t)|/F_E · nᵀ J K_v⁻¹ Jᵀ n  (the definition);
#   "dynamic" d_p from the linearised inner loop (29), M ḋ_p = −K_v d_p + Jᵀ F(t),
#             integrated with the simulator's explicit step (the actual d of (40));
#   "off"     no Theorem-1 constraint; k only has a search box k ≥ K_OFF_FRACTION·k_min
#             (static δ), i.e. F_pred ≥ F_target/4. F_pred is still reported.
# "static-ks" and "dynamic-ks" take the same Δ but keep the −k_s·ξ term of (16) that the
# proof of Theorem 1 drops: at |ξ| = ζ, ρ·ξ̇ = −k·h(ζ) − k_s·ρ·ζ + d with ρ ≥ ρ∞, so
# {|ξ| ≤ ζ} is invariant whenever Δ ≤ k·h(ζ) + k_s·ρ∞·ζ, and the condition becomes
#             Δ < max_ζ [k·h(ζ) + k_s·ρ∞·ζ] = k·b(k_s·ρ∞/k)      (b(0) = h_M: (17)),
# a sufficient condition of the same proof, never weaker than (17). It matters once k_s
# is large (1500 N/m needs k_s ≈ 20 1/s, where plain (17) is ≈ 5 % conservative).
THEOREM1_MODELS = ("static", "dynamic", "static-ks", "dynamic-ks", "off")
# The linearised inner loop (no C(q, q̇)·d_p, nominal path) under-predicts the closed
# loop's measured peak axis disturbance (J s_q)·n by 0.4 % (paper gains, 10.7 N:
# 0.022389 vs 0.022487 m/s per N); "dynamic" inflates δ by 1 % to stay on the safe side.
DYNAMIC_MARGIN = 1.01
DEFAULT_THEOREM1 = "dynamic-ks"
# iterations of k ← F·δ/b(k_s·ρ∞/k) from k = F·δ/h_M when ρ∞ is fixed: every iterate is
# an upper bound of the exact k_min (the map is monotone), 6 reach it to < 1e-6.
KS_FIXED_POINT_ITERS = 6
K_OFF_FRACTION = 0.25  # lower end of k's search box when Theorem 1 is off
BOUND_EPS = 1e-9  # relative slack so that rounding never crosses a ≤ constraint
KIND = "sine"  # the transformation of the tuner's rollouts (``Config.kind``'s default)


class Spec(NamedTuple):
    """Dynamic data of the reparametrisation (float64 array leaves; built by
    ``problem.make_problem``). Units: N, s, m, m/s; W control periods of the pulse window,
    nv joints."""

    f_guard: jax.Array  # force that Theorem 1 must cover (= target threshold) [N]
    dt: jax.Array  # control period [s]
    limit: jax.Array  # the limit on ``discretisation_ratio(k, ρ∞, dt)`` (``delay_limits``) [–]
    rho0: jax.Array  # ρ0 [m]
    rho_inf_hi: jax.Array  # upper end of ρ∞'s box [m]
    k_hi: jax.Array  # upper end of k's box [m/s]
    kv_lo: jax.Array  # lower end of kv's box [–, scale of the K_v pattern]
    kv_hi: jax.Array  # upper end of kv's box (inner-loop limit) [–]
    fixed: jax.Array  # (5,) values of GAINS used when not tuned (kv: scale)
    kv_pattern: jax.Array  # (nv,) the robot's K_v pattern: K_v = kv·kv_pattern
    jtn: jax.Array  # (W, nv) J(q_t)ᵀ n over the pulse window
    minv: jax.Array  # (W, nv, nv) M(q_t)⁻¹
    pulse: jax.Array  # (W,) |F(t)| / F_E
    h_m: jax.Array  # h_M = max |h| of the transformation ``KIND`` [–]


class Posed(Protocol):
    """What this module reads of a ``problem.Problem``: its ``spec`` and Theorem-1 model."""

    spec: Spec
    theorem1: str


def _delta_model(theorem1: str) -> str:
    """The Δ model ("static"/"dynamic") of a ``THEOREM1_MODELS`` name ("off": static)."""
    return "dynamic" if theorem1.startswith("dynamic") else "static"


def _keeps_ks(theorem1: str) -> bool:
    return theorem1.endswith("-ks")


def _b_ks(a):
    """b(a) = max over ζ ∈ [0, 1] of h(ζ) + a·ζ for the sine h; b(0) = h_M = π/4.

    The maximiser solves h'(ζ) = (π²/4)·cos(πζ) = −a: ζ* = arccos(−4a/π²)/π (clipped a hair
    inside [−1, 1] so the derivative stays finite; clipping only lowers b, i.e. is safe)."""
    c = jnp.clip(-4.0 * a / jnp.pi**2, -1.0 + 1e-9, 1.0)
    z = jnp.arccos(c) / jnp.pi
    return law.h(z, KIND) + a * z


def _k_lo(spec: Spec, names: tuple, theorem1: str, kv, ks):
    """Lower end of k's box: Theorem 1 at the target force (see ``THEOREM1_MODELS``)."""
    if theorem1 == "off":
        delta = _delta_unit(kv * spec.kv_pattern, spec, "static")
        return K_OFF_FRACTION * spec.f_guard * delta / spec.h_m
    need = spec.f_guard * _delta_unit(kv * spec.kv_pattern, spec, _delta_model(theorem1))
    if not _keeps_ks(theorem1):
        return need / spec.h_m * (1.0 + BOUND_EPS)
    if "rho_inf" in names:  # ρ∞ ≥ c·k (discretisation): worst case ρ∞ = c·k
        c = discretisation_ratio(1.0, spec.limit, spec.dt, KIND) * (1.0 + BOUND_EPS)
        return need / _b_ks(ks * c) * (1.0 + BOUND_EPS)
    k = need / spec.h_m
    for _ in range(KS_FIXED_POINT_ITERS):
        k = need / _b_ks(ks * spec.fixed[2] / k)
    return k * (1.0 + BOUND_EPS)


@functools.partial(jax.jit, static_argnames=("names", "theorem1"))
def _k_lo_jit(spec, names, theorem1, kv, ks):
    return _k_lo(spec, names, theorem1, kv, ks)


def _delta_unit(kv_vec, spec: Spec, model: str):
    """δ(kv) = Δ(F)/F: max over the window of the axis disturbance per newton."""
    if _delta_model(model) == "dynamic":

        def step(s, inp):
            jtn, minv, f = inp
            d = jnp.dot(jtn, s)
            return s + spec.dt * (minv @ (jtn * f - kv_vec * s)), d

        s0 = jnp.zeros_like(kv_vec)
        _, d = jax.lax.scan(step, s0, (spec.jtn, spec.minv, spec.pulse))
        return DYNAMIC_MARGIN * jnp.max(jnp.abs(d))
    return jnp.max(spec.pulse * jnp.sum(spec.jtn**2 / kv_vec, axis=-1))


def _delta_jit(kv_vec, spec, model):
    """Jitted ``_delta_unit`` through ``engine.program``; ``model`` is normalised first, so
    that each Δ model compiles once whatever Theorem-1 name a caller passes. Δ needs no MJX
    model (the path data are in ``spec``), so the program is keyed on no model/config."""
    model = _delta_model(model)

    def make():
        return jax.jit(functools.partial(_delta_unit, model=model))

    return engine.program(None, None, f"tuning.delta.{model}", make)(kv_vec, spec)


def predicted_threshold(problem: Posed, g: dict, model: str | None = None) -> float:
    """Theorem 1's threshold [N] for ``model`` (default: the problem's; "off": static):
    F_pred = h_M·k/δ(kv), or k·b(k_s·ρ∞/k)/δ(kv) for the "-ks" models."""
    model = model or ("static" if problem.theorem1 == "off" else problem.theorem1)
    kv_vec = jnp.asarray(g["kv"] * np.asarray(problem.spec.kv_pattern))
    d = float(_delta_jit(kv_vec, problem.spec, model))
    if _keeps_ks(model):
        return g["k"] * float(_b_ks(g["ks"] * g["rho_inf"] / g["k"])) / d
    return float(problem.spec.h_m) * g["k"] / d


def _kv_for_theorem1(problem: Posed, k: float, model=None, factor: float = 1.0) -> float:
    """Smallest kv in [kv_lo, kv_hi] with factor·F_target·δ(kv) < h_M·k (δ decreases with
    kv); bisection."""
    sp = problem.spec
    model = model or problem.theorem1
    need = float(sp.h_m) * k / (factor * float(sp.f_guard))

    def delta(kv):
        return float(_delta_jit(jnp.asarray(kv * np.asarray(sp.kv_pattern)), sp, model))

    lo, hi = float(sp.kv_lo), float(sp.kv_hi)
    if delta(lo) < need:
        return lo
    if delta(hi) >= need:
        return hi  # empty box: reported by _prior_constraints
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if delta(mid) < need else (mid, hi)
    return hi * (1 + BOUND_EPS)
