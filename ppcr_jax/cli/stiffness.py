"""``ppcr stiffness``: apparent stiffness vs impact force (the paper's Fig. 6; section 4.2's
push test on the LWR4+), for any registered robot and any scenario with a force."""

from __future__ import annotations

import os
import sys

from .common import (
    add_gain_args,
    add_plant_arg,
    add_robot_args,
    apply_gains,
    dumps,
    load_plant_spec,
    plant_defaults,
    resolve_robot,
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
    s.add_argument("--json", action="store_true", help="print one JSON object (NaN as null)")
    s.add_argument("--plot", metavar="DIR", default=None, help="write Figs. 4-6 as PNG")
    s.set_defaults(func=cmd_stiffness)


def cmd_stiffness(args) -> int:
    from .. import runtime

    runtime.configure(args.precision)
    import jax.numpy as jnp
    import numpy as np

    from .. import analysis, scenarios
    from ..core import checks
    from ..core.types import AXES

    if args.gains is not None:
        _apply_gains_file(args)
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
    res = analysis.stiffness_curve(
        su.m,
        params,
        forces,
        axis,
        site=rb.site,
        duration=duration,
        feedforward=feedforward,
        mode_axes=su.mode_axes,
        max_delay=0 if spec is None else spec.max_delay,
    )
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
        "engine": "auto",
        "plant": None if spec is None else spec.describe() + " (the centre of each range)",
    }
    if args.plot:
        out["figures"] = _figures(args.plot, su, params, res, forces, axis, duration, feedforward)
    if args.json:
        print(dumps(out))
    else:
        _print(out, res)
    return 0


def _apply_gains_file(args) -> None:
    """Fill the flags not given from a ``ppcr tune --save`` file (robot, dt, scenario,
    axis, gains; kv as the scale on the robot's pattern). A robot flag must name the
    file's robot (its kv is a scale on that robot's K_v pattern)."""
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
    if args.kv is None:  # K_v itself (kv is a scale on the pattern the file was tuned on)
        vec = d.get("kv_vector")
        args.kv = ",".join(map(repr, vec)) if vec and len(vec) > 1 else repr(float(g["kv"]))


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
