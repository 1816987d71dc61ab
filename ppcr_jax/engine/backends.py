"""The two engines behind one interface: ``mjx`` (MuJoCo's MJX, the reference) and
``chain`` (``engine.chain``, structure-of-arrays, for fixed-base trees of hinges).

``make(m, cfg)`` returns an object with the per-state quantities the rollout and the
controllers read — ``state(q, q̇) -> x`` (the tuple the rollout carries: (q, q̇) and what
the engine keeps with them), ``stages(*x) -> d``, ``site(d) -> (p (3,), J (3, nv))``,
``site_pose(d) -> (p, R (3, 3), J_p, J_r (3, nv))`` (the site frame and its rotational
Jacobian), ``kinematics_at(d, q)`` (the same at a configuration q: a pure function of q
for ``jax.jvp``; only the kinematics of ``d`` are replaced),
``mass(d) -> M``, ``bias(d) -> b(q, q̇)``, ``gravity(d)``, ``coriolis_times(d, v)``,
``jdot_times(d, v)``, ``jac_dot(d) -> (J̇_p, J̇_r)`` (3, nv) along the stage's q̇,
``finish(d, u, F, J, M, L) -> x'`` — so that controllers and the loop are written once.
``cfg.engine``: "mjx", "chain", or "auto" (chain where ``chain.supports(m)``, else mjx).
``dynamics_terms`` (→ ``Terms``) reads those quantities at one state through ``make``, for
the oracle tests.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.types import ENGINES, Config
from . import chain, linalg, model
from ._mjx import mjx

__all__ = ["Chain", "MJX", "Terms", "dynamics_terms", "make", "resolve"]


class MJX:
    """MJX's stages (``engine.model``) at a state; ``d`` is an ``mjx.Data``."""

    name = "mjx"

    def __init__(self, m, site: str, jdot: str):
        self.m, self.jdot = m, jdot
        self.sid = model.site_id(m, site)
        self.bid = int(np.asarray(m.site_bodyid)[self.sid])
        dtype = m.opt.timestep.dtype
        d0 = mjx.make_data(m)
        self.d0 = jax.tree_util.tree_map(
            lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, d0
        )

    def state(self, q, qd):
        return (q, qd)

    def stages(self, q, qd):
        return model.stages(self.m, self.d0.replace(qpos=q, qvel=qd))

    def site(self, d):
        return model.site_jac(self.m, d, self.sid, self.bid)

    def site_pose(self, d):
        return model.site_pose(self.m, d, self.sid, self.bid)

    def kinematics_at(self, d, q):
        return model.pose_at(self.m, d, self.sid, self.bid, q)

    def mass(self, d):
        return mjx.full_m(self.m, d)

    def bias(self, d):
        return d.qfrc_bias

    def gravity(self, d):
        return model.gravity(self.m, d)

    def coriolis_times(self, d, v):
        return model.coriolis_times(self.m, d, v)

    def jdot_times(self, d, v):
        return model.jdot_times(self.m, d, self.sid, self.bid, v, self.jdot)

    def jac_dot(self, d):
        return model.jac_dot(self.m, d, self.sid, self.bid, self.jdot)

    def finish(self, d, u, F, J, M, L):
        return self.finish_applied(d, u, J.T @ F, M, L)

    def finish_applied(self, d, u, qfrc, M, L, damping=None):
        """``finish`` with the applied joint torque qfrc (nv,) given directly, and
        ``damping`` (nv,) [N·m·s/rad] integrated implicitly (``model.finish``)."""
        dn = model.finish(self.m, d, u, qfrc, L, M, damping)
        return self.state(dn.qpos, dn.qvel)


class Chain:
    """The structure-of-arrays engine (``engine.chain``); ``d`` is a ``ChainData``."""

    name = "chain"

    def __init__(self, m, site: str | None, s=None, sid: int | None = None):
        self.m, self.s = m, chain.spec(m) if s is None else s
        self.sid = model.site_id(m, site) if sid is None else sid
        self.h = m.opt.timestep

    def state(self, q, qd):
        """(q, q̇, sin θ, cos θ), θ = q − qpos0: the joints' sines and cosines are computed
        once, where the state is made, and carried; computed inside the step, XLA would
        recompute them in every fusion that reads them (measured: 52 copies on arm3)."""
        return (q, qd, *chain.joint_sincos(self.s, q))

    def stages(self, q, qd, sin_th, cos_th):
        return chain.stages(self.s, q, qd, sin_th, cos_th)

    def site(self, d):
        return chain.site(self.s, d, self.sid)

    def site_pose(self, d):
        return chain.site_pose(self.s, d, self.sid)

    def kinematics_at(self, d, q):
        return chain.pose_at(self.s, self.sid, q)

    def mass(self, d):
        return chain.mass_matrix(self.s, d)

    def bias(self, d):
        return d.bias

    def gravity(self, d):
        return chain.gravity(self.s, d)

    def coriolis_times(self, d, v):
        return chain.coriolis_times(self.s, d, v)

    def jdot_times(self, d, v):
        return chain.jdot_times(self.s, d, self.sid, v)

    def jac_dot(self, d):
        return chain.jac_dot(self.s, d, self.sid)

    def finish(self, d, u, F, J, M, L):
        return self.finish_applied(d, u, linalg.matvec(J.T, F), M, L)

    def finish_applied(self, d, u, qfrc, M, L, damping=None):
        """``finish`` with the applied joint torque qfrc (nv,) given directly, and
        ``damping`` (nv,) [N·m·s/rad] integrated implicitly (``chain.step``)."""
        return self.state(*chain.step(self.s, d, u, qfrc, M, L, self.h, damping))


def resolve(m, engine: str) -> str:
    """The engine that ``engine`` (one of ``ENGINES``) means for model ``m``."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if engine == "auto":
        return "chain" if chain.supports(m) else "mjx"
    return engine


def make(m, cfg: Config):
    """The engine object for model ``m`` under ``cfg`` (``cfg.engine``, ``cfg.site``)."""
    if resolve(m, cfg.engine) == "chain":
        return Chain(m, cfg.site)
    return MJX(m, cfg.site, cfg.jdot)


class Terms(NamedTuple):
    """Model terms of (26)/(28) at one state, computed the way the controller does.

    p (3,) site position [m]; J (3, nv) translational site Jacobian; M (nv, nv);
    c_qr (nv,) = C(q, q̇)·v by polarisation ¼[b(q, q̇ + v) − b(q, q̇ − v)] [N·m];
    G (nv,) = b(q, 0) [N·m] in closed form (``model.gravity``); jdot_v (3,) = J̇(q, q̇)·v
    (``mjx.jac_dot``, or ``jax.jvp`` of q ↦ J(q)v along q̇ with ``jdot="jvp"``).
    """

    p: jax.Array
    J: jax.Array
    M: jax.Array
    c_qr: jax.Array
    G: jax.Array
    jdot_v: jax.Array


def dynamics_terms(m, q, qd, v, site: str = "ee", jdot: str = "mjx", engine: str = "mjx") -> Terms:
    """The controller's engine quantities at state (q, q̇) for a velocity v (e.g. q̇_r).

    Exposed for oracle tests against MuJoCo C and Pinocchio; the rollout uses the same
    helpers. Args: m ``mjx.Model``; q (nq,), qd (nv,), v (nv,); jdot one of ``JDOTS``;
    engine one of ``ENGINES``. Returns ``Terms``.
    """
    eng = make(m, Config(n_steps=1, site=site, jdot=jdot, engine=engine))
    d = eng.stages(*eng.state(q, qd))
    p, J = eng.site(d)
    return Terms(
        p=p,
        J=J,
        M=eng.mass(d),
        c_qr=eng.coriolis_times(d, v),
        G=eng.gravity(d),
        jdot_v=eng.jdot_times(d, v),
    )
