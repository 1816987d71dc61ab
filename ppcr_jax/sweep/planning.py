"""How a sweep is cut: ``plan`` → ``Plan`` (chunk size, memory and time estimates).

The grid is cut into fixed-size chunks that fit a memory budget; each chunk is one
``engine.rollout_batch`` call whose batch (the chunk rounded up to a multiple of the local
device count) is sharded over the devices (``runner``).

Memory estimate: per rollout, the bytes of one MJX ``Data`` (from
``jax.eval_shape(mjx.make_data, m)``), one ``Params`` and one ``Summary`` — the scan
carry and inputs — times ``MEMORY_SAFETY`` = 4. Measured on arm3 in float64 (XLA's
``memory_analysis`` of the compiled batch-1024 summary rollout: arguments + outputs +
temporaries ≈ 5.9 kB per rollout against ≈ 4.8 kB of carry and inputs), the factor leaves
≈ 3× headroom. The model itself, compiled code and the Python process are not counted.
The time estimate uses ``ROUGH_ENV_STEPS_PER_S`` and ``ROUGH_COMPILE_S``: rough figures
for a 2-core CPU, only meant to say "seconds", "minutes" or "hours".
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

from .spec import SweepSpec

# Memory estimate: carry + inputs per rollout times this (see the module docstring).
MEMORY_SAFETY = 4.0
# Rough closed-loop env-steps/s of a 2-core CPU at large batch, and compile seconds per
# program: only for the up-front time estimate.
ROUGH_ENV_STEPS_PER_S = {"float64": 2.0e5, "float32": 2.5e5}
ROUGH_COMPILE_S = 30.0
# Default memory budget per chunk [B] (--max-memory 4GiB).
DEFAULT_MAX_MEMORY = 4 * 2**30


@dataclasses.dataclass(frozen=True)
class Plan:
    """How a sweep is cut (``plan``).

    n_rollouts; shape (grid); n_steps; n_devices (local, per process); n_processes;
    chunk: rollouts per sweep chunk (= zarr chunk); batch: rollouts per device call
    (chunk rounded up to a multiple of n_devices, the padded size); n_groups (one per
    controller); group_size; chunks_per_group; n_chunks; bytes_per_rollout (estimate);
    bytes_per_chunk = batch·bytes_per_rollout; max_memory [B]; est_seconds (rough).
    """

    n_rollouts: int
    shape: tuple
    n_steps: int
    n_devices: int
    n_processes: int
    chunk: int
    batch: int
    n_groups: int
    group_size: int
    chunks_per_group: int
    n_chunks: int
    bytes_per_rollout: int
    bytes_per_chunk: int
    max_memory: int
    est_seconds: float

    def describe(self) -> str:
        shape = " x ".join(str(s) for s in self.shape) or "1"
        procs = f" x {self.n_processes} processes" if self.n_processes > 1 else ""
        return (
            f"sweep: {self.n_rollouts:,} rollouts ({shape}) x {self.n_steps:,} steps in "
            f"{self.n_chunks:,} chunks of {self.chunk:,} on {self.n_devices} device(s){procs}; "
            f"~{_fmt_bytes(self.bytes_per_chunk)} per chunk (budget "
            f"{_fmt_bytes(self.max_memory)}); roughly {_fmt_time(self.est_seconds)}"
        )


def _fmt_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(n) < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


def _fmt_time(s: float) -> str:
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


_UNITS = {
    "": 1,
    "b": 1,
    "k": 10**3,
    "kb": 10**3,
    "kib": 2**10,
    "m": 10**6,
    "mb": 10**6,
    "mib": 2**20,
    "g": 10**9,
    "gb": 10**9,
    "gib": 2**30,
    "t": 10**12,
    "tb": 10**12,
    "tib": 2**40,
}


def parse_bytes(text, name: str = "max_memory") -> int:
    """``4GiB``, ``512MiB``, ``1e9``, ``100kB`` … → bytes (int > 0); ``ValueError`` else."""
    if isinstance(text, int | float) and not isinstance(text, bool):
        val = float(text)
        unit = ""
    else:
        mt = re.fullmatch(r"\s*([0-9.]+(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*", str(text))
        if not mt or mt.group(2).lower() not in _UNITS:
            raise ValueError(f"{name} must be a size like 4GiB, 512MiB or 1e9, got {text!r}")
        val, unit = float(mt.group(1)), mt.group(2).lower()
    n = val * _UNITS[unit]
    if not math.isfinite(n) or n < 1:
        raise ValueError(f"{name} must be > 0 bytes, got {text!r}")
    return int(n)


def _rollout_bytes(m, robot: str, dtype) -> int:
    """Bytes of one rollout's scan carry and inputs: MJX Data + Params + Summary."""
    import jax

    from .. import robots
    from ..core.types import Summary
    from ..engine._mjx import mjx

    def nbytes(tree):
        return sum(
            int(np.prod(x.shape)) * np.dtype(x.dtype).itemsize
            for x in jax.tree_util.tree_leaves(tree)
            if hasattr(x, "dtype")
        )

    data = jax.eval_shape(mjx.make_data, m)
    itemsize = np.dtype(dtype).itemsize
    # Data's float leaves are cast to the model's dtype in the rollout.
    data_b = sum(
        int(np.prod(x.shape))
        * (itemsize if np.issubdtype(x.dtype, np.floating) else np.dtype(x.dtype).itemsize)
        for x in jax.tree_util.tree_leaves(data)
    )
    params_b = nbytes(jax.eval_shape(lambda: robots.get(robot).params(dtype)))
    summary_b = len(Summary._fields) * itemsize
    return data_b + params_b + summary_b


def local_devices(devices) -> list:
    """The local JAX devices a sweep runs on: all (None), the first ``devices`` (an int),
    or the given list."""
    import jax

    local = jax.local_devices()
    if devices is None:
        return list(local)
    if isinstance(devices, int) and not isinstance(devices, bool):
        if devices < 1:
            raise ValueError(f"devices must be >= 1, got devices = {devices}")
        if devices > len(local):
            raise ValueError(
                f"devices = {devices} but JAX has {len(local)} local device(s); on a CPU "
                f"set XLA_FLAGS=--xla_force_host_platform_device_count={devices} before "
                "JAX starts (ppcr sweep --devices does)"
            )
        return list(local[:devices])
    devs = list(devices)
    if not devs:
        raise ValueError("devices must not be empty")
    return devs


def plan(
    spec: SweepSpec,
    max_memory_bytes=DEFAULT_MAX_MEMORY,
    devices=None,
    chunk: int | None = None,
    *,
    _model=None,
) -> Plan:
    """Cut ``spec``'s grid into chunks that fit ``max_memory_bytes``.

    Args:
      spec: the sweep.
      max_memory_bytes: budget per chunk (int bytes or a string like "4GiB").
      devices: None (all local devices), a count, or a list of devices.
      chunk: rollouts per chunk (default: the largest multiple of the device count that
        fits the budget, at most one controller group rounded up to the device count).
    Returns:
      ``Plan``. Raises ``ValueError`` if even one rollout per device does not fit.
    """
    import jax

    from .. import robots
    from ..engine import make_model

    budget = parse_bytes(max_memory_bytes)
    devs = local_devices(devices)
    nd = len(devs)
    dtype = np.float64 if spec.precision == "float64" else np.float32
    m = (
        _model
        if _model is not None
        else make_model(robots.get(spec.robot).load(), dtype, dt=spec.dt)
    )
    bpr = int(math.ceil(MEMORY_SAFETY * _rollout_bytes(m, spec.robot, dtype)))
    fit = budget // bpr
    if fit < nd:
        raise ValueError(
            f"max_memory = {_fmt_bytes(budget)} cannot hold one rollout per device: "
            f"{nd} device(s) x ~{_fmt_bytes(bpr)} per rollout = {_fmt_bytes(nd * bpr)}; "
            "raise --max-memory or use fewer --devices"
        )
    group = int(np.prod(spec.inner_shape, dtype=np.int64))
    if chunk is None:
        chunk = min((fit // nd) * nd, -(-group // nd) * nd)
    else:
        if not isinstance(chunk, int | np.integer) or chunk < 1:
            raise ValueError(f"chunk must be an int >= 1, got chunk = {chunk!r}")
        chunk = int(chunk)
    batch = -(-chunk // nd) * nd
    if batch * bpr > budget:
        raise ValueError(
            f"chunk = {chunk} (padded to {batch} for {nd} device(s)) needs "
            f"~{_fmt_bytes(batch * bpr)}, more than max_memory = {_fmt_bytes(budget)}"
        )
    cpg = -(-group // chunk)
    n_groups = len(spec.controllers)
    n_chunks = n_groups * cpg
    steps = n_chunks * batch * spec.n_steps
    est = n_groups * ROUGH_COMPILE_S + steps / ROUGH_ENV_STEPS_PER_S[spec.precision]
    return Plan(
        n_rollouts=spec.n_rollouts,
        shape=spec.shape,
        n_steps=spec.n_steps,
        n_devices=nd,
        n_processes=jax.process_count(),
        chunk=chunk,
        batch=batch,
        n_groups=n_groups,
        group_size=group,
        chunks_per_group=cpg,
        n_chunks=n_chunks,
        bytes_per_rollout=bpr,
        bytes_per_chunk=batch * bpr,
        max_memory=budget,
        est_seconds=est,
    )


def chunk_indices(pl: Plan, i: int):
    """(group, start, n_valid, flat inner indices padded to ``pl.batch``) of chunk i."""
    g, b = divmod(i, pl.chunks_per_group)
    start = b * pl.chunk
    n = min(pl.chunk, pl.group_size - start)
    idx = np.arange(start, start + pl.batch)
    idx = np.minimum(idx, start + n - 1)  # padding repeats the last valid point
    return g, start, n, idx
