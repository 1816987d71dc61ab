"""The control law of the paper as pure ``jax.numpy`` functions (no MuJoCo import).

Equation numbers refer to Doulgeri, Karayiannidis et al., *Robot Control for Task
Performance and Enhanced Safety under Impact*. Every function is
unbatched and elementwise in its array arguments: batch with ``jax.vmap`` (or plain
broadcasting) at the call site. Units: time in s, errors in m (or the task's unit),
velocities in m/s; ξ is dimensionless.

Symbols
-------
ρ(t)          performance function (3), ``performance``
α(t)          = −ρ̇/ρ, ``alpha``                                           (after (14))
ξ             = e/ρ, modulated error                                     (sec. 2.1)
T(ξ)          saturated transformation (4)-(6), ``transform``
V(ξ)          = T², potential (7)-(8), ``potential``
h(ξ)          = T'·T = ½ dV/dξ (9), (13), ``h``
h_M           = max |h| (12), ``h_max``
u             scalar law (14), ``scalar_control``
v_r           reference velocity per task axis (27), ``reference_velocity``
ζ1 < ζ2       roots of h(|ξ|) = Δ/k, Theorem 1 (17)-(24), ``theorem1.invariant_set``

Transformation kinds (static, a Python string):

``"sine"``  T = sin(πξ/2) on [−1, 1], ±1 outside (6); h = (π/4) sin(πξ) (13); h_M = π/4.
``"cubic"`` T = (3ξ − ξ³)/2 on [−1, 1], ±1 outside. It satisfies (4)-(5): T(0) = 0,
            T' = 3(1 − ξ²)/2 > 0 on D, T'' = −3ξ < 0 on (0, 1), and T'(±1) = 0, so V = T²
            is C¹ at |ξ| = 1 as (7) requires. h = (3/4)(1 − ξ²)(3ξ − ξ³),
            h_M = (3/4)·max_x (3x − 4x³ + x⁵) at x*² = (6 − √21)/5.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import trig

__all__ = [
    "KINDS",
    "Gains",
    "alpha",
    "alpha_dot",
    "h",
    "h_dot",
    "h_max",
    "mode",
    "performance",
    "performance_dot",
    "performance_ddot",
    "potential",
    "reference_velocity",
    "reference_velocity_dot",
    "scalar_control",
    "transform",
    "transform_prime",
    "validate_gains",
]

KINDS = ("sine", "cubic")

_CUBIC_XSTAR = math.sqrt((6.0 - math.sqrt(21.0)) / 5.0)
_H_MAX = {
    "sine": math.pi / 4.0,
    "cubic": 0.75 * (3 * _CUBIC_XSTAR - 4 * _CUBIC_XSTAR**3 + _CUBIC_XSTAR**5),
}
# argmax of h on [0, 1] for each kind (where ζ1 and ζ2 meet when Δ = h_M k).
_H_ARGMAX = {"sine": 0.5, "cubic": _CUBIC_XSTAR}


def _check_kind(kind: str) -> str:
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    return kind


class Gains(NamedTuple):
    """Outer-loop gains of law (14)/(27); every leaf is a float array (scalar or per axis).

    Attributes:
      k:       gain of the h(ξ) term, k > 0 [m/s for the robot, e-units/s in general].
      k_s:     proportional gain, k_s ≥ 0 [1/s].
      rho0:    ρ(0) of the performance function (3), ρ0 > ρ∞ [m].
      rho_inf: steady-state bound ρ∞ > 0 [m].
      l:       decay rate of ρ, l > 0 [1/s].

    Batch by giving leaves a leading axis and ``jax.vmap`` over them; changing their
    values never recompiles a jitted function.
    """

    k: jax.Array | float
    k_s: jax.Array | float
    rho0: jax.Array | float
    rho_inf: jax.Array | float
    l: jax.Array | float


def validate_gains(gains: Gains) -> Gains:
    """Host-side check of ``gains``; raises ``ValueError`` naming the offending parameter.

    Allowed: k > 0, k_s ≥ 0, ρ∞ > 0, ρ0 > ρ∞, l > 0, all finite. Works on concrete
    (non-traced) values of any shape; returns ``gains`` unchanged.
    """
    vals = {f: np.asarray(getattr(gains, f), dtype=float) for f in Gains._fields}
    for name, v in vals.items():
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be finite, got {v}")
    rules = [
        ("k", vals["k"] > 0, "k must be > 0"),
        ("k_s", vals["k_s"] >= 0, "k_s must be >= 0"),
        ("rho_inf", vals["rho_inf"] > 0, "rho_inf must be > 0"),
        ("rho0", vals["rho0"] > vals["rho_inf"], "rho0 must be > rho_inf"),
        ("l", vals["l"] > 0, "l must be > 0"),
    ]
    for name, ok, msg in rules:
        if not np.all(ok):
            bad = (
                vals[name][~np.broadcast_to(ok, vals[name].shape)]
                if vals[name].ndim
                else vals[name]
            )
            extra = f" (rho_inf = {vals['rho_inf']})" if name == "rho0" else ""
            raise ValueError(f"{msg}, got {name} = {bad}{extra}")
    return gains


# --------------------------------------------------------------------------- ρ(t), α(t)


def performance(t, rho0, rho_inf, l):
    """Performance function (3): ρ(t) = (ρ0 − ρ∞) e^{−l t} + ρ∞.

    Args:
      t: time [s], any shape.
      rho0, rho_inf: ρ(0) and ρ∞ [m], broadcastable with ``t``.
      l: decay rate [1/s].
    Returns:
      ρ(t) [m], broadcast shape.
    """
    return (rho0 - rho_inf) * jnp.exp(-l * t) + rho_inf


def performance_dot(t, rho0, rho_inf, l):
    """ρ̇(t) = −l (ρ0 − ρ∞) e^{−l t} [m/s]."""
    return -l * (rho0 - rho_inf) * jnp.exp(-l * t)


def performance_ddot(t, rho0, rho_inf, l):
    """ρ̈(t) = l² (ρ0 − ρ∞) e^{−l t} [m/s²]."""
    return l * l * (rho0 - rho_inf) * jnp.exp(-l * t)


def alpha(t, rho0, rho_inf, l):
    """α(t) = −ρ̇/ρ ≥ 0 (defined after (14)) [1/s]; strictly decreasing, 0 < α(0) < l."""
    return -performance_dot(t, rho0, rho_inf, l) / performance(t, rho0, rho_inf, l)


def alpha_dot(t, rho0, rho_inf, l):
    """α̇(t) = −(ρ̈ ρ − ρ̇²)/ρ² [1/s²] (needed for v̇_r and q̈_r)."""
    r = performance(t, rho0, rho_inf, l)
    rd = performance_dot(t, rho0, rho_inf, l)
    rdd = performance_ddot(t, rho0, rho_inf, l)
    return -(rdd * r - rd * rd) / (r * r)


# ----------------------------------------------------------------------- T, V, h (4)-(13)


def transform(xi, kind: str = "sine"):
    """Saturated transformation T(ξ) of (4)-(6); ``kind`` is static ("sine" or "cubic").

    Args:
      xi: modulated error ξ = e/ρ, any shape, dimensionless.
    Returns:
      T(ξ) ∈ [−1, 1], same shape. Finite for |ξ| → ∞; gradients finite everywhere.
    """
    _check_kind(kind)
    x = jnp.clip(xi, -1.0, 1.0)
    if kind == "sine":
        return trig.sin(0.5 * jnp.pi * x)
    return 0.5 * (3.0 * x - x**3)


def transform_prime(xi, kind: str = "sine"):
    """T'(ξ) = dT/dξ: positive on D = (−1, 1), zero on its complement (5)."""
    _check_kind(kind)
    inside = jnp.abs(xi) < 1.0
    x = jnp.clip(xi, -1.0, 1.0)
    if kind == "sine":
        tp = 0.5 * jnp.pi * trig.cos(0.5 * jnp.pi * x)
    else:
        tp = 1.5 * (1.0 - x * x)
    return jnp.where(inside, tp, 0.0)


def potential(xi, kind: str = "sine"):
    """Potential V(ξ) = T²(ξ) ∈ [0, 1] of (7); for the sine, (8): ½(1 − cos πξ) on D."""
    return transform(xi, kind) ** 2


def h(xi, kind: str = "sine"):
    """h(ξ) = T'(ξ)·T(ξ) = ½ dV/dξ of (9); (13) for the sine. Zero on D^c (10).

    Args:
      xi: modulated error, any shape.
    Returns:
      h(ξ), same shape, |h| ≤ h_M (12).
    """
    _check_kind(kind)
    x = jnp.clip(xi, -1.0, 1.0)
    if kind == "sine":
        val = 0.25 * jnp.pi * trig.sin(jnp.pi * x)  # sin(π) ≈ 1.2e-16 ≠ 0 in float64
    else:
        val = 0.75 * (1.0 - x * x) * (3.0 * x - x**3)
    return jnp.where(jnp.abs(xi) < 1.0, val, 0.0)  # exactly 0 on D^c (10)


def h_dot(xi, kind: str = "sine"):
    """dh/dξ: (π²/4) cos(πξ) on D for the sine, 0 on D^c (one-sided at the kink |ξ| = 1)."""
    _check_kind(kind)
    inside = jnp.abs(xi) < 1.0
    x = jnp.clip(xi, -1.0, 1.0)
    if kind == "sine":
        d = 0.25 * jnp.pi**2 * trig.cos(jnp.pi * x)
    else:
        d = 0.75 * (3.0 - 12.0 * x * x + 5.0 * x**4)
    return jnp.where(inside, d, 0.0)


def h_max(kind: str = "sine") -> float:
    """h_M = max_ξ |h(ξ)| of (12): π/4 for the sine."""
    return _H_MAX[_check_kind(kind)]


def mode(xi):
    """Operation mode (sec. 2.1): 0 = nominal (|ξ| < 1), 1 = impact reaction (|ξ| ≥ 1)."""
    return (jnp.abs(xi) >= 1.0).astype(jnp.int32)


# ------------------------------------------------------------------------ laws (14), (27)


def scalar_control(t, e, gains: Gains, kind: str = "sine"):
    """Scalar control input (14): u = −[α(t) + k_s] e − k h(e/ρ(t)).

    Args:
      t: time [s]; e: error [m]; gains: ``Gains`` (leaves broadcast with ``e``).
    Returns:
      u [m/s], broadcast shape.
    """
    rho = performance(t, gains.rho0, gains.rho_inf, gains.l)
    a = alpha(t, gains.rho0, gains.rho_inf, gains.l)
    return -(a + gains.k_s) * e - gains.k * h(e / rho, kind)


def reference_velocity(t, e, pd_dot, gains: Gains, kind: str = "sine"):
    """Reference velocity (27) per task axis: v_r = ṗ_d − [α + k_s] e − k h(ξ).

    Args:
      t: time [s], scalar.
      e: task error p_e − p_d [m], shape (3,) (or any, elementwise).
      pd_dot: desired velocity ṗ_d [m/s], shape of ``e``.
      gains: ``Gains``, leaves scalar or shaped like ``e``.
    Returns:
      v_r [m/s], shape of ``e``.
    """
    return pd_dot + scalar_control(t, e, gains, kind)


def reference_velocity_dot(t, e, e_dot, pd_ddot, gains: Gains, kind: str = "sine"):
    """Closed-form time derivative of (27):

    v̇_r = p̈_d − α̇ e − (α + k_s) ė − k h'(ξ) ξ̇,  ξ̇ = (ė + α e)/ρ.

    Args:
      e, e_dot: error and its rate [m], [m/s]; pd_ddot: p̈_d [m/s²]; shapes of ``e``.
    Returns:
      v̇_r [m/s²], shape of ``e``.
    """
    rho = performance(t, gains.rho0, gains.rho_inf, gains.l)
    a = alpha(t, gains.rho0, gains.rho_inf, gains.l)
    ad = alpha_dot(t, gains.rho0, gains.rho_inf, gains.l)
    xi = e / rho
    xi_dot = (e_dot + a * e) / rho
    return pd_ddot - ad * e - (a + gains.k_s) * e_dot - gains.k * h_dot(xi, kind) * xi_dot
