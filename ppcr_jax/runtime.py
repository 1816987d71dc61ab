"""The process set-up of JAX for this package: the only code that touches ``XLA_FLAGS``.

``import ppcr_jax`` calls ``ensure_xla_flags()``: XLA reads ``XLA_FLAGS`` once, when its
backend starts, and XLA's CPU fusion emitters make MJX's kinematics of a 7-link chain
~350× slower (508 ms vs 2.1 ms per call on the LWR4+, measured), so the package adds
``XLA_CPU_FLAG`` before JAX starts. If JAX's backend already started without it (JAX was
used before ``ppcr_jax`` was imported), ``ensure_xla_flags`` raises ``RuntimeError``
naming the fix — never a silent 350× slowdown.

``configure(precision, devices)`` is for applications (the CLI, tests, notebooks, your
scripts): x64 for float64, JAX's persistent compilation cache, and the number of host CPU
devices. Library code never calls it.
"""

from __future__ import annotations

import os
import sys

__all__ = ["XLA_CPU_FLAG", "backend_started", "configure", "ensure_xla_flags", "set_host_devices"]

# XLA's CPU fusion emitters make MJX's kinematics of the 7-link LWR4+ ~350x slower.
XLA_CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"
_DEVICE_FLAG = "--xla_force_host_platform_device_count"
# The persistent compilation cache: $PPCR_JAX_CACHE, else this folder; programs that took
# longer than CACHE_MIN_COMPILE_S to compile are stored [s].
DEFAULT_CACHE_DIR = os.path.expanduser("~/.cache/ppcr_jax")
CACHE_MIN_COMPILE_S = 1.0


def backend_started() -> bool:
    """True when JAX's XLA backend has been initialised in this process."""
    if "jax" not in sys.modules:
        return False
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge._backends)
    except (ImportError, AttributeError):  # a JAX without that internal: assume started
        return True


def _add_flag(flag: str, replace_prefix: str | None = None) -> None:
    flags = os.environ.get("XLA_FLAGS", "").split()
    if replace_prefix is not None:
        flags = [f for f in flags if not f.startswith(replace_prefix)]
    if flag not in flags:
        flags.append(flag)
    os.environ["XLA_FLAGS"] = " ".join(flags)


def ensure_xla_flags() -> None:
    """Add ``XLA_CPU_FLAG`` to ``XLA_FLAGS`` before JAX's backend starts.

    Raises ``RuntimeError`` if the backend already started without it."""
    if XLA_CPU_FLAG in os.environ.get("XLA_FLAGS", "").split():
        return
    if backend_started():
        raise RuntimeError(
            "JAX's backend started before ppcr_jax was imported, without XLA_FLAGS="
            f"{XLA_CPU_FLAG} (which makes 7-DOF rollouts ~350x faster on CPU): import "
            "ppcr_jax before running any JAX computation, or start Python with "
            f"XLA_FLAGS={XLA_CPU_FLAG}"
        )
    _add_flag(XLA_CPU_FLAG)


def set_host_devices(n: int) -> None:
    """Split the host CPU into ``n`` JAX devices (must run before JAX's backend starts;
    ``ValueError`` otherwise or for n < 1)."""
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"devices must be an int >= 1, got {n!r}")
    if backend_started():
        raise ValueError("devices must be set before JAX starts (JAX's backend is running)")
    _add_flag(f"{_DEVICE_FLAG}={n}", replace_prefix=_DEVICE_FLAG)


def configure(precision: str = "float64", devices: int | None = None):
    """Set JAX up for an application: ``precision`` "float64" enables x64; the persistent
    compilation cache in ``$PPCR_JAX_CACHE`` (default ``DEFAULT_CACHE_DIR``); ``devices``
    host CPU devices (before JAX starts). Returns the ``jax`` module."""
    if precision not in ("float64", "float32"):
        raise ValueError(f"precision must be float64 or float32, got {precision!r}")
    if devices is not None:
        set_host_devices(devices)
    ensure_xla_flags()
    import jax

    if precision == "float64":
        jax.config.update("jax_enable_x64", True)
    jax.config.update(
        "jax_compilation_cache_dir", os.environ.get("PPCR_JAX_CACHE", DEFAULT_CACHE_DIR)
    )
    jax.config.update("jax_persistent_cache_min_compile_time_secs", CACHE_MIN_COMPILE_S)
    return jax
