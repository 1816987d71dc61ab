"""``ppcr stiffness``: apparent stiffness vs impact force (the paper's Fig. 6; section 4.2's
push test on the LWR4+), for any registered robot and any scenario with a force."""

from __future__ import annotations

import os
import sys

from .common import (
    add_engine_arg,
    add_gain_args,
    add_plant_arg,
    add_robot_args,
    add_strategy_args,
    add_task_args,
    apply_gains,
    apply_task,
    dumps,
    engine_name,
    engine_ran,
    load_plant_spec,
    plant_defaults,
    resolve_robot,
    strategy_from_args,
    task_dict,
    task_from_args,
    warn_loop_limits,
)


def add_parser(sub) -> None:
    from .. import scenarios

    s = sub.add_parser(
        "stiffness",
        help="apparent stiffness vs impact force (paper Fig. 6; LWR4+: section 4.2)",
        description="Apparent stiffness F_E/max|e| vs pulse amplitude, modes and the "
        "nominal-mode threshold. Every default comes from the robot's stiffness test and the "
        "scenario: arm3 = the paper's Fig. 6 (x-pulses 5:61:1 N at 0.95-1.05 s, 3 s, full "
        "feed-forward (28), mode from the force axis); lwr4plus = the section 4.2 push test "
        "(y-pushes 5:61:5 N at 0.5-0.8 s holding p_d = [-0.431, 0.6, 0.5] m, 1.5 s, "
        "gravity-only feed-forward u = -K_v s_q + G, mode from any axis).",
    )
    add_robot_args(s)
    force = [n for n in scenarios.names() if scenarios.get(n).force]
    s.add_argument(
        "--scenario",
        default=None,
        help=f"a scenario with a force pulse: {', '.join(force)} (default pulse, or --gains')",
    )
    s.add_argument("--forces", default=None, help="start:stop:step or list [N] (robot's default)")
    s.add_argument("--axis", default=None, help="x, y or z (robot's default: arm3 x, lwr4plus y)")
    s.add_argument("--dt", type=float, default=None, help="control period [s] (0.001, or --gains')")
    s.add_argument(
        "--duration", type=float, default=None, help="simulated time [s] (arm3 3, lwr4plus 1.5)"
    )
    s.add_argument(
        "--feedforward",
        choices=("full", "gravity"),
        default=None,
        help="full = law (28); gravity = the paper's experimental u = -K_v s_q + G "
        "(default: the robot's, arm3 full, lwr4plus gravity)",
    )
    s.add_argument("--precision", choices=("float64", "float32"), default="float64")
    add_gain_args(s, "arm3 section 4.1, lwr4plus section 4.2")
    s.add_argument(
        "--gains",
        metavar="FILE",
        default=None,
        help="a gains file of ppcr tune --save: its robot, dt, scenario and gains (flags given "
        "here override them)",
    )
    add_plant_arg(
        s,
        what="; here one plant: the centre of each range (ppcr robustness samples the spec)",
    )
    add_strategy_args(s)
    add_engine_arg(s)
    add_task_args(s)
    w = s.add_argument_group("where the pulse acts (Impact.point / Impact.torque)")
    w.add_argument(
        "--point",
        metavar="X,Y,Z",
        default=None,
        help="application point as an offset from the hand site in the SITE frame [m] "
        "(a tool tip; default the site itself)",
    )
    w.add_argument(
        "--torque",
        metavar="TX,TY,TZ",
        default=None,
        help="a torque [N m] (world frame) with the pulse's profile, on top of the force",
    )
    w.add_argument(
        "--rotation",
        action="store_true",
        help="also the hand's rotation per force (max, 1 s after the pulse, end) [deg]; "
        "always on with --task pose",
    )
    c = s.add_argument_group(
        "clamping (instead of the pulse sweep): a body region clamped on the path while the "
        "path goes on through it (scenario clamping; the ISO/TS 15066 limits)"
    )
    c.add_argument("--region", default=None, help="body region (e.g. hand, lower_arm, chest)")
    c.add_argument(
        "--speed", default=None, help="path speed(s) at first contact [m/s], a number or list"
    )
    c.add_argument(
        "--through",
        type=float,
        default=None,
        help="how far the path goes on past first contact [m] (default 0.2)",
    )
    s.add_argument("--json", action="store_true", help="print one JSON object (NaN as null)")
    s.add_argument(
        "--plot",
        metavar="DIR",
        default=None,
        help="write Figs. 4-6 as PNG (with --region: the clamping force over time)",
    )
    s.set_defaults(func=cmd_stiffness)


def cmd_stiffness(args) -> int:
    from .. import runtime

    runtime.configure(args.precision)
    import jax.numpy as jnp
    import numpy as np

    from .. import analysis, scenarios
    from ..core import checks
    from ..core.types import AXES

    task_from_args(args)  # the task flags, before anything is built
    if args.gains is not None:
        _apply_gains_file(args)
    if args.region is not None or args.speed is not None or args.through is not None:
        return _cmd_clamping(args)
    args.scenario = args.scenario or "pulse"
    args.dt = 1e-3 if args.dt is None else args.dt
    sc = scenarios.get(args.scenario)
    if not sc.force:
        raise ValueError(f"--scenario must have a force pulse, got {args.scenario!r}")
    if args.axis is not None and args.axis not in AXES:
        raise ValueError(f"--axis must be one of x, y, z, got {args.axis!r}")
    if args.dt <= 0:
        raise ValueError(f"--dt must be > 0 s, got {args.dt}")
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be > 0 s, got {args.duration}")
    dtype = jnp.float64 if args.precision == "float64" else jnp.float32
    su = analysis.setup(resolve_robot(args, args.dt), sc, dt=args.dt, dtype=dtype)
    rb = su.robot
    forces = checks.parse_range(args.forces or rb.stiffness.forces, "--forces")
    axis = args.axis or rb.stiffness.axis
    duration = args.duration or su.duration
    feedforward = args.feedforward or su.feedforward
    params = apply_gains(su.params, args, rb)
    params, task = apply_task(params, args, rb, args.dt)
    if task == "pose" and args.plot:
        raise ValueError("--plot goes with --task position (Figs. 4-6 show the position axes)")
    params = apply_wrench(params, args)
    t_off = float(params.impact.t_off)
    if not duration > t_off:
        raise ValueError(
            f"--duration must be longer than the pulse (it ends at {t_off:g} s on "
            f"{rb.name}), got {duration:g} s"
        )
    analysis.check_gains(rb, params, args.dt)
    spec = None
    if args.plant is not None:
        if args.plot:
            raise ValueError("--plot goes without --plant (the figures show the ideal plant)")
        spec = load_plant_spec(args.plant)
        nominal = spec.nominal(int(su.m.nv), plant_defaults(rb), dtype=dtype)
        params = params._replace(plant=nominal)
    strategy, sp = strategy_from_args(args, dtype)
    if sp is not None:
        params = params._replace(strategy=sp)
    kw = dict(
        site=rb.site,
        duration=duration,
        feedforward=feedforward,
        mode_axes=su.mode_axes,
        max_delay=0 if spec is None else spec.max_delay,
        strategy=strategy,
        engine=engine_name(su.m, args.engine),
    )
    res = analysis.stiffness_curve(su.m, params, forces, axis, task=task, **kw)
    rot_rows = None
    if task == "pose" or args.rotation:
        rot_rows = _rotation_rows(su, params, forces, axis, task, **kw)
    n_div = int(np.sum(res.diverged))
    if n_div:
        sys.stderr.write(
            f"ppcr: warning: {n_div} of {forces.size} rollouts diverged; they are flagged and "
            "left out of the threshold and the stiffness medians\n"
        )
    out = {
        "threshold_N": res.threshold_N,
        "threshold_bracket_N": list(res.threshold_bracket),
        "K_nominal_N_per_m": res.K_nominal_N_per_m,
        "K_reaction_N_per_m": res.K_reaction_N_per_m,
        "rollouts": res.n_rollouts,
        "rows": res.rows(),
        "robot": rb.name,
        "scenario": sc.name,
        "axis": axis,
        "feedforward": feedforward,
        "mode_axes": su.mode_axes,
        "duration_s": duration,
        "kv": np.asarray(params.kv).tolist(),
        "gains": {f: float(getattr(params.gains, f)) for f in params.gains._fields},
        "robot_notes": list(rb.notes),
        "engine": engine_ran(su.m, engine_name(su.m, args.engine)),
        "plant": None if spec is None else spec.describe() + " (the centre of each range)",
        "strategy": _strategy_dict(strategy, sp),
        **task_dict(params, task),
        "point_m": _vec(params.impact.point),
        "torque_Nm": _vec(params.impact.torque),
    }
    if rot_rows is not None:
        for row, extra in zip(out["rows"], rot_rows, strict=True):
            row.update(extra)
    if spec is not None:
        # The simulated (centre) plant's delay: the limits its sampled loop must respect.
        lim = analysis.loop_limits(rb, params, args.dt, int(np.asarray(params.plant.delay)))
        out["loop_limits"] = lim
        warn_loop_limits(lim, "these gains", "the plant's")
    if args.plot:
        out["figures"] = _figures(args.plot, su, params, res, forces, axis, duration, feedforward)
    if args.json:
        print(dumps(out))
    else:
        _print(out, res)
    return 0


def _vec(x):
    import numpy as np

    return None if x is None else np.asarray(x, dtype=float).tolist()


def apply_wrench(params, args):
    """``params`` with ``--point X,Y,Z`` [m] (Impact.point, site frame) and ``--torque
    TX,TY,TZ`` [N·m] (Impact.torque) where given; ``ValueError`` naming the flag."""
    import jax.numpy as jnp

    from ..scenarios.base import parse_vector

    dtype = jnp.asarray(params.impact.amplitude).dtype
    imp = params.impact
    for flag in ("point", "torque"):
        text = getattr(args, flag, None)
        if text is not None:
            vec = jnp.asarray(parse_vector(text, f"--{flag}"), dtype)
            imp = imp._replace(**{flag: vec})
    return params._replace(impact=imp)


# "1 s after the pulse": the rotation rollouts run at least this long past t_off [s].
ROT_AFTER_S = 1.0


def _rotation_rows(su, params, forces, axis, task, **kw) -> list[dict]:
    """Per force, the hand's rotation (``analysis.rotation_metrics``): rot_max_deg,
    rot_after_deg (ROT_AFTER_S after the pulse; the run is extended to reach it),
    rot_end_deg (at the stiffness run's horizon), and for the pose task the rotation
    axes' max |ξ| (max_abs_xi_rot). R_d: the pose task's own, else R_e(q0)."""
    import numpy as np

    from ..analysis import rotation_metrics as rm
    from ..core.types import AXES, Config, broadcast, replace
    from ..engine import rollout_batch
    from ..robots import pose_defaults

    kw.pop("mode_axes")
    duration = kw.pop("duration")
    t_after = float(np.max(np.asarray(params.impact.t_off))) + ROT_AFTER_S
    horizon = max(duration, t_after + su.dt)
    n = int(round(horizon / su.dt))
    cfg = Config(n_steps=n, record="full", task=task, **kw)
    batch = replace(
        broadcast(replace(params, **{"impact.direction": AXES[axis]}), len(forces)),
        **{"impact.amplitude": np.asarray(forces, dtype=float)},
    )
    obs = rollout_batch(su.m, batch, cfg).obs
    t = np.asarray(obs.t)[0]
    n_end = min(n, int(round(duration / su.dt))) - 1
    if task == "pose":
        theta = rm.rotation_angles(obs_e=np.asarray(obs.e))
        xi_rot = np.abs(np.asarray(obs.xi)[..., 3:]).max(axis=(1, 2))
    else:
        rd = pose_defaults.site_rotation(su.robot, np.asarray(params.q0, dtype=float))
        q = np.asarray(obs.q)
        theta = rm.rotation_angles(model=su.robot.load(), site=su.robot.site, q=q, rd=rd)
        xi_rot = None
    summ = rm.rotation_summary(theta, t, t_after)
    end = np.degrees(theta[:, n_end])
    rows = []
    for i in range(len(forces)):
        row = {
            "rot_max_deg": summ["max_deg"][i],
            "rot_after_deg": summ["after_deg"][i],
            "rot_after_t_s": summ["t_after_s"],
            "rot_end_deg": float(end[i]),
        }
        if xi_rot is not None:
            row["max_abs_xi_rot"] = float(xi_rot[i])
        rows.append(row)
    return rows


def _strategy_dict(name, sp):
    if sp is None:
        return {"name": name}
    return {"name": name, **{f: float(getattr(sp, f)) for f in sp._fields}}


def _cmd_clamping(args) -> int:
    """``--region R --speed V``: the clamping scenario with these gains (and strategy);
    one row per speed with the forces against the region's ISO/TS 15066 limits."""
    from .. import runtime

    runtime.configure(args.precision)
    import jax.numpy as jnp
    import numpy as np

    from .. import analysis
    from ..analysis import clamping as clamp_analysis
    from ..core import checks, iso15066
    from ..scenarios import clamping, collision

    for flag in ("forces", "duration", "plant"):
        if getattr(args, flag) is not None:
            raise ValueError(f"--{flag} goes without --region (the clamping has its own horizon)")
    for flag in ("point", "torque"):
        if getattr(args, flag) is not None:
            raise ValueError(f"--{flag} goes without --region (the clamping has no pulse)")
    if args.rotation:
        raise ValueError("--rotation goes without --region")
    if args.region is None:
        raise ValueError("--speed/--through go with --region (the clamping scenario)")
    reg = iso15066.region(args.region)
    if args.speed is None:
        raise ValueError("--region needs --speed V (a number or a list, m/s)")
    speeds = collision.check_speed(checks.parse_range(args.speed, "--speed"))
    through = clamping.check_through(clamping.THROUGH_M if args.through is None else args.through)
    args.dt = 1e-3 if args.dt is None else args.dt
    if args.dt <= 0:
        raise ValueError(f"--dt must be > 0 s, got {args.dt}")
    dtype = jnp.float64 if args.precision == "float64" else jnp.float32
    su = analysis.setup(resolve_robot(args, args.dt), "pulse", dt=args.dt, dtype=dtype)
    rb = su.robot
    params = apply_gains(su.params, args, rb)
    params, task = apply_task(params, args, rb, args.dt)  # R_d, q_n: the path start's
    analysis.check_gains(rb, params, args.dt)
    strategy, sp = strategy_from_args(args, dtype)
    if sp is not None:
        params = params._replace(strategy=sp)
    feedforward = args.feedforward or rb.stiffness.feedforward
    eng = engine_name(su.m, args.engine)
    kw = dict(
        dt=args.dt, through=through, feedforward=feedforward, axis=args.axis, engine=eng, task=task
    )
    res, t, fmag, _ = clamp_analysis.clamp(
        su.m, rb, params, speeds, args.region, strategy=strategy, traces=True, **kw
    )
    inside = res.inside(reg)
    figures = []
    if args.plot:  # ‖F‖(t) at the first speed, with the strategy and without it
        traces = {f"strategy {strategy}": fmag[0]}
        if strategy != "none":
            ref = clamp_analysis.clamp(
                su.m, rb, params, speeds[:1], args.region, strategy="none", traces=True, **kw
            )
            traces = {"strategy none (the paper's law)": ref[2][0], **traces}
        path = clamp_analysis.plot_forces(
            t,
            traces,
            args.region,
            os.path.join(args.plot, "clamping_force.png"),
            title=f"{rb.name}: {reg.name.lower()} clamped at {speeds[0]:g} m/s, the path "
            f"going on {through:g} m",
            t_release=res.t_release[0],
        )
        figures.append(str(path))
    rows = [dict(res.row(i), inside=bool(inside[i])) for i in range(len(speeds))]
    out = {
        "robot": rb.name,
        "scenario": "clamping",
        "region": args.region,
        "region_name": reg.name,
        "F_T_N": reg.F_T,
        "F_qs_N": reg.F_qs,
        "K_N_per_m": reg.K,
        "through_m": through,
        "feedforward": feedforward,
        "kv": np.asarray(params.kv).tolist(),
        "gains": {f: float(getattr(params.gains, f)) for f in params.gains._fields},
        "strategy": _strategy_dict(strategy, sp),
        "engine": engine_ran(su.m, eng),
        **task_dict(params, task),
        "rows": rows,
        "figures": figures,
    }
    if args.json:
        print(dumps(out))
        return 0
    st = out["strategy"]["name"]
    print(
        f"{rb.name}: {reg.name.lower()} clamped (K {reg.K:,.0f} N/m), the path goes on "
        f"{through:g} m past first contact; {task} task; strategy {st}; limits F_T {reg.F_T} N, "
        f"F_qs {reg.F_qs} N"
    )
    print(
        f"{'V [m/s]':>8} {'transient [N]':>14} {'quasi-static [N]':>17} {'at release [N]':>15} "
        f"{'below F_qs [s]':>15} {'return [s]':>11}  inside"
    )

    def f(x, spec):
        width = int(spec.split(".")[0])
        return "-".rjust(width) if x is None else format(x, spec)

    for r in rows:
        print(
            f"{r['speed']:8.3f} {f(r['peak_transient_N'], '14.1f')} "
            f"{f(r['quasi_static_N'], '17.1f')} {f(r['quasi_static_end_N'], '15.1f')} "
            f"{f(r['t_below_qs_s'], '15.3f')} {f(r['return_time_s'], '11.2f')}  "
            f"{'yes' if r['inside'] else 'NO'}{'  DIVERGED' if r['diverged'] else ''}"
        )
    print(
        "(below F_qs: from first contact; '-': still above at the release. return: from "
        "the end of contact to the nominal mode; '-': not within the horizon)"
    )
    for path in figures:
        print(f"wrote {path}")
    return 0


def _apply_gains_file(args) -> None:
    """Fill the flags not given from a ``ppcr tune --save`` file (robot, dt, scenario,
    axis, gains; kv as the scale on the robot's pattern; the task, rotation gains and
    posture, ``_apply_file_task``). A robot flag must name the file's robot (its kv is a
    scale on that robot's K_v pattern)."""
    from ..tuning.safety import load_gains

    d = load_gains(args.gains)
    src = d.get("robot_file")
    flags = [f for f in ("robot", "urdf", "mjcf") if getattr(args, f) is not None]
    if flags:
        same = (
            args.robot == d["robot"]
            if args.robot is not None
            else src is not None and getattr(args, flags[0]) == src.get(flags[0])
        )
        if not same:
            raise ValueError(
                f"--gains: {args.gains} holds gains of robot {d['robot']!r}; drop --{flags[0]} "
                "(the file names its robot) or tune this robot"
            )
    elif src:
        for key in ("urdf", "ee", "mjcf", "site", "lock", "q0"):
            if src.get(key) is not None and getattr(args, key) is None:
                setattr(args, key, src[key])
    else:
        args.robot = d["robot"]
    if args.dt is None:
        args.dt = float(d["dt"])
    if args.scenario is None:
        args.scenario = d["scenario"]
    if args.axis is None and d.get("axis") is not None:
        args.axis = d["axis"]
    g = d["gains"]
    for flag in ("k", "ks", "rho0", "rho_inf", "l"):
        if getattr(args, flag) is None:
            setattr(args, flag, float(g[flag]))
    st = d.get("strategy")
    if st and getattr(args, "strategy", None) is None:  # the file's post-impact strategy
        from .common import STRATEGY_FLAGS

        args.strategy = st["name"]
        for leaf in STRATEGY_FLAGS:
            if st.get(leaf) is not None and getattr(args, f"strategy_{leaf}") is None:
                if args.strategy == "stop" and leaf in ("d_r", "t_r"):
                    continue
                setattr(args, f"strategy_{leaf}", float(st[leaf]))
    safety = d.get("safety") or {}
    if safety.get("scenario") == "clamping" and args.through is None and args.region:
        args.through = safety.get("through_m")
    if args.kv is None:  # K_v itself (kv is a scale on the pattern the file was tuned on)
        vec = d.get("kv_vector")
        args.kv = ",".join(map(repr, vec)) if vec and len(vec) > 1 else repr(float(g["kv"]))
    _apply_file_task(args, d)


def _apply_file_task(args, d: dict) -> None:
    """The file's task (format ppcr-gains/2): with no ``--task`` flag, a pose file's task,
    its rotation gains (the flags not given) and its posture k_n (no ``--posture``); R_d is
    then R_e(q0) (``cli.common.apply_task``), the tuner's own. ``--task position`` runs the
    file's position gains alone."""
    from ..core import gainsfile
    from .common import ROT_FLAGS

    if getattr(args, "task", None) is not None or not hasattr(args, "task"):
        return
    if gainsfile.task_of(d) == "pose":
        args.task = "pose"
        rg = d["rot_gains"]
        for dest, (_, field, _) in ROT_FLAGS.items():
            if getattr(args, dest, None) is None:
                setattr(args, dest, float(rg[field]))
    k_n = d.get("posture_k_n")
    if k_n is not None and getattr(args, "posture", None) is None:
        args.posture = float(k_n)


def _figures(folder, su, params, res, forces, axis, duration, feedforward) -> list[str]:
    import jax
    import numpy as np

    from .. import engine, paper
    from ..core.types import AXES, Config, broadcast, replace

    sel = [float(np.clip(f, forces[0], forces[-1])) for f in (10.0, 40.0)]
    cfg = Config(n_steps=int(round(duration / su.dt)), site=su.site, feedforward=feedforward)
    batch = replace(
        broadcast(replace(params, **{"impact.direction": AXES[axis]}), 2),
        **{"impact.amplitude": np.array(sel)},
    )
    obs = engine.rollout_batch(su.m, batch, cfg).obs
    cases = [
        (
            f"F_E = {f:g} N ({res.modes[int(np.argmin(np.abs(forces - f)))]} mode)",
            jax.tree_util.tree_map(lambda x, i=i: np.asarray(x[i]), obs),
        )
        for i, f in enumerate(sel)
    ]
    if su.robot.name == "arm3":
        titles = (
            "Position error responses (paper Fig. 4)",
            "Control efforts (paper Fig. 5)",
            "Apparent stiffness vs impact force (paper Fig. 6)",
        )
    else:
        what = f"{su.robot.name}, {axis}-push, {feedforward} feed-forward"
        titles = (
            f"Position errors ({what}; cf. paper Fig. 10)",
            f"Control efforts ({what})",
            f"Apparent stiffness vs push force ({what})",
        )
    paths = [
        paper.figures.fig_errors(cases, os.path.join(folder, "fig4_errors.png"), titles[0]),
        paper.figures.fig_efforts(cases, os.path.join(folder, "fig5_efforts.png"), titles[1]),
        paper.figures.fig_stiffness(res, os.path.join(folder, "fig6_stiffness.png"), titles[2]),
    ]
    return [str(p) for p in paths]


def _print(out: dict, res) -> None:
    from .. import analysis

    by = "any axis" if out["mode_axes"] == "any" else "the force axis"
    for line in out["robot_notes"]:
        print(line)
    if out.get("plant"):
        print(f"plant != model: {out['plant']}")
    print(
        f"{out['robot']}: {out['axis']}-pulses ({out['scenario']}), {out['feedforward']} "
        f"feed-forward, {out['duration_s']:g} s, mode from {by}"
    )
    print(
        f"{'F_E [N]':>8} {'max|xi|':>9} {'max|xi_i|':>10} {'max|e| [m]':>11} {'K [N/m]':>10}  mode"
    )
    for r in out["rows"]:
        flag = "  DIVERGED" if r["diverged"] else ""
        print(
            f"{r['F_N']:8.2f} {r['max_abs_xi']:9.3f} {r['max_abs_xi_all']:10.3f} "
            f"{r['max_abs_e_m']:11.3e} {r['K_N_per_m']:10.1f}  {r['mode']}{flag}"
        )
    print("(max|xi|, max|e|: on the force axis after onset; max|xi_i|: any axis, whole run)")
    if "rot_max_deg" in out["rows"][0]:
        _print_rotation(out)
    print(
        f"threshold: {res.threshold_N:.2f} N (bracket {res.threshold_bracket[0]:.2f}"
        f"-{res.threshold_bracket[1]:.2f} N)"
    )
    print(
        f"K nominal (median): {res.K_nominal_N_per_m:,.0f} N/m; K reaction (median, "
        f"F >= {analysis.REACTION_MIN_FORCE_N:g} N): {res.K_reaction_N_per_m:,.0f} N/m"
    )
    for p in out.get("figures", []):
        print(f"wrote {p}")


def _print_rotation(out: dict) -> None:
    """The hand's rotation rows (``_rotation_rows``)."""
    pose = out["task"] == "pose"
    t_after = out["rows"][0]["rot_after_t_s"]
    print(
        f"hand rotation ({out['task']} task): {'F_E [N]':>8} {'max [deg]':>10} "
        f"{'at ' + format(t_after, 'g') + ' s':>11} {'end [deg]':>10}"
        + (f" {'max|xi_rot|':>12}" if pose else "")
    )
    for r in out["rows"]:
        print(
            f"{'':>{len(out['task']) + 21}}{r['F_N']:8.2f} {r['rot_max_deg']:10.4f} "
            f"{r['rot_after_deg']:11.4f} {r['rot_end_deg']:10.4f}"
            + (f" {r['max_abs_xi_rot']:12.3f}" if pose else "")
        )
    print(f"(at {t_after:g} s: {ROT_AFTER_S:g} s after the pulse; R_d = the hand at q0)")
