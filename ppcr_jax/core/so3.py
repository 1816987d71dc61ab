"""The rotation group SO(3) for the pose task: hat/vee, exp/log and the left Jacobian.

Pure ``jax.numpy``, unbatched (batch with ``jax.vmap``), float32 or float64, and
differentiable everywhere the pose task evaluates them, θ = 0 included (each closed form
that is 0/0 at θ = 0 is replaced by its series below a switch angle through ``jnp.where``
with a safe argument, so that forward- and reverse-mode derivatives stay finite).

Symbols (world frame; docs/pose.md, issue 28):

[φ]×        the skew matrix of φ ∈ ℝ³ (``hat``), with ([φ]×)∨ = φ (``vee``).
exp(φ)      = I + (sin θ/θ)[φ]× + ((1 − cos θ)/θ²)[φ]×², θ = |φ| (Rodrigues; ``exp``).
log(R)∨ = φ the rotation vector of R: θ = atan2(|v|, (tr R − 1)/2), φ = (θ/sin θ)·v with
            v = ½(R − Rᵀ)∨ = sin θ·axis (``log``). θ < π is assumed: the pose task's
            errors are small; near θ = π the axis is ill-conditioned (not handled).
J_l(φ)      = I + ((1 − cos θ)/θ²)[φ]× + ((θ − sin θ)/θ³)[φ]×², the left Jacobian:
            for R(t) = exp(φ(t)), ω = J_l(φ)φ̇ with ω the world-frame angular velocity
            (Ṙ Rᵀ = [ω]×); ``left_jacobian``.
J_l(φ)⁻¹    = I − ½[φ]× + (1/θ² − (1 + cos θ)/(2θ sin θ))[φ]×² (``left_jacobian_inv``).

The pose task's orientation error is e_o = φ = log(R_e R_dᵀ) [rad]; with R_d fixed,
φ̇ = J_l(φ)⁻¹ ω, so ω_r = J_l(φ)·ν_r,o makes φ̇ = ν_r,o when s_q = 0.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import trig

__all__ = ["exp", "hat", "left_jacobian", "left_jacobian_inv", "log", "vee"]

# θ below which log(R) uses the series θ/sin θ ≈ 1 + θ²/6 [rad] (the interface's 1e-4: the
# next term, 7θ⁴/360, is < 2e-18 there).
LOG_SERIES_BELOW = 1.0e-4
# θ below which J_l and J_l⁻¹ use their series through θ⁶ [rad]: the truncation is
# < 1e-17 at 0.05, and above it the closed forms' cancellation (θ − sin θ) costs at most
# ~6·eps/θ² relative on a term that is itself O(θ²).
JL_SERIES_BELOW = 5.0e-2


def hat(v):
    """[v]× (3, 3), the skew matrix with [v]× w = v × w; v (3,)."""
    z = jnp.zeros((), v.dtype)
    return jnp.stack(
        [
            jnp.stack([z, -v[2], v[1]]),
            jnp.stack([v[2], z, -v[0]]),
            jnp.stack([-v[1], v[0], z]),
        ]
    )


def vee(A):
    """(A)∨ = (A[2,1], A[0,2], A[1,0]) (3,), the inverse of ``hat`` on skew matrices."""
    return jnp.stack([A[2, 1], A[0, 2], A[1, 0]])


def _theta(phi, below):
    """(θ² , θ, small) of φ (3,): θ = |φ| with a safe square root where θ < ``below``."""
    th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    small = th2 < below * below
    th = jnp.sqrt(jnp.where(small, jnp.ones_like(th2), th2))
    return th2, th, small


def exp(phi):
    """exp(φ) (3, 3), Rodrigues' formula; φ (3,) [rad] (series below LOG_SERIES_BELOW)."""
    th2, th, small = _theta(phi, LOG_SERIES_BELOW)
    s, c = trig.sin(th), trig.cos(th)
    a = jnp.where(small, 1.0 - th2 / 6.0, s / th)
    b = jnp.where(small, 0.5 - th2 / 24.0, (1.0 - c) / (th * th))
    K = hat(phi)
    return jnp.eye(3, dtype=phi.dtype) + a * K + b * (K @ K)


def log(R):
    """φ = log(R)∨ (3,) [rad], the rotation vector of R (3, 3), |φ| < π (see the module).

    θ = atan2(|v|, (tr R − 1)/2) with v = ½(R − Rᵀ)∨ (accurate at small θ, unlike the
    arccos); φ = (θ/sin θ)·v, and 1 + θ²/6 for θ/sin θ below LOG_SERIES_BELOW. Gradients
    are finite at R = I.
    """
    v = 0.5 * vee(R - R.T)
    s2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    small = (s2 < LOG_SERIES_BELOW * LOG_SERIES_BELOW) & (c > 0)
    s = jnp.sqrt(jnp.where(small, jnp.ones_like(s2), s2))
    th = jnp.arctan2(s, c)
    factor = jnp.where(small, 1.0 + s2 / 6.0, th / s)
    return factor * v


def _jl_coefficients(th2, th, small):
    """(1 − cos θ)/θ² and (θ − sin θ)/θ³, series through θ⁶ where ``small``."""
    s, c = trig.sin(th), trig.cos(th)
    a_ser = 0.5 - th2 / 24.0 + th2 * th2 / 720.0 - th2 * th2 * th2 / 40320.0
    b_ser = 1.0 / 6.0 - th2 / 120.0 + th2 * th2 / 5040.0 - th2 * th2 * th2 / 362880.0
    half = trig.sin(0.5 * th) / th  # (1 − cos θ)/θ² = 2 (sin(θ/2)/θ)², no cancellation
    a = jnp.where(small, a_ser, 2.0 * half * half)
    b = jnp.where(small, b_ser, (th - s) / (th * th * th))
    return a, b, s, c


def left_jacobian(phi):
    """J_l(φ) (3, 3) = I + ((1 − cos θ)/θ²)[φ]× + ((θ − sin θ)/θ³)[φ]×²; φ (3,) [rad]."""
    th2, th, small = _theta(phi, JL_SERIES_BELOW)
    a, b, _, _ = _jl_coefficients(th2, th, small)
    K = hat(phi)
    return jnp.eye(3, dtype=phi.dtype) + a * K + b * (K @ K)


def left_jacobian_inv(phi):
    """J_l(φ)⁻¹ (3, 3) = I − ½[φ]× + (1/θ² − (1 + cos θ)/(2θ sin θ))[φ]×²; φ (3,) [rad],
    θ < π (series 1/12 + θ²/720 + θ⁴/30240 + θ⁶/1209600 below JL_SERIES_BELOW)."""
    th2, th, small = _theta(phi, JL_SERIES_BELOW)
    s, c = trig.sin(th), trig.cos(th)
    d_ser = 1.0 / 12.0 + th2 / 720.0 + th2 * th2 / 30240.0 + th2 * th2 * th2 / 1209600.0
    d = jnp.where(small, d_ser, 1.0 / (th * th) - (1.0 + c) / (2.0 * th * s))
    K = hat(phi)
    return jnp.eye(3, dtype=phi.dtype) - 0.5 * K + d * (K @ K)
