"""Step latency of the deployed controller (``ppcr_jax.deploy.Controller.step``) on the
Panda: the Panda's stiffness-test pulse run in closed loop with a MuJoCo C plant for
``--steps`` control periods (repeated from q0 every 3 s), each ``step`` timed alone with
``time.perf_counter_ns``. Prints median / p90 / p99 / p99.9 / max [µs] against the 1 ms
period, and what dominates (cProfile of 10,000 steps, the top entries by own time).

Usage: python benchmarks/deploy_latency.py [--robot panda] [--steps 100000] [--json]
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import pstats
import time

import mujoco
import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from ppcr_jax import analysis
    from ppcr_jax.core.types import replace
    from ppcr_jax.deploy import Controller

    su = analysis.setup(a.robot, "pulse")
    rb, dt = su.robot, su.dt
    params = replace(su.params, **{"impact.amplitude": 40.0})
    ctrl = Controller.from_params(rb, params, dt, su.feedforward)
    m = rb.load()
    d = mujoco.MjData(m)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    J = np.zeros((3, m.nv))
    imp = params.impact
    steep, amp = float(imp.steepness), float(imp.amplitude)
    t_on, t_off = float(imp.t_on), float(imp.t_off)
    direction = np.asarray(imp.direction, float)
    q0 = np.asarray(params.q0, float)
    period = int(round(su.duration / dt))
    lat = np.zeros(a.steps)

    def run(n, timed=True):
        for i in range(n):
            k = i % period
            if k == 0:
                mujoco.mj_resetData(m, d)
                d.qpos[:] = q0
                ctrl.u_prev = None
            t = k * dt
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, J, None, sid)
            f = 0.5 * amp * (math.tanh(steep * (t - t_on)) - math.tanh(steep * (t - t_off)))
            t0 = time.perf_counter_ns()
            tau = ctrl.step(t, d.qpos, d.qvel)
            if timed:
                lat[i] = time.perf_counter_ns() - t0
            d.ctrl[:] = tau
            d.qfrc_applied[:] = J.T @ (f * direction)
            mujoco.mj_step(m, d)

    run(1000, timed=False)  # warm-up
    run(a.steps)
    us = lat / 1e3
    q = {
        k: float(np.percentile(us, p))
        for k, p in (("median", 50), ("p90", 90), ("p99", 99), ("p99.9", 99.9))
    }
    q["max"] = float(us.max())
    prof = cProfile.Profile()
    prof.enable()
    run(10_000, timed=False)
    prof.disable()
    st = pstats.Stats(prof)
    rows = sorted(((v[2], k) for k, v in st.stats.items()), reverse=True)[
        :8
    ]  # (own time, (file, line, name))
    total = sum(v[2] for v in st.stats.values())
    top = [
        {"function": f"{k[2]} ({k[0].split('/')[-1]}:{k[1]})", "share": t / total} for t, k in rows
    ]
    out = {
        "robot": rb.name,
        "steps": a.steps,
        "latency_us": q,
        "period_us": dt * 1e6,
        "p99_share_of_period": q["p99"] / (dt * 1e6),
        "profile_top_own_time": top,
        "note": "closed loop, the plant stepping between calls (its time not counted)",
    }
    if a.json:
        print(json.dumps(out, indent=1))
    else:
        print(
            f"{rb.name}: Controller.step over {a.steps:,} steps: "
            + ", ".join(f"{k} {v:.1f} us" for k, v in q.items())
        )
        print(f"p99 = {100 * out['p99_share_of_period']:.1f} % of the {dt * 1e3:g} ms period")
        print("own time, 10,000 profiled steps (whole loop incl. the plant):")
        for r in top:
            print(f"  {100 * r['share']:5.1f} %  {r['function']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
