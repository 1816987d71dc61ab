#!/usr/bin/env python
"""Closed-loop throughput of the MJX rollout against MuJoCo-C peers measured in the same run.

For each robot (arm3: 3-DOF, lwr4plus: 7-DOF, panda: 7-DOF from example-robot-data's
URDF), dtype (float32, float64) and batch size (1, 256, 4096) this measures the batched
rollout of ``engine.rollout_batch`` (controller "proposed", feedforward "full",
``record="summary"``, the paper's force pulse with amplitudes 5..60 N across the batch):

* env-steps/s = batch × control steps / wall seconds of one call of the compiled program
  (after compilation, ``block_until_ready``; best of the calls made until ``--target-s``
  seconds of measured work have accumulated);
* compile seconds = wall time of ``jit(...).lower(...).compile()`` (tracing + XLA) in a
  fresh process, with JAX's persistent compilation cache disabled;
* the peer: ``mjc.rollout`` (MuJoCo C + numpy controller, float64, batch 1 from a Python
  loop) on the same robot, measured right before and right after each point's timed calls
  (the better of the two is that point's peer and ``ratio_vs_peer`` divides by it;
  ``peer_env_steps_per_s`` is the robot's best). ``run.points`` also has both rates per
  process-CPU second and their ratio, which depend less on other load on the machine;
* the sharded figures: batch 4096, each of ``--dtypes``, the first of ``--engines``, every
  robot of ``--robots`` with the batch sharded over 2 host CPU
  devices (``XLA_FLAGS=--xla_force_host_platform_device_count=2`` set before JAX starts;
  ``NamedSharding`` over a 1-D mesh of ``jax.devices()``, ``PartitionSpec("batch")`` on
  every parameter leaf's leading axis, the model replicated);
* the native peer: the same closed loop written in C against MuJoCo C
  (``benchmarks/native/ppcr_loop.c``, float64, controller "proposed", feedforward "full",
  the same batch of parameters as the largest batch's points), rollouts split over POSIX
  threads, on all cores and on one thread, measured once per robot after its MJX points
  (``--native-steps`` control steps, best of ``--native-reps``; only the stepping loop is
  timed). ``ratio_vs_native`` divides each point's env-steps/s by the all-cores native
  rate (``ratio_vs_native_1t`` by the one-thread rate). It needs a C compiler; without one
  the reason is printed and the native rows are skipped. The table names each robot's
  strongest peer (the fastest of the Python-loop peer and the native ones).

Every point runs in a child process of this script (``--point``), so that compile times
are those of a fresh process, the sharded point can set XLA_FLAGS, and a point that hangs
or runs far too long is reported (``error``, ``env_steps_per_s: null``) instead of
stalling the run: the first timed call has ``--point-timeout`` seconds.

x64 is on in every child (float64 needs it); float32 points pass ``dtype=jnp.float32`` to
``engine.make_model``/``Robot.params``. ``--float32-x64-off`` adds one reference point (arm3,
float32, the largest batch) with x64 off, i.e. a program without float64 promotions.

Usage::

    python benchmarks/throughput.py [--json] [--quick] [--robots arm3,lwr4plus,panda]
        [--batches 1,256,4096] [--dtypes float32,float64] [--steps N] [--target-s S]
        [--point-timeout S] [--no-sharded] [--float32-x64-off] [--xla-flags FLAGS]
        [--no-native] [--native-steps N] [--native-reps R]

``--json`` prints exactly one JSON object on stdout; progress goes to stderr. The machine
may be shared: compare the ratios (peer measured next to each point), not absolute
figures across runs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import threading
import time

ROBOTS = ("arm3", "lwr4plus", "panda")  # panda needs pip install -e ".[robots]"
DTYPES = ("float32", "float64")
ENGINES = ("chain", "mjx")  # engine.backends; the first is the sharded/x64-off point's
DT = 1e-3  # control period [s] (= the models' timestep; the paper's)
# Control steps per call (the scan length is static: one compile per point). Batch 1 uses
# BATCH1_STEPS (the paper's 3 s trajectory); larger batches use enough steps for half the
# measured-time target at the rate of the previous (smaller) batch, clamped to
# [MIN_STEPS, MAX_STEPS]; calls are repeated until the target is reached.
BATCH1_STEPS, MIN_STEPS, MAX_STEPS = 3000, 200, 1000
BATCH1_STEPS_QUICK, MIN_STEPS_QUICK, MAX_STEPS_QUICK = 300, 50, 100
TARGET_S, TARGET_S_QUICK = 2.0, 0.3
MAX_REPS = 50
# The peer is measured right before and right after each point's timed calls.
PEER_STEPS, PEER_REPS = 1500, 2
PEER_STEPS_QUICK, PEER_REPS_QUICK = 300, 1
POINT_TIMEOUT_S, POINT_TIMEOUT_S_QUICK = 300.0, 60.0
COMPILE_ALLOWANCE_S = 1200.0  # a child that has not answered by then is killed
SHARDED_BATCH = 4096
SHARDED_DEVICES = 2
# The native C peer: control steps per rollout and repeats (best of) at the largest batch.
NATIVE_STEPS, NATIVE_STEPS_QUICK = 500, 100
NATIVE_REPS, NATIVE_REPS_QUICK = 2, 1
NATIVE_TIMEOUT_S = 600.0


# The XLA CPU flag that ``import ppcr_jax`` sets (importing ppcr_jax.runtime imports no JAX).
from ppcr_jax.runtime import XLA_CPU_FLAG  # noqa: E402


def log(*args):
    print(*args, file=sys.stderr, flush=True)


def _jax(x64=True):
    """Import JAX configured for the benchmark: x64 as asked, no persistent cache."""
    import jax

    jax.config.update("jax_enable_x64", bool(x64))
    jax.config.update("jax_enable_compilation_cache", False)
    return jax


# --------------------------------------------------------------- one point (child process)


def _batch_params(robot, dtype, n):
    """The robot's default params, batched, with pulse amplitudes 5..60 N across the batch."""
    import numpy as np

    from ppcr_jax import robots
    from ppcr_jax.core import types

    p = types.broadcast(robots.get(robot).params(dtype), n)
    amps = np.linspace(5.0, 60.0, n) if n > 1 else np.array([10.0])
    return types.replace(p, **{"impact.amplitude": amps})


def _program(robot, dtype_name, batch, n_steps):
    """(jitted batched rollout, its arguments) as ``engine.rollout_batch`` would run it;
    ``dtype_name`` is "float32/chain"-style (dtype/engine)."""
    import jax.numpy as jnp

    from ppcr_jax import engine, robots
    from ppcr_jax.core import types

    dtype_name, eng = dtype_name.split("/")
    dtype = getattr(jnp, dtype_name)
    m = engine.make_model(robots.get(robot).load(), dtype, dt=DT)
    params = _batch_params(robot, dtype, batch)
    cfg = types.Config(n_steps=n_steps, record="summary", site=robots.get(robot).site, engine=eng)
    engine.loop._validate(m, params, cfg)  # what rollout_batch checks before its jit
    # rollout_batch's own compiled entry (the model closed over): fn(params).
    return engine.loop._compiled(m, cfg, batched=True), (params,)


def _peer_setup(robot):
    """(MjModel, float64 numpy params, site) of the peer."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from ppcr_jax import robots

    with jax.enable_x64(True):  # also in an x64-off child
        params = robots.get(robot).params(jnp.float64)
    params = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), params)
    return robots.get(robot).load(), params, robots.get(robot).site


def _peer(peer, n_steps, repeats):
    """MuJoCo-C + numpy closed loop (``mjc.rollout``, float64, batch 1, Python loop).

    Returns (best control steps per wall second, control steps per CPU second of the
    calling thread; the peer is single-threaded, and idle XLA pool threads are not its).
    """
    from ppcr_jax.oracle import mjc

    mj_model, params, site = peer
    best, c0 = float("inf"), time.thread_time()
    for _ in range(repeats):
        t0 = time.perf_counter()
        mjc.rollout(mj_model, params, n_steps, site=site, dt=DT)
        best = min(best, time.perf_counter() - t0)
    return n_steps / best, n_steps * repeats / (time.thread_time() - c0)


def _cost(compiled):
    """XLA's cost analysis of the compiled program (flops, bytes accessed), or None."""
    try:
        ca = compiled.cost_analysis()
        if isinstance(ca, list | tuple):
            ca = ca[0] if ca else {}
        return {k: float(ca[k]) for k in ("flops", "bytes accessed") if k in ca}
    except Exception:  # not every backend/version provides it
        return None


def _emit(res):
    print(json.dumps(res), flush=True)


def _point_child(args):
    """Measure one point and print its JSON on stdout (the ``--point`` mode)."""
    robot, dtype_name, batch, n_steps = args.point.split(",")
    batch, n_steps = int(batch), int(n_steps)
    jax = _jax(x64=not args.x64_off)
    import numpy as np

    tag = (
        f"[{robot} {dtype_name} {batch}{' sharded' if args.sharded else ''}"
        f"{' x64 off' if args.x64_off else ''}]"
    )
    fn, fargs = _program(robot, dtype_name, batch, n_steps)
    res = dict(
        robot=robot,
        dtype=dtype_name,
        batch=batch,
        steps=n_steps,
        x64=not args.x64_off,
        env_steps_per_s=None,
    )
    if args.sharded:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        devs = jax.devices()
        res["devices"] = len(devs)
        if len(devs) < 2:
            res["error"] = (
                f"{len(devs)} device(s): XLA_FLAGS=--xla_force_host_platform_"
                "device_count=N must be set before JAX starts"
            )
            return _emit(res)
        mesh = Mesh(np.array(devs), ("batch",))
        shard = NamedSharding(mesh, PartitionSpec("batch"))
        repl = NamedSharding(mesh, PartitionSpec())
        *rest, params = fargs
        rest = [jax.device_put(x, repl) for x in rest]  # (the model is replicated too)
        params = jax.tree_util.tree_map(lambda x: jax.device_put(x, shard), params)
        fargs = (*rest, params)

    c0, t0 = time.process_time(), time.perf_counter()
    lowered = jax.jit(fn).lower(*fargs) if not hasattr(fn, "lower") else fn.lower(*fargs)
    compiled = lowered.compile()
    res["compile_s"] = time.perf_counter() - t0
    res["compile_cpu_s"] = time.process_time() - c0
    res["cost"] = _cost(compiled)
    if dtype_name.startswith("float32"):
        # float64 values inside a float32 program (promotions under x64) cost speed.
        res["f64_tokens_in_float32_hlo"] = len(re.findall(r"\bf64\b", lowered.as_text()))
    if args.sharded:
        in_sh = jax.tree_util.tree_leaves(compiled.input_shardings[0][-1])
        res["params_sharding"] = sorted({str(getattr(s, "spec", s)) for s in in_sh})
    log(f"{tag} compiled in {res['compile_s']:.1f} s ({res['compile_cpu_s']:.1f} CPU-s)")

    peer = _peer_setup(robot)
    pb = _peer(peer, args.peer_steps, args.peer_reps)

    # The first call under a watchdog: a hang (seen with 2 CPU devices on 2 cores) or a
    # pathologically slow program is reported instead of stalling the benchmark.
    first = {}

    def _first_call():
        try:
            t = time.perf_counter()
            first["out"] = jax.block_until_ready(compiled(*fargs))
            first["s"] = time.perf_counter() - t
        except Exception as exc:  # reported below
            first["error"] = repr(exc)

    c0 = time.process_time()
    th = threading.Thread(target=_first_call, daemon=True)
    th.start()
    th.join(args.point_timeout)
    if th.is_alive() or "error" in first:
        res["error"] = first.get("error") or (
            f"first call gave no result within {args.point_timeout:.0f} s "
            f"(CPU used meanwhile {time.process_time() - c0:.0f} s: "
            f"{'a hang' if time.process_time() - c0 < 0.2 * args.point_timeout else 'slow'})"
        )
        res["env_steps_per_s_upper_bound"] = batch * n_steps / args.point_timeout
        res["peer_env_steps_per_s"] = pb[0]
        log(f"{tag} FAILED: {res['error']}")
        _emit(res)
        os._exit(0)  # a stuck executor thread cannot be joined
    times, out = [first["s"]], first["out"]
    while sum(times) < args.target_s and len(times) < MAX_REPS:
        t = time.perf_counter()
        out = jax.block_until_ready(compiled(*fargs))
        times.append(time.perf_counter() - t)
    cpu_s = time.process_time() - c0
    pa = _peer(peer, args.peer_steps, args.peer_reps)

    rate = batch * n_steps / min(times)
    rate_cpu = batch * n_steps * len(times) / cpu_s
    peer_rate, peer_cpu = max(pb[0], pa[0]), max(pb[1], pa[1])
    res.update(
        env_steps_per_s=rate,
        peer_env_steps_per_s=peer_rate,
        ratio_vs_peer=rate / peer_rate,
        peer_before_after=[pb[0], pa[0]],
        calls=len(times),
        call_s=times,
        cpu_s=cpu_s,
        # Work per CPU second (less sensitive to other load; XLA may use both cores, the
        # peer uses one): their ratio is the efficiency ratio.
        env_steps_per_cpu_s=rate_cpu,
        peer_env_steps_per_cpu_s=peer_cpu,
        ratio_per_cpu_s=rate_cpu / peer_cpu,
        diverged_fraction=float(np.mean(np.asarray(out.summary.diverged))),
    )
    if args.sharded:
        res["output_sharding"] = str(
            getattr(jax.tree_util.tree_leaves(out)[0].sharding, "spec", "?")
        )
    log(
        f"{tag} {rate:,.0f} env-steps/s (x{rate / peer_rate:.2f} the peer's "
        f"{peer_rate:,.0f}; per CPU-s x{rate_cpu / peer_cpu:.2f}), {len(times)} call(s) "
        f"{sum(times):.1f} s"
    )
    _emit(res)


def _native_module():
    """``benchmarks/native/build.py`` as a module (imported by path: no package needed)."""
    import importlib.util

    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "native", "build.py")
    spec = importlib.util.spec_from_file_location("ppcr_native_build", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _native_child(args):
    """Measure the native C peer on one robot (the ``--native`` mode): the largest batch's
    parameters, feedforward "full", on all cores and on one thread; prints its JSON."""
    robot, batch, n_steps = args.native.split(",")
    batch, n_steps = int(batch), int(n_steps)
    _jax(x64=True)
    import numpy as np

    native = _native_module()
    params = _batch_params(robot, "float64", batch)
    res = dict(robot=robot, dtype="float64", batch=batch, steps=n_steps, runs={})
    all_cores = os.cpu_count() or 1
    for threads in dict.fromkeys((all_cores, 1)):
        r = native.run(
            robot,
            params,
            n_steps,
            "full",
            threads=threads,
            trajectories=0,
            repeats=args.native_reps,
            dt=DT,
            timeout=NATIVE_TIMEOUT_S,
        )
        res["runs"][str(threads)] = dict(
            threads=r["threads"],
            env_steps_per_s=r["env_steps_per_s"],
            env_steps_per_cpu_s=r["env_steps_per_cpu_s"],
            wall_s_all=r["wall_s_all"],
            diverged_fraction=float(np.mean(r["diverged"])),
        )
        log(
            f"[{robot} native C {batch}] {r['env_steps_per_s']:,.0f} env-steps/s on "
            f"{r['threads']} thread(s) (best of {len(r['wall_s_all'])}: "
            f"{', '.join(f'{w:.2f}' for w in r['wall_s_all'])} s)"
        )
    _emit(res)


# ------------------------------------------------------------------------ parent process


def _failed(robot, dtype_name, batch, n_steps, error):
    """The result row of a point that gave no measurement."""
    return dict(
        robot=robot,
        dtype=dtype_name,
        batch=batch,
        steps=n_steps,
        env_steps_per_s=None,
        compile_s=None,
        error=error,
    )


def _run_point(
    args, robot, dtype_name, batch, n_steps, sharded=False, x64_off=False, point_timeout=None
):
    env = dict(os.environ)
    if args.xla_flags:
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + args.xla_flags).strip()
    if sharded:
        flag = f"--xla_force_host_platform_device_count={SHARDED_DEVICES}"
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + flag).strip()
    point_timeout = point_timeout or args.point_timeout
    cmd = [
        sys.executable,
        os.path.abspath(__file__),
        "--point",
        f"{robot},{dtype_name},{batch},{n_steps}",
        "--target-s",
        str(args.target_s),
        "--point-timeout",
        f"{point_timeout:.0f}",
        "--peer-steps",
        str(args.peer_steps),
        "--peer-reps",
        str(args.peer_reps),
    ]
    cmd += ["--sharded"] if sharded else []
    cmd += ["--x64-off"] if x64_off else []
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, text=True)
    try:
        stdout, _ = proc.communicate(timeout=point_timeout + COMPILE_ALLOWANCE_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return _failed(
            robot,
            dtype_name,
            batch,
            n_steps,
            f"child killed after {point_timeout + COMPILE_ALLOWANCE_S:.0f} s",
        )
    lines = [ln for ln in stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        return _failed(
            robot, dtype_name, batch, n_steps, f"child exited with status {proc.returncode}"
        )
    return json.loads(lines[-1])


def _run_native(args, robot, batch, n_steps):
    """The native peer's measurement (a child process, like the MJX points)."""
    cmd = [
        sys.executable,
        os.path.abspath(__file__),
        "--native",
        f"{robot},{batch},{n_steps}",
        "--native-reps",
        str(args.native_reps),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        stdout, _ = proc.communicate(timeout=2 * NATIVE_TIMEOUT_S + COMPILE_ALLOWANCE_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return dict(robot=robot, batch=batch, steps=n_steps, runs={}, error="child killed")
    lines = [ln for ln in stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        err = f"child exited with status {proc.returncode}"
        return dict(robot=robot, batch=batch, steps=n_steps, runs={}, error=err)
    return json.loads(lines[-1])


def _steps_for(batch, est_rate, args):
    """Control steps per call for ``batch`` given an estimated env-steps/s (or None)."""
    if args.steps:
        return args.steps
    b1, lo, hi = (
        (BATCH1_STEPS_QUICK, MIN_STEPS_QUICK, MAX_STEPS_QUICK)
        if args.quick
        else (BATCH1_STEPS, MIN_STEPS, MAX_STEPS)
    )
    if batch == 1:
        return b1
    if est_rate is None:
        return hi
    n = int(-(-0.5 * args.target_s * est_rate / batch // 50) * 50)
    return max(lo, min(hi, n))


def _parse(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--quick", action="store_true", help="small step counts (development)")
    p.add_argument("--robots", default=",".join(ROBOTS), help="comma list (arm3,lwr4plus,panda)")
    p.add_argument("--batches", default="1,256,4096", help="comma list of batch sizes")
    p.add_argument("--dtypes", default=",".join(DTYPES), help="comma list (float32,float64)")
    p.add_argument(
        "--engines",
        default=",".join(ENGINES),
        help="comma list of engines (chain,mjx); points are keyed dtype/engine",
    )
    p.add_argument(
        "--steps",
        type=int,
        default=None,
        help=f"control steps per call for every point (default: batch 1 "
        f"{BATCH1_STEPS}, else {MIN_STEPS}..{MAX_STEPS} for ~target-s/2 "
        f"per call; --quick: {BATCH1_STEPS_QUICK}, {MIN_STEPS_QUICK}.."
        f"{MAX_STEPS_QUICK})",
    )
    p.add_argument(
        "--target-s",
        type=float,
        default=None,
        help=f"measured seconds per point (default {TARGET_S}; quick {TARGET_S_QUICK})",
    )
    p.add_argument(
        "--point-timeout",
        type=float,
        default=None,
        help=f"seconds the first timed call of a point may take (default "
        f"{POINT_TIMEOUT_S:g}; quick {POINT_TIMEOUT_S_QUICK:g})",
    )
    p.add_argument("--no-sharded", action="store_true", help="skip the 2-device point")
    p.add_argument("--no-native", action="store_true", help="skip the native C peer")
    p.add_argument(
        "--native-steps",
        type=int,
        default=None,
        help=f"control steps per rollout of the native C peer (default {NATIVE_STEPS}; "
        f"quick {NATIVE_STEPS_QUICK})",
    )
    p.add_argument(
        "--native-reps",
        type=int,
        default=None,
        help=f"native C runs per thread count, best reported (default {NATIVE_REPS}; "
        f"quick {NATIVE_REPS_QUICK})",
    )
    p.add_argument(
        "--float32-x64-off",
        action="store_true",
        help="add arm3 float32 at the largest batch with x64 off (reference)",
    )
    p.add_argument(
        "--xla-flags",
        default=XLA_CPU_FLAG,
        help=f"extra XLA_FLAGS for every point (default {XLA_CPU_FLAG}, the flag that "
        "`ppcr` sets; --xla-flags='' measures XLA's defaults)",
    )
    # Internal (child process) options.
    p.add_argument("--point", default=None, help=argparse.SUPPRESS)
    p.add_argument("--native", default=None, help=argparse.SUPPRESS)
    p.add_argument("--sharded", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--x64-off", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--peer-steps", type=int, default=None, help=argparse.SUPPRESS)
    p.add_argument("--peer-reps", type=int, default=None, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    a.robots = [r.strip() for r in a.robots.split(",") if r.strip()]
    a.batches = sorted({int(b) for b in a.batches.split(",") if b.strip()})
    a.dtypes = [d.strip() for d in a.dtypes.split(",") if d.strip()]
    for r in a.robots:
        if r not in ROBOTS:
            p.error(f"unknown robot {r!r} (known: {', '.join(ROBOTS)})")
    for d in a.dtypes:
        if d not in DTYPES:
            p.error(f"unknown dtype {d!r}")
    a.engines = [e.strip() for e in a.engines.split(",") if e.strip()]
    for e in a.engines:
        if e not in ENGINES:
            p.error(f"unknown engine {e!r} (known: {', '.join(ENGINES)})")
    if not a.point:
        a.dtypes = [f"{d}/{e}" for d in a.dtypes for e in a.engines]
    if not a.robots or not a.dtypes or not a.engines or not a.batches or min(a.batches) < 1:
        p.error("need at least one robot, dtype and batch size >= 1")
    if a.steps is not None and a.steps < 1:
        p.error("--steps must be >= 1")
    a.target_s = a.target_s or (TARGET_S_QUICK if a.quick else TARGET_S)
    a.point_timeout = a.point_timeout or (POINT_TIMEOUT_S_QUICK if a.quick else POINT_TIMEOUT_S)
    a.peer_steps = a.peer_steps or (PEER_STEPS_QUICK if a.quick else PEER_STEPS)
    a.peer_reps = a.peer_reps or (PEER_REPS_QUICK if a.quick else PEER_REPS)
    a.native_steps = a.native_steps or (NATIVE_STEPS_QUICK if a.quick else NATIVE_STEPS)
    a.native_reps = a.native_reps or (NATIVE_REPS_QUICK if a.quick else NATIVE_REPS)
    return a


def _fmt(v, spec):
    if isinstance(v, int | float):
        return format(v, spec)
    return format("-", ">" + re.match(r">(\d+)", spec).group(1))


def _native_rates(nat):
    """{threads (int): run} of a native measurement (empty when it failed or was skipped)."""
    return {int(k): v for k, v in ((nat or {}).get("runs") or {}).items()}


def _add_native_ratios(pt, nat):
    """Ratios of an MJX point to the native peer of its robot (ours / native), in place."""
    runs = _native_rates(nat)
    if not runs or not pt.get("env_steps_per_s"):
        return
    top, one = runs[max(runs)], runs.get(1)
    pt["native_env_steps_per_s"] = top["env_steps_per_s"]
    pt["native_threads"] = top["threads"]
    pt["ratio_vs_native"] = pt["env_steps_per_s"] / top["env_steps_per_s"]
    if one:
        pt["ratio_vs_native_1t"] = pt["env_steps_per_s"] / one["env_steps_per_s"]
    if pt.get("env_steps_per_cpu_s"):
        pt["ratio_per_cpu_s_vs_native"] = pt["env_steps_per_cpu_s"] / top["env_steps_per_cpu_s"]


def _strongest_peer(robot, python_peer, nat):
    """(description, env-steps/s) of the fastest peer of ``robot``, or None."""
    cands = []
    if python_peer:
        cands.append(("MuJoCo C + numpy controller from a Python loop, 1 thread", python_peer))
    for th, r in _native_rates(nat).items():
        label = f"native C loop, {th} thread{'s' if th > 1 else ''}"
        cands.append((label, r["env_steps_per_s"]))
    return max(cands, key=lambda c: c[1]) if cands else None


def _table(result):
    hdr = (
        f"{'robot':<9} {'dtype/engine':<13} {'batch':>6} {'steps':>6} {'env-steps/s':>13} "
        f"{'x peer':>8} {'compile s':>10} {'peer/s':>8} {'x per CPU-s':>12} "
        f"{'x native':>9} {'x nat 1t':>9}"
    )
    lines = [hdr]
    run = result["run"]
    natives = run.get("native") or {}

    def row(pt, note=""):
        v = pt.get("env_steps_per_s")
        err = f"  {pt['error']}" if pt.get("error") else ""
        lines.append(
            f"{pt['robot']:<9} {pt['dtype']:<13} {pt['batch']:>6} {pt['steps']:>6} "
            f"{_fmt(v, '>13,.0f')} {_fmt(pt.get('ratio_vs_peer'), '>8.3g')} "
            f"{_fmt(pt.get('compile_s'), '>10.1f')} "
            f"{_fmt(pt.get('peer_env_steps_per_s'), '>8,.0f')} "
            f"{_fmt(pt.get('ratio_per_cpu_s'), '>12.3g')} "
            f"{_fmt(pt.get('ratio_vs_native'), '>9.3g')} "
            f"{_fmt(pt.get('ratio_vs_native_1t'), '>9.3g')}{note}{err}"
        )

    for robot, by_dt in run["points"].items():
        for by_b in by_dt.values():
            for pt in by_b.values():
                row(pt)
        lines.append(
            f"{robot:<9} {'peer':<13} {1:>6} {'':>6} "
            f"{_fmt(result['peer_env_steps_per_s'].get(robot), '>13,.0f')}   "
            "(MuJoCo C + numpy, float64, best next to any point)"
        )
        nat = natives.get(robot)
        if isinstance(nat, dict) and nat.get("error"):
            lines.append(
                f"{robot:<9} {'native':<13} {nat['batch']:>6} {nat['steps']:>6}   {nat['error']}"
            )
        for th, r in sorted(_native_rates(nat).items(), reverse=True):
            lines.append(
                f"{robot:<9} {'native':<13} {nat['batch']:>6} {nat['steps']:>6} "
                f"{_fmt(r['env_steps_per_s'], '>13,.0f')}   (the same loop in C + MuJoCo C, "
                f"float64, {th} thread{'s' if th > 1 else ''})"
            )
    for sh in (run.get("sharded_all") or {}).values():
        row(sh, f"  (sharded over {sh.get('devices')} CPU devices)")
    if run.get("float32_x64_off"):
        row(run["float32_x64_off"], "  (x64 off)")
    if run.get("native_skipped"):
        lines.append(f"native C peer skipped: {run['native_skipped']}")
    for robot, sp in result.get("strongest_peer", {}).items():
        if not sp:
            continue
        best = [
            pt
            for by_b in run["points"][robot].values()
            for pt in by_b.values()
            if pt.get("env_steps_per_s")
        ]
        extra = [*(run.get("sharded_all") or {}).values(), run.get("float32_x64_off")]
        best += [pt for pt in extra if pt and pt["robot"] == robot and pt.get("env_steps_per_s")]
        line = f"{robot}: strongest peer = {sp['peer']} ({sp['env_steps_per_s']:,.0f} env-steps/s)"
        if best:
            b = max(best, key=lambda pt: pt["env_steps_per_s"])
            how = " sharded" if b.get("devices") else (" x64 off" if not b.get("x64", 1) else "")
            line += (
                f"; our best point {b['dtype']}{how} batch {b['batch']}: "
                f"{b['env_steps_per_s']:,.0f} = x{b['env_steps_per_s'] / sp['env_steps_per_s']:.3g}"
            )
        lines.append(line)
    m = result["machine"]
    lines.append(
        f"machine: {m['cpu_count']} CPUs, {m['platform']}, jax {m['jax']}, "
        f"mujoco {m['mujoco']}; wall {run['wall_s']:.0f} s"
    )
    return "\n".join(lines)


def main(argv=None):
    args = _parse(argv)
    if args.point:
        return _point_child(args)
    if args.native:
        return _native_child(args)
    t_start = time.perf_counter()
    load_at_start = list(os.getloadavg()) if hasattr(os, "getloadavg") else None

    native_skipped = "--no-native" if args.no_native else None
    if native_skipped is None:
        ok, why = _native_module().available()
        native_skipped = None if ok else why
        if not ok:
            log(f"native C peer skipped: {why}")
    natives = {}
    points = {}
    for robot in args.robots:
        points[robot] = {}
        for dt in args.dtypes:
            points[robot][dt] = {}
            est, failed = None, None
            for b in args.batches:
                n = _steps_for(b, est, args)
                if failed:  # a smaller batch already hung or crawled: do not wait again
                    err = f"skipped: batch {failed} failed"
                    points[robot][dt][str(b)] = _failed(robot, dt, b, n, err)
                    continue
                log(f"[{robot} {dt} {b}] {n} steps ...")
                r = _run_point(args, robot, dt, b, n)
                points[robot][dt][str(b)] = r
                est = r.get("env_steps_per_s")
                if est is None:
                    failed = b
        if native_skipped is None:
            b = max(args.batches)
            log(f"[{robot} native C {b}] {args.native_steps} steps ...")
            natives[robot] = _run_native(args, robot, b, args.native_steps)
    for ro, by_dt in points.items():
        for by_b in by_dt.values():
            for pt in by_b.values():
                _add_native_ratios(pt, natives.get(ro))

    def nest(key):
        return {
            ro: {dt: {b: pt.get(key) for b, pt in by_b.items()} for dt, by_b in by_dt.items()}
            for ro, by_dt in points.items()
        }

    peers = {}
    for ro, by_dt in points.items():
        vals = [
            pt["peer_env_steps_per_s"]
            for by_b in by_dt.values()
            for pt in by_b.values()
            if pt.get("peer_env_steps_per_s")
        ]
        peers[ro] = max(vals) if vals else None
    result = {
        "env_steps_per_s": nest("env_steps_per_s"),
        "peer_env_steps_per_s": peers,
        "ratio_vs_peer": nest("ratio_vs_peer"),
        "native_env_steps_per_s": {
            ro: {str(th): r["env_steps_per_s"] for th, r in _native_rates(nat).items()}
            for ro, nat in natives.items()
        },
        "ratio_vs_native": nest("ratio_vs_native"),
        "ratio_vs_native_1t": nest("ratio_vs_native_1t"),
        "compile_s": nest("compile_s"),
    }
    strongest = {}
    for ro in points:
        sp = _strongest_peer(ro, peers.get(ro), natives.get(ro))
        strongest[ro] = sp and {"peer": sp[0], "env_steps_per_s": sp[1]}
    result["strongest_peer"] = strongest
    run = {
        "points": points,
        "target_s": args.target_s,
        "peer_steps": args.peer_steps,
        "peer_reps": args.peer_reps,
        "point_timeout_s": args.point_timeout,
        "dt": DT,
        "quick": args.quick,
        "xla_flags": args.xla_flags,
        "load_avg_at_start": load_at_start,
        "native": natives,
        "native_skipped": native_skipped,
        "native_steps": args.native_steps,
        "native_reps": args.native_reps,
    }
    if not args.no_sharded:
        # Every robot at SHARDED_BATCH over both cores, in each precision, on the first
        # engine (the native peer's "all cores" counterpart).
        result["sharded_env_steps_per_s"] = {}
        run["sharded_all"] = {}
        for robot in args.robots:
            result["sharded_env_steps_per_s"][robot] = {}
            for base in dict.fromkeys(d.split("/")[0] for d in args.dtypes):
                key = f"{base}/{args.engines[0]}"
                ref = points.get(robot, {}).get(key, {}).get(str(SHARDED_BATCH))
                n = ref["steps"] if ref else _steps_for(SHARDED_BATCH, None, args)
                # Two devices should not be 10x slower than one.
                t = max(ref["call_s"]) if ref and ref.get("call_s") else args.point_timeout / 10
                log(
                    f"[{robot} {key} {SHARDED_BATCH} sharded] {n} steps, "
                    f"{SHARDED_DEVICES} devices ..."
                )
                sh = _run_point(
                    args,
                    robot,
                    key,
                    SHARDED_BATCH,
                    n,
                    sharded=True,
                    point_timeout=max(120.0, 10.0 * t),
                )
                entry = {
                    str(SHARDED_BATCH): sh.get("env_steps_per_s"),
                    "devices": sh.get("devices", SHARDED_DEVICES),
                }
                if sh.get("error"):
                    entry["error"] = sh["error"]
                result["sharded_env_steps_per_s"][robot][key] = entry
                _add_native_ratios(sh, natives.get(robot))
                run["sharded_all"][f"{robot}/{key}"] = sh
                run.setdefault("sharded", sh)  # the first point's, as before
    if args.float32_x64_off and "arm3" in args.robots:
        b = max(args.batches)
        r = points["arm3"].get(f"float32/{args.engines[0]}", {}).get(str(b))
        n = r["steps"] if r else _steps_for(b, None, args)
        log(f"[arm3 float32 {b} x64 off] {n} steps ...")
        f32 = f"float32/{args.engines[0]}"
        run["float32_x64_off"] = _run_point(args, "arm3", f32, b, n, x64_off=True)
        _add_native_ratios(run["float32_x64_off"], natives.get("arm3"))

    import jax
    import mujoco

    result["machine"] = {
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jax_backend": jax.default_backend(),
        "mujoco": mujoco.__version__,
        "load_avg_at_end": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }
    run["wall_s"] = time.perf_counter() - t_start
    result["run"] = run
    print(json.dumps(result) if args.json else _table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
