"""The two engines behind one interface: ``mjx`` (MuJoCo's MJX, the reference) and
``chain`` (``engine.chain``, structure-of-arrays, for fixed-base trees of hinges).

``make(m, cfg)`` returns an object with the per-state quantities the rollout and the
controllers read — ``state(q, q̇) -> x`` (the tuple the rollout carries: (q, q̇) and what
the engine keeps with them), ``stages(*x) -> d``, ``site(d) -> (p (3,), J (3, nv))``,
``mass(d) -> M``, ``bias(d) -> b(q, q̇)``, ``gravity(d)``, ``coriolis_times(d, v)``,
``jdot_times(d, v)``, ``finish(d, u, F, J, M, L) -> x'`` — so that controllers and
the loop are written once. ``cfg.engine``: "mjx", "chain", or "auto" (chain where
``chain.supports(m)``, else mjx).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..core.types import ENGINES, Config
from . import chain, linalg, model
from ._mjx import mjx

__all__ = ["Chain", "MJX", "make", "resolve"]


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
