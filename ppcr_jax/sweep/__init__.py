"""Batched grids over impact force × gains: chunked, sharded, resumable, on disk (zarr).

A sweep is a ``SweepSpec`` — robot, controller, scenario, duration, control period,
precision — plus ``axes``: an ordered mapping of swept parameter → 1-D values. The grid
is their Cartesian product. ``run`` cuts it into fixed-size chunks that fit a memory
budget (``plan``), runs each chunk as one ``engine.rollout_batch`` call whose batch is
sharded over the local JAX devices (the last chunk padded, so nothing recompiles) and
writes it to a zarr store, chunk by chunk, while the next chunk computes; several
processes (``jax.distributed``) split the chunks. ``open`` returns the
``xarray.Dataset``; ``plot`` draws its threshold and stiffness maps.

Values are bit-for-bit reproducible for the same device set and chunk size; another
split of the batch (e.g. 2 devices instead of 1) may differ in the last bits, since XLA
vectorises differently per batch size.

Modules (each documents its part)::

    spec       SweepSpec; the swept parameters (AXIS_NAMES) and the scenarios
    planning   plan → Plan: chunk size, memory and time estimates; parse_bytes
    store      the on-disk format (zarr layout, done flags, resume)
    params     the Params of each grid point; the Dataset variables of a Summary
    runner     run: per-chunk compute on the devices, writes, several processes
    dataset    open → xarray.Dataset; threshold / stiffness reductions; plot
    (the command line is ``ppcr sweep``, ``ppcr_jax.cli.sweep``)

The library never changes JAX's configuration: float64 sweeps need x64 enabled by the
caller (the CLI does), and the device count of a CPU is fixed before JAX starts (the CLI's
``--devices N`` sets ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` first).
Importing this package imports JAX but starts no backend (``--devices`` still acts).
"""

from .dataset import open, plot
from .params import plants
from .planning import MEMORY_SAFETY, Plan, parse_bytes, plan
from .runner import run
from .spec import AXIS_NAMES, GAIN_AXES, VARIABLES, SweepSpec

__all__ = [
    "AXIS_NAMES",
    "GAIN_AXES",
    "MEMORY_SAFETY",
    "VARIABLES",
    "Plan",
    "SweepSpec",
    "open",
    "parse_bytes",
    "plan",
    "plants",
    "plot",
    "run",
]
