"""``ppcr tune``: gains for a target force threshold and reaction stiffness, for any
registered robot and any scenario with a force pulse (``ppcr_jax.tuning``)."""

from __future__ import annotations

import argparse
import logging
import sys

from .common import add_robot_args, dumps, resolve_robot


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``ppcr tune`` on an argparse sub-parsers object (func = ``cmd_tune``).
    Imports the library (JAX included) but starts no JAX backend."""
    from .. import scenarios
    from ..tuning.grad import OPTIMIZERS
    from ..tuning.problem import DEFAULT_TUNE, F_REF_DEFAULT, GAINS
    from ..tuning.theorem1 import DEFAULT_THEOREM1, THEOREM1_MODELS

    p = subparsers.add_parser(
        "tune",
        help="gains for a target force threshold and reaction stiffness",
        description="Tune the PMPCR gains so that the nominal-mode force threshold and the "
        "reaction-mode stiffness at F_ref hit the targets (Theorem 1 and the "
        "discretisation limits hold by construction). Exit status: 0 feasible, 1 "
        "infeasible (closest point and binding constraints printed), 2 bad input.",
    )
    p.add_argument(
        "--threshold",
        type=float,
        required=True,
        metavar="N",
        help="target nominal-mode force threshold [N]",
    )
    p.add_argument(
        "--stiffness",
        type=float,
        required=True,
        metavar="N_PER_M",
        help="target reaction stiffness at F_ref [N/m]",
    )
    p.add_argument(
        "--tune",
        default=",".join(DEFAULT_TUNE),
        help=f"gains to tune, from {','.join(GAINS)} (default {','.join(DEFAULT_TUNE)}); kv is "
        "a scale on the robot's K_v pattern, K_v = kv * pattern (arm3: pattern I, paper kv = "
        "15; lwr4plus: pattern diag(25,50,25,25,2.5,0.25,0.025), paper kv = 1)",
    )
    p.add_argument(
        "--method",
        default="grad",
        help="grad (optax, implicit-function gradient of the threshold) or grid",
    )
    p.add_argument(
        "--optimizer",
        default="gauss_newton",
        help=f"grad's optax chain: {', '.join(OPTIMIZERS)} (see default_optimizer)",
    )
    p.add_argument(
        "--f-ref",
        type=float,
        default=F_REF_DEFAULT,
        metavar="N",
        help="reference impact of the stiffness [N] (40)",
    )
    add_robot_args(p)
    force = [n for n in scenarios.names() if scenarios.get(n).force]
    p.add_argument(
        "--scenario",
        default="pulse",
        help=f"a scenario with a force pulse: {', '.join(force)} (pulse on arm3: the paper's "
        "x-pulse at 0.95-1.05 s); its timing, axis, feed-forward and mode reading are used",
    )
    p.add_argument("--dt", type=float, default=1e-3, help="control period [s] (0.001)")
    p.add_argument(
        "--theorem1",
        default=DEFAULT_THEOREM1,
        help=f"Theorem-1 disturbance model: {', '.join(THEOREM1_MODELS)}",
    )
    p.add_argument("--max-iter", type=int, default=40, help="gradient iterations (40)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no per-iteration log on stderr")
    p.set_defaults(func=cmd_tune)
    return p


class _StderrHandler(logging.StreamHandler):
    """Writes to the current ``sys.stderr`` (looked up at each record)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass


def cmd_tune(args) -> int:
    """``ppcr tune``: validate, tune, print. Exit status 0 when feasible, 1 when reported
    infeasible (result still printed), 2 on bad input (ValueError, via the CLI)."""
    from .. import runtime

    runtime.configure("float64")
    from ..tuning import METHODS, OPTIMIZERS, make_problem, setup, tune
    from ..tuning.result import log

    if args.method not in METHODS:
        raise ValueError(f"--method must be one of {', '.join(METHODS)}, got {args.method!r}")
    if args.max_iter < 0:
        raise ValueError(f"--max-iter must be >= 0, got {args.max_iter}")
    if not args.quiet and not any(isinstance(h, _StderrHandler) for h in log.handlers):
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("ppcr tune: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        log.propagate = False  # mjx's logging.info gives the root logger a handler too
    problem = make_problem(
        args.threshold,
        args.stiffness,
        tune=args.tune,
        f_ref=args.f_ref,
        scenario=args.scenario,
        robot=resolve_robot(args, args.dt),
        dt=args.dt,
        theorem1=args.theorem1,
    )
    m = setup(problem.robot, problem.dt)
    if args.optimizer not in OPTIMIZERS:
        raise ValueError(
            f"--optimizer must be one of {', '.join(OPTIMIZERS)}, got {args.optimizer!r}"
        )
    kw = {"max_iter": args.max_iter, "optimizer": args.optimizer} if args.method == "grad" else {}
    res = tune(m, problem, args.method, **kw)
    if args.json:
        print(dumps(res.to_dict()))
        return 0 if res.feasible else 1
    g = res.gains
    print(
        f"{problem.robot.name} / {problem.scenario}: method {res.method}, tuned "
        f"{','.join(res.tune)}: "
        f"{'FEASIBLE' if res.feasible else 'INFEASIBLE'}"
    )
    print("gains: " + ", ".join(f"{k} = {v:.6g}" for k, v in g.items()))
    a, t = res.achieved, res.targets
    print(
        f"threshold {a['threshold_N']:.3f} N (target {t['threshold_N']:g}); "
        f"K at {t['f_ref_N']:g} N {a['K_reaction_N_per_m']:.1f} N/m "
        f"(target {t['K_reaction_N_per_m']:g}); Theorem 1 predicts "
        f"{res.theorem1_predicted_threshold_N:.3f} N"
    )
    for c in res.binding_constraints:
        print(f"binding: {c['name']}: {c['message']}")
    print(f"{res.iterations} iterations, {res.rollouts} rollouts, {res.seconds:.1f} s")
    return 0 if res.feasible else 1
