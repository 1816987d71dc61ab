"""Closed-form 3×3 linear algebra for the control loop (no LAPACK call, no new array).

``inv3``: the inverse by the adjugate; ``cho_solve3``: A⁻¹B for a symmetric positive
definite 3×3 A by its Cholesky factor in scalars (``engine.linalg.cholesky`` and
``cho_solve``'s order of operations); ``sqrtm3``: the symmetric square root of a symmetric
positive definite 3×3 by its eigenvalues in closed form and Cayley–Hamilton. All write into
caller-owned float64 arrays.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["cho_solve3", "inv3", "sqrtm3"]


def inv3(A, out):
    """The inverse of the 3×3 matrix A into ``out`` (adjugate / determinant)."""
    a, b, c = A[0]
    d, e, f = A[1]
    g, h, i = A[2]
    co0, co1, co2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co0 + b * co1 + c * co2
    r = 1.0 / det
    out[0, 0], out[1, 0], out[2, 0] = co0 * r, co1 * r, co2 * r
    out[0, 1] = (c * h - b * i) * r
    out[1, 1] = (a * i - c * g) * r
    out[2, 1] = (b * g - a * h) * r
    out[0, 2] = (b * f - c * e) * r
    out[1, 2] = (c * d - a * f) * r
    out[2, 2] = (a * e - b * d) * r


def cho_solve3(A, B, X, t, t2):
    """X = A⁻¹B (3, n) for the symmetric positive definite 3×3 A (its lower triangle read)
    and B (3, n): L = chol(A) in scalars, then forward and back substitution on B's rows
    (t, t2: (n,) work rows; X must not share memory with B). Backward stable where A is
    ill-conditioned (an adjugate inverse is not: 2e-5 relative error in a torque at
    arm3's near-singular poses, measured against the engine's Cholesky)."""
    l00 = math.sqrt(A[0, 0])
    l10 = A[1, 0] / l00
    l20 = A[2, 0] / l00
    l11 = math.sqrt(A[1, 1] - l10 * l10)
    l21 = (A[2, 1] - l20 * l10) / l11
    l22 = math.sqrt(A[2, 2] - (l20 * l20 + l21 * l21))
    x0, x1, x2 = X[0], X[1], X[2]
    # L y = B
    np.divide(B[0], l00, out=x0)
    np.multiply(x0, l10, out=t)
    np.subtract(B[1], t, out=x1)
    x1 /= l11
    np.multiply(x0, l20, out=t)
    np.multiply(x1, l21, out=t2)
    t += t2
    np.subtract(B[2], t, out=x2)
    x2 /= l22
    # Lᵀ x = y
    x2 /= l22
    np.multiply(x2, l21, out=t)
    x1 -= t
    x1 /= l11
    np.multiply(x1, l10, out=t)
    np.multiply(x2, l20, out=t2)
    t += t2
    x0 -= t
    x0 /= l00


def sqrtm3(S, out, W, X):
    """The symmetric square root of the symmetric positive definite 3×3 S into ``out``
    (W, X: 3×3 work arrays), in closed form: S's eigenvalues μ by the trigonometric
    solution of its characteristic cubic, s = √μ, the invariants I1 = Σs, I2 = Σ sᵢsⱼ,
    I3 = Πs of B = √S, and Cayley–Hamilton: B³ − I1B² + I2B − I3I = 0 with B² = S gives
    B(S + I2I) = I1S + I3I, so B = (I1S + I3I)(S + I2I)⁻¹ (S + I2I is well conditioned:
    its eigenvalues are μ + I2 ≥ I2 > 0). The same matrix as ``(V √w) Vᵀ`` of ``eigh``
    (the JAX law's), to round-off."""
    a, b, c = S[0, 0], S[1, 1], S[2, 2]
    x, y, z = S[0, 1], S[0, 2], S[1, 2]
    q = (a + b + c) / 3.0
    p1 = x * x + y * y + z * z
    aq, bq, cq = a - q, b - q, c - q
    p2 = aq * aq + bq * bq + cq * cq + 2.0 * p1
    if p2 <= 1e-30 * q * q:  # S = qI (to round-off)
        mu0 = mu1 = mu2 = q
    else:
        pp = math.sqrt(p2 / 6.0)
        # det((S − qI)/pp) / 2, clipped to the acos domain
        det = aq * (bq * cq - z * z) - x * (x * cq - z * y) + y * (x * z - bq * y)
        r = min(max(det / (2.0 * pp * pp * pp), -1.0), 1.0)
        phi = math.acos(r) / 3.0
        mu0 = q + 2.0 * pp * math.cos(phi)
        mu2 = q + 2.0 * pp * math.cos(phi + 2.0 * math.pi / 3.0)
        mu1 = 3.0 * q - mu0 - mu2
    s0, s1, s2 = (math.sqrt(max(v, 0.0)) for v in (mu0, mu1, mu2))
    i1, i2, i3 = s0 + s1 + s2, s0 * s1 + s0 * s2 + s1 * s2, s0 * s1 * s2
    W[:] = S
    W[0, 0] += i2
    W[1, 1] += i2
    W[2, 2] += i2
    inv3(W, X)
    np.multiply(S, i1, out=W)
    W[0, 0] += i3
    W[1, 1] += i3
    W[2, 2] += i3
    np.matmul(W, X, out=out)
