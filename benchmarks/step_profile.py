#!/usr/bin/env python
"""Where the time of one closed-loop control period goes (arm3 / LWR4+, batched, CPU).

Cumulative stages of one period of ``engine.simulate``, each jitted and vmapped over a batch
of random states, timed as µs per env-step (best of ``--reps`` calls, after compile):

1. ``stages``: the engine's position stage and RNE bias (MJX: kinematics, com, composite
   inertia, transmission, com velocities, RNE; chain: ``chain.stages``);
2. ``+ jac, M, chol``: the site position and Jacobian, M and its unrolled Cholesky factor;
3. ``+ controller``: the proposed law (27)-(28) with ``feedforward="full"``;
4. ``+ finish``: actuation, ``qfrc_applied = JᵀF``, q̈ by the Cholesky solve, Euler.

and, for comparison, ``rollout``: a whole ``rollout_batch`` period (with the external
force, the running ``Summary`` and the divergence guard) = call time / steps. For each
stage the optimised HLO's instruction count, fusions and custom calls (LAPACK) are
printed: the "ops per step".

Usage::

    python benchmarks/step_profile.py [--robot arm3] [--batch 4096] [--dtype float32]
        [--reps 5] [--steps 100] [--engine auto|mjx|chain] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time

from ppcr_jax.runtime import XLA_CPU_FLAG  # noqa: E402  (imports no JAX)


def _hlo_counts(compiled) -> dict:
    text = compiled.as_text()
    body = [ln for ln in text.splitlines() if "=" in ln and not ln.lstrip().startswith("//")]
    return {
        "instructions": len(body),
        "fusions": len(re.findall(r"\bfusion\(", text)),
        "custom_calls": len(re.findall(r"custom-call\(", text)),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", default="arm3")
    p.add_argument("--batch", type=int, default=4096)
    p.add_argument("--dtype", default="float32", choices=("float32", "float64"))
    p.add_argument("--reps", type=int, default=5)
    p.add_argument("--steps", type=int, default=100, help="steps of the whole-rollout row")
    p.add_argument("--engine", default="auto", choices=("auto", "mjx", "chain"))
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + XLA_CPU_FLAG).strip()
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    from ppcr_jax import engine, robots
    from ppcr_jax.core import types
    from ppcr_jax.engine import backends, controllers, linalg

    dtype = getattr(jnp, a.dtype)
    mjm = robots.get(a.robot).load()
    m = engine.make_model(mjm, dtype, dt=1e-3)
    site = robots.get(a.robot).site
    params = robots.get(a.robot).params(dtype)
    cfg = types.Config(n_steps=1, site=site, engine=a.engine)
    eng = backends.make(m, cfg)
    rng = np.random.default_rng(0)
    q = jnp.asarray(np.asarray(params.q0) + 0.05 * rng.standard_normal((a.batch, mjm.nq)), dtype)
    qd = jnp.asarray(0.1 * rng.standard_normal((a.batch, mjm.nv)), dtype)

    def upto(level):
        def one(qi, qdi):
            d = eng.stages(*eng.state(qi, qdi))
            if level == 1:
                return eng.bias(d)
            p_, J = eng.site(d)
            M = eng.mass(d)
            L = linalg.cholesky(M)
            if level == 2:
                return p_, J, L
            t = jnp.asarray(0.5, dtype)
            st = controllers.State(
                t=t, p=p_, J=J, M=M, L=L, bias=eng.bias(d), q=qi, qd=qdi, t_contact=t
            )
            u, e, xi, rho = controllers.REGISTRY["proposed"](eng, d, st, params, cfg)
            if level == 3:
                return u, xi
            F = jnp.zeros(3, dtype)
            qn, qdn = eng.finish(d, u, F, J, M, L)[:2]
            return qn, qdn, xi

        return jax.jit(jax.vmap(one))

    names = ["stages", "+ jac, M, chol", "+ controller", "+ finish"]
    rows = []
    for level, name in enumerate(names, start=1):
        fn = upto(level)
        t0 = time.perf_counter()
        c = fn.lower(q, qd).compile()
        tc = time.perf_counter() - t0
        jax.block_until_ready(c(q, qd))
        best = min(_timed(jax, c, q, qd) for _ in range(a.reps))
        rows.append(dict(stage=name, us_per_env_step=1e6 * best / a.batch, compile_s=tc))
        rows[-1].update(_hlo_counts(c))

    bp = types.broadcast(params, a.batch)
    rcfg = types.Config(n_steps=a.steps, record="summary", site=site, engine=a.engine)
    fn = engine.loop._compiled(m, rcfg, batched=True)
    t0 = time.perf_counter()
    c = fn.lower(bp).compile()
    tc = time.perf_counter() - t0
    jax.block_until_ready(c(bp))
    best = min(_timed(jax, c, bp) for _ in range(a.reps))
    rows.append(
        dict(stage="rollout", us_per_env_step=1e6 * best / (a.batch * a.steps), compile_s=tc)
    )
    rows[-1].update(_hlo_counts(c))
    for r in rows:
        r["env_steps_per_s"] = 1e6 / r["us_per_env_step"]
    out = dict(
        robot=a.robot,
        dtype=a.dtype,
        batch=a.batch,
        cpu_count=os.cpu_count(),
        load_avg=list(os.getloadavg()),
        rows=rows,
    )
    if a.json:
        print(json.dumps(out))
        return 0
    print(
        f"{a.robot} {a.dtype} batch {a.batch} "
        f"({os.cpu_count()} CPUs, load {out['load_avg'][0]:.1f})"
    )
    print(
        f"{'stage':<16} {'us/env-step':>12} {'env-steps/s':>12} {'HLO instr':>10} "
        f"{'fusions':>8} {'custom':>7} {'compile s':>10}"
    )
    for r in rows:
        print(
            f"{r['stage']:<16} {r['us_per_env_step']:12.3f} {r['env_steps_per_s']:12,.0f} "
            f"{r['instructions']:10d} {r['fusions']:8d} {r['custom_calls']:7d} "
            f"{r['compile_s']:10.1f}"
        )
    return 0


def _timed(jax, c, *args):
    t = time.perf_counter()
    jax.block_until_ready(c(*args))
    return time.perf_counter() - t


if __name__ == "__main__":
    sys.exit(main())
