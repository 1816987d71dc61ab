"""Lazy imports shared by the tuning modules, so that importing ``ppcr_jax.tuning`` (as
``ppcr``'s parser does to register ``ppcr tune``) starts no JAX."""

from __future__ import annotations

import functools
import importlib


class _Lazy:
    """A module imported on first attribute access, so that importing ``tuning`` (as
    ``ppcr``'s parser does to register ``ppcr tune``) starts no JAX: XLA flags and
    ``--devices`` must act before JAX does."""

    def __init__(self, name: str):
        self.__dict__["_name"] = name

    def __getattr__(self, attr):
        return getattr(importlib.import_module(self.__dict__["_name"]), attr)


jax = _Lazy("jax")
jnp = _Lazy("jax.numpy")
optax = _Lazy("optax")
experiments = _Lazy("ppcr_jax.experiments")
law = _Lazy("ppcr_jax.law")
robots = _Lazy("ppcr_jax.robots")
sim = _Lazy("ppcr_jax.sim")
ik = _Lazy("ppcr_jax.robots.ik")


def _jit(**jit_kwargs):
    """``jax.jit`` applied on the first call (see ``_Lazy``)."""

    def deco(f):
        compiled = []

        @functools.wraps(f)
        def wrapper(*args, **kwargs):
            if not compiled:
                compiled.append(jax.jit(f, **jit_kwargs))
            return compiled[0](*args, **kwargs)

        return wrapper

    return deco
