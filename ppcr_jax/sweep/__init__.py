"""Batched grids over impact force × gains: chunked, sharded, resumable, on disk (zarr).

A sweep is a ``SweepSpec`` — robot, controller, scenario, duration, control period,
precision — plus ``axes``: an ordered mapping of swept parameter → 1-D values. The grid
is their Cartesian product. ``run`` cuts it into fixed-size chunks that fit a memory
budget (``plan``), runs each chunk as one ``sim.rollout_batch`` call whose batch is
sharded over the local JAX devices (``jax.sharding.NamedSharding`` on a 1-D ``Mesh``,
``PartitionSpec`` on the batch axis, the model replicated; on a single device the batch
is simply placed there; the last chunk is padded by repeating its last point, so nothing
recompiles, and the padding is dropped on write) and writes it to a zarr store, chunk by
chunk, while the next chunk computes. ``open`` returns the ``xarray.Dataset``.

Values are bit-for-bit reproducible for the same device set and chunk size; another
split of the batch (e.g. 2 devices instead of 1) may differ in the last bits, since XLA
vectorises differently per batch size.

Swept parameters (``AXIS_NAMES``)::

    force       F_E, pulse amplitude [N]            (scenario "pulse" only)
    axis        pulse direction "x" | "y" | "z"      (scenario "pulse" only; categorical)
    k, ks       k [m/s], k_s [1/s] of law (27)
    rho0        ρ0 [m];  rho_inf  ρ∞ [m];  l  decay rate of ρ [1/s]
    kv          K_v = kv·I [N·m·s/rad]
    controller  "proposed" | "impedance" | "switched" (categorical)

Scenarios: ``pulse`` — the paper's end-effector force pulse (t_on/t_off from the spec,
0.95/1.05 s by default; 10 N along x unless swept); ``wall`` — the spring wall of
``reproduce``: 1000 N/m, the half-space x < x_w with x_w = p_dx(1.0 s), from t = 0 to
1.5 s; ``partial_gravity`` — the controller's gravity model is 0.6·G, no impact. On the
LWR4+ (``robot="lwr4plus"``, section 4.2): ``push`` — the stationary push test of
``ppcr_jax.lwr`` (hold p_d = [−0.431, 0.6, 0.5] m at ``lwr.Q_PUSH``, a push along y unless
the axis is swept, with the spec's t_on/t_off); ``moving_contact`` — the 2 s path into
the person's back (spring–mass, retreating after contact), no impact.
``wall`` is arm3's and ``push``/``moving_contact`` are the LWR4+'s; ``feedforward``
("full" = law (28), "gravity" = the paper's experimental variant) applies to all.

Variables of the Dataset (one dimension per swept parameter, in ``axes`` order):
max_abs_e [m] and max_abs_xi [–] on the disturbance axis from its onset (over all axes and
times for partial_gravity), stiffness K = F_E/max_abs_e [N/m] (NaN without a force axis
or for F_E = 0), mode (0 nominal, 1 reaction: max_abs_xi ≥ 1), peak_force [N],
return_time [s] = max(0, last instant with any |ξ_i| ≥ 1 − end of the disturbance)
(0 if never in reaction, inf if still in reaction at the last step — as
``metrics.return_time``; the end is t_off of the pulse/wall, 0 for partial_gravity, the
instant of the peak contact force for moving_contact),
diverged (state non-finite or |q̇| > ``sim.MAX_JOINT_SPEED``, or any value non-finite),
singular (σ_min/σ_max of J < ``sim.SINGULAR_INV_COND`` somewhere). A diverged rollout is
flagged and the sweep carries on.

Store layout (zarr v3 group, metadata consolidated once at creation and never changed):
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

Several processes (``jax.distributed``): after the caller ran
``jax.distributed.initialize(...)``, ``jax.process_count() > 1`` splits the chunk list —
chunk i runs on process i % P, sharded over that process's local devices. Process 0
creates (or checks) the store; the others wait for it; every process writes only its own
chunks (disjoint zarr chunks, so concurrent writes are safe) and all meet at a barrier at
the end. On CPU, JAX 0.10.2 uses gloo for the cross-process collectives by default
(``jax_cpu_collectives_implementation``); nothing needs setting.

Memory estimate (``plan``): per rollout, the bytes of one MJX ``Data`` (from
``jax.eval_shape(mjx.make_data, m)``), one ``Params`` and one ``Summary`` — the scan
carry and inputs — times ``MEMORY_SAFETY`` = 4. Measured on arm3 in float64 (XLA's
``memory_analysis`` of the compiled batch-1024 summary rollout: arguments + outputs +
temporaries ≈ 5.9 kB per rollout against ≈ 4.8 kB of carry and inputs), the factor leaves
≈ 3× headroom. The model itself, compiled code and the Python process are not counted.
The time estimate uses ``ROUGH_ENV_STEPS_PER_S`` and ``ROUGH_COMPILE_S``: rough figures
for a 2-core CPU, only meant to say "seconds", "minutes" or "hours".

The library never changes JAX's configuration: float64 sweeps need x64 enabled by the
caller (the CLI does), and the device count of a CPU is fixed before JAX starts (the CLI's
``--devices N`` sets ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` first).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import pathlib
import re
import sys
import time
import uuid
import warnings
from collections.abc import Callable, Mapping, Sequence

import numpy as np

__all__ = [
    "AXIS_NAMES",
    "GAIN_AXES",
    "MEMORY_SAFETY",
    "SCENARIOS",
    "VARIABLES",
    "Plan",
    "SweepSpec",
    "add_parser",
    "cmd_sweep",
    "main",
    "open",
    "parse_bytes",
    "plan",
    "plot",
    "run",
]

SCENARIOS = ("pulse", "wall", "partial_gravity", "push", "moving_contact")
# Scenarios that only one robot has (the others run on every robot).
_SCENARIO_ROBOT = {"wall": "arm3", "push": "lwr4plus", "moving_contact": "lwr4plus"}
_FORCE_SCENARIOS = ("pulse", "push")  # where force and axis can be swept
FEEDFORWARDS = ("full", "gravity")  # = sim.FEEDFORWARDS
CONTROLLERS = ("proposed", "impedance", "switched")  # = sim.CONTROLLERS
PRECISIONS = ("float64", "float32")
AXES3 = ("x", "y", "z")
GAIN_AXES = ("k", "ks", "rho0", "rho_inf", "l", "kv")
AXIS_NAMES = ("force", "axis", *GAIN_AXES, "controller")
CATEGORICAL = ("axis", "controller")
# Where a swept value goes in ``sim.Params`` (kv is expanded to K_v = kv·I).
_PATHS = {
    "force": "impact.amplitude",
    "axis": "impact.direction",
    "k": "gains.k",
    "ks": "gains.k_s",
    "rho0": "gains.rho0",
    "rho_inf": "gains.rho_inf",
    "l": "gains.l",
    "kv": "kv",
}
AXIS_UNITS = {
    "force": "N",
    "axis": "",
    "k": "m/s",
    "ks": "1/s",
    "rho0": "m",
    "rho_inf": "m",
    "l": "1/s",
    "kv": "N m s/rad",
    "controller": "",
}
AXIS_LABELS = {
    "force": "impact force F_E",
    "axis": "pulse axis",
    "k": "k",
    "ks": "k_s",
    "rho0": "rho_0",
    "rho_inf": "rho_inf",
    "l": "l",
    "kv": "K_v (= kv I)",
    "controller": "controller",
}
# name: (dtype, fill value, units, description)
VARIABLES = {
    "max_abs_e": ("float64", np.nan, "m", "max |e| on the disturbance axis from its onset"),
    "max_abs_xi": ("float64", np.nan, "1", "max |xi| on the disturbance axis from its onset"),
    "stiffness": ("float64", np.nan, "N/m", "apparent stiffness F_E / max |e|"),
    "mode": ("int8", -1, "1", "0 nominal (max |xi| < 1), 1 reaction; -1 not computed"),
    "peak_force": ("float64", np.nan, "N", "peak external end-effector force"),
    "return_time": (
        "float64",
        np.nan,
        "s",
        "last time any |xi_i| >= 1 minus the end of the disturbance (>= 0; "
        "inf if still in reaction at the end)",
    ),
    "diverged": ("bool", False, "", "state diverged or a value is non-finite"),
    "singular": ("bool", False, "", "Jacobian near-singular (sigma_min/sigma_max small)"),
}
# Memory estimate: carry + inputs per rollout times this (see the module docstring).
MEMORY_SAFETY = 4.0
# Rough closed-loop env-steps/s of a 2-core CPU at large batch, and compile seconds per
# program: only for the up-front time estimate.
ROUGH_ENV_STEPS_PER_S = {"float64": 2.0e5, "float32": 2.5e5}
ROUGH_COMPILE_S = 30.0
PARTIAL_GRAVITY_SCALE = 0.6
# How long a non-zero process waits for process 0's store to appear [s].
STORE_WAIT_S = 120.0
FORMAT = "ppcr_jax.sweep/1"
DEFAULT_MAX_MEMORY = 4 * 2**30


# ------------------------------------------------------------------------------- spec


def _canonical_axis(name: str, values) -> np.ndarray:
    """Validate one axis and return its values (float64, or str for categorical)."""
    if isinstance(values, str):
        values = [v for v in values.split(",") if v.strip()] if name in CATEGORICAL else [values]
    arr = np.asarray(values)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"{name} values must be 1-D, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} is empty: give at least one value")
    if name in CATEGORICAL:
        allowed = AXES3 if name == "axis" else CONTROLLERS
        vals = [str(v).strip() for v in arr.tolist()]
        bad = [v for v in vals if v not in allowed]
        if bad:
            raise ValueError(f"{name} must be among {', '.join(allowed)}, got {bad[0]!r}")
        out = np.array(vals, dtype=f"<U{max(len(v) for v in vals)}")
    else:
        try:
            out = np.asarray(arr, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name} values must be numbers, got {arr.tolist()!r}") from None
        if not np.all(np.isfinite(out)):
            raise ValueError(f"{name} values must be finite, got {out.tolist()}")
        low_ok = {"force": (out >= 0, ">= 0 N"), "ks": (out >= 0, ">= 0")}
        ok, what = low_ok.get(name, (out > 0, "> 0"))
        if not np.all(ok):
            raise ValueError(f"{name} must be {what}, got {name} = {out[~ok][0]:g}")
    if len(set(out.tolist())) != out.size:
        raise ValueError(f"{name} has duplicate values: {out.tolist()}")
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class SweepSpec:
    """What a sweep computes (validated on construction; ``ValueError`` names the field).

    Attributes:
      robot: robot asset name ("arm3").
      controller: "proposed" | "impedance" | "switched" (ignored if ``controller`` is an
        axis).
      scenario: "pulse" | "wall" | "partial_gravity" (see the module docstring).
      duration: simulated time [s]; dt: control period [s]; n_steps = round(duration/dt).
      precision: "float64" | "float32".
      axes: ordered mapping name → 1-D values over any subset of ``AXIS_NAMES``; the
        grid is their Cartesian product, dimensions in this order. Strings are allowed
        for the categorical axes ("x,y"). Non-swept parameters keep the paper's values.
      pulse_t_on, pulse_t_off: pulse timing [s] (scenarios "pulse" and "push").
      feedforward: "full" (law (28)) | "gravity" (u = −K_v s_q + G, the paper's LWR4+
        experiment).
    """

    robot: str = "arm3"
    controller: str = "proposed"
    scenario: str = "pulse"
    duration: float = 3.0
    dt: float = 1e-3
    precision: str = "float64"
    axes: Mapping[str, object] = dataclasses.field(default_factory=dict)
    pulse_t_on: float = 0.95
    pulse_t_off: float = 1.05
    feedforward: str = "full"

    def __post_init__(self):
        from .. import robots

        if self.robot not in robots.ROBOTS:
            raise ValueError(f"robot must be one of {', '.join(robots.ROBOTS)}, got {self.robot!r}")
        for name, allowed in (
            ("controller", CONTROLLERS),
            ("scenario", SCENARIOS),
            ("precision", PRECISIONS),
            ("feedforward", FEEDFORWARDS),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}"
                )
        need = _SCENARIO_ROBOT.get(self.scenario)
        if need is not None and self.robot != need:
            raise ValueError(
                f"scenario {self.scenario!r} is defined for robot {need!r}, got robot "
                f"{self.robot!r}"
            )
        for name in ("duration", "dt", "pulse_t_on", "pulse_t_off"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number [s], got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.dt <= 0:
            raise ValueError(f"dt must be > 0 s, got dt = {self.dt:g}")
        if self.duration <= 0:
            raise ValueError(f"duration must be > 0 s, got duration = {self.duration:g}")
        if round(self.duration / self.dt) < 1:
            raise ValueError(
                f"duration ({self.duration:g} s) must be at least one control "
                f"period dt ({self.dt:g} s)"
            )
        if self.pulse_t_on < 0 or self.pulse_t_off <= self.pulse_t_on:
            raise ValueError(
                f"pulse_t_off must be > pulse_t_on >= 0 s, got "
                f"{self.pulse_t_on:g}, {self.pulse_t_off:g}"
            )
        if not isinstance(self.axes, Mapping):
            raise ValueError("axes must be a mapping name -> values")
        axes = {}
        for name, values in self.axes.items():
            if name not in AXIS_NAMES:
                raise ValueError(
                    f"unknown sweep parameter {name!r}; allowed: {', '.join(AXIS_NAMES)}"
                )
            axes[name] = _canonical_axis(name, values)
        if self.scenario not in _FORCE_SCENARIOS:
            for name in ("force", "axis"):
                if name in axes:
                    raise ValueError(
                        f"{name} can only be swept in the pulse and push scenarios "
                        f"(scenario = {self.scenario!r})"
                    )
        object.__setattr__(self, "axes", axes)
        self._check_gains()

    def _check_gains(self):
        from .. import sim

        g = sim.default_params(self.robot).gains
        lo = {
            n: float(np.min(self.axes[n])) if n in self.axes else float(getattr(g, f))
            for n, f in (("rho0", "rho0"), ("rho_inf", "rho_inf"), ("k", "k"))
        }
        hi = {
            n: float(np.max(self.axes[n])) if n in self.axes else float(getattr(g, f))
            for n, f in (("rho_inf", "rho_inf"), ("k", "k"))
        }
        if lo["rho0"] <= hi["rho_inf"]:
            raise ValueError(
                f"rho0 must be > rho_inf at every grid point, got rho0 = "
                f"{lo['rho0']:g} with rho_inf = {hi['rho_inf']:g}"
            )
        if "proposed" in self.controllers:
            sim.check_discretisation(hi["k"], lo["rho_inf"], self.dt)

    # -- derived
    @property
    def controllers(self) -> tuple[str, ...]:
        """The controller of each group (one group unless ``controller`` is swept)."""
        if "controller" in self.axes:
            return tuple(self.axes["controller"].tolist())
        return (self.controller,)

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))

    @property
    def dims(self) -> tuple[str, ...]:
        return tuple(self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(int(v.size) for v in self.axes.values())

    @property
    def inner_dims(self) -> tuple[str, ...]:
        """Dimensions inside a group (all but ``controller``), in ``axes`` order."""
        return tuple(d for d in self.axes if d != "controller")

    @property
    def inner_shape(self) -> tuple[int, ...]:
        return tuple(int(self.axes[d].size) for d in self.inner_dims)

    @property
    def n_rollouts(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64))

    def to_dict(self) -> dict:
        """JSON-able dict; ``axes`` as an ordered list of [name, values]."""
        return {
            "robot": self.robot,
            "controller": self.controller,
            "scenario": self.scenario,
            "duration": self.duration,
            "dt": self.dt,
            "precision": self.precision,
            "pulse_t_on": self.pulse_t_on,
            "pulse_t_off": self.pulse_t_off,
            "feedforward": self.feedforward,
            "axes": [[n, v.tolist()] for n, v in self.axes.items()],
        }

    @classmethod
    def from_dict(cls, d: dict) -> SweepSpec:
        d = dict(d)
        d["axes"] = {n: v for n, v in d["axes"]}
        return cls(**d)

    def __eq__(self, other):
        if not isinstance(other, SweepSpec):
            return NotImplemented
        return json.dumps(self.to_dict()) == json.dumps(other.to_dict())

    __hash__ = None


# ------------------------------------------------------------------------------- plan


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

    from .. import sim
    from .._mjx import mjx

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
    params_b = nbytes(jax.eval_shape(lambda: sim.default_params(robot, dtype)))
    summary_b = len(sim.Summary._fields) * itemsize
    return data_b + params_b + summary_b


def _local_devices(devices):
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

    from .. import experiments

    budget = parse_bytes(max_memory_bytes)
    devs = _local_devices(devices)
    nd = len(devs)
    dtype = np.float64 if spec.precision == "float64" else np.float32
    m = _model if _model is not None else experiments.setup(spec.robot, spec.dt, dtype)[0]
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


# --------------------------------------------------------------------------- the store


def _config(spec: SweepSpec, pl: Plan) -> dict:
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


def _create_store(out: pathlib.Path, spec: SweepSpec, pl: Plan) -> None:
    """Create the whole store in a temporary folder, then rename it into place."""
    import zarr

    from .. import __version__

    cfg = _config(spec, pl)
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


def _read_config(out: pathlib.Path) -> dict:
    import zarr

    try:
        root = zarr.open_group(str(out), mode="r")
        cfg = dict(root.attrs["config"])
    except Exception as exc:  # noqa: BLE001 — anything unreadable is "not a sweep store"
        raise ValueError(f"{out} is not a ppcr sweep store ({type(exc).__name__})") from None
    if cfg.get("format") != FORMAT:
        raise ValueError(f"{out} is not a ppcr sweep store (format {cfg.get('format')!r})")
    return cfg


def _check_resume(out: pathlib.Path, spec: SweepSpec) -> dict:
    cfg = _read_config(out)
    stored = SweepSpec.from_dict(cfg["spec"])
    if stored != spec:
        a, b = stored.to_dict(), spec.to_dict()
        diff = [k for k in a if a[k] != b[k]]
        raise ValueError(
            f"{out} holds a different sweep ({', '.join(diff)} differ); resume it with the "
            "same parameters or choose another output"
        )
    return cfg


def _done(out: pathlib.Path) -> np.ndarray:
    import zarr

    return np.asarray(zarr.open_array(str(out / "done"), mode="r")[:], dtype=bool)


# ------------------------------------------------------------------------------ params


def _base_params(spec: SweepSpec, dtype):
    from .. import sim

    p = sim.default_params(spec.robot, dtype)
    if spec.scenario in ("push", "moving_contact"):
        from .. import lwr

        if spec.scenario == "moving_contact":
            return lwr.moving_params(dtype)
        p = lwr.push_params(float(p.impact.amplitude), dtype=dtype)
    if spec.scenario in _FORCE_SCENARIOS:
        return sim.replace(p, **{"impact.t_on": spec.pulse_t_on, "impact.t_off": spec.pulse_t_off})
    if spec.scenario == "wall":
        from .. import experiments

        return experiments.wall_params(p)
    return sim.replace(p, **{"impact.amplitude": 0.0, "g_scale": PARTIAL_GRAVITY_SCALE})


def _disturbance_end(spec: SweepSpec, s=None):
    """End of the disturbance [s] that return_time counts from; for moving_contact the
    instant of each rollout's peak contact force (needs the summary fields ``s``)."""
    if spec.scenario == "moving_contact":
        return s["t_peak_force"]
    from ..experiments import WALL_CONTACT_T, WALL_DURATION

    return {
        "pulse": spec.pulse_t_off,
        "push": spec.pulse_t_off,
        "wall": WALL_CONTACT_T + WALL_DURATION,
        "partial_gravity": 0.0,
    }[spec.scenario]


def _chunk_indices(pl: Plan, i: int):
    """(group, start, n_valid, flat inner indices padded to ``pl.batch``) of chunk i."""
    g, b = divmod(i, pl.chunks_per_group)
    start = b * pl.chunk
    n = min(pl.chunk, pl.group_size - start)
    idx = np.arange(start, start + pl.batch)
    idx = np.minimum(idx, start + n - 1)  # padding repeats the last valid point
    return g, start, n, idx


def _chunk_params(spec: SweepSpec, base, idx: np.ndarray):
    """Batched ``sim.Params`` for the flat inner-grid indices ``idx``."""
    from .. import experiments, sim

    B = idx.size
    batch = sim.broadcast(base, B)
    if not spec.inner_dims:
        return batch
    sub = np.unravel_index(idx, spec.inner_shape)
    upd = {}
    for d, ix in zip(spec.inner_dims, sub, strict=True):
        vals = spec.axes[d][ix]
        if d == "axis":
            upd[_PATHS[d]] = np.array([experiments.AXES[v] for v in vals])
        elif d == "kv":
            upd[_PATHS[d]] = vals[:, None] * np.ones(np.shape(base.kv))
        else:
            upd[_PATHS[d]] = vals
    return sim.replace(batch, **upd)


def _variables(spec: SweepSpec, s, n: int, forces) -> dict:
    """Dataset variables (numpy, length n) from a batch ``sim.Summary``."""
    f = {
        k: np.asarray(getattr(s, k))[:n].astype(np.float64)
        for k in s._fields
        if k not in ("singular", "diverged")
    }
    if spec.scenario == "partial_gravity":
        e, xi = f["max_abs_e_all"], f["max_abs_xi_all"]
    else:
        e, xi = f["max_abs_e"], f["max_abs_xi"]
    finite = np.all([np.isfinite(v) for v in f.values()], axis=0)
    diverged = np.asarray(s.diverged)[:n].astype(bool) | ~finite
    if forces is None:
        K = np.full(n, np.nan)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            K = np.where(forces > 0, forces / e, np.nan)
    last = f["last_reaction_t"]
    ret = np.where(last >= 0, np.maximum(last - _disturbance_end(spec, f), 0.0), 0.0)
    t_final = (spec.n_steps - 1) * spec.dt
    ret = np.where(last >= t_final - 0.5 * spec.dt, np.inf, ret)  # never back inside
    return {
        "max_abs_e": e,
        "max_abs_xi": xi,
        "stiffness": K,
        "mode": (xi >= 1.0).astype(np.int8),
        "peak_force": f["peak_force"],
        "return_time": ret,
        "diverged": diverged,
        "singular": np.asarray(s.singular)[:n].astype(bool),
    }


# ------------------------------------------------------------------------------- run


def _make_model(spec: SweepSpec, dtype, device):
    """``sim.make_model`` for ``spec`` with its arrays on ``device`` (a local device: in
    a distributed run ``jax.devices()[0]`` belongs to process 0)."""
    from .. import robots, sim

    return sim.make_model(robots.load(spec.robot), dtype, dt=spec.dt, device=device)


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
      overall), n_diverged (whole store, process 0; None elsewhere), plan (``Plan``).
    Raises:
      ValueError: bad input, a grid that cannot fit the budget, ``out`` existing without
        ``resume``, a stored sweep that differs, float64 without x64 enabled.
    """
    import jax
    import jax.numpy as jnp
    from jax.sharding import Mesh, NamedSharding, PartitionSpec, SingleDeviceSharding

    from .. import robots, sim

    t0 = time.perf_counter()
    if not isinstance(spec, SweepSpec):
        raise ValueError("spec must be a SweepSpec")
    if spec.precision == "float64" and not jax.config.jax_enable_x64:
        raise ValueError(
            "precision float64 needs jax_enable_x64: call "
            "jax.config.update('jax_enable_x64', True) first (the CLI does)"
        )
    out = pathlib.Path(out)
    dtype = jnp.float64 if spec.precision == "float64" else jnp.float32
    devs = _local_devices(devices)
    nproc, rank = jax.process_count(), jax.process_index()
    m = _make_model(spec, dtype, devs[0])
    site = robots.spec(spec.robot).site

    def setup0():
        stored_chunk = None
        if out.exists() or out.is_symlink():
            if not resume:
                raise ValueError(
                    f"{out} exists; pass --resume to continue it or choose another output"
                )
            stored_chunk = _check_resume(out, spec)["chunk"]
            if chunk is not None and chunk != stored_chunk:
                raise ValueError(
                    f"chunk = {chunk} differs from the stored chunk size {stored_chunk} of {out}"
                )
        pl = plan(spec, max_memory, devs, stored_chunk or chunk, _model=m)
        sys.stderr.write(pl.describe() + "\n")
        if stored_chunk is None:
            _create_store(out, spec, pl)
        return pl

    # Process 0 plans and creates (or checks) the store; then the others find it, check
    # it and plan their own device count. Every process takes part in both steps (each
    # is one collective when there are several processes), so all fail together.
    pl = _sync("store", setup0 if rank == 0 else lambda: None)

    def setup_other():
        deadline = time.monotonic() + STORE_WAIT_S
        while not (out / "zarr.json").exists():
            if time.monotonic() > deadline:
                raise ValueError(f"process {rank}: {out} did not appear within {STORE_WAIT_S:g} s")
            time.sleep(0.05)
        cfg = _check_resume(out, spec)
        return plan(spec, max_memory, devs, cfg["chunk"], _model=m)

    pl = _sync("plan", (lambda: pl) if rank == 0 else setup_other)

    import zarr

    root = zarr.open_group(str(out), mode="r+")
    arrays = {name: root[name] for name in VARIABLES}
    done_arr = root["done"]
    done = np.asarray(done_arr[:], dtype=bool)
    mine = [i for i in range(pl.n_chunks) if i % nproc == rank]
    todo = [i for i in mine if not done[i]]
    skipped = len(mine) - len(todo)

    # Several devices: the batch axis sharded over a 1-D mesh, the model replicated. One
    # device: no explicit placement when it is the device ``mjx.put_model`` put the model
    # on (jax.devices()[0]; the program is then the very one a plain
    # ``sim.rollout_batch`` call compiles, so compiled executables are shared with other
    # callers and the persistent cache — a 1-device mesh would compile an equivalent but
    # separate program). Otherwise (e.g. process > 0 of a distributed run, whose model
    # ``mjx.put_model`` placed on process 0's device) model and batch go to the device.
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
        if shard is None  # the same model object: sim._compiled's entry is shared
        else jax.tree_util.tree_map(lambda x: place(x, repl) if isinstance(x, jax.Array) else x, m)
    )
    base = _base_params(spec, dtype)
    cfgs = [
        sim.Config(
            n_steps=spec.n_steps,
            controller=c,
            feedforward=spec.feedforward,
            record="summary",
            site=site,
        )
        for c in spec.controllers
    ]

    def dispatch(i):
        g, start, n, idx = _chunk_indices(pl, i)
        params = place(_chunk_params(spec, base, idx), shard)
        return i, g, start, n, idx, sim.rollout_batch(m_rep, params, cfgs[g]).summary

    from tqdm import tqdm

    total = sum(_chunk_indices(pl, i)[2] for i in todo)
    bar = tqdm(
        total=total,
        disable=not progress,
        unit="rollout",
        file=sys.stderr,
        desc=f"sweep p{rank}" if nproc > 1 else "sweep",
        dynamic_ncols=True,
    )
    computed, n_roll, t_run = [], 0, time.perf_counter()
    first = [None, 0]  # time when the first chunk (with the compile) was written, its size

    def finish(job):
        nonlocal n_roll
        i, g, start, n, idx, summ = job
        forces = None
        if "force" in spec.axes:
            sub = np.unravel_index(idx[:n], spec.inner_shape)
            forces = spec.axes["force"][sub[spec.inner_dims.index("force")]]
        vals = _variables(spec, summ, n, forces)
        for name, v in vals.items():
            arrays[name][g, start : start + n] = v
        done_arr[i] = True  # only after the chunk's data is written
        computed.append(i)
        n_roll += n
        if first[0] is None:
            first[:] = [time.perf_counter(), n]
        el = time.perf_counter() - t_run
        bar.update(n)
        bar.set_postfix_str(f"{n_roll * spec.n_steps / max(el, 1e-9):,.0f} env-steps/s")
        if callback is not None:
            callback(i)

    try:
        pending = None
        for i in todo:  # one chunk in flight while the previous one is written
            job = dispatch(i)
            if pending is not None:
                finish(pending)
            pending = job
        if pending is not None:
            finish(pending)
    finally:
        bar.close()
    t_end = time.perf_counter()
    if nproc > 1:  # the sweep is complete everywhere when run() returns anywhere
        from jax.experimental import multihost_utils as mu

        mu.sync_global_devices(f"ppcr_sweep_done:{out}")
    if len(computed) > 1:  # steady state: after the first chunk (which compiles)
        rate = (n_roll - first[1]) * spec.n_steps / max(t_end - first[0], 1e-9)
    else:
        rate = n_roll * spec.n_steps / max(t_end - t_run, 1e-9)
    n_div = int(np.sum(root["diverged"][:])) if rank == 0 else None
    return {
        "out": str(out),
        "n_rollouts": pl.n_rollouts,
        "n_chunks": pl.n_chunks,
        "chunk": pl.chunk,
        "computed_chunks": computed,
        "computed_rollouts": n_roll,
        "skipped_chunks": skipped,
        "seconds": time.perf_counter() - t0,
        "first_chunk_s": (first[0] - t_run) if first[0] is not None else 0.0,
        "env_steps_per_s": rate if n_roll else 0.0,
        "n_diverged": n_div,
        "plan": pl,
    }


# ------------------------------------------------------------------------------ open


def open(out):  # noqa: A001 — ``sweep.open(OUT)`` is the documented entry point
    """The sweep in ``out`` as an ``xarray.Dataset``.

    One dimension per swept parameter (``axes`` order), coordinates = the values (with
    units), the variables of ``VARIABLES`` (with units); attrs: ``config`` (JSON of the
    resolved configuration), ``ppcr_jax_version``, ``complete`` (all chunks done) and
    ``chunks_done``. Points of chunks not yet done hold the fill values (NaN, mode −1).
    """
    import xarray as xr
    import zarr

    out = pathlib.Path(out)
    cfg = _read_config(out)
    root = zarr.open_group(str(out), mode="r")
    spec = SweepSpec.from_dict(cfg["spec"])
    dims = spec.dims
    inner = spec.inner_dims
    lead = ("controller",) if "controller" in spec.axes else ()
    stored_dims = lead + inner
    stored_shape = (cfg["n_groups"],) * bool(lead) + spec.inner_shape
    data = {}
    for name, (_, _, units, desc) in VARIABLES.items():
        a = np.asarray(root[name][:]).reshape(stored_shape)
        data[name] = xr.Variable(stored_dims, a, {"units": units, "long_name": desc}).transpose(
            *dims
        )
    coords = {
        d: xr.Variable((d,), spec.axes[d], {"units": AXIS_UNITS[d], "long_name": AXIS_LABELS[d]})
        for d in dims
    }
    done = np.asarray(root["done"][:], dtype=bool)
    attrs = {
        "config": json.dumps(cfg),
        "ppcr_jax_version": str(root.attrs.get("ppcr_jax_version")),
        "scenario": spec.scenario,
        "n_steps": spec.n_steps,
        "complete": int(done.all()),
        "chunks_done": int(done.sum()),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


# ------------------------------------------------------------------------------ plot


def _threshold(ds, gain_dims):
    """Largest grid force before the first non-nominal one, reduced (min) over the dims
    other than ``gain_dims`` and force (0 if the smallest force already reacts)."""
    ds = ds.sortby("force")
    f = ds["force"].values
    nominal = (ds["mode"] == 0) & ~ds["diverged"]
    nom = nominal.transpose(..., "force").values
    react = ~nom
    j = np.argmax(react, axis=-1)
    thr = np.where(react.any(axis=-1), np.where(j > 0, f[np.maximum(j - 1, 0)], 0.0), f[-1])
    import xarray as xr

    rest = [d for d in nominal.dims if d != "force"]
    t = xr.DataArray(
        thr,
        dims=rest,
        coords={d: ds[d] for d in rest},
        attrs={"units": "N", "long_name": "largest nominal grid force"},
    )
    other = [d for d in rest if d not in gain_dims]
    return t.min(other) if other else t


def _reaction_stiffness(ds, gain_dims):
    K = ds["stiffness"].where((ds["mode"] == 1) & ~ds["diverged"])
    other = [d for d in K.dims if d not in gain_dims]
    return K.median(other, skipna=True) if other else K


def _label(ds, d):
    u = ds[d].attrs.get("units", AXIS_UNITS.get(d, ""))
    return f"{AXIS_LABELS.get(d, d)} [{u}]" if u else AXIS_LABELS.get(d, d)


def _heatmap(da, xd, yd, ds, title, cbar, path):
    import matplotlib.pyplot as plt

    from .. import plots

    da = da.transpose(yd, xd)
    fig, ax = plt.subplots(figsize=(5.6, 4.4))
    im = ax.imshow(da.values, origin="lower", aspect="auto", cmap="viridis")
    xs, ys = ds[xd].values, ds[yd].values
    step = lambda n: max(1, n // 8)  # noqa: E731
    ax.set_xticks(range(0, len(xs), step(len(xs))))
    ax.set_xticklabels([f"{v:g}" for v in xs[:: step(len(xs))]])
    ax.set_yticks(range(0, len(ys), step(len(ys))))
    ax.set_yticklabels([f"{v:g}" for v in ys[:: step(len(ys))]])
    ax.set_xlabel(_label(ds, xd))
    ax.set_ylabel(_label(ds, yd))
    ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax, label=cbar)
    return plots.save(fig, path)


def _line(da, xd, ds, title, ylabel, path):
    import matplotlib.pyplot as plt

    from .. import plots

    fig, ax = plt.subplots(figsize=(5.6, 3.8))
    ax.plot(ds[xd].values, da.values, "o-")
    ax.set_xlabel(_label(ds, xd))
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    return plots.save(fig, path)


def plot(ds, out_dir) -> list[pathlib.Path]:
    """Threshold and stiffness maps of a sweep Dataset as PNGs in ``out_dir``.

    For each pair of swept gains (``GAIN_AXES``): ``threshold_<a>_<b>.png`` — the largest
    grid force that stays nominal (needs a force axis; min over the other dimensions) —
    and ``stiffness_<a>_<b>.png`` — the median reaction-mode stiffness (median over the
    forces and the other dimensions). With one swept gain the maps are curves over it;
    with none, ``stiffness_force.png`` is K vs F_E. Returns the paths written.
    """
    out_dir = pathlib.Path(out_dir)
    dims = ds["mode"].dims
    gains = [d for d in dims if d in GAIN_AXES]
    has_f = "force" in dims
    paths = []
    thr_lbl, k_lbl = "nominal threshold F* [N]", "median reaction stiffness [N/m]"
    if len(gains) >= 2:
        for a, b in itertools.combinations(gains, 2):
            if has_f:
                paths.append(
                    _heatmap(
                        _threshold(ds, (a, b)),
                        a,
                        b,
                        ds,
                        "largest force staying nominal",
                        thr_lbl,
                        out_dir / f"threshold_{a}_{b}.png",
                    )
                )
            paths.append(
                _heatmap(
                    _reaction_stiffness(ds, (a, b)),
                    a,
                    b,
                    ds,
                    "median reaction-mode stiffness",
                    k_lbl,
                    out_dir / f"stiffness_{a}_{b}.png",
                )
            )
    elif len(gains) == 1:
        (a,) = gains
        if has_f:
            paths.append(
                _line(
                    _threshold(ds, (a,)),
                    a,
                    ds,
                    "largest force staying nominal",
                    thr_lbl,
                    out_dir / f"threshold_{a}.png",
                )
            )
        paths.append(
            _line(
                _reaction_stiffness(ds, (a,)),
                a,
                ds,
                "median reaction-mode stiffness",
                k_lbl,
                out_dir / f"stiffness_{a}.png",
            )
        )
    elif has_f:
        K = ds["stiffness"].where(~ds["diverged"])
        other = [d for d in K.dims if d != "force"]
        K = K.median(other) if other else K
        paths.append(
            _line(
                K,
                "force",
                ds,
                "apparent stiffness",
                "K = F_E / max|e| [N/m]",
                out_dir / "stiffness_force.png",
            )
        )
    return paths


# ------------------------------------------------------------------------------- CLI


def add_parser(subparsers):
    """Register ``ppcr sweep`` on an argparse subparsers object (sets ``func``)."""
    s = subparsers.add_parser(
        "sweep",
        help="batched grid over impact force x gains, chunked to zarr",
        description="Sweep a grid over impact force x gains; results in a zarr store "
        "(open with ppcr_jax.sweep.open). Values: start:stop:step (stop "
        "exclusive) or a comma list. Dimensions in the order: controller, "
        "axis, k, ks, rho0, rho-inf, l, kv, force.",
    )
    s.add_argument("out", metavar="OUT", help="output zarr store (a folder)")
    g = s.add_argument_group("swept parameters (default: --force 5:61:1 for a pulse)")
    g.add_argument("--controller", default=None, help="proposed,impedance,switched")
    g.add_argument("--axis", default=None, help="pulse axis list: x,y,z")
    g.add_argument("--k", default=None, help="k [m/s] (paper: 0.3)")
    g.add_argument("--ks", default=None, help="k_s [1/s] (5)")
    g.add_argument("--rho0", default=None, help="rho_0 [m] (0.02)")
    g.add_argument("--rho-inf", dest="rho_inf", default=None, help="rho_inf [m] (1e-3)")
    g.add_argument("--l", default=None, help="l [1/s] (20)")
    g.add_argument("--kv", default=None, help="K_v = kv*I [N m s/rad] (15)")
    g.add_argument("--force", default=None, help="F_E [N], e.g. 5:61:1")
    s.add_argument(
        "--scenario",
        default="pulse",
        help="pulse, wall, partial_gravity (arm3); pulse, partial_gravity, push, "
        "moving_contact (lwr4plus)",
    )
    s.add_argument("--robot", default="arm3", help="arm3 or lwr4plus")
    s.add_argument(
        "--feedforward",
        default="full",
        help="full (law (28)) or gravity (u = -K_v s_q + G, the paper's LWR4+ test)",
    )
    s.add_argument("--duration", type=float, default=3.0, help="simulated time [s]")
    s.add_argument("--dt", type=float, default=1e-3, help="control period [s]")
    s.add_argument("--pulse-on", type=float, default=0.95, help="pulse t_on [s]")
    s.add_argument("--pulse-off", type=float, default=1.05, help="pulse t_off [s]")
    s.add_argument("--precision", default="float64", help="float64 or float32")
    s.add_argument("--max-memory", default="4GiB", help="budget per chunk (4GiB)")
    s.add_argument("--chunk", type=int, default=None, help="rollouts per chunk")
    s.add_argument(
        "--devices",
        type=int,
        default=None,
        help="CPU devices to shard over (sets XLA_FLAGS before JAX starts)",
    )
    s.add_argument("--resume", action="store_true", help="continue a killed sweep in OUT")
    s.add_argument(
        "--plot",
        nargs="?",
        const="",
        default=None,
        metavar="DIR",
        help="write threshold/stiffness maps (PNG) to DIR (default OUT_plots)",
    )
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    d = s.add_argument_group("several processes (jax.distributed)")
    d.add_argument(
        "--coordinator", default=None, metavar="HOST:PORT", help="coordinator address of process 0"
    )
    d.add_argument("--num-processes", type=int, default=None)
    d.add_argument("--process-id", type=int, default=None)
    s.set_defaults(func=cmd_sweep)
    return s


_CLI_ORDER = ("controller", "axis", "k", "ks", "rho0", "rho_inf", "l", "kv", "force")


def _set_devices(n: int) -> None:
    """``XLA_FLAGS=--xla_force_host_platform_device_count=n`` — must run before JAX
    initialises its backend (before any JAX computation or device query)."""
    from jax._src import xla_bridge

    if n < 1:
        raise ValueError(f"--devices must be >= 1, got {n}")
    flags = re.sub(
        r"--xla_force_host_platform_device_count=\S+", "", os.environ.get("XLA_FLAGS", "")
    ).strip()
    os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
    if xla_bridge.backends_are_initialized():
        import jax

        if len(jax.local_devices()) < n:
            raise ValueError(
                f"--devices {n}: JAX already started with {len(jax.local_devices())} device(s)"
            )


def _parse_range(text: str, flag: str) -> np.ndarray:
    """``experiments.parse_range`` with every message naming the flag."""
    from .. import experiments

    try:
        return experiments.parse_range(text, flag)
    except ValueError as exc:
        if flag in str(exc):
            raise
        raise ValueError(
            f"{flag} must be start:stop:step or a comma list of numbers, got {text!r}"
        ) from None


def cmd_sweep(args) -> int:
    """``ppcr sweep``. Order matters: XLA_FLAGS (``--devices``), then
    ``jax.distributed.initialize`` (``--coordinator``), then any other JAX use."""
    if args.devices is not None:
        _set_devices(args.devices)
    if args.coordinator is not None:
        if args.num_processes is None or args.process_id is None:
            raise ValueError("--coordinator needs --num-processes and --process-id")
        import jax

        jax.distributed.initialize(args.coordinator, int(args.num_processes), int(args.process_id))
    elif args.num_processes not in (None, 1):
        raise ValueError("--num-processes > 1 needs --coordinator HOST:PORT")
    if args.precision not in PRECISIONS:
        raise ValueError(f"--precision must be float64 or float32, got {args.precision!r}")
    from .. import cli, experiments

    cli._jax_setup(args.precision)
    axes = {}
    for name in _CLI_ORDER:
        text = getattr(args, name)
        if text is None:
            continue
        flag = "--" + name.replace("_", "-")
        if name in CATEGORICAL:
            vals = [v.strip() for v in str(text).split(",") if v.strip()]
            if not vals:
                raise ValueError(f"{flag} is empty: {text!r}")
            axes[name] = vals
        else:
            axes[name] = _parse_range(text, flag)
    if not axes and args.scenario in _FORCE_SCENARIOS:
        axes["force"] = experiments.parse_range("5:61:1", "--force")
    spec = SweepSpec(
        robot=args.robot,
        scenario=args.scenario,
        duration=args.duration,
        dt=args.dt,
        precision=args.precision,
        axes=axes,
        pulse_t_on=args.pulse_on,
        pulse_t_off=args.pulse_off,
        feedforward=args.feedforward,
    )
    res = run(
        spec,
        args.out,
        max_memory=args.max_memory,
        devices=args.devices,
        resume=args.resume,
        progress=not args.no_progress,
        chunk=args.chunk,
    )
    import jax

    summary = {k: v for k, v in res.items() if k not in ("plan", "computed_chunks")}
    summary["computed_chunks"] = len(res["computed_chunks"])
    summary["process"] = jax.process_index()
    if args.plot is not None and jax.process_index() == 0:
        out_dir = args.plot or f"{str(args.out).rstrip('/')}_plots"
        summary["figures"] = [str(p) for p in plot(open(args.out), out_dir)]
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"wrote {res['out']}: {res['n_rollouts']:,} rollouts in {res['n_chunks']} "
            f"chunks ({summary['computed_chunks']} computed, {res['skipped_chunks']} "
            f"already done) in {res['seconds']:.1f} s, "
            f"{res['env_steps_per_s']:,.0f} env-steps/s"
            + (f"; {res['n_diverged']} diverged" if res["n_diverged"] is not None else "")
        )
        for p in summary.get("figures", []):
            print(f"wrote {p}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``ppcr sweep ARGS`` (``python -m ppcr_jax.sweep ARGS``): the CLI's own parser and
    error handling (bad input → one line on stderr, exit status 2)."""
    from .. import cli

    return cli.main(["sweep", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
