#!/usr/bin/env python
"""Compile time of the programs a user waits for (issue 22's targets: ≤ 10 s for every
built-in robot's rollout program, ≤ 30 s for the 7-DOF forward-mode program), and the
gradient tuner's wall time on arm3 (issue 6's target: ≤ 2 min with its programs compiled).

For each robot of ``--robots`` (default: every built-in one), in a fresh process each
(``--point``), JAX's persistent compilation cache off:

* ``rollout``: ``jit(engine.rollout_batch).lower(...).compile()`` of the proposed law on
  the robot's default scenario, batch ``--batch`` (4096), float64 and float32, summary
  recording — the sweep's and the robustness tests' program;
* ``jvp``: the gradient tuner's forward-mode program (``tuning.evaluate``: ``jax.jvp`` of
  one pulse rollout along 6 tangents, float64), timed as its first call minus its second
  (the call itself is one rollout of the tuner's horizon);
* ``tune`` (arm3 only): ``tuning.tune(..., "grad")`` on issue 6's acceptance pair (20 N,
  650 N/m; k, k_s, ρ∞), run twice: ``seconds`` is the second run (its programs compiled,
  what ``tests/test_tuning.py::test_acceptance`` used to assert), ``first_call_s`` the
  first (compiles included).

Prints one line per program and, with ``--json``, one JSON object. Wall seconds on a shared
machine: compare against the targets with the load average it prints.
Usage: ``python benchmarks/compile_time.py [--robots arm3,lwr4plus,panda,ur5] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

ROLLOUT_TARGET_S = 10.0
JVP_TARGET_S = 30.0
TUNE_TARGET_S = 120.0  # issue 6: the gradient tuner finishes within 2 min (warm)
TARGETS = {"rollout": ROLLOUT_TARGET_S, "jvp": JVP_TARGET_S, "tune": TUNE_TARGET_S}


def _point(robot: str, what: str, dtype: str, batch: int) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from ppcr_jax import analysis, engine
    from ppcr_jax.core.types import Config

    if what == "rollout":
        dt = jnp.float32 if dtype == "float32" else jnp.float64
        su = analysis.setup(robot, "pulse", dtype=dt)
        p = jax.tree_util.tree_map(
            lambda x: jnp.broadcast_to(jnp.asarray(x), (batch,) + jnp.shape(x)), su.params
        )
        cfg = Config(n_steps=1000, record="summary", site=su.robot.site, feedforward=su.feedforward)
        fn = jax.jit(lambda p: engine.rollout_batch(su.m, p, cfg))
        t0 = time.perf_counter()
        fn.lower(p).compile()
        return {
            "seconds": time.perf_counter() - t0,
            "engine": engine.backends.resolve(su.m, "auto"),
        }
    import numpy as np

    from ppcr_jax import tuning
    from ppcr_jax.tuning import evaluate, make_problem, setup

    if what == "tune":
        prob = make_problem(20.0, 650.0, tune="k,ks,rho_inf", robot=robot)
        m = setup(robot)
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            res = tuning.tune(m, prob, "grad")
            times.append(time.perf_counter() - t0)
        return {"seconds": times[1], "first_call_s": times[0], "feasible": bool(res.feasible)}

    prob = make_problem(20.0, 1000.0, tune="k,ks,rho_inf,kv", robot=robot, scenario="pulse")
    m = setup(robot)
    g5 = evaluate._full_gains(prob, {})
    tang = np.eye(6)
    times = []
    for _ in range(2):
        t0 = time.perf_counter()
        evaluate._evaluate_jvp(m, prob, g5, 20.0, tang, evaluate._Counter())
        times.append(time.perf_counter() - t0)
    return {"seconds": times[0] - times[1], "first_call_s": times[0], "call_s": times[1]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="arm3,lwr4plus,panda,ur5")
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--point", nargs=3, help=argparse.SUPPRESS)  # robot what dtype
    args = ap.parse_args(argv)
    if args.point:
        print(json.dumps(_point(*args.point, args.batch)))
        return 0
    env = {k: v for k, v in os.environ.items() if k != "PPCR_JAX_CACHE"}
    env["JAX_ENABLE_COMPILATION_CACHE"] = "false"
    out = {"load_avg_at_start": list(os.getloadavg()), "points": []}
    for robot in args.robots.split(","):
        jobs = [("rollout", "float64"), ("rollout", "float32")]
        jobs.append(("tune", "float64") if robot == "arm3" else ("jvp", "float64"))
        for what, dtype in jobs:
            cmd = [
                sys.executable,
                __file__,
                "--point",
                robot,
                what,
                dtype,
                "--batch",
                str(args.batch),
            ]
            r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
            pt = {"robot": robot, "program": what, "dtype": dtype}
            if r.returncode:
                pt["error"] = (r.stderr.strip().splitlines() or ["?"])[-1]
            else:
                pt.update(json.loads(r.stdout.strip().splitlines()[-1]))
            target = TARGETS[what]
            pt["target_s"] = target
            out["points"].append(pt)
            sec = pt.get("seconds")
            msg = f"{sec:6.1f} s (target {target:g} s)" if sec is not None else pt["error"]
            print(f"{robot:9s} {what:8s} {dtype:8s} {msg}", file=sys.stderr, flush=True)
    out["load_avg_at_end"] = list(os.getloadavg())
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
