"""float32 without x64 — what a user's fresh session has (JAX's default) — in process.

The test harness enables x64 (conftest); a user who never does gets float32 everywhere.
Inside ``jax.enable_x64(False)`` the paper's Fig. 6 experiment runs in float32 and must
give the float64 science: the same modes, the threshold in the same 0.1 N bracket, and
the apparent stiffness within float32's accumulated round-off."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ppcr_jax import analysis

FORCES = np.array([5.0, 10.0, 20.0, 40.0])
# float32 over 3,000 control periods: K = F/max|e|, and at 5 N max|e| = 1.6e-4 m where
# one float32 ulp of p (~0.6 m) is 6e-8 m, 4e-4 of e: measured 9.0e-4 relative to float64
# (the 5 N row; ≤ 1e-4 at the reaction forces), so 5e-3 flags a broken precision path (a
# silently float64 leaf, a float32 overflow) without chasing round-off.
K_REL_F32 = 5e-3
THRESHOLD_TOL_N = 0.1  # the bisection's resolution


def _curve(dtype):
    su = analysis.setup("arm3", "pulse", dtype=dtype)
    return su, analysis.stiffness_curve(su.m, su.params, FORCES, "x")


def test_float32_without_x64_gives_the_float64_science():
    _, ref = _curve(jnp.float64)
    with jax.enable_x64(False):
        su, res = _curve(jnp.float32)
        assert su.params.kv.dtype == jnp.float32 and jnp.zeros(()).dtype == jnp.float32
    assert res.modes == ref.modes
    assert abs(res.threshold_N - ref.threshold_N) <= THRESHOLD_TOL_N
    np.testing.assert_allclose(res.stiffness, ref.stiffness, rtol=K_REL_F32)
    assert not np.any(res.diverged)
