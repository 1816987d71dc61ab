#!/usr/bin/env python
"""Closed-loop throughput of the MJX rollout against a MuJoCo-C peer measured in the same run.

For each robot (arm3: 3-DOF, lwr4plus: 7-DOF), dtype (float32, float64) and batch size
(1, 256, 4096) this measures, for ``sim.rollout_batch`` with controller "proposed",
feedforward "full", ``record="summary"`` and the paper's force pulse with amplitudes varied
across the batch:

* env-steps/s = batch × control steps / wall seconds of one call of the compiled program
  (after compilation, ``block_until_ready``; best of the calls made until ``--target-s``
  seconds of measured work have accumulated);
* float32 points run with ``jax_enable_x64`` off, float64 points with it on (with x64 on,
  MJX promotes parts of a float32 model's state to float64 and the rollout fails to
  trace; ``ppcr --precision float32`` also runs without x64);
* compile seconds = wall time of ``jit(...).lower(...).compile()`` (tracing + XLA), with
  JAX's persistent compilation cache disabled and its in-memory caches cleared per point;
* the peer: ``mjc.rollout`` (MuJoCo C + numpy controller, float64, batch 1 from a Python
  loop) on the same robot, measured right before and right after each point's timed calls
  (the better of the two is that point's peer; ``ratio_vs_peer`` divides by it, and
  ``peer_env_steps_per_s`` is the robot's best); also, under ``run.points``, both rates
  per process-CPU second and their ratio (less sensitive to other load on the machine);
* the sharded figure: batch 4096, float32, arm3 with the batch sharded over 2 host CPU
  devices (a subprocess started with ``XLA_FLAGS=--xla_force_host_platform_device_count=2``
  and ``--sharded-only``; ``NamedSharding`` over a 1-D mesh, ``PartitionSpec("batch")`` on
  every parameter leaf, model replicated), with its own peer measurement.

Usage::

    python benchmarks/throughput.py [--json] [--quick] [--robots arm3,lwr4plus]
        [--batches 1,256,4096] [--steps N] [--target-s S] [--no-sharded]

``--json`` prints exactly one JSON object on stdout; progress goes to stderr.
The machine is shared: compare the ratios (peer measured in the same run), not the absolute
figures across runs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import threading
import time

ROBOTS = ("arm3", "lwr4plus")
DTYPES = ("float32", "float64")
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
SHARDED_BATCH = 4096
SHARDED_DEVICES = 2


def log(*args):
    print(*args, file=sys.stderr, flush=True)


_CONFIGURED = False


def _jax():
    """Import JAX configured for the benchmark (once): x64 on, no persistent cache."""
    global _CONFIGURED
    import jax

    if not _CONFIGURED:
        jax.config.update("jax_enable_x64", True)
        jax.config.update("jax_enable_compilation_cache", False)
        _CONFIGURED = True
    return jax


# ------------------------------------------------------------------------- measurements


def _batch_params(robot, dtype, n):
    """The robot's default params, batched, with pulse amplitudes 5..60 N across the batch."""
    import numpy as np

    from ppcr_jax import sim

    p = sim.broadcast(sim.default_params(robot, dtype), n)
    amps = np.linspace(5.0, 60.0, n) if n > 1 else np.array([10.0])
    return sim.replace(p, **{"impact.amplitude": amps})


def _x64_for(dtype_name):
    """Set jax_enable_x64 for a point: on for float64, OFF for float32.

    With x64 on, a float32 model does not stay float32: MJX's position/velocity stages
    return float64 fields (xanchor, xaxis, cvel, cdof, cdof_dot, qfrc_bias, ...) and
    ``sim._proposed``'s ``jax.jvp`` then raises a primal/tangent dtype mismatch (float32
    vs float64). ``ppcr --precision float32`` runs without x64 as well.
    """
    _jax().config.update("jax_enable_x64", dtype_name == "float64")


def _setup(robot, dtype_name, batch, n_steps):
    import jax.numpy as jnp

    from ppcr_jax import robots, sim

    dtype = getattr(jnp, dtype_name)
    m = sim.make_model(robots.load(robot), dtype, dt=DT)
    params = _batch_params(robot, dtype, batch)
    cfg = sim.Config(n_steps=n_steps, record="summary", site=robots.spec(robot).site)
    sim._validate(m, params, cfg)  # what rollout_batch checks before its jit
    return m, params, cfg


def _compile(m, params, cfg):
    """(compiled executable, lower+compile seconds) of ``sim._rollout_batch_jit``."""
    jax = _jax()
    from ppcr_jax import sim

    jax.clear_caches()
    c0, t0 = time.process_time(), time.perf_counter()
    lowered = sim._rollout_batch_jit.lower(m, params, cfg)
    compiled = lowered.compile()
    return compiled, time.perf_counter() - t0, time.process_time() - c0, lowered


def _time_calls(compiled, m, params, target_s, max_reps=MAX_REPS):
    """Best wall seconds of one call, over calls until ``target_s`` accumulated; the list
    of call times; the process CPU seconds of all calls; and the last output."""
    jax = _jax()
    times = []
    out = None
    c0 = time.process_time()
    while True:
        t0 = time.perf_counter()
        out = compiled(m, params)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
        if sum(times) >= target_s or len(times) >= max_reps:
            break
    return min(times), times, time.process_time() - c0, out


def _steps_for(batch, est_rate, args, target_s):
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
    n = int(-(-0.5 * target_s * est_rate / batch // 50) * 50)
    return max(lo, min(hi, n))


def _diverged_fraction(out):
    import numpy as np

    return float(np.mean(np.asarray(out.summary.diverged)))


def _cost(compiled):
    """XLA's cost analysis of the compiled program (flops, bytes accessed), or None."""
    try:
        ca = compiled.cost_analysis()
        if isinstance(ca, list | tuple):
            ca = ca[0] if ca else {}
        return {k: float(ca[k]) for k in ("flops", "bytes accessed") if k in ca}
    except Exception:  # not every backend/version provides it
        return None


def _peer_setup(robot):
    """(MjModel, float64 numpy params, site) of the peer; built once per robot."""
    import jax.numpy as jnp
    import numpy as np

    from ppcr_jax import robots, sim

    jax = _jax()
    with jax.enable_x64(True):
        params = sim.default_params(robot, jnp.float64)
    params = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), params)
    return robots.load(robot), params, robots.spec(robot).site


def _peer(peer, n_steps, repeats):
    """MuJoCo-C + numpy closed loop (``mjc.rollout``, float64, batch 1, Python loop).

    Returns (best control steps per wall second, control steps per process-CPU second).
    """
    from ppcr_jax import mjc

    mj_model, params, site = peer
    best, c0 = float("inf"), time.process_time()
    for _ in range(repeats):
        t0 = time.perf_counter()
        mjc.rollout(mj_model, params, n_steps, site=site, dt=DT)
        best = min(best, time.perf_counter() - t0)
    return n_steps / best, n_steps * repeats / (time.process_time() - c0)


def _point(robot, dtype_name, batch, n_steps, target_s, peer, peer_steps, peer_reps):
    """One (robot, dtype, batch) point, with the peer measured right before and after its
    timed calls (the machine is shared: the load changes over minutes)."""
    _x64_for(dtype_name)
    m, params, cfg = _setup(robot, dtype_name, batch, n_steps)
    compiled, compile_s, compile_cpu_s, lowered = _compile(m, params, cfg)
    pb = _peer(peer, peer_steps, peer_reps)
    best, times, cpu_s, out = _time_calls(compiled, m, params, target_s)
    pa = _peer(peer, peer_steps, peer_reps)
    rate = batch * n_steps / best
    peer_rate = max(pb[0], pa[0])
    rate_cpu = batch * n_steps * len(times) / cpu_s
    peer_cpu = max(pb[1], pa[1])
    res = dict(
        env_steps_per_s=rate,
        peer_env_steps_per_s=peer_rate,
        ratio_vs_peer=rate / peer_rate,
        peer_before_after=[pb[0], pa[0]],
        compile_s=compile_s,
        compile_cpu_s=compile_cpu_s,
        steps=n_steps,
        calls=len(times),
        call_s=times,
        cpu_s=cpu_s,
        # Work per CPU second (contention-insensitive to first order; XLA may use both
        # cores, the peer one): the ratio of these is the efficiency ratio.
        env_steps_per_cpu_s=rate_cpu,
        peer_env_steps_per_cpu_s=peer_cpu,
        ratio_per_cpu_s=rate_cpu / peer_cpu,
        x64=dtype_name == "float64",
        diverged_fraction=_diverged_fraction(out),
        cost=_cost(compiled),
    )
    if dtype_name == "float32":
        # float64 ops left in a float32 program (promotions in the library) cost speed.
        res["f64_tokens_in_float32_hlo"] = lowered.as_text().count("f64")
    _jax().config.update("jax_enable_x64", True)
    return res


# --------------------------------------------------------------------------- sharded run


def _sharded_only(args):
    jax = _jax()
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devs = jax.devices()
    if len(devs) < 2:
        raise SystemExit(
            f"--sharded-only needs >= 2 devices (XLA_FLAGS=--xla_force_host_platform_device_"
            f"count=2 before importing jax); got {len(devs)}"
        )
    mesh = Mesh(np.array(devs), ("batch",))
    shard = NamedSharding(mesh, PartitionSpec("batch"))
    repl = NamedSharding(mesh, PartitionSpec())
    n_steps = _steps_for(SHARDED_BATCH, None, args, 0.0)
    target_s = args.target_s or (TARGET_S_QUICK if args.quick else TARGET_S)
    robot, dtype_name, batch = "arm3", "float32", SHARDED_BATCH
    _x64_for(dtype_name)
    log(f"[sharded] {robot} {dtype_name} batch {batch} over {len(devs)} devices, {n_steps} steps")
    m, params, cfg = _setup(robot, dtype_name, batch, n_steps)
    m = jax.device_put(m, repl)
    params = jax.tree_util.tree_map(lambda x: jax.device_put(x, shard), params)
    compiled, compile_s, compile_cpu_s, _ = _compile(m, params, cfg)
    in_sh = jax.tree_util.tree_leaves(compiled.input_shardings[0][1])
    if not all(len(sh.device_set) == len(devs) for sh in in_sh):
        log(f"[sharded] warning: parameter shardings not over all devices: {in_sh[:2]}")
    # Watchdog: on a machine whose intra-op thread pool is no larger than the device count
    # (here 2 cores, 2 devices) jaxlib's batched LAPACK kernels (eigvalsh's syevd, run
    # through ``ParallelBatchMap`` on that pool) can deadlock: every pool thread waits
    # for sub-tasks that no free thread can run. Report that instead of hanging.
    first = {}

    def _first_call():
        try:
            first["out"] = jax.block_until_ready(compiled(m, params))
        except Exception as exc:  # reported below
            first["error"] = repr(exc)

    t0 = time.perf_counter()
    th = threading.Thread(target=_first_call, daemon=True)
    th.start()
    th.join(args.run_timeout)
    if th.is_alive() or "error" in first:
        why = first.get("error") or (
            f"no result after {args.run_timeout:.0f} s (a hang; seen here as a deadlock of "
            "jaxlib's LAPACK ParallelBatchMap on the shared intra-op pool with "
            f"{len(devs)} concurrent device executions on {os.cpu_count()} cores)"
        )
        log(f"[sharded] FAILED: {why}")
        print(
            json.dumps(
                dict(
                    env_steps_per_s=None,
                    devices=len(devs),
                    compile_s=compile_s,
                    compile_cpu_s=compile_cpu_s,
                    steps=n_steps,
                    error=why,
                )
            )
        )
        sys.stdout.flush()
        os._exit(0)  # the stuck executor thread cannot be joined
    log(f"[sharded] first call {time.perf_counter() - t0:.1f} s")
    peer_steps = PEER_STEPS_QUICK if args.quick else PEER_STEPS
    peer_reps = PEER_REPS_QUICK if args.quick else PEER_REPS
    peer_model = _peer_setup(robot)
    pb = _peer(peer_model, peer_steps, peer_reps)
    best, times, cpu_s, out = _time_calls(compiled, m, params, target_s)
    pa = _peer(peer_model, peer_steps, peer_reps)
    peer = max(pb[0], pa[0])
    out_sh = jax.tree_util.tree_leaves(out)[0].sharding
    res = dict(
        env_steps_per_s=batch * n_steps / best,
        devices=len(devs),
        compile_s=compile_s,
        compile_cpu_s=compile_cpu_s,
        steps=n_steps,
        calls=len(times),
        call_s=times,
        cpu_s=cpu_s,
        peer_env_steps_per_s=peer,
        peer_before_after=[pb[0], pa[0]],
        ratio_vs_peer=batch * n_steps / best / peer,
        output_sharding=str(out_sh.spec) if hasattr(out_sh, "spec") else str(out_sh),
        diverged_fraction=_diverged_fraction(out),
    )
    log(
        f"[sharded] {res['env_steps_per_s']:,.0f} env-steps/s, compile {compile_s:.1f} s, "
        f"peer {peer:,.0f} steps/s"
    )
    print(json.dumps(res))


def _run_sharded(args, n_steps, run_timeout):
    env = dict(os.environ)
    flag = f"--xla_force_host_platform_device_count={SHARDED_DEVICES}"
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + flag).strip()
    cmd = [sys.executable, os.path.abspath(__file__), "--sharded-only"]
    if args.quick:
        cmd.append("--quick")
    cmd += ["--steps", str(n_steps), "--run-timeout", f"{run_timeout:.0f}"]
    if args.target_s:
        cmd += ["--target-s", str(args.target_s)]
    proc = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"sharded subprocess failed with status {proc.returncode}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------------------- main


def _parse(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--quick", action="store_true", help="small step counts (development)")
    p.add_argument("--robots", default=",".join(ROBOTS), help="comma list (arm3,lwr4plus)")
    p.add_argument("--batches", default="1,256,4096", help="comma list of batch sizes")
    p.add_argument("--dtypes", default=",".join(DTYPES), help="comma list (float32,float64)")
    p.add_argument(
        "--steps",
        type=int,
        default=None,
        help=f"control steps per call for every point (default: batch 1 "
        f"{BATCH1_STEPS}, else {MIN_STEPS}..{MAX_STEPS} for ~target-s/2 per "
        f"call; --quick: {BATCH1_STEPS_QUICK}, {MIN_STEPS_QUICK}.."
        f"{MAX_STEPS_QUICK})",
    )
    p.add_argument(
        "--target-s",
        type=float,
        default=None,
        help=f"measured seconds per point (default {TARGET_S}; quick {TARGET_S_QUICK})",
    )
    p.add_argument("--no-sharded", action="store_true", help="skip the 2-device run")
    p.add_argument("--sharded-only", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--run-timeout", type=float, default=600.0, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    a.robots = [r.strip() for r in a.robots.split(",") if r.strip()]
    a.batches = [int(b) for b in a.batches.split(",") if b.strip()]
    a.dtypes = [d.strip() for d in a.dtypes.split(",") if d.strip()]
    for r in a.robots:
        if r not in ROBOTS:
            p.error(f"unknown robot {r!r} (known: {', '.join(ROBOTS)})")
    for d in a.dtypes:
        if d not in DTYPES:
            p.error(f"unknown dtype {d!r}")
    if any(b < 1 for b in a.batches):
        p.error("batch sizes must be >= 1")
    if a.steps is not None and a.steps < 1:
        p.error("--steps must be >= 1")
    return a


def _table(result):
    lines = [
        f"{'robot':<9} {'dtype':<8} {'batch':>6} {'steps':>6} {'env-steps/s':>13} "
        f"{'x peer':>8} {'compile s':>10} {'peer/s':>8} {'x per CPU-s':>12}"
    ]
    run = result["run"]
    for robot, by_dt in result["env_steps_per_s"].items():
        for dt, by_b in by_dt.items():
            for b, v in by_b.items():
                pt = run["points"][robot][dt][b]
                lines.append(
                    f"{robot:<9} {dt:<8} {b:>6} {pt['steps']:>6} "
                    f"{v:>13,.0f} {result['ratio_vs_peer'][robot][dt][b]:>8.2f} "
                    f"{result['compile_s'][robot][dt][b]:>10.1f} "
                    f"{pt['peer_env_steps_per_s']:>8,.0f} {pt['ratio_per_cpu_s']:>12.2f}"
                )
        lines.append(
            f"{robot:<9} {'peer':<8} {1:>6} {'':>6} "
            f"{result['peer_env_steps_per_s'][robot]:>13,.0f}   (MuJoCo C + numpy, float64)"
        )
    sh = run.get("sharded")
    if sh is not None:
        if sh.get("env_steps_per_s") is None:
            lines.append(
                f"{'arm3':<9} {'float32':<8} {SHARDED_BATCH:>6} {sh['steps']:>6} "
                f"{'failed':>13} {'':>8} {sh['compile_s']:>10.1f}  (sharded over "
                f"{sh['devices']} CPU devices: {sh['error']})"
            )
        else:
            lines.append(
                f"{'arm3':<9} {'float32':<8} {SHARDED_BATCH:>6} {sh['steps']:>6} "
                f"{sh['env_steps_per_s']:>13,.0f} {sh['ratio_vs_peer']:>8.2f} "
                f"{sh['compile_s']:>10.1f}  (sharded over {sh['devices']} CPU devices; its "
                f"own peer {sh['peer_env_steps_per_s']:,.0f})"
            )
    m = result["machine"]
    lines.append(
        f"machine: {m['cpu_count']} CPUs, {m['platform']}, jax {m['jax']}, "
        f"mujoco {m['mujoco']}; wall {run['wall_s']:.0f} s"
    )
    return "\n".join(lines)


def main(argv=None):
    args = _parse(argv)
    if args.sharded_only:
        return _sharded_only(args)
    t_start = time.perf_counter()
    jax = _jax()
    import mujoco

    target_s = args.target_s or (TARGET_S_QUICK if args.quick else TARGET_S)
    peer_steps = PEER_STEPS_QUICK if args.quick else PEER_STEPS
    peer_reps = PEER_REPS_QUICK if args.quick else PEER_REPS

    sps, ratio, comp, peers, points = {}, {}, {}, {}, {}
    for robot in args.robots:
        peer = _peer_setup(robot)
        points[robot] = {}
        for dt in args.dtypes:
            points[robot][dt] = {}
            est = None
            for b in sorted(args.batches):
                n = _steps_for(b, est, args, target_s)
                log(f"[{robot}] {dt} batch {b}: {n} steps ...")
                r = _point(robot, dt, b, n, target_s, peer, peer_steps, peer_reps)
                points[robot][dt][str(b)] = r
                est = r["env_steps_per_s"]
                log(
                    f"[{robot}] {dt} batch {b}: {r['env_steps_per_s']:,.0f} env-steps/s "
                    f"(x{r['ratio_vs_peer']:.2f} the peer's {r['peer_env_steps_per_s']:,.0f}; "
                    f"per CPU-s x{r['ratio_per_cpu_s']:.2f}), compile {r['compile_s']:.1f} s "
                    f"({r['compile_cpu_s']:.1f} CPU-s), {r['calls']} call(s) "
                    f"{sum(r['call_s']):.1f} s"
                )
        sps[robot], ratio[robot], comp[robot] = {}, {}, {}
        for dt, by_b in points[robot].items():
            sps[robot][dt] = {b: r["env_steps_per_s"] for b, r in by_b.items()}
            ratio[robot][dt] = {b: r["ratio_vs_peer"] for b, r in by_b.items()}
            comp[robot][dt] = {b: r["compile_s"] for b, r in by_b.items()}
        # The robot's peer figure: the best of its measurements next to every point.
        peers[robot] = max(
            r["peer_env_steps_per_s"] for by_b in points[robot].values() for r in by_b.values()
        )

    result = {
        "env_steps_per_s": sps,
        "peer_env_steps_per_s": peers,
        "ratio_vs_peer": ratio,
        "compile_s": comp,
    }
    run = {
        "points": points,
        "target_s": target_s,
        "peer_steps": peer_steps,
        "dt": DT,
        "quick": args.quick,
    }
    if not args.no_sharded:
        log("[sharded] subprocess with 2 host devices ...")
        p = points.get("arm3", {}).get("float32", {}).get(str(SHARDED_BATCH))
        n = p["steps"] if p else _steps_for(SHARDED_BATCH, None, args, 0)
        # Allow 10x the single-device call (two devices should not be slower than that).
        t_call = max(p["call_s"]) if p else 60.0
        sh = _run_sharded(args, n, max(120.0, 10.0 * t_call))
        entry = {str(SHARDED_BATCH): sh["env_steps_per_s"], "devices": sh["devices"]}
        if sh.get("error"):
            entry["error"] = sh["error"]
        result["sharded_env_steps_per_s"] = {"arm3": {"float32": entry}}
        run["sharded"] = sh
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
    if args.json:
        print(json.dumps(result))
    else:
        print(_table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
