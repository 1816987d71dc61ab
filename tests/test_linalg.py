"""The unrolled small linear algebra of ``engine.linalg`` (Cholesky, its solve, the closed-form
3 × 3 symmetric eigenvalues, the damped pseudo-inverse) against numpy's LAPACK."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ppcr_jax.engine import linalg

# float64 round-off of an n ≤ 7 factorisation of matrices with condition number ≤ ~1e4:
# ~cond·n·eps ≈ 1e-11; 1e-9 leaves room and still catches any wrong index (errors O(1)).
LINALG_TOL = 1e-9
# The closed-form eigenvalues have absolute error ~eps·‖A‖ (trigonometric cubic solution).
EIG_ABS_TOL = 1e-12


def _spd(rng, n, cond=1e3):
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (Q * np.geomspace(1.0, 1.0 / cond, n)) @ Q.T


@pytest.mark.parametrize("n", [1, 3, 7])
def test_cholesky_and_solve_match_numpy(n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        A = _spd(rng, n)
        B = rng.standard_normal((n, 4))
        L = np.asarray(jax.jit(linalg.cholesky)(jnp.asarray(A)))
        np.testing.assert_allclose(L, np.linalg.cholesky(A), atol=LINALG_TOL)
        X = np.asarray(jax.jit(linalg.cho_solve)(jnp.asarray(L), jnp.asarray(B)))
        np.testing.assert_allclose(X, np.linalg.solve(A, B), atol=LINALG_TOL * 1e3)
        x = np.asarray(linalg.cho_solve(jnp.asarray(L), jnp.asarray(B[:, 0])))
        np.testing.assert_allclose(x, np.linalg.solve(A, B[:, 0]), atol=LINALG_TOL * 1e3)


def test_sym3_eigvalsh_matches_numpy_including_repeated_eigenvalues():
    rng = np.random.default_rng(0)
    cases = [_spd(rng, 3, c) for c in (1.0, 2.0, 1e2, 1e6)]
    cases += [np.diag([2.0, 2.0, 0.5]), np.diag([0.5, 2.0, 2.0]), np.zeros((3, 3))]
    cases += [rng.standard_normal((3, 3)) for _ in range(20)]
    fn = jax.jit(linalg.sym3_eigvalsh)
    for A in cases:
        A = 0.5 * (A + A.T)
        lo, hi = (float(x) for x in fn(jnp.asarray(A)))
        w = np.linalg.eigvalsh(A)
        assert abs(lo - w[0]) <= EIG_ABS_TOL * max(1.0, abs(w).max()), (A, lo, w)
        assert abs(hi - w[-1]) <= EIG_ABS_TOL * max(1.0, abs(w).max()), (A, hi, w)


@pytest.mark.parametrize("shape", [(3, 3), (3, 7)])
def test_damped_pinv_matches_numpy(shape):
    rng = np.random.default_rng(shape[1])
    J = rng.standard_normal(shape)
    for lam in (0.0, 0.05):
        ref = J.T @ np.linalg.inv(J @ J.T + lam**2 * np.eye(3))
        got = np.asarray(linalg.pinv(jnp.asarray(J), lam))
        np.testing.assert_allclose(got, ref, atol=LINALG_TOL * 1e2)
    sv = np.linalg.svd(J, compute_uv=False)
    assert abs(float(linalg.inv_cond(jnp.asarray(J))) - sv[-1] / sv[0]) <= 1e-9
