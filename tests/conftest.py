"""Test configuration: float64 everywhere and a persistent compilation cache.

MJX compilation dominates the suite's time, so compiled executables are cached on disk
(``.jax_cache`` at the repo root, or ``$PPCR_JAX_CACHE``) and re-used by later runs.
"""

import os
import pathlib

# XLA's CPU fusion emitters make MJX's kinematics of the 7-link LWR4+ ~350x slower
# (measured 508 ms vs 2.1 ms per call); must be set before JAX starts its backend.
_FLAG = "--xla_cpu_use_fusion_emitters=false"
if _FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + _FLAG).strip()

import jax  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"

os.environ.setdefault("PPCR_JAX_CACHE", str(ROOT / ".jax_cache"))
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", os.environ["PPCR_JAX_CACHE"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
