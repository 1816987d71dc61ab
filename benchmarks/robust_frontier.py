"""What can be promised at all: the (threshold, K(40 N)) pairs that robust tuning reaches at
the 95 % quantile on a Panda with an unknown 0–3 kg part (issue 19).

For each stiffness target K in ``--stiffness`` and each threshold target F in
``--thresholds`` (increasing), ``tuning.robust.tune_robust`` tunes k, k_s, ρ∞, kv on
``--samples`` plants; a pair is reached when ≥ 95 % of them meet both targets (threshold
≥ F − 1 N, K within ±10 %). The frontier is, per K, the largest F reached; the first F
beyond it is reported with its binding constraint. Writes ``frontier.json``, ``frontier.md``
and ``frontier.png`` into ``--out``.

    python benchmarks/robust_frontier.py --out benchmarks/results/robust/frontier
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

from ppcr_jax import runtime

runtime.configure("float64")


from ppcr_jax.analysis import plotting  # noqa: E402
from ppcr_jax.core import plantspec  # noqa: E402
from ppcr_jax.tuning import make_problem, setup  # noqa: E402
from ppcr_jax.tuning.robust import tune_robust  # noqa: E402

SPEC = "payload=0:3,payload_com=0.1,seed=3"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results/robust/frontier")
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--scenario", default="pulse")
    ap.add_argument("--plant", default=SPEC)
    ap.add_argument("--stiffness", default="800,1600,3200")
    ap.add_argument("--thresholds", default="8,12,16,20,24")
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--quantile", type=float, default=0.95)
    a = ap.parse_args(argv)
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    spec = plantspec.parse(a.plant)
    Ks = [float(v) for v in a.stiffness.split(",")]
    Fs = [float(v) for v in a.thresholds.split(",")]
    rows = []
    m = None
    for K in Ks:
        for F in Fs:
            t0 = time.perf_counter()
            prob = make_problem(
                F,
                K,
                robot=a.robot,
                scenario=a.scenario,
                tune="k,ks,rho_inf,kv",
                max_delay=spec.max_delay,
            )
            m = m or setup(prob.robot, prob.dt)
            r = tune_robust(m, prob, spec, quantile=a.quantile, samples=a.samples, validate=0)
            frac = r.tuning.stats()["fraction_meeting_targets"]
            row = {
                "threshold_N": F,
                "stiffness_N_per_m": K,
                "fraction_meeting": frac,
                "reached": bool(frac >= a.quantile),
                "binding_constraint": r.binding_constraint,
                "gains": r.gains,
                "threshold_share_N": r.model_error["threshold_share_N"],
                "seconds": time.perf_counter() - t0,
            }
            rows.append(row)
            print(json.dumps({k: v for k, v in row.items() if k != "gains"}), flush=True)
            if not row["reached"]:
                break  # larger thresholds at this K are beyond the frontier too
    frontier = []
    for K in Ks:
        mine = [r for r in rows if r["stiffness_N_per_m"] == K]
        ok = [r["threshold_N"] for r in mine if r["reached"]]
        beyond = next((r for r in mine if not r["reached"]), None)
        frontier.append(
            {
                "stiffness_N_per_m": K,
                "max_threshold_N": max(ok) if ok else None,
                "first_beyond_N": None if beyond is None else beyond["threshold_N"],
                "binding_constraint": None if beyond is None else beyond["binding_constraint"],
            }
        )
    (out / "frontier.json").write_text(
        json.dumps({"spec": spec.to_dict(), "rows": rows, "frontier": frontier}, indent=1)
    )
    lines = [
        f"# Robust frontier: {a.robot}, {spec.describe()}, {100 * a.quantile:g} % of "
        f"{a.samples} plants",
        "",
        "| K(40 N) target [N/m] | largest threshold reached [N] | first beyond [N] | binding |",
        "|---|---|---|---|",
    ]
    for f in frontier:
        lines.append(
            f"| {f['stiffness_N_per_m']:g} | {f['max_threshold_N']} | {f['first_beyond_N']} | "
            f"{f['binding_constraint']} |"
        )
    (out / "frontier.md").write_text("\n".join(lines) + "\n")
    fig, ax = plotting.subplots(figsize=(6, 4))
    for r in rows:
        ax.scatter(
            r["stiffness_N_per_m"],
            r["threshold_N"],
            marker="o" if r["reached"] else "x",
            color="tab:green" if r["reached"] else "tab:red",
        )
    xs = [f["stiffness_N_per_m"] for f in frontier if f["max_threshold_N"] is not None]
    ys = [f["max_threshold_N"] for f in frontier if f["max_threshold_N"] is not None]
    ax.plot(xs, ys, "-", color="tab:green", label="frontier (95 % of plants meet both)")
    ax.set_xscale("log")
    ax.set_xlabel("K(40 N) target [N/m]")
    ax.set_ylabel("threshold target [N]")
    ax.set_title(f"{a.robot}: {spec.describe()}", fontsize=8)
    ax.legend(fontsize=8)
    plotting.save(fig, out / "frontier.png")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
