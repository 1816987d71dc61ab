"""``ppcr tune``: gains for a target force threshold and reaction stiffness, for any
registered robot and any scenario with a force pulse (``ppcr_jax.tuning``); with ``--task
pose`` also the rotation group's torque threshold and rotational stiffness
(``ppcr_jax.tuning.pose``)."""

from __future__ import annotations

import argparse
import logging
import sys

from .common import (
    add_engine_arg,
    add_robot_args,
    add_strategy_args,
    add_task_args,
    check_engine,
    dumps,
    engine_ran,
    resolve_robot,
    strategy_from_args,
)
from .tune_files import _add_fields, _save
from .tune_pose import _check_task_args, _tune_pose, _with_posture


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
        "15; lwr4plus: pattern diag(25,50,25,25,2.5,0.25,0.025), paper kv = 1); with "
        "--strategy and --region also the strategy's t_p,t_s,d_r,t_r,t_n (chosen on a grid "
        "against the clamping's limits after the gains)",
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
    p.add_argument(
        "--axis",
        default=None,
        help="x, y or z: the pulse's (and the collision's) axis (default: the robot's "
        "stiffness axis, arm3 x, lwr4plus y)",
    )
    p.add_argument("--dt", type=float, default=1e-3, help="control period [s] (0.001)")
    p.add_argument(
        "--theorem1",
        default=DEFAULT_THEOREM1,
        help=f"Theorem-1 disturbance model: {', '.join(THEOREM1_MODELS)}",
    )
    p.add_argument("--max-iter", type=int, default=40, help="gradient iterations (40)")
    from ..core.iso15066 import REGIONS
    from ..scenarios.collision import CONTACTS, DEPTH_M

    s = p.add_argument_group(
        "safety (ISO/TS 15066 Annex A): the arm's path runs into a body region "
        f"(spring K, mass m_H; the path asks for {DEPTH_M:g} m of penetration)"
    )
    s.add_argument(
        "--region",
        default=None,
        help=f"body region: {', '.join(REGIONS)}; adds peak transient <= F_T and "
        "quasi-static <= F_qs to the targets (needs --speed or --maximize speed)",
    )
    s.add_argument(
        "--speed",
        type=float,
        default=None,
        metavar="M_PER_S",
        help="peak speed of the path into the body [m/s]",
    )
    s.add_argument(
        "--contact",
        default=None,
        help=f"{' or '.join(CONTACTS)}: body backed by a rigid surface (quasi-static, "
        "default) or pushed away (transient)",
    )
    s.add_argument(
        "--maximize",
        default=None,
        metavar="speed",
        help="'speed': the largest path speed whose collision stays inside the limits",
    )
    s.add_argument(
        "--report",
        metavar="DIR",
        default=None,
        help="write safety.md, safety.json and safety_force.png (speed table per region)",
    )
    s.add_argument(
        "--regions",
        default=None,
        metavar="R1,R2",
        help="regions of the report's speed table (default: --region, lower_arm, chest, back)",
    )
    s.add_argument(
        "--through",
        type=float,
        default=None,
        metavar="M",
        help="the clamping scenario: the path goes on this far past first contact [m] "
        "(default 0.2 with --strategy; needs --contact clamped)",
    )
    add_strategy_args(p)
    add_engine_arg(p)
    from .common import add_plant_arg

    rg = p.add_argument_group(
        "robust tuning: the targets must hold on sampled plants (plant != model), not on "
        "the nominal one"
    )
    add_plant_arg(rg)
    rg.add_argument(
        "--quantile",
        type=float,
        default=None,
        help="fraction of plants that must meet both targets (threshold >= target - 1 N, K "
        "within +-10 %%), in (0, 1] (default 0.95 with --plant)",
    )
    rg.add_argument("--worst", action="store_true", help="every tuning plant must meet them")
    rg.add_argument("--samples", type=int, default=32, help="tuning plants (32)")
    rg.add_argument(
        "--validate",
        type=int,
        default=256,
        metavar="M",
        help="fresh plants the tuner never saw, for the final check (256; 0: none)",
    )
    rg.add_argument("--seed", type=int, default=0, help="the tuning plants' seed (0)")
    rg.add_argument(
        "--search",
        type=int,
        default=0,
        metavar="L",
        help="when the rounds miss the quantile, also evaluate a grid of L levels per tuned "
        "gain over its feasible box on the tuning plants (L^p candidates x plants in one "
        "batch) for the pair and the closest feasible one (0: none)",
    )
    add_task_args(p)
    t = p.add_argument_group(
        "pose task targets (--task pose; the rotation flags above are the rotation gains the "
        "tuner starts from): a torque pulse about the hand's axes, the scenario's timing"
    )
    t.add_argument(
        "--torque-threshold",
        type=float,
        default=None,
        metavar="N_M",
        help="target torque threshold [N*m]: the largest torque pulse about any hand axis "
        "that keeps every rotation axis inside its funnel",
    )
    t.add_argument(
        "--rot-stiffness",
        type=float,
        default=None,
        metavar="N_M_PER_RAD",
        help="target reaction-mode rotational stiffness K_rot = tau_ref / max|theta| "
        "[N*m/rad] at --ref-torque (the softest hand axis)",
    )
    t.add_argument(
        "--ref-torque",
        type=float,
        default=None,
        metavar="N_M",
        help="reference torque of K_rot [N*m] (default 2 x --torque-threshold)",
    )
    t.add_argument("--rounds", type=int, default=2, help="position/rotation alternations (2)")
    p.add_argument(
        "--save",
        metavar="FILE",
        default=None,
        help="write the tuned gains, robot, dt, scenario, targets, achieved values and every "
        "constraint's margin as JSON (ppcr stiffness --gains FILE re-simulates them)",
    )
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
    task = _check_task_args(args)
    safety = _check_safety_args(args)
    spec = _check_robust_args(args)
    if task == "pose" and (safety or spec is not None):
        raise ValueError(
            f"--{'region' if safety else 'plant'} goes without --task pose "
            "(the pose task's safety and robust tuning are not built)"
        )
    if spec is not None and safety:
        raise ValueError("--plant goes without --region (robust collision tuning is not built)")
    if args.save is not None:
        _writable_file(args.save, "--save")
    if not args.quiet and not any(isinstance(h, _StderrHandler) for h in log.handlers):
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("ppcr tune: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        log.propagate = False  # mjx's logging.info gives the root logger a handler too
    if task == "pose":
        return _tune_pose(args)
    problem = make_problem(
        args.threshold,
        args.stiffness,
        tune=args.tune,
        f_ref=args.f_ref,
        scenario=args.scenario,
        robot=resolve_robot(args, args.dt),
        dt=args.dt,
        theorem1=args.theorem1,
        axis=args.axis,
        max_delay=0 if spec is None else spec.max_delay,
        engine=check_engine(args.engine),
    )
    m = setup(problem.robot, problem.dt)
    if args.optimizer not in OPTIMIZERS:
        raise ValueError(
            f"--optimizer must be one of {', '.join(OPTIMIZERS)}, got {args.optimizer!r}"
        )
    kw = {"max_iter": args.max_iter, "optimizer": args.optimizer} if args.method == "grad" else {}
    if safety:
        return _tune_safe(args, problem, m, kw)
    if spec is not None:
        return _tune_robust(args, problem, m, spec, kw)
    if args.posture is not None:
        problem = _with_posture(problem, args.posture)
    res = tune(m, problem, args.method, **kw)
    if args.save:
        _save(args, problem, res.to_dict())
        _add_fields(args.save, {"task": "position", "posture_k_n": args.posture})
    if args.json:
        print(dumps({**res.to_dict(), "engine": engine_ran(m, args.engine)}))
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


def _check_safety_args(args) -> bool:
    """Validate the safety flags before any work; True when a region is given."""
    from ..core import iso15066
    from ..scenarios import collision
    from ..tuning.clamping import parse_tune

    flags = ("speed", "maximize", "report", "regions", "contact", "through", "strategy")
    given = [f for f in flags if getattr(args, f) is not None]
    gains, leaves = parse_tune(args.tune) if args.tune else ([], [])
    args.strategy_name, args.strategy_leaves = strategy_from_args(args)
    if leaves:
        if args.strategy_name == "none":
            raise ValueError(f"--tune {','.join(leaves)} needs --strategy stop|retract")
        if args.strategy_name == "stop" and {"d_r", "t_r"} & set(leaves):
            raise ValueError("--tune d_r,t_r goes with --strategy retract")
        args.tune = ",".join(gains) if gains else None
    args.tune_leaves = leaves
    if args.region is None:
        if given:
            raise ValueError(f"--{given[0]} goes with --region")
        if leaves:
            raise ValueError(f"--tune {','.join(leaves)} goes with --region (the clamping)")
        return False
    if (args.strategy_name != "none" or args.through is not None) and (
        args.contact not in (None, "clamped")
    ):
        raise ValueError("--strategy/--through go with --contact clamped (the clamping scenario)")
    iso15066.region(args.region)
    args.contact = collision.check_contact(args.contact or collision.DEFAULT_CONTACT)
    if args.maximize is not None and args.maximize != "speed":
        raise ValueError(f"--maximize must be 'speed', got {args.maximize!r}")
    if args.speed is not None:
        collision.check_speed(args.speed)
    if args.speed is None and args.maximize is None:
        raise ValueError("--region needs --speed V or --maximize speed")
    if args.regions is not None:
        if args.report is None:
            raise ValueError("--regions goes with --report DIR (the report's speed table)")
        names = [r.strip() for r in args.regions.split(",") if r.strip()]
        if not names:
            raise ValueError("--regions must name at least one region")
        for r in names:
            if r not in iso15066.REGIONS:
                raise ValueError(
                    f"--regions: {r!r} is not a region; choose from {', '.join(iso15066.REGIONS)}"
                )
        args.regions = names
    if args.report is not None:
        _writable_dir(args.report, "--report")
    return True


def _writable_dir(path, flag) -> None:
    """Create ``path`` (a folder) now, so a bad path fails before any tuning."""
    import os

    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{flag}: cannot create the folder {path}: {exc.strerror}") from None
    if not os.access(path, os.W_OK):
        raise ValueError(f"{flag}: the folder {path} is not writable")


def _writable_file(path, flag) -> None:
    """Fail before any tuning if ``path`` cannot be written (its folder must exist)."""
    import os

    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(f"{flag}: the folder {folder} does not exist")
    if os.path.isdir(path) or not os.access(folder, os.W_OK):
        raise ValueError(f"{flag}: cannot write {path}")


def _tune_safe(args, problem, m, kw) -> int:
    from ..tuning.safety import REPORT_REGIONS, tune_safe
    from ..tuning.safety_report import safety_report

    sres = tune_safe(
        m,
        problem,
        args.region,
        speed=args.speed,
        contact=args.contact,
        maximize=args.maximize == "speed",
        method=args.method,
        strategy=args.strategy_name,
        strategy_params=args.strategy_leaves,
        through=args.through,
        tune_leaves=args.tune_leaves,
        **kw,
    )
    out = sres.to_dict()
    if args.report:
        regions = args.regions or [args.region] + [r for r in REPORT_REGIONS[1:]]
        out = safety_report(args.report, sres, problem, m, regions)
    out["engine"] = engine_ran(m, args.engine)
    if args.save:
        _save(args, problem, out)
    if args.json:
        print(dumps(out))
        return 0 if sres.feasible else 1
    res, s = sres.result, out["safety"]
    g = res.gains
    print(
        f"{problem.robot.name} / {problem.scenario} + {s['contact']} {s['region_name'].lower()}: "
        f"{'FEASIBLE' if sres.feasible else 'INFEASIBLE'}"
    )
    print("gains: " + ", ".join(f"{k} = {v:.6g}" for k, v in g.items()))
    a, t = res.achieved, out["targets"]
    print(
        f"threshold {a['threshold_N']:.3f} N (target {t['threshold_N']:g}); K at "
        f"{t['f_ref_N']:g} N {a['K_reaction_N_per_m']:.1f} N/m (target "
        f"{t['K_reaction_N_per_m']:g})"
    )
    F_T = "not permissible" if s["F_T_N"] is None else f"{s['F_T_N']:g} N"
    lim = f"F_T = {F_T}, F_qs = {s['F_qs_N']:g} N"
    c = s["collision"]
    if c is not None:
        print(
            f"collision at {c['speed']:.4g} m/s: peak transient "
            f"{c['peak_transient_N']:.1f} N, quasi-static {c['quasi_static_N']:.1f} N ({lim})"
        )
    if s["v_max_m_per_s"] is not None:
        print(f"largest speed inside the limits: {s['v_max_m_per_s']:.3g} m/s ({lim})")
    if s.get("strategy"):
        st = s["strategy"]
        print(
            f"post-impact strategy {st['name']}: "
            + ", ".join(f"{k} = {st[k]:g}" for k in ("t_p", "t_s", "d_r", "t_r", "t_n"))
            + f" (clamping: the path goes on {s['through_m']:g} m past first contact)"
        )
    for r in out.get("speed_table", []):
        print(
            f"  {r['region']:>10}: rigid formula {r['v_rigid_m_per_s']:.3g} m/s, stiff "
            f"impedance {r['v_impedance_m_per_s']:.3g} m/s, tuned {r['v_tuned_m_per_s']:.3g} m/s"
            + (
                f"; clamping: tuned {r['v_clamping_tuned_m_per_s']:.3g} m/s, tuned + strategy "
                f"{r['v_clamping_strategy_m_per_s']:.3g} m/s"
                if "v_clamping_strategy_m_per_s" in r
                else ""
            )
        )
    for c in out["binding_constraints"]:
        print(f"binding: {c['name']}: {c['message']}")
    if args.report:
        print(f"wrote {args.report}/safety.md, safety.json, safety_force.png")
    return 0 if sres.feasible else 1


def _check_robust_args(args):
    """Validate the robust-tuning flags; the ``PlantSpec`` (None without --plant)."""
    from .common import load_plant_spec

    given = [f for f in ("quantile",) if getattr(args, f) is not None]
    if args.search:
        given.append("search")
    if args.worst:
        given.append("worst")
    if args.plant is None:
        if given:
            raise ValueError(f"--{given[0]} goes with --plant")
        return None
    if args.worst and args.quantile is not None:
        raise ValueError("give --quantile or --worst, not both")
    if args.quantile is not None and not 0.0 < args.quantile <= 1.0:
        raise ValueError(f"--quantile must be in (0, 1], got {args.quantile}")
    if args.samples < 1:
        raise ValueError(f"--samples must be >= 1, got {args.samples}")
    if args.validate < 0:
        raise ValueError(f"--validate must be >= 0, got {args.validate}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    if args.search and args.search < 2:
        raise ValueError(f"--search must be >= 2 levels per gain (0: none), got {args.search}")
    if not args.worst and args.quantile is None:
        args.quantile = 0.95
    return load_plant_spec(args.plant)


def _tune_robust(args, problem, m, spec, kw) -> int:
    from ..tuning.robust import tune_robust

    def say(msg):
        if not args.quiet:
            sys.stderr.write(f"ppcr tune: {msg}\n")

    rres = tune_robust(
        m,
        problem,
        spec,
        quantile=None if args.worst else args.quantile,
        samples=args.samples,
        validate=args.validate,
        seed=args.seed,
        method=args.method,
        progress=say,
        search=args.search,
        **kw,
    )
    out = rres.to_dict()
    out["plant_spec"] = spec.to_dict()
    out["plant_spec_text"] = spec.describe()
    out["engine"] = engine_ran(m, args.engine)
    if args.save:
        nominal = rres.nominal.to_dict()
        # the targets are the robust ones (the nominal tune aimed at the moved goals):
        # the requested pair, or the closest feasible one whose gains these are
        t = rres.targets
        nominal["targets"] = {
            "threshold_N": t["threshold_N"],
            "K_reaction_N_per_m": t["stiffness_N_per_m"],
            "f_ref_N": t["f_ref_N"],
        }
        nominal["robust"] = {k: v for k, v in out.items() if k != "nominal"}
        _save(args, rres.problem, nominal)  # the shaped problem: its pattern is kv's
    if args.json:
        print(dumps(out))
        return 0 if rres.feasible else 1
    q = "every plant" if rres.quantile is None else f"{100 * rres.quantile:g} % of plants"
    print(
        f"{problem.robot.name} / {problem.scenario}, robust ({q} of {spec.describe()}): "
        f"{'FEASIBLE' if rres.feasible else 'INFEASIBLE'}"
    )
    print("gains: " + ", ".join(f"{k} = {v:.6g}" for k, v in rres.gains.items()))
    me = out["model_error"]
    print(
        f"model error: Delta_model = {me['delta_model_m_per_s']:.4f} m/s along the path, "
        f"{me['threshold_share_N']:.2f} N of the threshold (Theorem 1, static, worst sign); "
        f"sampled-loop limits for a delay of {rres.max_delay} periods (inner loop <= "
        f"{rres.inner_loop_limit:.3g})"
    )
    for r in out["rounds"]:
        print(
            f"  round {r['round']}: nominal goals {r['nominal_goal_threshold_N']:.2f} N / "
            f"{r['nominal_goal_stiffness_N_per_m']:.0f} N/m -> plants' threshold "
            f"{r['quantile_threshold_N']:.2f} N, median K {r['median_K_N_per_m']:.0f} N/m, "
            f"{100 * r['fraction_meeting']:.1f} % meet"
        )
    for name in ("tuning_plants", "validation_plants"):
        st = out[name]
        if st is None:
            continue
        thr, K = st["threshold_N"], st["K_ref_N_per_m"]
        print(
            f"{name.replace('_', ' ')} ({st['n_plants']}): threshold worst {thr['worst']:.2f} "
            f"N, 5 % {thr['q05']:.2f} N; K 5-95 % {K['q05']:.0f}-{K['q95']:.0f} N/m; "
            f"{100 * st['fraction_meeting_targets']:.1f} % meet the targets"
        )
    if rres.binding_constraint:
        print(f"binding: {rres.binding_constraint}")
    c = rres.closest
    if c is not None:
        v = c.get("fraction_validation")
        print(
            f"closest feasible pair: {c['threshold_N']:.2f} N, {c['stiffness_N_per_m']:.0f} N/m "
            f"(relative distance {c['distance_rel']:.3f}; {c['source']}'s gains; "
            f"{100 * c['fraction_tuning']:.1f} % of the tuning plants"
            + ("" if v is None else f", {100 * v:.1f} % of the fresh plants")
            + "): the gains above are for it"
        )
    elif not rres.feasible:
        where = "the rounds' and the search's" if rres.search else "the rounds'"
        print(f"closest feasible pair: none of {where} gains reaches any pair")
    if rres.search:
        sr = rres.search
        print(
            f"search: {sr['candidates']} candidates ({sr['levels']} levels per gain); the best "
            f"meets the pair on {100 * sr['best_fraction_meeting']:.1f} % of the tuning plants; "
            f"the narrowest K({problem.f_ref_N:g} N) window holding the quantile's plants "
            f"spans x{sr['narrowest_K_band_min']:.3f} over every candidate and round "
            f"(x{sr['narrowest_K_band_min_any_threshold']:.3f} counting plants without a "
            "nominal mode; a +-10 % band: x1.222)"
        )
    print(f"gains from: {rres.source}")
    print(f"{rres.seconds:.1f} s")
    return 0 if rres.feasible else 1
