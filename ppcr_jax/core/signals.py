"""Time signals of a rollout: the task's quintic, the force pulse, the spring wall.

Every function is unbatched and pure ``jax.numpy``; the same ``pulse`` drives the scalar
system, the MJX engine, the MuJoCo C oracle's numpy twin and the tuner's models.
"""

from __future__ import annotations

import jax.numpy as jnp

from .quintic import quintic
from .types import Impact, Params, Wall

__all__ = ["external_force", "impact_force", "pulse", "quintic", "surface_step", "wall_force"]


def pulse(t, amplitude, t_on, t_off, steepness):
    """The paper's smooth pulse (A/2)(tanh(s(t − t_on)) − tanh(s(t − t_off))).

    Args: t [s] (any shape); amplitude A; t_on, t_off [s]; steepness s [1/s].
    Returns: t's shape (broadcast), |pulse| < |A|.
    """
    return 0.5 * amplitude * (jnp.tanh(steepness * (t - t_on)) - jnp.tanh(steepness * (t - t_off)))


def impact_force(t, imp: Impact):
    """The end-effector force pulse F(t) = pulse(t)·n [N], shape (3,)."""
    return pulse(t, imp.amplitude, imp.t_on, imp.t_off, imp.steepness) * imp.direction


def _dot3(a, b):
    """a · b of two (3,) vectors as elementwise arithmetic (fuses into the step; an XLA
    reduce would not)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def wall_force(t, p, wall: Wall, s=0.0):
    """Force of the spring wall on the end-effector at p [m] (3,) [N]; s [m] is how far
    the surface has moved away (see ``Wall``)."""
    depth = jnp.maximum(_dot3(wall.point - s * wall.normal - p, wall.normal), 0.0)
    active = (t >= wall.t_on) & (t < wall.t_off)
    return jnp.where(active, wall.stiffness * depth, 0.0) * wall.normal


def external_force(t, p, params: Params, s=0.0):
    """Total external end-effector force at time t, position p [N], shape (3,); ``s`` [m]
    is how far the wall's surface has moved away (see ``Wall``)."""
    return impact_force(t, params.impact) + wall_force(t, p, params.wall, s)


def surface_step(env, F, t, t_contact, wall: Wall, h):
    """Advance the wall's surface state (s, ṡ) over one physics step h (semi-implicit)."""
    s, sd = env
    push = _dot3(F, wall.normal)  # ≥ 0: the force the robot exerts on the body
    acc = jnp.where(wall.mass > 0, push / jnp.where(wall.mass > 0, wall.mass, 1.0), 0.0)
    retreat = t >= t_contact + wall.retreat_delay
    sd = jnp.where(retreat, wall.retreat_speed, sd + h * acc)
    return s + h * sd, sd
