"""SO(3) in scalars for the pose task: the log map, the left Jacobian J_l(φ), its inverse
and its derivative along φ̇ (no LAPACK call, no JAX).

With R_err = R_e R_dᵀ (R_d fixed) and ω the hand's world-frame angular velocity,
Ṙ_err = [ω]× R_err, and the rotation vector φ = log(R_err)∨ obeys ω = J_l(φ) φ̇:

  J_l(φ)   = I + a(θ)[φ]× + b(θ)[φ]×²,   a = (1 − cos θ)/θ²,  b = (θ − sin θ)/θ³,
  J_l(φ)⁻¹ = I − ½[φ]× + c(θ)[φ]×²,      c = (1 − (θ/2)cot(θ/2))/θ²,
  d/dt J_l(φ) v = (a'/θ)(φ·φ̇) φ×v + a φ̇×v + (b'/θ)(φ·φ̇) φ×(φ×v)
                  + b (φ̇×(φ×v) + φ×(φ̇×v)),
  a'/θ = (sin θ/θ − 2a)/θ²,  b'/θ = (a − 3b)/θ²   (θ = |φ|, θ̇ = φ·φ̇/θ).

Below ``SERIES_RAD`` the coefficients are their Taylor series (each to θ⁴: truncation
< 3e-17), where the closed forms lose digits to cancellation; 1 − cos θ is 2 sin²(θ/2).

The log map: v = ½(R − Rᵀ)∨ = sin θ·axis, cos θ = (tr R − 1)/2, θ = atan2(|v|, cos θ)
(accurate at every θ, where arccos of the trace is not near 0), φ = (θ/sin θ)·v with
θ/sin θ = 1 + θ²/6 below 1e-4 rad. θ < π is assumed (near π the axis is ill-determined
from R − Rᵀ; the pose task keeps R_err near I).

Vectors are 3-tuples of floats; ``log_map``/``left_jacobian``/``left_jacobian_inv`` also
give arrays, for tests and callers outside the loop. Units: rad, rad/s.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "SERIES_RAD",
    "coefficients",
    "cross",
    "jl_apply",
    "jl_dot_apply",
    "jl_inv_apply",
    "left_jacobian",
    "left_jacobian_inv",
    "log",
    "log_map",
]

# Where the coefficients switch to their series [rad] (closed forms: ≤ 3e-11 relative
# error from cancellation at 1e-2; series to θ⁴: truncation ≤ 3e-17 below it).
SERIES_RAD = 1e-2


def cross(a, b):
    """a × b of two 3-tuples."""
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def log(R):
    """(φ (3-tuple) [rad], θ [rad]) of a rotation matrix R (3, 3), θ < π: the rotation
    vector with R = exp([φ]×)."""
    v0 = 0.5 * (R[2, 1] - R[1, 2])
    v1 = 0.5 * (R[0, 2] - R[2, 0])
    v2 = 0.5 * (R[1, 0] - R[0, 1])
    s = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)  # sin θ
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)  # cos θ
    theta = math.atan2(s, c)
    ratio = theta / s if theta >= 1e-4 else 1.0 + theta * theta / 6.0  # θ / sin θ
    return (ratio * v0, ratio * v1, ratio * v2), theta


def coefficients(theta: float):
    """(a, b, c, a'/θ, b'/θ) of the module docstring at θ = |φ| [rad]."""
    t2 = theta * theta
    if theta < SERIES_RAD:
        a = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
        b = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0
        c = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
        da = -1.0 / 12.0 + t2 / 180.0 - t2 * t2 / 6720.0
        db = -1.0 / 60.0 + t2 / 1260.0 - t2 * t2 / 60480.0
        return a, b, c, da, db
    sh = math.sin(0.5 * theta)
    s = math.sin(theta)
    a = 2.0 * sh * sh / t2
    b = (theta - s) / (t2 * theta)
    c = (1.0 - 0.5 * theta * math.cos(0.5 * theta) / sh) / t2
    da = (s / theta - 2.0 * a) / t2
    db = (a - 3.0 * b) / t2
    return a, b, c, da, db


def jl_apply(phi, v, co):
    """J_l(φ) v (3-tuple); ``co`` = ``coefficients(|φ|)``."""
    a, b = co[0], co[1]
    w = cross(phi, v)
    ww = cross(phi, w)
    return (v[0] + a * w[0] + b * ww[0], v[1] + a * w[1] + b * ww[1], v[2] + a * w[2] + b * ww[2])


def jl_inv_apply(phi, v, co):
    """J_l(φ)⁻¹ v (3-tuple)."""
    c = co[2]
    w = cross(phi, v)
    ww = cross(phi, w)
    return (
        v[0] - 0.5 * w[0] + c * ww[0],
        v[1] - 0.5 * w[1] + c * ww[1],
        v[2] - 0.5 * w[2] + c * ww[2],
    )


def jl_dot_apply(phi, phid, v, co):
    """(d/dt J_l(φ)) v along φ̇ (3-tuple) [rad/s per unit of v]."""
    a, b, da, db = co[0], co[1], co[3], co[4]
    pp = phi[0] * phid[0] + phi[1] * phid[1] + phi[2] * phid[2]  # θ θ̇
    w = cross(phi, v)
    ww = cross(phi, w)
    wd = cross(phid, v)
    x = cross(phid, w)
    y = cross(phi, wd)
    ga, gb = da * pp, db * pp
    return tuple(ga * w[i] + a * wd[i] + gb * ww[i] + b * (x[i] + y[i]) for i in range(3))


def _skew(phi) -> np.ndarray:
    """[φ]× (3, 3)."""
    x, y, z = phi
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def log_map(R) -> np.ndarray:
    """φ = log(R)∨ (3,) [rad] of a rotation matrix R (3, 3), θ < π."""
    phi, _ = log(np.asarray(R, float))
    return np.array(phi)


def left_jacobian(phi) -> np.ndarray:
    """J_l(φ) (3, 3)."""
    phi = tuple(float(x) for x in phi)
    a, b, *_ = coefficients(math.sqrt(sum(x * x for x in phi)))
    S = _skew(phi)
    return np.eye(3) + a * S + b * (S @ S)


def left_jacobian_inv(phi) -> np.ndarray:
    """J_l(φ)⁻¹ (3, 3)."""
    phi = tuple(float(x) for x in phi)
    c = coefficients(math.sqrt(sum(x * x for x in phi)))[2]
    S = _skew(phi)
    return np.eye(3) - 0.5 * S + c * (S @ S)
