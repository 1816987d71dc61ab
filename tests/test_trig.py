"""``core.trig``'s polynomial sin/cos against numpy's libm (an independent implementation).

Reference values are computed in float64 by numpy; the float32 version is compared with
the float64 reference of its (float32) input, so its own rounding is what is measured.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ppcr_jax.core import trig

# |error| ≤ 2 machine epsilons (|sin|, |cos| ≤ 1): the reduction's and Horner's round-off
# measured 0.5 (float64) and 0.58 (float32) eps on this grid; a wrong coefficient or
# quadrant is ≥ 1e-3.
MAX_ERR_EPS = 2.0
# The derivative goes through Horner's rule by the chain rule: measured 1.5 eps.
DERIV_MAX_ERR_EPS = 4.0
X_MAX = 50.0  # [rad]: the rollouts' joint angles and the law's π·ξ stay within a few rad
N_POINTS = 200_001


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_sincos_matches_libm(dtype):
    x = np.linspace(-X_MAX, X_MAX, N_POINTS).astype(dtype)
    x = np.concatenate([x, (np.arange(-40, 41) * np.pi / 4).astype(dtype)])  # quadrant edges
    s, c = jax.jit(trig.sincos)(jnp.asarray(x))
    assert s.dtype == dtype and c.dtype == dtype
    ref = x.astype(np.float64)
    eps = np.finfo(dtype).eps
    err_s = np.max(np.abs(np.asarray(s, np.float64) - np.sin(ref))) / eps
    err_c = np.max(np.abs(np.asarray(c, np.float64) - np.cos(ref))) / eps
    assert err_s <= MAX_ERR_EPS and err_c <= MAX_ERR_EPS, (err_s, err_c)


def test_derivatives_are_the_other_function():
    x = jnp.linspace(-7.0, 7.0, 100_001, dtype=jnp.float64)
    ds = jax.vmap(jax.grad(trig.sin))(x)
    dc = jax.vmap(jax.grad(trig.cos))(x)
    eps = np.finfo(np.float64).eps
    assert np.max(np.abs(np.asarray(ds) - np.cos(np.asarray(x)))) <= DERIV_MAX_ERR_EPS * eps
    assert np.max(np.abs(np.asarray(dc) + np.sin(np.asarray(x)))) <= DERIV_MAX_ERR_EPS * eps


def test_non_finite_input_gives_nan():
    s, c = trig.sincos(jnp.array([jnp.nan, jnp.inf, -jnp.inf]))
    assert np.all(np.isnan(np.asarray(s))) and np.all(np.isnan(np.asarray(c)))
