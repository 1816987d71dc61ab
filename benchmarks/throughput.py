#!/usr/bin/env python
"""Closed-loop throughput of the MJX rollout against a MuJoCo-C peer measured in the same run.

For each robot (arm3: 3-DOF, lwr4plus: 7-DOF), dtype (float32, float64) and batch size
(1, 256, 4096) this measures, for ``sim.rollout_batch`` with controller "proposed",
feedforward "full", ``record="summary"`` and the paper's force pulse with amplitudes varied
across the batch:

* env-steps/s = batch × control steps / wall seconds of one call of the compiled program
  (after compilation, ``block_until_ready``; best of the calls made until ``--target-s``
  seconds of measured work have accumulated);
* compile seconds = wall time of ``jit(...).lower(...).compile()`` (tracing + XLA), with
  JAX's persistent compilation cache disabled and its in-memory caches cleared per point;
* the peer: ``mjc.rollout`` (MuJoCo C + numpy controller, float64, batch 1 from a Python
  loop) on the same robot, measured before and after that robot's points (the better of
  the two is the peer; both are reported under ``run``), and the ratios to it;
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
import time

ROBOTS = ("arm3", "lwr4plus")
DTYPES = ("float32", "float64")
DT = 1e-3  # control period [s] (= the models' timestep; the paper's)
# Control steps per call by batch size (the scan length is static: one compile per point).
STEPS = {1: 3000, 256: 1000, 4096: 1000}
STEPS_QUICK = {1: 300, 256: 200, 4096: 100}
DEFAULT_STEPS_OTHER, QUICK_STEPS_OTHER = 1000, 100
TARGET_S, TARGET_S_QUICK = 2.0, 0.3
MAX_REPS = 50
PEER_STEPS, PEER_REPS = 3000, 3
PEER_STEPS_QUICK, PEER_REPS_QUICK = 300, 2
SHARDED_BATCH = 4096
SHARDED_DEVICES = 2


def log(*args):
    print(*args, file=sys.stderr, flush=True)


def _jax():
    """Import JAX configured for the benchmark: x64 available, no persistent cache."""
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_enable_compilation_cache", False)
    return jax


# ------------------------------------------------------------------------- measurements


def _batch_params(robot, dtype, n):
    """The robot's default params, batched, with pulse amplitudes 5..60 N across the batch."""
    import numpy as np

    from ppcr_jax import sim

    p = sim.broadcast(sim.default_params(robot, dtype), n)
    amps = np.linspace(5.0, 60.0, n) if n > 1 else np.array([10.0])
    return sim.replace(p, **{"impact.amplitude": amps})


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
    t0 = time.perf_counter()
    lowered = sim._rollout_batch_jit.lower(m, params, cfg)
    compiled = lowered.compile()
    return compiled, time.perf_counter() - t0, lowered


def _time_calls(compiled, m, params, target_s, max_reps=MAX_REPS):
    """Best wall seconds of one call, over calls until ``target_s`` accumulated; and the
    list of call times; and the last output."""
    jax = _jax()
    times = []
    out = None
    while True:
        t0 = time.perf_counter()
        out = compiled(m, params)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
        if sum(times) >= target_s or len(times) >= max_reps:
            break
    return min(times), times, out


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


def _peer(robot, n_steps, repeats):
    """MuJoCo-C + numpy closed loop (float64, batch 1): control steps per second."""
    import jax.numpy as jnp

    from ppcr_jax import mjc, robots, sim

    params = sim.default_params(robot, jnp.float64)
    return float(
        mjc.steps_per_second(
            robots.load(robot), params, n_steps=n_steps, repeats=repeats,
            site=robots.spec(robot).site, dt=DT,
        )
    )


def _point(robot, dtype_name, batch, n_steps, target_s):
    m, params, cfg = _setup(robot, dtype_name, batch, n_steps)
    compiled, compile_s, lowered = _compile(m, params, cfg)
    best, times, out = _time_calls(compiled, m, params, target_s)
    res = dict(
        env_steps_per_s=batch * n_steps / best,
        compile_s=compile_s,
        steps=n_steps,
        calls=len(times),
        measured_s=sum(times),
        diverged_fraction=_diverged_fraction(out),
        cost=_cost(compiled),
    )
    if dtype_name == "float32":
        # float64 ops left in a float32 program (promotions in the library) cost speed.
        res["f64_tokens_in_float32_hlo"] = lowered.as_text().count("f64")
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
    n_steps = args.steps or (QUICK_STEPS_OTHER if args.quick else STEPS[SHARDED_BATCH])
    target_s = args.target_s or (TARGET_S_QUICK if args.quick else TARGET_S)
    robot, dtype_name, batch = "arm3", "float32", SHARDED_BATCH
    log(f"[sharded] {robot} {dtype_name} batch {batch} over {len(devs)} devices, "
        f"{n_steps} steps")
    m, params, cfg = _setup(robot, dtype_name, batch, n_steps)
    m = jax.device_put(m, repl)
    params = jax.tree_util.tree_map(lambda x: jax.device_put(x, shard), params)
    compiled, compile_s, _ = _compile(m, params, cfg)
    in_sh = jax.tree_util.tree_leaves(compiled.input_shardings[0][1])
    if not all(s.is_equivalent_to(jax.tree_util.tree_leaves(params)[0].sharding, 1)
               or len(s.device_set) == len(devs) for s in in_sh):
        log(f"[sharded] warning: parameter shardings not over all devices: {in_sh[:2]}")
    best, times, out = _time_calls(compiled, m, params, target_s)
    out_sh = jax.tree_util.tree_leaves(out)[0].sharding
    peer_steps = PEER_STEPS_QUICK if args.quick else PEER_STEPS
    peer_reps = PEER_REPS_QUICK if args.quick else PEER_REPS
    peer = _peer(robot, peer_steps, peer_reps)
    res = dict(
        env_steps_per_s=batch * n_steps / best,
        devices=len(devs),
        compile_s=compile_s,
        steps=n_steps,
        calls=len(times),
        measured_s=sum(times),
        peer_env_steps_per_s=peer,
        ratio_vs_peer=batch * n_steps / best / peer,
        output_sharding=str(out_sh.spec) if hasattr(out_sh, "spec") else str(out_sh),
        diverged_fraction=_diverged_fraction(out),
    )
    log(f"[sharded] {res['env_steps_per_s']:,.0f} env-steps/s, compile {compile_s:.1f} s, "
        f"peer {peer:,.0f} steps/s")
    print(json.dumps(res))


def _run_sharded(args):
    env = dict(os.environ)
    flag = f"--xla_force_host_platform_device_count={SHARDED_DEVICES}"
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + flag).strip()
    cmd = [sys.executable, os.path.abspath(__file__), "--sharded-only"]
    if args.quick:
        cmd.append("--quick")
    if args.steps:
        cmd += ["--steps", str(args.steps)]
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
    p.add_argument("--steps", type=int, default=None,
                   help="control steps per call for every point (default by batch: "
                        f"{STEPS}; --quick: {STEPS_QUICK})")
    p.add_argument("--target-s", type=float, default=None,
                   help=f"measured seconds per point (default {TARGET_S}; quick "
                        f"{TARGET_S_QUICK})")
    p.add_argument("--no-sharded", action="store_true", help="skip the 2-device run")
    p.add_argument("--sharded-only", action="store_true", help=argparse.SUPPRESS)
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
        f"{'x peer':>8} {'compile s':>10}"
    ]
    run = result["run"]
    for robot, by_dt in result["env_steps_per_s"].items():
        for dt, by_b in by_dt.items():
            for b, v in by_b.items():
                lines.append(
                    f"{robot:<9} {dt:<8} {b:>6} {run['points'][robot][dt][b]['steps']:>6} "
                    f"{v:>13,.0f} {result['ratio_vs_peer'][robot][dt][b]:>8.2f} "
                    f"{result['compile_s'][robot][dt][b]:>10.1f}"
                )
        lines.append(
            f"{robot:<9} {'peer':<8} {1:>6} {'':>6} "
            f"{result['peer_env_steps_per_s'][robot]:>13,.0f}   (MuJoCo C + numpy, float64)"
        )
    for robot, by_dt in result.get("sharded_env_steps_per_s", {}).items():
        for dt, d in by_dt.items():
            for b, v in d.items():
                if b == "devices":
                    continue
                s = run["sharded"]
                lines.append(
                    f"{robot:<9} {dt:<8} {b:>6} {s['steps']:>6} {v:>13,.0f} "
                    f"{s['ratio_vs_peer']:>8.2f} {s['compile_s']:>10.1f}  "
                    f"(sharded over {d['devices']} CPU devices; its own peer "
                    f"{s['peer_env_steps_per_s']:,.0f})"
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

    steps_by_batch = STEPS_QUICK if args.quick else STEPS
    other = QUICK_STEPS_OTHER if args.quick else DEFAULT_STEPS_OTHER
    target_s = args.target_s or (TARGET_S_QUICK if args.quick else TARGET_S)
    peer_steps = PEER_STEPS_QUICK if args.quick else PEER_STEPS
    peer_reps = PEER_REPS_QUICK if args.quick else PEER_REPS

    sps, ratio, comp, peers, points, peer_runs = {}, {}, {}, {}, {}, {}
    for robot in args.robots:
        before = _peer(robot, peer_steps, peer_reps)
        log(f"[{robot}] peer (MuJoCo C + numpy, batch 1): {before:,.0f} steps/s")
        points[robot] = {}
        for dt in args.dtypes:
            points[robot][dt] = {}
            for b in args.batches:
                n = args.steps or steps_by_batch.get(b, other)
                log(f"[{robot}] {dt} batch {b}: {n} steps ...")
                r = _point(robot, dt, b, n, target_s)
                points[robot][dt][str(b)] = r
                log(f"[{robot}] {dt} batch {b}: {r['env_steps_per_s']:,.0f} env-steps/s, "
                    f"compile {r['compile_s']:.1f} s, {r['calls']} call(s) "
                    f"{r['measured_s']:.1f} s")
        after = _peer(robot, peer_steps, peer_reps)
        log(f"[{robot}] peer again: {after:,.0f} steps/s")
        peer_runs[robot] = [before, after]
        peers[robot] = max(before, after)
        sps[robot], ratio[robot], comp[robot] = {}, {}, {}
        for dt, by_b in points[robot].items():
            sps[robot][dt] = {b: r["env_steps_per_s"] for b, r in by_b.items()}
            ratio[robot][dt] = {b: r["env_steps_per_s"] / peers[robot] for b, r in by_b.items()}
            comp[robot][dt] = {b: r["compile_s"] for b, r in by_b.items()}

    result = {
        "env_steps_per_s": sps,
        "peer_env_steps_per_s": peers,
        "ratio_vs_peer": ratio,
        "compile_s": comp,
    }
    run = {"points": points, "peer_runs": peer_runs, "target_s": target_s,
           "peer_steps": peer_steps, "dt": DT, "quick": args.quick}
    if not args.no_sharded:
        log("[sharded] subprocess with 2 host devices ...")
        sh = _run_sharded(args)
        result["sharded_env_steps_per_s"] = {
            "arm3": {"float32": {str(SHARDED_BATCH): sh["env_steps_per_s"],
                                 "devices": sh["devices"]}}
        }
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
