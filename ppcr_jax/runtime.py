"""JAX set-up of a ``ppcr`` process: XLA flags and precision, applied before JAX starts.

Imports no JAX at module level, so that a command can set XLA flags first.
"""

from __future__ import annotations

import os

# XLA's CPU fusion emitters make MJX's kinematics of the 7-link LWR4+ ~350x slower
# (508 ms vs 2.1 ms per call, measured); read by XLA when its backend starts.
XLA_CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"


def ensure_xla_flags():
    """Append ``XLA_CPU_FLAG`` to the ``XLA_FLAGS`` environment variable (once)."""
    if XLA_CPU_FLAG not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + XLA_CPU_FLAG).strip()


def configure(precision: str = "float64"):
    """Set XLA flags, import JAX, enable float64 when ``precision`` is "float64", and
    point the persistent compilation cache at ``$PPCR_JAX_CACHE`` (default
    ``~/.cache/ppcr_jax``). Returns the ``jax`` module."""
    ensure_xla_flags()
    import jax

    if precision == "float64":
        jax.config.update("jax_enable_x64", True)
    cache = os.environ.get("PPCR_JAX_CACHE", os.path.expanduser("~/.cache/ppcr_jax"))
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return jax
