"""The paper's desired trajectory: the quintic p_d(t) from p0 to pf over the duration T.

A leaf module (only ``jax.numpy``): ``signals`` re-exports it and ``strategy`` time-scales
it, and neither may import the other's imports (``types`` imports ``strategy``).
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["quintic"]


def quintic(t, task):
    """p_d, ṗ_d, p̈_d of the paper's quintic p0 + (pf − p0)(10s³ − 15s⁴ + 6s⁵), s = t/T.

    Args: t [s] (scalar); task: a ``core.types.Task`` (any object with ``p0``, ``pf`` [m]
    (3,) and ``duration`` T [s]; duck-typed so this module imports nothing of the package).
    Returns: (p_d [m], ṗ_d [m/s], p̈_d [m/s²]), each (3,); ṗ_d = p̈_d = 0 outside [0, T].
    """
    T = jnp.maximum(task.duration, 1e-12)
    s = jnp.clip(t / T, 0.0, 1.0)
    inside = (t >= 0) & (t <= T)
    dp = task.pf - task.p0
    pos = 10 * s**3 - 15 * s**4 + 6 * s**5
    vel = jnp.where(inside, (30 * s**2 - 60 * s**3 + 30 * s**4) / T, 0.0)
    acc = jnp.where(inside, (60 * s - 180 * s**2 + 120 * s**3) / T**2, 0.0)
    return task.p0 + dp * pos, dp * vel, dp * acc
