#!/usr/bin/env python
"""Build and run ``ppcr_loop.c``: the closed loop of ``ppcr_jax.oracle.mjc`` in C.

The C program is compiled by the system C compiler (``$CC``, default ``cc``) against the
headers and shared library that the ``mujoco`` wheel ships (``<mujoco>/include`` and
``<mujoco>/libmujoco.so.<version>``, rpath to that folder), ``-O3 -march=native``, into
``benchmarks/native/build/`` (git-ignored); the binary's name carries a hash of the source,
the flags and the library, so a change rebuilds it and nothing stale is run.

    from benchmarks.native import build      # or: sys.path.insert(0, "benchmarks/native")
    ok, why = build.available()              # (False, "one line") without a compiler
    res = build.run("arm3", params_batch, n_steps=500, feedforward="full", threads=2)
    res["env_steps_per_s"], res["max_abs_e"], res["p"]   # rate, per rollout (B,), (k, n, 3)

The robot's model goes to the program as an MJB file (``mujoco.mj_saveModel`` of
``ppcr_jax.robots.get(name).load()``): a bit-exact copy of the in-memory model for every
robot, including the URDF-derived ``panda``, whose MjSpec-built model ``mj_saveLastXML``
cannot save and whose re-printed XML would round the numbers.

``python benchmarks/native/build.py [--robot arm3] [--threads N]`` builds and runs one
batch as a smoke test.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
SOURCE = HERE / "ppcr_loop.c"
BUILD_DIR = HERE / "build"
CFLAGS = ("-O3", "-march=native", "-std=c11", "-Wall", "-Wextra")
LIBS = ("-lpthread", "-lm")
PARAMS_MAGIC, PARAMS_VERSION, OUT_MAGIC = 20262715.0, 1.0, 20262716.0
RESULT_FIELDS = (
    "max_abs_e",
    "max_abs_xi",
    "max_abs_xi_all",
    "max_abs_e_all",
    "diverged",
    "warnings",
)
FEEDFORWARDS = ("full", "gravity")

__all__ = ["available", "binary", "model_file", "pack_params", "run"]


def _compiler():
    return os.environ.get("CC", "cc")


def mujoco_paths():
    """(include dir, shared library) of the installed ``mujoco`` wheel; ``RuntimeError``
    with one line when either is missing."""
    try:
        import mujoco
    except ImportError as exc:
        raise RuntimeError(f"the mujoco Python package is not importable ({exc})") from None
    root = pathlib.Path(mujoco.__file__).resolve().parent
    inc = root / "include"
    if not (inc / "mujoco" / "mujoco.h").is_file():
        raise RuntimeError(f"the mujoco wheel has no C headers ({inc / 'mujoco' / 'mujoco.h'})")
    libs = sorted(root.glob("libmujoco.so*")) + sorted(root.glob("libmujoco*.dylib"))
    want = [p for p in libs if p.name == f"libmujoco.so.{mujoco.__version__}"]
    lib = (want or libs or [None])[0]
    if lib is None:
        raise RuntimeError(f"the mujoco wheel ships no libmujoco shared library in {root}")
    return inc, lib


def _command(out: pathlib.Path, inc: pathlib.Path, lib: pathlib.Path):
    return [
        _compiler(),
        *CFLAGS,
        f"-I{inc}",
        str(SOURCE),
        "-o",
        str(out),
        str(lib),
        f"-Wl,-rpath,{lib.parent}",
        *LIBS,
    ]


def binary() -> pathlib.Path:
    """Path of the compiled program, building it if needed; ``RuntimeError`` (one line
    naming the cause) when it cannot be built."""
    inc, lib = mujoco_paths()
    if shutil.which(_compiler()) is None:
        raise RuntimeError(f"no C compiler: {_compiler()!r} not found on PATH (set CC)")
    key = hashlib.sha256()
    key.update(SOURCE.read_bytes())
    key.update(" ".join(_command(pathlib.Path("x"), inc, lib)).encode())
    key.update(str(lib.stat().st_mtime_ns).encode())
    out = BUILD_DIR / f"ppcr_loop-{key.hexdigest()[:12]}"
    if out.is_file():
        return out
    BUILD_DIR.mkdir(exist_ok=True)
    tmp = out.with_suffix(".tmp")
    proc = subprocess.run(_command(tmp, inc, lib), capture_output=True, text=True)
    if proc.returncode != 0:
        first = (proc.stderr.strip().splitlines() or ["(no message)"])[0]
        raise RuntimeError(f"cannot compile {SOURCE.name} with {_compiler()}: {first}")
    tmp.replace(out)
    return out


def available() -> tuple[bool, str]:
    """(True, "") when the native loop can be built and run here, else (False, reason)
    with a one-line reason (no compiler, no MuJoCo headers or library, a compile error)."""
    try:
        binary()
    except (RuntimeError, OSError) as exc:
        return False, str(exc)
    return True, ""


def model_file(robot_name: str, dt: float | None = None) -> pathlib.Path:
    """The robot's MuJoCo model as an MJB file (bit-exact ``mj_saveModel``), with
    ``opt.timestep = dt`` if given, in ``build/models/``; ``RuntimeError`` if the robot
    cannot be loaded or saved."""
    import copy

    import mujoco

    from ppcr_jax import robots

    try:
        m = robots.get(robot_name).load()
    except Exception as exc:  # unknown robot, missing optional package, contract
        raise RuntimeError(f"cannot load robot {robot_name!r}: {exc}") from None
    if dt is not None:
        m = copy.copy(m)
        m.opt.timestep = float(dt)
    folder = BUILD_DIR / "models"
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".mjb", dir=folder)
    os.close(fd)
    try:
        mujoco.mj_saveModel(m, tmp, None)
    except Exception as exc:
        os.unlink(tmp)
        raise RuntimeError(f"cannot save robot {robot_name!r} as MJB: {exc}") from None
    tag = "" if dt is None else f"-dt{float(dt):.9g}"
    out = folder / f"{robot_name}{tag}.mjb"
    os.replace(tmp, out)
    return out


def _leaf(x, batch, shape):
    """One Params leaf as float64 (batch, *shape): batched leaves keep their values,
    per-rollout scalars broadcast to the per-axis shape (gains given as scalars)."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0:
        a = np.broadcast_to(a, (batch,))
    if a.shape[0] != batch:
        raise ValueError(f"a Params leaf of shape {a.shape} has no leading batch axis {batch}")
    if shape and a.ndim == 1:  # (B,) -> (B, 3): a scalar gain per rollout
        a = a[:, None]
    return np.broadcast_to(a, (batch, *shape))


def pack_params(params, nq: int, nv: int) -> np.ndarray:
    """``core.types.Params`` with a leading batch axis (or unbatched: batch 1) → the
    (B, 44 + nv + nq) float64 records of ``ppcr_loop.c`` (layout in its header)."""
    q0 = np.asarray(params.q0, dtype=np.float64)
    if q0.ndim == 1:
        import jax

        params = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64)[None], params)
        q0 = q0[None]
    B = q0.shape[0]
    g, task, imp, wall = params.gains, params.task, params.impact, params.wall
    cols = [
        _leaf(g.k, B, (3,)),
        _leaf(g.k_s, B, (3,)),
        _leaf(g.rho0, B, (3,)),
        _leaf(g.rho_inf, B, (3,)),
        _leaf(g.l, B, (3,)),
        _leaf(params.kv, B, (nv,)),
        _leaf(params.g_scale, B, (1,)),
        _leaf(params.q0, B, (nq,)),
        _leaf(task.p0, B, (3,)),
        _leaf(task.pf, B, (3,)),
        _leaf(task.duration, B, (1,)),
        _leaf(imp.amplitude, B, (1,)),
        _leaf(imp.direction, B, (3,)),
        _leaf(imp.t_on, B, (1,)),
        _leaf(imp.t_off, B, (1,)),
        _leaf(imp.steepness, B, (1,)),
        _leaf(wall.stiffness, B, (1,)),
        _leaf(wall.point, B, (3,)),
        _leaf(wall.normal, B, (3,)),
        _leaf(wall.t_on, B, (1,)),
        _leaf(wall.t_off, B, (1,)),
        _leaf(wall.mass, B, (1,)),
        _leaf(wall.retreat_delay, B, (1,)),
        _leaf(wall.retreat_speed, B, (1,)),
        _leaf(params.impedance.contact_threshold, B, (1,)),
        _leaf(params.damping, B, (1,)),
    ]
    rec = np.ascontiguousarray(np.concatenate(cols, axis=1))
    assert rec.shape == (B, 44 + nv + nq), rec.shape
    return rec


def run(
    robot_name: str,
    params_batch,
    n_steps: int,
    feedforward: str = "full",
    threads: int | None = None,
    trajectories: int = 1,
    repeats: int = 1,
    dt: float | None = None,
    site: str | None = None,
    timeout: float | None = None,
) -> dict:
    """Run the native closed loop on a batch of rollouts.

    Args:
      robot_name: a ``ppcr_jax.robots`` name (arm3, lwr4plus, panda, ...).
      params_batch: ``core.types.Params`` with a leading batch axis (numpy or JAX).
      n_steps: control periods (= physics steps) per rollout.
      feedforward: "full" (28) or "gravity".
      threads: worker threads (default ``os.cpu_count()``).
      trajectories: record p(t) of this many leading rollouts.
      repeats: run the batch this many times; the best wall time is reported.
      dt: physics step = control period [s] (default: the model's ``opt.timestep``).
      site: end-effector site (default: the robot's).
      timeout: seconds before the program is killed (``RuntimeError``).
    Returns:
      dict: ``max_abs_e``, ``max_abs_xi`` (B,) on the disturbance axis from its onset
      (the engine's ``Summary`` fields), ``max_abs_xi_all``, ``max_abs_e_all`` (B,),
      ``diverged`` (B,) bool, ``warnings`` (B,) MuJoCo warning counts, ``p``
      (trajectories, n_steps, 3) [m]; ``wall_s`` (best stepping-loop wall time),
      ``wall_s_all``, ``cpu_s``, ``threads``, ``env_steps_per_s`` = B·n_steps/wall_s,
      ``env_steps_per_cpu_s``, ``timestep``.
    """
    if feedforward not in FEEDFORWARDS:
        raise ValueError(f"feedforward must be one of {FEEDFORWARDS}, got {feedforward!r}")
    from ppcr_jax import robots

    exe = binary()
    model = model_file(robot_name, dt)
    site = site or robots.get(robot_name).site
    import mujoco

    m = mujoco.MjModel.from_binary_path(str(model))
    rec = pack_params(params_batch, m.nq, m.nv)
    threads = int(threads or os.cpu_count() or 1)
    with tempfile.TemporaryDirectory(dir=BUILD_DIR) as tmp:
        pin, pout = pathlib.Path(tmp) / "params.bin", pathlib.Path(tmp) / "out.bin"
        hdr = np.array([PARAMS_MAGIC, PARAMS_VERSION, rec.shape[0], m.nq, m.nv, rec.shape[1], 0, 0])
        with open(pin, "wb") as f:
            f.write(hdr.astype(np.float64).tobytes())
            f.write(rec.tobytes())
        cmd = [str(exe), str(model), site, str(int(n_steps)), str(pin), str(pout)]
        cmd += [feedforward, str(threads), str(int(trajectories)), str(int(repeats))]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"ppcr_loop gave no result within {timeout:.0f} s") from None
        if proc.returncode != 0:
            msg = proc.stderr.strip().splitlines()[-1:] or [f"exit status {proc.returncode}"]
            raise RuntimeError(f"ppcr_loop failed: {msg[0]}")
        info = json.loads([ln for ln in proc.stdout.splitlines() if ln.startswith("{")][-1])
        raw = np.fromfile(pout, dtype=np.float64)
    ohdr, raw = raw[:8], raw[8:]
    if ohdr[0] != OUT_MAGIC:
        raise RuntimeError("ppcr_loop wrote an output file of an unknown layout")
    B, n, k, nres = (int(x) for x in ohdr[1:5])
    res = raw[: B * nres].reshape(B, nres)
    out = {name: res[:, i].copy() for i, name in enumerate(RESULT_FIELDS)}
    out["diverged"] = out["diverged"] != 0
    out["p"] = raw[B * nres : B * nres + k * n * 3].reshape(k, n, 3).copy()
    out.update(info)
    return out


def _main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(description="build ppcr_loop.c and run one batch")
    ap.add_argument("--robot", default="arm3")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--feedforward", default="full", choices=FEEDFORWARDS)
    a = ap.parse_args(argv)
    ok, why = available()
    if not ok:
        print(f"native loop unavailable: {why}")
        return 1
    print(f"binary: {binary()}")
    import jax

    import ppcr_jax  # noqa: F401  (the XLA flag before JAX starts)

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from ppcr_jax import robots
    from ppcr_jax.core import types

    p = types.broadcast(robots.get(a.robot).params(jnp.float64), a.batch)
    p = types.replace(p, **{"impact.amplitude": np.linspace(5.0, 60.0, a.batch)})
    r = run(a.robot, p, a.steps, a.feedforward, a.threads, trajectories=0, repeats=2)
    print(
        f"{a.robot} {a.feedforward}: {r['env_steps_per_s']:,.0f} env-steps/s on {r['threads']} "
        f"thread(s) ({a.batch} x {a.steps} steps, best of {len(r['wall_s_all'])}); "
        f"max|e| on the pulse axis {r['max_abs_e'].min():.3g}..{r['max_abs_e'].max():.3g} m, "
        f"diverged {int(r['diverged'].sum())}"
    )
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(HERE.parents[1]))
    sys.exit(_main())
