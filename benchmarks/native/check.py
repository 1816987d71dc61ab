#!/usr/bin/env python
"""Correctness of the native C loop (``ppcr_loop.c``) against the MJX rollout, float64.

For each robot case, 10 impact forces (5..50 N) run through ``engine.rollout_batch``
(``record="full"``, float64, x64 on) and through the native loop; printed per case:

* max |p_mjx − p_native| over the 10 rollouts, every control period and axis [m], relative
  to the path's scale (the largest distance the site travels from p(0), and also relative
  to max ‖p‖);
* the largest relative difference of the summary's max|e| and max|ξ| (on the impact axis,
  from its onset);
* the Python oracle (``mjc.rollout``) against the native loop for the strongest force.

Cases (the feed-forward each runs by default):

* arm3, scenario ``pulse`` (the paper's Fig. 6 case), feed-forward "full", 3 s;
* lwr4plus, scenario ``push``, feed-forward "gravity" (as ``ppcr stiffness --robot lwr4plus``);
* panda, scenario ``pulse``, its default feed-forward ("full").

Target: ≤ 1e-9 relative for every figure (exit status 1 otherwise).

    python benchmarks/native/check.py [--robots arm3,lwr4plus,panda] [--forces 5:50:10]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import ppcr_jax  # noqa: E402,F401  (the XLA flag before JAX starts)

TARGET = 1e-9
CASES = {  # robot: (scenario, feed-forward or None for the robot's default)
    "arm3": ("pulse", None),
    "lwr4plus": ("push", "gravity"),
    "panda": ("pulse", None),
}


def _rel(a, b):
    """Largest |a − b| / |a| over the batch (a = MJX's)."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-300)))


def check(robot: str, forces, verbose=True) -> dict:
    import build
    import jax
    import jax.numpy as jnp

    from ppcr_jax import engine, robots, scenarios
    from ppcr_jax.core import types
    from ppcr_jax.oracle import mjc

    scenario, ff = CASES[robot]
    r = robots.get(robot)
    ff = ff or r.stiffness.feedforward
    mjm = r.load()
    n_steps = int(round(r.stiffness.duration / mjm.opt.timestep))
    base = scenarios.params(scenario, robot, jnp.float64)
    params = types.replace(
        types.broadcast(base, len(forces)), **{"impact.amplitude": np.asarray(forces)}
    )

    t0 = time.perf_counter()
    m = engine.make_model(mjm, jnp.float64)
    cfg = types.Config(n_steps=n_steps, feedforward=ff, record="full", site=r.site)
    out = jax.block_until_ready(engine.rollout_batch(m, params, cfg))
    t_mjx = time.perf_counter() - t0
    p_mjx = np.asarray(out.obs.p)  # (B, n, 3)

    nat = build.run(robot, params, n_steps, ff, trajectories=len(forces))
    p_nat = nat["p"]

    dp = float(np.max(np.abs(p_mjx - p_nat)))
    travel = float(np.max(np.linalg.norm(p_mjx - p_mjx[:, :1], axis=-1)))
    size = float(np.max(np.linalg.norm(p_mjx, axis=-1)))
    s = out.summary
    res = dict(
        robot=robot,
        scenario=scenario,
        feedforward=ff,
        n_steps=n_steps,
        forces=list(map(float, forces)),
        max_abs_dp_m=dp,
        path_travel_m=travel,
        rel_dp_travel=dp / travel,
        rel_dp_size=dp / size,
        rel_max_abs_e=_rel(s.max_abs_e, nat["max_abs_e"]),
        rel_max_abs_xi=_rel(s.max_abs_xi, nat["max_abs_xi"]),
        max_abs_xi_range=[float(np.min(s.max_abs_xi)), float(np.max(s.max_abs_xi))],
        diverged_mjx=int(np.sum(np.asarray(s.diverged))),
        diverged_native=int(np.sum(nat["diverged"])),
        mjx_s=t_mjx,
    )
    # The Python oracle (MuJoCo C + numpy) on the strongest force, against the native loop.
    p_last = jax.tree_util.tree_map(lambda x: np.asarray(x)[-1], params)
    ref = mjc.rollout(mjm, p_last, n_steps, feedforward=ff, site=r.site)
    res["oracle_vs_native_dp_m"] = float(np.max(np.abs(ref["p"] - p_nat[-1])))
    res["oracle_vs_mjx_dp_m"] = float(np.max(np.abs(ref["p"] - p_mjx[-1])))
    worst = max(res["rel_dp_travel"], res["rel_max_abs_e"], res["rel_max_abs_xi"])
    res["ok"] = bool(worst <= TARGET and res["diverged_mjx"] == res["diverged_native"])
    if verbose:
        print(
            f"{robot:<9} {scenario:<6} {ff:<8} {n_steps:>5} steps  "
            f"max|dp| {dp:.2e} m = {res['rel_dp_travel']:.1e} x travel "
            f"({travel:.3g} m), {res['rel_dp_size']:.1e} x max|p|;  "
            f"max|e| rel {res['rel_max_abs_e']:.1e}, max|xi| rel {res['rel_max_abs_xi']:.1e} "
            f"(max|xi| {res['max_abs_xi_range'][0]:.3g}..{res['max_abs_xi_range'][1]:.3g});  "
            f"oracle-native {res['oracle_vs_native_dp_m']:.1e} m, "
            f"oracle-MJX {res['oracle_vs_mjx_dp_m']:.1e} m  "
            f"[{'ok' if res['ok'] else 'ABOVE TARGET'}]",
            flush=True,
        )
    return res


def _forces(spec: str):
    lo, hi, n = spec.split(":")
    return np.linspace(float(lo), float(hi), int(n))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", default=",".join(CASES))
    ap.add_argument("--forces", default="5:50:10", help="lo:hi:count [N]")
    a = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import build

    ok, why = build.available()
    if not ok:
        print(f"native loop unavailable: {why}")
        return 1
    forces = _forces(a.forces)
    print(f"target: every relative figure <= {TARGET:g} (float64); forces {a.forces} N")
    results = [check(rb.strip(), forces) for rb in a.robots.split(",") if rb.strip()]
    return 0 if all(r["ok"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
