"""``ppcr robustness``: the stiffness test of given gains over N sampled plants (payload,
link inertials, friction, torque limits, delay, encoder noise), with the distribution of
the threshold and K(F_ref) and the plants that miss the targets."""

from __future__ import annotations

import sys

from .common import (
    add_engine_arg,
    add_gain_args,
    add_plant_arg,
    add_robot_args,
    add_task_args,
    apply_gains,
    apply_task,
    dumps,
    engine_name,
    engine_ran,
    load_plant_spec,
    plant_defaults,
    resolve_robot,
    task_dict,
    task_from_args,
    warn_loop_limits,
)


def add_parser(sub) -> None:
    s = sub.add_parser(
        "robustness",
        help="the stiffness test of given gains over sampled plants (plant != model)",
        description="Run the robot's stiffness test on N plants drawn from --plant (the "
        "controller keeps its nominal model) and report the threshold, K(F_ref), tracking "
        "error and torque saturation: worst case, quantiles, the fraction meeting the "
        "targets and the plants that miss them (robustness.md/.json and figures with --out).",
    )
    add_robot_args(s)
    add_gain_args(s, "the robot's own, or --gains'")
    s.add_argument("--gains", metavar="FILE", default=None, help="a gains file of ppcr tune --save")
    add_plant_arg(s, required=True)
    s.add_argument("--samples", type=int, default=64, help="plants to sample (64)")
    s.add_argument("--seed", type=int, default=0, help="sampling seed (0); another = fresh plants")
    s.add_argument("--scenario", default=None, help="a scenario with a force pulse (push)")
    s.add_argument("--forces", default=None, help="start:stop:step [N] (the robot's default)")
    s.add_argument("--axis", default=None, help="x, y or z (the robot's default)")
    s.add_argument("--f-ref", type=float, default=40.0, metavar="N", help="where K is read (40)")
    s.add_argument("--dt", type=float, default=None, help="control period [s] (0.001)")
    s.add_argument(
        "--target-threshold",
        type=float,
        default=None,
        metavar="N",
        help="threshold target [N] (default: the gains file's target)",
    )
    s.add_argument(
        "--target-stiffness",
        type=float,
        default=None,
        metavar="N_PER_M",
        help="K(F_ref) target [N/m] (default: the gains file's target)",
    )
    c = s.add_argument_group(
        "ISO/TS 15066 collision over the plants (as ppcr tune --region; default: the gains "
        "file's region, contact and speed)"
    )
    c.add_argument("--region", default=None, help="a body region key (e.g. hand, chest)")
    c.add_argument("--contact", default=None, help="free or clamped (the gains file's, or free)")
    c.add_argument("--speed", type=float, default=None, metavar="M_PER_S", help="path speed [m/s]")
    s.add_argument("--out", metavar="DIR", default=None, help="write robustness.md/.json + PNGs")
    s.add_argument("--json", action="store_true", help="print one JSON object (NaN as null)")
    add_engine_arg(s)
    add_task_args(s)
    s.set_defaults(func=cmd_robustness)


def cmd_robustness(args) -> int:
    from .. import runtime

    runtime.configure("float64")
    from .. import analysis
    from ..analysis.robustness import Targets, robustness
    from ..core import checks
    from .stiffness import _apply_gains_file

    if not 1 <= args.samples <= 100_000:
        raise ValueError(f"--samples must be in 1..100000, got {args.samples}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    task_from_args(args)  # the task flags, before anything is built
    targets_file = safety_file = {}
    if args.gains is not None:
        _apply_gains_file(args)
        from ..tuning.safety import load_gains

        saved = load_gains(args.gains)
        targets_file = saved.get("targets") or {}
        safety_file = saved.get("safety") or {}
    spec = load_plant_spec(args.plant)
    dt = 1e-3 if args.dt is None else args.dt
    if dt <= 0:
        raise ValueError(f"--dt must be > 0 s, got {dt}")
    su = analysis.setup(resolve_robot(args, dt), args.scenario or "push", dt=dt)
    rb = su.robot
    params = apply_gains(su.params, args, rb)
    params, task = apply_task(params, args, rb, dt)
    analysis.check_gains(rb, params, dt)
    forces = checks.parse_range(args.forces, "--forces") if args.forces else None
    thr = args.target_threshold
    K = args.target_stiffness
    thr = targets_file.get("threshold_N") if thr is None else thr
    K = targets_file.get("K_reaction_N_per_m") if K is None else K
    targets = Targets(thr, K) if (thr is not None or K is not None) else None
    region, contact, speed = _collision_args(args, safety_file)
    if region is not None and task != "position":
        raise ValueError(
            "--region (the collision over the plants) goes with --task position "
            "(analysis.collision_robustness runs the position task)"
        )
    plants = spec.sample(args.samples, nv=int(su.m.nv), seed=args.seed, defaults=plant_defaults(rb))

    eng = engine_name(su.m, args.engine)

    def say(msg):
        if not args.json:
            sys.stderr.write(f"ppcr: {msg}\n")

    res = robustness(
        su,
        params,
        plants,
        forces=forces,
        axis=args.axis,
        f_ref=args.f_ref,
        max_delay=spec.max_delay,
        targets=targets,
        engine=eng,
        progress=say,
        task=task,
    )
    res.spec = spec.to_dict()
    res.spec_text = spec.describe()
    lim = res.loop_limits
    warn_loop_limits(lim, "these gains", "the spec's")
    if region is not None:
        from ..analysis.collision_robustness import collision_robustness

        res.collision = collision_robustness(
            su.m,
            rb,
            params,
            plants,
            region,
            speed,
            contact,
            dt=dt,
            axis=args.axis,
            max_delay=spec.max_delay,
            feedforward=su.feedforward,
            engine=eng,
            progress=say,
        )
    if args.out:
        from ..analysis.robustness_report import write_report

        out = write_report(res, args.out)
    else:
        out = res.to_dict()
    out["engine"] = engine_ran(su.m, eng)
    if task != "position" or params.posture is not None:  # older outputs unchanged
        out.update(task_dict(params, task))
    if args.json:
        print(dumps(out))
    else:
        _print(res, out)
    return 0


def _collision_args(args, saved: dict):
    """(region, contact, speed) of the collision check, or (None, None, None): the flags,
    else the gains file's ``safety`` (a ``ppcr tune --region`` result)."""
    from ..core import iso15066
    from ..scenarios import collision

    region = args.region
    if region is None and args.speed is None and args.contact is None:
        region = saved.get("region")
        if region is None:
            return None, None, None
    if region is None:
        raise ValueError(
            "--speed/--contact go with --region (or a gains file of ppcr tune --region)"
        )
    iso15066.region(region)  # ValueError naming the known regions
    contact = args.contact or saved.get("contact") or collision.DEFAULT_CONTACT
    collision.check_contact(contact)
    speed = args.speed if args.speed is not None else saved.get("speed_m_per_s")
    if speed is None:
        raise ValueError(f"--region {region} needs --speed M_PER_S (the gains file has none)")
    if not speed > 0:
        raise ValueError(f"--speed must be > 0 m/s, got {speed:g}")
    return region, contact, float(speed)


def _print(res, out) -> None:
    from ..analysis.robustness_report import markdown

    print(markdown(res), end="")
    for p in out.get("files", []):
        print(f"wrote {p}")
