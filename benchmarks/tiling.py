"""Batch tiling of the chain engine's rollout, measured (benchmarks/README.md, "batch
tiling"): the same float32 program at batch 4096 as one ``_rollout_batch`` and as
``lax.map`` over T tiles of 4096/T rollouts, compiled in one process and timed alternately
(4 rounds), in env-steps/s.

Usage: python benchmarks/tiling.py ROBOT T1,T2,...   (e.g. lwr4plus 1,8,16,32)
"""

from __future__ import annotations

import sys
import time

BATCH, STEPS, ROUNDS = 4096, 200, 4


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    robot, tiles = argv[0], [int(x) for x in argv[1].split(",")]
    import jax
    import jax.numpy as jnp
    import numpy as np

    import ppcr_jax  # noqa: F401  (the XLA CPU flag before JAX starts)
    from ppcr_jax import engine, robots
    from ppcr_jax.core import types
    from ppcr_jax.engine import loop

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_enable_compilation_cache", False)
    dtype = jnp.float32
    rb = robots.get(robot)
    m = engine.make_model(rb.load(), dtype, dt=1e-3)
    p = types.broadcast(rb.params(dtype), BATCH)
    p = types.replace(p, **{"impact.amplitude": np.linspace(5, 60, BATCH)})
    cfg = types.Config(n_steps=STEPS, record="summary", site=rb.site, engine="chain")

    def program(T):
        def f(params):
            if T == 1:
                return loop._rollout_batch(m, params, cfg).summary
            tiled = jax.tree_util.tree_map(
                lambda x: x.reshape((T, BATCH // T) + x.shape[1:]), params
            )
            out = jax.lax.map(lambda q: loop._rollout_batch(m, q, cfg).summary, tiled)
            return jax.tree_util.tree_map(lambda x: x.reshape((BATCH,) + x.shape[2:]), out)

        return f

    fns = {}
    for T in tiles:
        t0 = time.perf_counter()
        fns[T] = jax.jit(program(T)).lower(p).compile()
        print(f"T={T} compile {time.perf_counter() - t0:.1f} s", flush=True)
    for r in range(ROUNDS):
        for T, c in fns.items():
            jax.block_until_ready(c(p))
            t0 = time.perf_counter()
            jax.block_until_ready(c(p))
            w = time.perf_counter() - t0
            print(f"round {r} T={T} tile {BATCH // T}: {BATCH * STEPS / w:,.0f} env-steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
