"""The first-order scalar system (1) under law (14): the closed loop (15)/(16).

    ė = u + d(t),   u = −[α(t) + k_s] e − k h(e/ρ(t))        (1), (14)  ⇒  (15)

rolled out with ``lax.scan`` at a fixed step ``dt``; the disturbance is given as data,
one sample per step (held over the step), so any bounded signal can be fed in.
Everything is unbatched: ``jax.vmap`` over gains, ``e0``, ``dt`` or disturbance
realisations at the call site. The disturbance generators below build such samples
(the paper's pulse is ``signals.pulse``).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import checks, law

__all__ = [
    "ScalarTrajectory",
    "bounded_random",
    "constant",
    "rollout",
    "time_grid",
]


class ScalarTrajectory(NamedTuple):
    """A scalar rollout, n steps → n + 1 samples (the first is the initial state).

    Attributes:
      t:    time [s], shape (n + 1,).
      e:    error e(t) [m], shape (n + 1,).
      xi:   modulated error ξ = e/ρ, shape (n + 1,).
      mode: 0 nominal (|ξ| < 1), 1 impact reaction, int32, shape (n + 1,).
      diverged: bool scalar, True if any sample is non-finite (the rollout is then junk;
        the rest of a batch is unaffected).
    """

    t: jax.Array
    e: jax.Array
    xi: jax.Array
    mode: jax.Array
    diverged: jax.Array


def time_grid(n: int, dt: float) -> np.ndarray:
    """Step start times t_i = i·dt, i = 0..n−1 [s] (where disturbance samples sit)."""
    return np.arange(n) * dt


def constant(delta, n: int):
    """A constant disturbance d(t) = Δ, shape (n,)."""
    return jnp.full((n,), delta, dtype=jnp.result_type(float))


def bounded_random(key, n: int, delta, hold: int = 10):
    """A random signal with |d| ≤ Δ: uniform values on [−Δ, Δ] held for ``hold`` steps.

    Piecewise-constant with random levels is the hardest family for Theorem 1 among
    bounded signals of a given Δ that a ZOH sampler produces; smoother signals are
    convex combinations of such levels.

    Args:
      key: ``jax.random`` key. n: number of samples. delta: bound Δ ≥ 0.
      hold: samples per level (static).
    Returns:
      shape (n,), every |value| ≤ Δ.
    """
    m = -(-n // hold)
    levels = jax.random.uniform(key, (m,), minval=-1.0, maxval=1.0)
    return (delta * jnp.repeat(levels, hold))[:n]


def _field(t, e, d, gains, kind):
    """Right-hand side of (15): ė = −[α + k_s] e − k h(ξ) + d."""
    return law.scalar_control(t, e, gains, kind) + d


@partial(jax.jit, static_argnames=("kind", "method"))
def _rollout(gains, e0, d, dt, kind, method):
    n = d.shape[0]

    def step(e, inp):
        i, di = inp
        t = i * dt
        if method == "euler":
            e_next = e + dt * _field(t, e, di, gains, kind)
        else:  # classical RK4 with the disturbance held over the step
            k1 = _field(t, e, di, gains, kind)
            k2 = _field(t + 0.5 * dt, e + 0.5 * dt * k1, di, gains, kind)
            k3 = _field(t + 0.5 * dt, e + 0.5 * dt * k2, di, gains, kind)
            k4 = _field(t + dt, e + dt * k3, di, gains, kind)
            e_next = e + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return e_next, e_next

    idx = jnp.arange(n, dtype=d.dtype)
    _, es = jax.lax.scan(step, jnp.asarray(e0, d.dtype), (idx, d))
    e = jnp.concatenate([jnp.asarray(e0, d.dtype)[None], es])
    t = jnp.arange(n + 1, dtype=d.dtype) * dt
    rho = law.performance(t, gains.rho0, gains.rho_inf, gains.l)
    xi = e / rho
    diverged = ~jnp.all(jnp.isfinite(e))
    return ScalarTrajectory(t=t, e=e, xi=xi, mode=law.mode(xi), diverged=diverged)


def rollout(gains: law.Gains, e0, d, dt, kind: str = "sine", method: str = "rk4"):
    """Roll the scalar closed loop (15) out over ``len(d)`` steps of ``dt``.

    Args:
      gains: ``law.Gains`` with scalar leaves (vmap for batches).
      e0: initial error e(0) [m], scalar.
      d: disturbance samples d(t_i) [m/s], shape (n,); held constant over each step.
      dt: step [s], scalar > 0.
      kind: transformation kind (static), see ``law.KINDS``.
      method: "rk4" (default) or "euler" (static).
    Returns:
      ``ScalarTrajectory`` with n + 1 samples.
    Raises:
      ValueError: bad gains, dt ≤ 0, unknown ``kind``/``method`` (checked on host when the
        arguments are concrete; inside ``vmap``/``jit`` they are traced and not checked).
    """
    if method not in ("rk4", "euler"):
        raise ValueError(f"method must be 'rk4' or 'euler', got {method!r}")
    law._check_kind(kind)
    d = jnp.asarray(d)
    if d.ndim != 1:
        raise ValueError(f"d must have shape (n,), got shape {d.shape}")
    if not jnp.issubdtype(d.dtype, jnp.floating):
        d = d.astype(jnp.result_type(float))
    if checks.is_concrete(gains, e0, dt):
        law.validate_gains(gains)
        checks.positive("dt", dt)
    gains = law.Gains(*(jnp.asarray(g, d.dtype) for g in gains))
    return _rollout(gains, e0, d, jnp.asarray(dt, d.dtype), kind, method)
