#!/usr/bin/env python
"""Tune PMPCR gains for the cases of a JSON config, using the public ``ppcr_jax.tuning`` API.

    python tuning/tune.py tuning/configs/paper_targets.json               # every case, grad
    python tuning/tune.py CONFIG --case kv_fixed --method grid --verify
    python tuning/tune.py CONFIG --method both --verify --out results.json

A config has ``defaults`` (f_ref, scenario, robot, dt, theorem1 — any ``make_problem``
keyword; robot a registered name, scenario one with a force pulse) and ``cases``, each
with name, threshold [N], stiffness [N/m], tune (list of gains) and optionally
method ("grad" or "grid": overrides ``--method`` for that case), expect_feasible (a
bool, or {theorem1 model: bool}) and per-case overrides of the defaults. A case with
``plant`` (a plant spec, ``ppcr_jax.core.plantspec``) is tuned robustly
(``tuning.robust.tune_robust``: ``quantile``, ``samples``, ``validate`` keys; its
validation on fresh plants replaces ``--verify``).
``--theorem1`` overrides the config's Theorem-1 model.

``--verify`` re-simulates the returned gains with a fresh ``analysis.stiffness_curve``
sweep (the scenario's horizon and the robot's stiffness-test forces plus F_ref — on arm3
3 s, 5:61:1 N —, threshold to 0.1 N) — not the tuner's own numbers — and checks threshold
±1 N and stiffness ±5 %. Per-iteration progress goes to
stderr; the summary to stdout; ``--out`` writes every result as one JSON file.
Exit status: 0 if every case met its expectation, 1 otherwise, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import logging
import pathlib
import sys
import time

from ppcr_jax import runtime

runtime.configure("float64")  # x64, the compilation cache, XLA's CPU flag

from ppcr_jax import tuning  # noqa: E402
from ppcr_jax.core import plantspec  # noqa: E402
from ppcr_jax.tuning.result import ACCEPT_STIFFNESS_REL, ACCEPT_THRESHOLD_N  # noqa: E402
from ppcr_jax.tuning.robust import tune_robust  # noqa: E402

KEYS = ("f_ref", "scenario", "robot", "dt", "theorem1", "duration", "axis")


def load_config(path) -> dict:
    path = pathlib.Path(path)
    if not path.is_file():
        raise ValueError(f"config {path} not found")
    try:
        cfg = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"config {path} is not valid JSON: {exc}") from None
    if not isinstance(cfg.get("cases"), list) or not cfg["cases"]:
        raise ValueError(f"config {path} needs a non-empty list 'cases'")
    for c in cfg["cases"]:
        for key in ("name", "threshold", "stiffness"):
            if key not in c:
                raise ValueError(f"config {path}: a case lacks {key!r}: {c}")
    return cfg


def run_case(
    case: dict, defaults: dict, methods, verify: bool, max_iter: int, theorem1=None
) -> list[dict]:
    kw = {k: v for k, v in {**defaults, **case}.items() if k in KEYS}
    if theorem1 is not None:
        kw["theorem1"] = theorem1
    spec = plantspec.parse(case["plant"]) if "plant" in case else None
    if spec is not None:
        kw["max_delay"] = spec.max_delay
    problem = tuning.make_problem(
        case["threshold"], case["stiffness"], tune=case.get("tune", tuning.DEFAULT_TUNE), **kw
    )
    m = tuning.setup(problem.robot, problem.dt)
    out = []
    if "method" in case:  # a case that only one tuner solves names it
        methods = (case["method"],)
    for method in methods:
        extra = {"max_iter": max_iter} if method == "grad" else {}
        if spec is not None:  # robust: the targets hold on a quantile of sampled plants
            rres = tune_robust(
                m,
                problem,
                spec,
                quantile=case.get("quantile", 0.95),
                samples=case.get("samples", 32),
                validate=case.get("validate", 256),
                method=method,
                progress=lambda msg: print(f"  {msg}", file=sys.stderr, flush=True),
                **extra,
            )
            res = rres.nominal.to_dict(history=True)
            res["feasible"] = rres.feasible
            res["robust"] = {k: v for k, v in rres.to_dict().items() if k != "nominal"}
            verify_this = False  # the validation on fresh plants is the independent check
        else:
            res = tuning.tune(m, problem, method, **extra).to_dict(history=True)
            verify_this = verify
        rec = {
            "case": case["name"],
            "robot": problem.robot.name,
            "scenario": problem.scenario,
            "theorem1": problem.theorem1,
            **res,
        }
        if verify_this and res["feasible"]:
            t0 = time.perf_counter()
            thr, K, _ = tuning.resimulate(
                res["gains"],
                f_ref=problem.f_ref_N,
                robot=problem.robot,
                scenario=problem.scenario,
                dt=problem.dt,
                axis=problem.axis,
            )
            rec["resimulated"] = {
                "threshold_N": thr,
                "K_reaction_N_per_m": K,
                "threshold_error_N": thr - problem.threshold_N,
                "stiffness_error_rel": K / problem.stiffness_N_per_m - 1.0,
                "within_acceptance": bool(
                    abs(thr - problem.threshold_N) <= ACCEPT_THRESHOLD_N
                    and abs(K / problem.stiffness_N_per_m - 1.0) <= ACCEPT_STIFFNESS_REL
                ),
                "seconds": time.perf_counter() - t0,
            }
        expect = case.get("expect_feasible")
        if isinstance(expect, dict):
            expect = expect.get(problem.theorem1)
        ok = expect is None or res["feasible"] == expect
        if verify_this and res["feasible"]:
            ok = ok and rec["resimulated"]["within_acceptance"]
        rec["as_expected"] = bool(ok)
        out.append(rec)
        print(summary(rec), flush=True)
    return out


def summary(rec: dict) -> str:
    g, a, t = rec["gains"], rec["achieved"], rec["targets"]
    lines = [
        f"[{rec['case']} / {rec['robot']} / {rec['scenario']} / {rec['method']} / "
        f"theorem1={rec['theorem1']}] "
        f"{'feasible' if rec['feasible'] else 'INFEASIBLE'}"
        f" ({rec['iterations']} iterations, {rec['rollouts']} rollouts, {rec['seconds']:.1f} s)",
        "  gains: " + ", ".join(f"{k} = {v:.5g}" for k, v in g.items()),
        f"  tuner:  threshold {a['threshold_N']:.3f} N (target {t['threshold_N']:g}), "
        f"K {a['K_reaction_N_per_m']:.1f} N/m (target {t['K_reaction_N_per_m']:g}); "
        f"Theorem 1 predicts {rec['theorem1_predicted_threshold_N']:.3f} N",
    ]
    if "resimulated" in rec:
        r = rec["resimulated"]
        lines.append(
            f"  re-sim: threshold {r['threshold_N']:.2f} N ({r['threshold_error_N']:+.2f}), "
            f"K {r['K_reaction_N_per_m']:.1f} N/m ({100 * r['stiffness_error_rel']:+.2f} %) "
            f"-> {'PASS' if r['within_acceptance'] else 'FAIL'}"
        )
    for c in rec["binding_constraints"]:
        lines.append(f"  binding: {c['name']}: {c['message']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config", help="JSON config (see tuning/configs/paper_targets.json)")
    p.add_argument("--case", action="append", help="run only this case (repeatable)")
    p.add_argument("--method", default="grad", choices=("grad", "grid", "both"))
    p.add_argument("--max-iter", type=int, default=40)
    p.add_argument("--theorem1", choices=tuning.THEOREM1_MODELS, help="override the config")
    p.add_argument(
        "--verify", action="store_true", help="fresh re-simulation (analysis.stiffness_curve)"
    )
    p.add_argument("--out", help="write all results to this JSON file")
    p.add_argument("--quiet", action="store_true", help="no per-iteration log")
    args = p.parse_args(argv)
    if not args.quiet:
        logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(message)s")
        logging.getLogger("jax").setLevel(logging.WARNING)
    try:
        cfg = load_config(args.config)
        cases = cfg["cases"]
        if args.case:
            unknown = set(args.case) - {c["name"] for c in cases}
            if unknown:
                raise ValueError(f"--case: no case named {sorted(unknown)} in {args.config}")
            cases = [c for c in cases if c["name"] in args.case]
        methods = ("grad", "grid") if args.method == "both" else (args.method,)
        results = []
        for case in cases:
            results += run_case(
                case, cfg.get("defaults", {}), methods, args.verify, args.max_iter, args.theorem1
            )
    except ValueError as exc:
        sys.stderr.write(f"tune.py: error: {exc}\n")
        return 2
    if args.out:
        pathlib.Path(args.out).write_text(json.dumps(results, indent=1))
        print(f"wrote {args.out}")
    return 0 if all(r["as_expected"] for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
