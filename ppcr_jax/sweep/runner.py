"""Running a sweep: ``run`` computes the chunks of a ``Plan`` and writes them to the store.

Each chunk runs as one ``engine.rollout_batch`` call whose batch is sharded over the local
JAX devices (``jax.sharding.NamedSharding`` on a 1-D ``Mesh``, ``PartitionSpec`` on the
batch axis, the model replicated; on a single device the batch is simply placed there;
the last chunk is padded by repeating its last point, so nothing recompiles, and the
padding is dropped on write) and is written to the zarr store (``store``), chunk by
chunk, while the next chunk computes.

Values are bit-for-bit reproducible for the same device set and chunk size; another
split of the batch (e.g. 2 devices instead of 1) may differ in the last bits, since XLA
vectorises differently per batch size.

Several processes (``jax.distributed``): after the caller ran
``jax.distributed.initialize(...)``, ``jax.process_count() > 1`` splits the chunk list —
chunk i runs on process i % P, sharded over that process's local devices. Process 0
creates (or checks) the store; the others wait for it; every process writes only its own
chunks (disjoint zarr chunks, so concurrent writes are safe) and all meet at a barrier at
the end. On CPU, JAX 0.10.2 uses gloo for the cross-process collectives by default
(``jax_cpu_collectives_implementation``); nothing needs setting.
"""

from __future__ import annotations

import pathlib
import sys
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from . import params, planning, store
from .planning import DEFAULT_MAX_MEMORY, Plan
from .spec import SweepSpec


def _make_model(spec: SweepSpec, dtype, device):
    """``engine.make_model`` for ``spec`` with its arrays on ``device`` (a local device: in
    a distributed run ``jax.devices()[0]`` belongs to process 0)."""
    from .. import robots
    from ..engine import make_model

    return make_model(robots.get(spec.robot).load(), dtype, dt=spec.dt, device=device)


def _allgather_ok(ok: bool) -> np.ndarray:
    from jax.experimental import multihost_utils as mu

    return np.asarray(mu.process_allgather(np.int32(1 if ok else 0))).reshape(-1)


def _sync(name, fn):
    """Run ``fn`` (may raise ValueError) on every process and fail everywhere together."""
    import jax

    if jax.process_count() == 1:
        return fn()
    err, res = None, None
    try:
        res = fn()
    except ValueError as exc:
        err = exc
    oks = _allgather_ok(err is None)
    if err is not None:
        raise err
    if not oks.all():
        bad = ", ".join(str(i) for i in np.flatnonzero(oks == 0))
        raise ValueError(f"sweep setup failed on process {bad} ({name}); see its error")
    return res


def _check(spec: SweepSpec):
    """``ValueError`` unless ``spec`` is a SweepSpec JAX can run; returns its float dtype."""
    import jax
    import jax.numpy as jnp

    if not isinstance(spec, SweepSpec):
        raise ValueError("spec must be a SweepSpec")
    if spec.precision == "float64" and not jax.config.jax_enable_x64:
        raise ValueError(
            "precision float64 needs jax_enable_x64: call "
            "jax.config.update('jax_enable_x64', True) first (the CLI does)"
        )
    return jnp.float64 if spec.precision == "float64" else jnp.float32


def _create_or_check(spec: SweepSpec, out: pathlib.Path, m, devs, max_memory, resume, chunk):
    """Process 0's setup: plan, print the plan on stderr, create the store (or check the
    one to resume, whose chunk size is kept)."""
    stored_chunk = None
    if out.exists() or out.is_symlink():
        if not resume:
            raise ValueError(f"{out} exists; pass --resume to continue it or choose another output")
        stored_chunk = store.check_resume(out, spec)["chunk"]
        if chunk is not None and chunk != stored_chunk:
            raise ValueError(
                f"chunk = {chunk} differs from the stored chunk size {stored_chunk} of {out}"
            )
    pl = planning.plan(spec, max_memory, devs, stored_chunk or chunk, _model=m)
    sys.stderr.write(pl.describe() + "\n")
    if stored_chunk is None:
        store.create(out, spec, pl)
    return pl


def _setup(spec: SweepSpec, out: pathlib.Path, m, devs, max_memory, resume, chunk) -> Plan:
    """The plan of this process, once the store exists and holds ``spec``.

    Process 0 plans and creates (or checks) the store; then the others find it, check it
    and plan their own device count. Every process takes part in both steps (each is one
    collective when there are several processes), so all fail together.
    """
    import jax

    rank = jax.process_index()
    args = (spec, out, m, devs, max_memory, resume, chunk)
    pl = _sync("store", (lambda: _create_or_check(*args)) if rank == 0 else lambda: None)

    def setup_other():
        cfg = store.wait_for(out, spec, rank)
        return planning.plan(spec, max_memory, devs, cfg["chunk"], _model=m)

    return _sync("plan", (lambda: pl) if rank == 0 else setup_other)


def _placement(m, devs):
    """(shard, place, model): the batch's sharding, ``place(x, sharding)`` and the model
    as the rollouts see it.

    Several devices: the batch axis sharded over a 1-D mesh, the model replicated. One
    device: no explicit placement when it is the device ``mjx.put_model`` put the model
    on (jax.devices()[0]; the program is then the very one a plain
    ``engine.rollout_batch`` call compiles, so compiled executables are shared with other
    callers and the persistent cache — a 1-device mesh would compile an equivalent but
    separate program). Otherwise (e.g. process > 0 of a distributed run, whose model
    ``mjx.put_model`` placed on process 0's device) model and batch go to the device.
    """
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec, SingleDeviceSharding

    if len(devs) > 1:
        mesh = Mesh(np.array(devs), ("batch",))
        shard = NamedSharding(mesh, PartitionSpec("batch"))
        repl = NamedSharding(mesh, PartitionSpec())
    elif devs[0] != jax.devices()[0]:
        shard = repl = SingleDeviceSharding(devs[0])
    else:
        shard = repl = None
    place = (lambda x, s: x) if shard is None else jax.device_put
    m_rep = (
        m
        if shard is None  # the same model object: the engine's compiled entry is shared
        else jax.tree_util.tree_map(lambda x: place(x, repl) if isinstance(x, jax.Array) else x, m)
    )
    return shard, place, m_rep


def _engine_ran(m, engine: str) -> str | None:
    """The engine the loop built for the rollouts of ``m`` under ``Config.engine == engine``."""
    from ..engine import loop

    return loop.engine_ran(m, engine)


class _Job(NamedTuple):
    """A dispatched chunk: index, group, start and valid size in the group, the flat
    inner indices (padded, shape (batch,)) and the batch ``Summary`` (in flight)."""

    i: int
    group: int
    start: int
    n: int
    idx: np.ndarray
    summary: object


class _Chunks:
    """Per-chunk compute: a chunk's batched ``Params`` on the devices, one
    ``engine.rollout_batch`` call (dispatched asynchronously), and its Dataset values."""

    def __init__(self, spec: SweepSpec, pl: Plan, m, devs, dtype):
        from .. import robots
        from ..core.types import Config

        self.spec, self.pl = spec, pl
        self.shard, self.place, self.model = _placement(m, devs)
        self.base = params.base_params(spec, dtype)
        site = robots.get(spec.robot).site
        self.cfgs = [
            Config(
                n_steps=spec.n_steps,
                controller=c,
                feedforward=spec.feedforward,
                record="summary",
                site=site,
                max_delay=spec.max_delay,
                strategy=spec.strategy,
                engine=spec.engine,
                task=spec.task,
            )
            for c in spec.controllers
        ]

    def dispatch(self, i: int) -> _Job:
        from ..engine import rollout_batch

        g, start, n, idx = planning.chunk_indices(self.pl, i)
        p = self.place(params.chunk_params(self.spec, self.base, idx), self.shard)
        return _Job(i, g, start, n, idx, rollout_batch(self.model, p, self.cfgs[g]).summary)

    def values(self, job: _Job) -> dict:
        """The chunk's Dataset variables (numpy, length ``job.n``; waits for the rollout)."""
        spec, forces = self.spec, None
        if "force" in spec.axes:
            sub = np.unravel_index(job.idx[: job.n], spec.inner_shape)
            forces = spec.axes["force"][sub[spec.inner_dims.index("force")]]
        return params.variables(spec, self.base, job.summary, job.n, forces)


class _Tally:
    """Chunks written by this process and call: progress bar, counts and timing."""

    def __init__(self, spec: SweepSpec, total: int, progress: bool, callback):
        import jax
        from tqdm import tqdm

        nproc, rank = jax.process_count(), jax.process_index()
        self.n_steps, self.callback = spec.n_steps, callback
        self.bar = tqdm(
            total=total,
            disable=not progress,
            unit="rollout",
            file=sys.stderr,
            desc=f"sweep p{rank}" if nproc > 1 else "sweep",
            dynamic_ncols=True,
        )
        self.computed, self.n_roll, self.t_run = [], 0, time.perf_counter()
        # When the first chunk (with the compile) was written, and its size.
        self.first_t, self.first_n = None, 0

    def chunk_done(self, i: int, n: int) -> None:
        self.computed.append(i)
        self.n_roll += n
        if self.first_t is None:
            self.first_t, self.first_n = time.perf_counter(), n
        el = time.perf_counter() - self.t_run
        self.bar.update(n)
        self.bar.set_postfix_str(f"{self.n_roll * self.n_steps / max(el, 1e-9):,.0f} env-steps/s")
        if self.callback is not None:
            self.callback(i)

    def env_steps_per_s(self, t_end: float) -> float:
        """After the first chunk (which compiles) when more than one was computed, else
        overall; 0 if nothing was computed."""
        if not self.n_roll:
            return 0.0
        if len(self.computed) > 1:
            return (self.n_roll - self.first_n) * self.n_steps / max(t_end - self.first_t, 1e-9)
        return self.n_roll * self.n_steps / max(t_end - self.t_run, 1e-9)

    def first_chunk_s(self) -> float:
        return (self.first_t - self.t_run) if self.first_t is not None else 0.0


def _compute_and_write(todo, chunks: _Chunks, writer: store.Writer, tally: _Tally) -> None:
    """Run the chunks ``todo`` in order, one in flight while the previous one is written."""

    def finish(job: _Job):
        writer.write(job.i, job.group, job.start, job.n, chunks.values(job))
        tally.chunk_done(job.i, job.n)

    try:
        pending = None
        for i in todo:
            job = chunks.dispatch(i)
            if pending is not None:
                finish(pending)
            pending = job
        if pending is not None:
            finish(pending)
    finally:
        tally.bar.close()


def _barrier(out: pathlib.Path) -> None:
    """Several processes: the sweep is complete everywhere when run() returns anywhere."""
    import jax

    if jax.process_count() > 1:
        from jax.experimental import multihost_utils as mu

        mu.sync_global_devices(f"ppcr_sweep_done:{out}")


def run(
    spec: SweepSpec,
    out,
    max_memory=DEFAULT_MAX_MEMORY,
    devices=None,
    resume: bool = False,
    progress: bool = True,
    chunk: int | None = None,
    callback: Callable[[int], None] | None = None,
) -> dict:
    """Run (or resume) a sweep into the zarr store ``out``; print the plan on stderr.

    Args:
      spec: the sweep.
      out: path of the store (created; must not exist unless ``resume``).
      max_memory: memory budget per chunk (bytes or "4GiB"); devices: None (all local
        devices), a count or a list; chunk: rollouts per chunk (default from the budget).
      resume: continue ``out`` if it exists (the stored spec must equal ``spec``; its
        chunk size is kept); done chunks are skipped, nothing finished is recomputed.
      progress: tqdm bar on stderr (rollouts, env-steps/s, ETA).
      callback: called with the chunk index after each chunk is marked done.
    Returns:
      dict: out, n_rollouts, n_chunks, chunk, computed_chunks (list), computed_rollouts
      (valid ones, by this process and call), skipped_chunks, seconds (the whole call),
      first_chunk_s (until the first chunk was written, compile included),
      env_steps_per_s (after the first chunk when more than one was computed, else
      overall), n_diverged (whole store, process 0; None elsewhere), engine (the engine
      the rollouts ran on, "chain" or "mjx"; None if this call computed none), plan
      (``Plan``).
    Raises:
      ValueError: bad input, a grid that cannot fit the budget, ``out`` existing without
        ``resume``, a stored sweep that differs, float64 without x64 enabled.
    """
    import jax

    t0 = time.perf_counter()
    dtype = _check(spec)
    out = pathlib.Path(out)
    devs = planning.local_devices(devices)
    nproc, rank = jax.process_count(), jax.process_index()
    m = _make_model(spec, dtype, devs[0])
    pl = _setup(spec, out, m, devs, max_memory, resume, chunk)
    writer = store.Writer(out)
    done = writer.done()
    mine = [i for i in range(pl.n_chunks) if i % nproc == rank]
    todo = [i for i in mine if not done[i]]
    chunks = _Chunks(spec, pl, m, devs, dtype)
    total = sum(planning.chunk_indices(pl, i)[2] for i in todo)
    tally = _Tally(spec, total, progress, callback)
    _compute_and_write(todo, chunks, writer, tally)
    t_end = time.perf_counter()
    _barrier(out)
    return {
        "out": str(out),
        "n_rollouts": pl.n_rollouts,
        "n_chunks": pl.n_chunks,
        "chunk": pl.chunk,
        "computed_chunks": tally.computed,
        "computed_rollouts": tally.n_roll,
        "skipped_chunks": len(mine) - len(todo),
        "seconds": time.perf_counter() - t0,
        "first_chunk_s": tally.first_chunk_s(),
        "env_steps_per_s": tally.env_steps_per_s(t_end),
        "n_diverged": writer.n_diverged() if rank == 0 else None,
        "engine": _engine_ran(chunks.model, spec.engine),
        "plan": pl,
    }
