#!/usr/bin/env python
"""Wall time and peak memory of a 4,096-rollout × 3 s `ppcr sweep`, compile included.

Runs ``ppcr sweep`` in a fresh process (persistent compilation cache off, so compile time
counts) on 64 forces × 8 k × 8 k_s (the paper's arm3, pulse scenario, 3 s at 1 kHz:
12.3 M env-steps) and prints the wall seconds, the sweep's own env-steps/s, the child's
peak resident memory and the ratios against the project's targets (≤ 60 s; memory under the
``--max-memory`` budget).

Usage::

    python benchmarks/sweep_time.py [--precision float32] [--devices 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

TARGET_S = 60.0  # target: the 4,096-rollout × 3 s sweep, compile included
BUDGET = "4GiB"  # the sweep's default --max-memory
GRID = ["--force", "5:69:1", "--k", "0.2:0.36:0.02", "--ks", "2:10:1"]  # 64 × 8 × 8


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--precision", default="float32", choices=("float32", "float64"))
    p.add_argument("--devices", type=int, default=2, help="CPU devices to shard over")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    ppcr = os.path.join(os.path.dirname(sys.executable), "ppcr")
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "sweep.zarr")
        env = dict(os.environ, PPCR_JAX_CACHE=os.path.join(tmp, "cache"))
        cmd = [ppcr, "sweep", out, *GRID, "--precision", a.precision, "--json"]
        cmd += ["--no-progress", "--devices", str(a.devices), "--max-memory", BUDGET]
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        res = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if res.returncode != 0:
            sys.stderr.write(res.stderr)
            return res.returncode
        info = json.loads(res.stdout.strip().splitlines()[-1])
    peak_mib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    row = dict(
        rollouts=info["n_rollouts"],
        precision=a.precision,
        devices=a.devices,
        wall_s=wall,
        target_s=TARGET_S,
        wall_over_target=wall / TARGET_S,
        sweep_env_steps_per_s=info["env_steps_per_s"],
        peak_rss_MiB=peak_mib,
        budget=BUDGET,
        n_diverged=info["n_diverged"],
        load_avg_at_start=load0,
        cpu_count=os.cpu_count(),
    )
    if a.json:
        print(json.dumps(row))
    else:
        print(
            f"{row['rollouts']} rollouts x 3 s ({a.precision}, {a.devices} device(s)): "
            f"{wall:.1f} s wall incl. compile = {wall / TARGET_S:.2f} x the {TARGET_S:g} s "
            f"target; {info['env_steps_per_s']:,.0f} env-steps/s; peak RSS {peak_mib:,.0f} MiB "
            f"(budget {BUDGET}); load {load0:.1f} at start, {os.cpu_count()} CPUs"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
