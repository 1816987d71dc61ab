"""Wall time of the safety tuner on a 7-DOF arm (issue 14: a gradient tune of the Panda in
≤ 5 min on the 2-core dev machine), with the worked examples' numbers.

Runs, each in a fresh process through the public CLI (cold compilation, as a user's first
run: the persistent compilation cache points at an empty temporary folder):

  ppcr tune --robot panda ... --region hand --speed V --maximize speed --report DIR --save FILE
  ppcr stiffness --gains FILE --json      (the independent re-simulation)

and prints the wall times, the tuned gains, the tuner's and the re-simulation's threshold
and stiffness, and the collision forces against the hand's limits.

Usage: python benchmarks/tune_safety.py [OUT_DIR]    (default: a temporary folder)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

BUDGET_S = 300.0  # issue 14: ≤ 5 min for the gradient tune of the Panda
PANDA = [
    "--robot", "panda", "--threshold", "14", "--stiffness", "1200",
    "--tune", "k,ks,rho_inf,kv", "--region", "hand", "--speed", "0.3",
    "--maximize", "speed",
]  # fmt: skip


def _run(args, env):
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "ppcr_jax.cli", *args], capture_output=True, text=True, env=env
    )
    return r, time.perf_counter() - t0


def main(out=None) -> int:
    out = out or tempfile.mkdtemp(prefix="ppcr-safety-")
    env = dict(os.environ, PPCR_JAX_CACHE=tempfile.mkdtemp(prefix="ppcr-cache-"))
    gains = os.path.join(out, "gains.json")
    r, wall = _run(["tune", *PANDA, "--report", out, "--save", gains, "--json", "--quiet"], env)
    if r.returncode not in (0, 1):
        sys.stderr.write(r.stderr)
        return 2
    res = json.loads(r.stdout)
    s = res["safety"]
    print(
        f"ppcr tune {' '.join(PANDA)}: {wall:.1f} s wall (budget {BUDGET_S:g} s), "
        f"{res['rollouts']} threshold/stiffness rollouts, feasible {res['feasible']}"
    )
    print("gains: " + ", ".join(f"{k} = {v:.5g}" for k, v in res["gains"].items()))
    print(
        f"tuner: threshold {res['achieved']['threshold_N']:.2f} N, K "
        f"{res['achieved']['K_reaction_N_per_m']:.1f} N/m"
    )
    c = s["collision"]
    print(
        f"hand at {s['speed_m_per_s']:g} m/s ({s['contact']}): peak transient "
        f"{c['peak_transient_N']:.1f} N (F_T {s['F_T_N']:g}), quasi-static "
        f"{c['quasi_static_N']:.1f} N (F_qs {s['F_qs_N']:g}); v_max {s['v_max_m_per_s']:.3g} m/s"
    )
    for row in res["speed_table"]:
        print(
            f"  {row['region']:>10}: rigid {row['v_rigid_m_per_s']:.3g}, stiff impedance "
            f"{row['v_impedance_m_per_s']:.3g}, tuned {row['v_tuned_m_per_s']:.3g} m/s"
        )
    r2, wall2 = _run(["stiffness", "--gains", gains, "--json"], env)
    if r2.returncode != 0:
        sys.stderr.write(r2.stderr)
        return 2
    sim = json.loads(r2.stdout)
    K40 = next(x["K_N_per_m"] for x in sim["rows"] if x["F_N"] == 40.0)
    print(
        f"ppcr stiffness --gains: {wall2:.1f} s; threshold {sim['threshold_N']:.2f} N, "
        f"K(40 N) {K40:.1f} N/m"
    )
    print(f"ratio wall/budget: {wall / BUDGET_S:.2f}; report in {out}")
    return 0 if wall <= BUDGET_S else 1


if __name__ == "__main__":
    raise SystemExit(main(*sys.argv[1:2]))
