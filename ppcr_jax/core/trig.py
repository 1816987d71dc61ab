"""sin and cos as elementwise polynomial arithmetic, so that XLA vectorises them.

On CPU, XLA lowers ``jnp.sin``/``jnp.cos`` to a scalar libm call per element (measured in a
``perf`` profile of the arm3 rollout: ``__sincosf_fma`` ≈ 25 % of the run time, ≈ 5 ns per
element against ≈ 0.5 ns for a multiply-add). These versions are multiplies, adds and
selects that fuse into the step's vectorised loops:

* Cody–Waite reduction x = k·π/2 + r, |r| ≲ π/4, with π/2 split into parts whose products
  with k are exact (fdlibm's split for float64 — exact for |k| < 2²⁰, i.e. |x| < 1.6e6;
  Cephes' for float32 — |x| < 6e3); the rollouts' angles are a few radians.
* Taylor polynomials on |r| ≤ π/4 through r¹⁷ (sin) and r¹⁸ (cos): the first neglected
  term is < 1e-19, below float64's half-ulp; evaluated by Horner's rule.
* the quadrant k mod 4 picks ±sin r or ±cos r.

Accuracy (``tests/test_trig.py``, against numpy's libm on 10⁶ points in [−50, 50] rad):
a few ulp in float64 and float32. Differentiable (the derivative of the polynomial is
the other polynomial to the same accuracy; k is piecewise constant).
"""

from __future__ import annotations

import math

import jax.numpy as jnp

__all__ = ["cos", "sin", "sincos"]

# π/2 = P1 + P2 + P3 (+ a remainder below 1e-31): fdlibm's pio2_1, pio2_2, pio2_3.
_PIO2_F64 = (1.57079632673412561417e00, 6.07710050630396597660e-11, 2.02226624871116645580e-21)
# Cephes sinf's DP1..DP3 (for π/4), doubled: 8 + 12 significant bits, then the rest.
_PIO2_F32 = (1.5703125, 4.837512969970703125e-4, 7.54978995489188216e-8)
_SIN = tuple((-1.0) ** n / math.factorial(2 * n + 1) for n in range(1, 9))  # r³ … r¹⁷
_COS = tuple((-1.0) ** n / math.factorial(2 * n) for n in range(1, 10))  # r² … r¹⁸


def _horner(z, coeffs):
    acc = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        acc = acc * z + c
    return acc


def sincos(x):
    """(sin x, cos x) elementwise; x any shape, floating [rad]."""
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    p1, p2, p3 = _PIO2_F64 if x.dtype == jnp.float64 else _PIO2_F32
    k = jnp.round(x * (2.0 / math.pi))
    r = ((x - k * p1) - k * p2) - k * p3
    z = r * r
    s = r + r * z * _horner(z, _SIN)
    c = 1.0 + z * _horner(z, _COS)
    n = k - 4.0 * jnp.floor(0.25 * k)  # k mod 4 in {0, 1, 2, 3}
    odd = (n == 1.0) | (n == 3.0)
    sin_x = jnp.where(odd, c, s)
    cos_x = jnp.where(odd, s, c)
    sin_x = jnp.where(n >= 2.0, -sin_x, sin_x)
    cos_x = jnp.where((n == 1.0) | (n == 2.0), -cos_x, cos_x)
    return sin_x, cos_x


def sin(x):
    """sin x elementwise (see ``sincos``)."""
    return sincos(x)[0]


def cos(x):
    """cos x elementwise (see ``sincos``)."""
    return sincos(x)[1]
