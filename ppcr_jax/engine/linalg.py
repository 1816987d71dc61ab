"""Small dense linear algebra unrolled into elementwise arithmetic (no LAPACK calls).

A batched LAPACK call per step does not fuse and, on CPU, runs as a per-matrix loop;
these unrolled versions of M = LLᵀ and its solve, (JJᵀ + λ²I)⁻¹ and the eigenvalues of a
3 × 3 JJᵀ fuse into the step (measured on arm3, batch 4096, float32: replacing MJX's own
``cho_factor``/``cho_solve``, ``linalg.solve`` and ``eigvalsh``, and J̇q̇_r by
``mjx.jac_dot`` instead of ``jax.jvp``, gave 5.8× the env-steps/s; ``benchmarks/README.md``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = [
    "cho_solve",
    "cholesky",
    "dot",
    "gram",
    "inv_cond",
    "matvec",
    "max_abs",
    "norm",
    "pinv",
    "sym3_eigvalsh",
]


# Products and reductions over the small static axes, unrolled: under vmap a ``@`` or
# ``jnp.max`` over 3 elements becomes an XLA reduce, which the CPU backend runs as a
# separate library call (YNNPACK) that does not fuse into the step (``perf``: ~4 % of the
# arm3 rollout in ``ynn::sum_k1``, plus the thread-pool hand-offs around it).


def dot(a, b):
    """a · b for vectors of one static length n. (n,), (n,) -> ()"""
    return sum((a[i] * b[i] for i in range(1, a.shape[0])), a[0] * b[0])


def matvec(A, x):
    """A x, unrolled. A (m, n), x (n,) -> (m,)"""
    return jnp.stack([dot(A[i], x) for i in range(A.shape[0])])


def gram(J):
    """J Jᵀ, unrolled. J (m, n) -> (m, m)"""
    m = J.shape[0]
    G = [[None] * m for _ in range(m)]
    for i in range(m):
        for k in range(i, m):
            G[i][k] = G[k][i] = dot(J[i], J[k])
    return jnp.stack([jnp.stack(row) for row in G])


def norm(v):
    """Euclidean norm of a small vector, unrolled. (n,) -> ()"""
    return jnp.sqrt(dot(v, v))


def max_abs(v):
    """max |v_i| of a small vector, unrolled. (n,) -> ()"""
    out = jnp.abs(v[0])
    for i in range(1, v.shape[0]):
        out = jnp.maximum(out, jnp.abs(v[i]))
    return out


def cholesky(A):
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


def cho_solve(L, B):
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


def sym3_eigvalsh(A):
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


def inv_cond(J):
    """σ_min/σ_max of the (3, nv) site Jacobian (a diagnostic: no gradient flows)."""
    A = jax.lax.stop_gradient(gram(J))
    if A.shape == (3, 3):
        lo, hi = sym3_eigvalsh(A)
    else:
        sv = jnp.linalg.eigvalsh(A)
        lo, hi = sv[0], sv[-1]
    return jnp.sqrt(jnp.maximum(lo, 0.0) / hi)


def pinv(J, lam):
    """Damped pseudo-inverse J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ (= J⁻¹ for square J and λ = 0).
    J (m, n) -> (n, m)."""
    A = gram(J) + (lam**2) * jnp.eye(J.shape[0], dtype=J.dtype)
    return cho_solve(cholesky(A), J).T
