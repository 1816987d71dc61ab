"""Reparametrisation θ ∈ R^p ↔ gains (k, k_s, ρ∞, kv, l): constraints by construction.

Constraints, enforced by construction (never a penalty), in the order kv → k → ρ∞:
  kv  a scale on the robot's K_v pattern, K_v = kv·``Robot.kv_pattern`` (arm3: pattern I,
      paper kv = 15; LWR4+: pattern diag(25, 50, 25, 25, 2.5, 0.25, 0.025), paper kv = 1),
      kv_min ≤ kv ≤ kv_max (kv_min = KV_MIN_FRACTION of the robot's default scale): the
      inner loop is explicit in K_v (the torque is computed from the velocity at the start
      of the period), so dt·λ_max(M⁻¹K_v) along the path
      must stay ≤ ``core.theorem1.INNER_LOOP_LIMIT`` (kv_max ≈ 18 for arm3 at 1 kHz;
      measured: kv = 25 chatters, kv ≥ 60 diverges).
  k   Theorem 1 (``theorem1``): k > k_min(kv) (or k_min(kv, k_s) for the "-ks" models),
      and k ≤ k_max = L·ρ∞_max/(h'(0)·dt) so that the discretisation limit
      ``core.theorem1.discretisation_ratio`` ≤ L can be met with ρ∞ ≤ ρ∞_max. Order:
      kv → k_s → k → ρ∞.
  ρ∞  discretisation k·h'(0)·dt/ρ∞ ≤ L ⇒ ρ∞ ≥ ρ∞_min(k); ρ∞ ≤ ρ∞_max = ρ0/2 (< ρ0).
  k_s, l  positive: g = exp(θ).
Every bounded gain is g = exp(log lo + (log hi − log lo)·sigmoid(θ)) with its (possibly
gain-dependent) bounds [lo, hi]: any θ lands in the feasible set.

Shapes: θ (p,) with p = len(problem.tune); gains5 (5,) in ``GAINS`` order.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ..core.theorem1 import discretisation_ratio
from .problem import GAINS, Problem
from .theorem1 import BOUND_EPS, KIND, Spec, _k_lo, _k_lo_jit

# k_s and l are only constrained to be positive (g = exp θ, one unit of θ = a factor e);
# the grid tuner spans these log ranges for them [1/s]:
GRID_RANGE = {"ks": (0.3, 60.0), "l": (2.0, 100.0)}
_EXP = ("ks", "l")


def _logbox(th, lo, hi):
    a, b = jnp.log(lo), jnp.log(hi)
    return jnp.exp(a + (b - a) * jax.nn.sigmoid(th))


def _gains5(theta, spec: Spec, names: tuple, theorem1: str):
    """θ (p,) → (k, k_s, ρ∞, kv, l) (5,), inside the feasible set for every θ."""
    th = dict(zip(names, [theta[i] for i in range(len(names))], strict=True))
    fx = spec.fixed
    kv = _logbox(th["kv"], spec.kv_lo, spec.kv_hi) if "kv" in th else fx[3]
    ks = jnp.exp(th["ks"]) if "ks" in th else fx[1]
    if "k" in th:
        # k_lo ≤ the plain (17) bound < k_hi whenever make_problem found k's box non-empty
        k_lo = jnp.minimum(_k_lo(spec, names, theorem1, kv, ks), spec.k_hi * (1 - 1e-6))
        k = _logbox(th["k"], k_lo, spec.k_hi)
    else:
        k = fx[0]
    if "rho_inf" in th:
        # the ratio is k·h'(0)·dt/ρ∞, so ratio ≤ L ⇔ ρ∞ ≥ ratio(k, L, dt)
        r_lo = discretisation_ratio(k, spec.limit, spec.dt, KIND) * (1.0 + BOUND_EPS)
        rho_inf = _logbox(th["rho_inf"], r_lo, spec.rho_inf_hi)
    else:
        rho_inf = fx[2]
    l = jnp.exp(th["l"]) if "l" in th else fx[4]
    return jnp.stack([k, ks, rho_inf, kv, l])


@functools.partial(jax.jit, static_argnames=("names", "theorem1"))
def _gains5_jit(theta, spec, names, theorem1):
    return _gains5(theta, spec, names, theorem1)


@functools.partial(jax.jit, static_argnames=("names", "theorem1"))
def _gains5_rows(thetas, spec, names, theorem1):
    return jax.vmap(lambda th: _gains5(th, spec, names, theorem1))(thetas)


@functools.partial(jax.jit, static_argnames=("names", "theorem1"))
def _gains5_jac(theta, spec, names, theorem1):
    f = lambda th: _gains5(th, spec, names, theorem1)  # noqa: E731
    return f(theta), jax.jacfwd(f)(theta)


def _as_dict(g5) -> dict:
    return {name: float(v) for name, v in zip(GAINS, np.asarray(g5), strict=True)}


def to_gains(problem: Problem, theta) -> dict:
    """Map unconstrained ``theta`` (p,) to the gains dict {k, ks, rho_inf, kv, l}."""
    th = jnp.asarray(theta, jnp.float64).reshape(len(problem.tune))
    return _as_dict(_gains5_jit(th, problem.spec, problem.tune, problem.theorem1))


def _bounds(problem: Problem, g: dict) -> dict:
    """{gain: (lo, hi)} of each tuned bounded gain at the gains ``g`` (host); k_s and l
    (positive, unbounded) get their ``GRID_RANGE``."""
    sp = problem.spec
    out = {}
    for name in problem.tune:
        if name == "kv":
            out[name] = (float(sp.kv_lo), float(sp.kv_hi))
        elif name == "k":
            lo = _k_lo_jit(
                sp, problem.tune, problem.theorem1, jnp.float64(g["kv"]), jnp.float64(g["ks"])
            )
            lo = min(float(lo), float(sp.k_hi) * (1 - 1e-6))
            out[name] = (lo, float(sp.k_hi))
        elif name == "rho_inf":
            lo = discretisation_ratio(g["k"], float(sp.limit), problem.dt, KIND)
            lo = float(lo) * (1 + BOUND_EPS)
            out[name] = (lo, float(sp.rho_inf_hi))
        else:
            out[name] = GRID_RANGE[name]
    return out


def _fractions(problem: Problem, g: dict) -> dict:
    """Log-box fraction u ∈ [0, 1] of each tuned gain (0: at its lower bound)."""
    out = {}
    for name, (lo, hi) in _bounds(problem, g).items():
        out[name] = (math.log(g[name]) - math.log(lo)) / (math.log(hi) - math.log(lo))
    return out


def to_theta(problem: Problem, gains: dict, clip: float = 1e-4) -> np.ndarray:
    """Inverse of ``to_gains`` (bounded gains: box fractions clipped to [clip, 1 − clip],
    so a gain outside its box is projected onto it; k_s, l: θ = log g). Gains not given
    take the problem's fixed (paper) values; ``clip`` may be a {gain: clip} dict."""
    g = _as_dict(problem.spec.fixed)
    g.update({k: float(v) for k, v in gains.items()})
    theta = []
    for name in problem.tune:  # in order: the bounds of later gains use earlier ones
        if name in _EXP:
            theta.append(math.log(g[name]))
            continue
        c = clip.get(name, 1e-4) if isinstance(clip, dict) else clip
        lo, hi = _bounds(problem, g)[name]
        u = (math.log(g[name]) - math.log(lo)) / (math.log(hi) - math.log(lo))
        u = min(max(u, c), 1.0 - c)
        g[name] = math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
        theta.append(math.log(u / (1.0 - u)))
    return np.array(theta)


def _u_to_theta(problem: Problem, U):
    """Grid coordinates U (..., p) in [0, 1] → θ: logit for bounded gains, the log of
    ``GRID_RANGE`` for k_s and l."""
    U = np.asarray(U, dtype=float)
    th = np.empty_like(U)
    for j, name in enumerate(problem.tune):
        if name in _EXP:
            lo, hi = GRID_RANGE[name]
            th[..., j] = math.log(lo) + U[..., j] * (math.log(hi) - math.log(lo))
        else:
            u = np.clip(U[..., j], 1e-6, 1 - 1e-6)
            th[..., j] = np.log(u / (1.0 - u))
    return th


def _theta_to_u(problem: Problem, theta):
    theta = np.asarray(theta, dtype=float)
    U = np.empty_like(theta)
    for j, name in enumerate(problem.tune):
        if name in _EXP:
            lo, hi = GRID_RANGE[name]
            U[..., j] = (theta[..., j] - math.log(lo)) / (math.log(hi) - math.log(lo))
        else:
            U[..., j] = 1.0 / (1.0 + np.exp(-theta[..., j]))
    return U
