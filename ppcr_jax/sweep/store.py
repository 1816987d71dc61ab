"""The on-disk format of a sweep: a zarr v3 store (``FORMAT``).

Layout (zarr v3 group, metadata consolidated once at creation and never changed):
every variable is a 2-D array (n_groups, group_size) with zarr chunks (1, chunk), where a
group is one controller (n_groups = 1 unless ``controller`` is swept: changing the
controller changes the program, so chunks never mix controllers) and group_size is the
number of grid points per controller (the flat C-order index over the other axes).
Sweep chunk i is group i // chunks_per_group, block i % chunks_per_group: exactly one zarr
chunk of every variable. ``done`` (bool, one zarr chunk per sweep chunk) is set only after
the chunk's data is written; zarr's LocalStore writes every chunk file atomically
(temporary file + rename), so a SIGKILL at any instant leaves each chunk either done or
not done, never half-counted. ``resume=True`` skips done chunks and recomputes the rest
(a not-done chunk may hold stale data from the killed run; it is overwritten). The store
is created in a temporary folder and renamed into place, so it appears whole or not at
all. The attributes hold the resolved configuration (``config``: JSON of the spec, axis
values, chunk size, …) and ``ppcr_jax_version``.

Several processes write disjoint zarr chunks of one store (safe concurrently); process 0
creates it and the others wait for it (``wait_for``).
"""

from __future__ import annotations

import os
import pathlib
import time
import uuid
import warnings

import numpy as np

from .planning import Plan
from .spec import VARIABLES, SweepSpec

# How long a non-zero process waits for process 0's store to appear [s].
STORE_WAIT_S = 120.0
FORMAT = "ppcr_jax.sweep/1"


def config(spec: SweepSpec, pl: Plan) -> dict:
    """The resolved configuration kept in the store's attributes (JSON-able)."""
    from .. import __version__

    return {
        "format": FORMAT,
        "ppcr_jax_version": __version__,
        "spec": spec.to_dict(),
        "dims": list(spec.dims),
        "shape": list(spec.shape),
        "n_steps": spec.n_steps,
        "chunk": pl.chunk,
        "n_chunks": pl.n_chunks,
        "n_groups": pl.n_groups,
        "group_size": pl.group_size,
        "chunks_per_group": pl.chunks_per_group,
        "groups": list(spec.controllers),
        "storage_dims": ["group", "index"],
    }


def create(out: pathlib.Path, spec: SweepSpec, pl: Plan) -> None:
    """Create the whole store in a temporary folder, then rename it into place."""
    import zarr

    from .. import __version__

    cfg = config(spec, pl)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{uuid.uuid4().hex[:8]}"
    root = zarr.open_group(str(tmp), mode="w-", zarr_format=3)
    root.attrs.update({"ppcr_jax_version": __version__, "config": cfg})
    shape = (pl.n_groups, pl.group_size)
    for name, (dtype, fill, units, desc) in VARIABLES.items():
        a = root.create_array(name, shape=shape, chunks=(1, pl.chunk), dtype=dtype, fill_value=fill)
        a.attrs.update({"units": units, "long_name": desc})
    root.create_array("done", shape=(pl.n_chunks,), chunks=(1,), dtype="bool", fill_value=False)
    with warnings.catch_warnings():  # "consolidated metadata is not in the v3 spec"
        warnings.simplefilter("ignore")
        zarr.consolidate_metadata(str(tmp))
    try:
        os.rename(tmp, out)
    except OSError as exc:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
        raise ValueError(f"{out} exists; pass --resume to continue it") from exc


def read_config(out: pathlib.Path) -> dict:
    import zarr

    try:
        root = zarr.open_group(str(out), mode="r")
        cfg = dict(root.attrs["config"])
    except Exception as exc:  # noqa: BLE001 — anything unreadable is "not a sweep store"
        raise ValueError(f"{out} is not a ppcr sweep store ({type(exc).__name__})") from None
    if cfg.get("format") != FORMAT:
        raise ValueError(f"{out} is not a ppcr sweep store (format {cfg.get('format')!r})")
    return cfg


def check_resume(out: pathlib.Path, spec: SweepSpec) -> dict:
    cfg = read_config(out)
    stored = SweepSpec.from_dict(cfg["spec"])
    if stored != spec:
        a, b = stored.to_dict(), spec.to_dict()
        diff = [k for k in a if a[k] != b[k]]
        raise ValueError(
            f"{out} holds a different sweep ({', '.join(diff)} differ); resume it with the "
            "same parameters or choose another output"
        )
    return cfg


def done_flags(out: pathlib.Path) -> np.ndarray:
    """The ``done`` flag of every sweep chunk (bool, shape (n_chunks,))."""
    import zarr

    return np.asarray(zarr.open_array(str(out / "done"), mode="r")[:], dtype=bool)


def wait_for(out: pathlib.Path, spec: SweepSpec, rank: int) -> dict:
    """On process ``rank`` > 0: wait up to ``STORE_WAIT_S`` for process 0's store, then
    check it holds ``spec``; returns its configuration."""
    deadline = time.monotonic() + STORE_WAIT_S
    while not (out / "zarr.json").exists():
        if time.monotonic() > deadline:
            raise ValueError(f"process {rank}: {out} did not appear within {STORE_WAIT_S:g} s")
        time.sleep(0.05)
    return check_resume(out, spec)


class Writer:
    """The store ``out`` opened for writing chunks (its arrays looked up once)."""

    def __init__(self, out: pathlib.Path):
        import zarr

        self.root = zarr.open_group(str(out), mode="r+")
        self.arrays = {name: self.root[name] for name in VARIABLES}
        self.done_arr = self.root["done"]

    def done(self) -> np.ndarray:
        """The ``done`` flag of every sweep chunk (bool, shape (n_chunks,))."""
        return np.asarray(self.done_arr[:], dtype=bool)

    def write(self, i: int, group: int, start: int, n: int, values: dict) -> None:
        """Write chunk ``i``: ``values[name]`` (length ``n``) at ``[group, start:start+n]``,
        then (only then) its ``done`` flag."""
        for name, v in values.items():
            self.arrays[name][group, start : start + n] = v
        self.done_arr[i] = True  # only after the chunk's data is written

    def n_diverged(self) -> int:
        """Diverged rollouts in the whole store."""
        return int(np.sum(self.root["diverged"][:]))
