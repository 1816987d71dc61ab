"""What the commands share: the one-line-error parser, the gain flags, JSON output."""

from __future__ import annotations

import argparse
import sys

__all__ = [
    "Parser",
    "add_gain_args",
    "add_plant_arg",
    "add_engine_arg",
    "warn_loop_limits",
    "add_robot_args",
    "add_strategy_args",
    "add_task_args",
    "apply_gains",
    "apply_task",
    "task_arguments",
    "check_engine",
    "dumps",
    "engine_name",
    "engine_ran",
    "load_plant_spec",
    "parse_kv",
    "plant_defaults",
    "resolve_robot",
    "strategy_from_args",
    "task_dict",
    "task_from_args",
]

KV_HELP = (
    "K_v [N m s/rad]: one number s gives K_v = s * the robot's K_v pattern (arm3: pattern I, "
    "default s = 15; lwr4plus: pattern diag(25,50,25,25,2.5,0.25,0.025), default s = 1; "
    "other robots: pattern and default scale in the robot notes); a comma list of one value "
    "per joint gives diag(list)"
)


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``ppcr: error: ...`` on stderr, exit status 2."""

    def error(self, message):  # no usage dump
        sys.stderr.write(f"ppcr: error: {message}\n")
        raise SystemExit(2)


def add_gain_args(p: argparse.ArgumentParser, robots_help: str) -> None:
    """The gain flags of a single run (``--k --ks --rho0 --rho-inf --l --kv``)."""
    g = p.add_argument_group(f"gains (defaults: the robot's own; {robots_help})")
    g.add_argument("--k", type=float, default=None, help="k of (27) [m/s]")
    g.add_argument("--ks", type=float, default=None, help="k_s [1/s]")
    g.add_argument("--rho0", type=float, default=None, help="rho_0 [m]")
    g.add_argument("--rho-inf", type=float, default=None, help="rho_inf [m]")
    g.add_argument("--l", type=float, default=None, help="l [1/s]")
    g.add_argument("--kv", default=None, help=KV_HELP)


def parse_kv(text: str, robot):
    """``--kv``: one number = a scale on ``robot``'s K_v pattern, or one value per joint.
    Returns K_v's diagonal (nv,) [N·m·s/rad]; ``ValueError`` names the flag."""
    import numpy as np

    try:
        vals = np.array([float(v) for v in str(text).split(",") if v.strip()])
    except ValueError:
        raise ValueError(
            f"--kv must be a number or a comma list of numbers, got {text!r}"
        ) from None
    nv = len(robot.kv_pattern)
    if vals.size == 1:
        return robot.kv_vector(vals[0])
    if vals.size != nv:
        raise ValueError(
            f"--kv needs 1 value (a scale on the K_v pattern) or {nv} (one per joint), got "
            f"{vals.size}: {text!r}"
        )
    return vals


def apply_gains(params, args, robot):
    """``params`` with the gain flags that were given."""
    from ..core.types import GAIN_PATHS, replace

    upd = {path: getattr(args, a) for a, path in GAIN_PATHS.items() if getattr(args, a) is not None}
    if args.kv is not None:
        upd["kv"] = parse_kv(args.kv, robot)
    return replace(params, **upd) if upd else params


def dumps(obj) -> str:
    """Strict JSON: non-finite floats are written as ``null`` (``core.jsonio``)."""
    from ..core import jsonio

    return jsonio.dumps(obj)


def add_robot_args(p: argparse.ArgumentParser) -> None:
    """``--robot NAME`` or ``--urdf PATH --ee LINK`` or ``--mjcf PATH --site NAME``, plus
    ``--lock`` and ``--q0`` (deg) for a robot file."""
    from .. import robots

    g = p.add_argument_group("robot: --robot NAME, or a robot file (--urdf/--mjcf)")
    g.add_argument(
        "--robot",
        default=None,
        help=f"a registered robot: {', '.join(robots.names())} (default arm3; panda and ur5 "
        'need pip install -e ".[robots]")',
    )
    g.add_argument("--urdf", metavar="PATH", default=None, help="your arm's URDF (with --ee)")
    g.add_argument("--ee", metavar="LINK", default=None, help="end-effector link of --urdf")
    g.add_argument("--mjcf", metavar="PATH", default=None, help="your arm's MJCF (with --site)")
    g.add_argument("--site", metavar="NAME", default=None, help="end-effector site of --mjcf")
    g.add_argument(
        "--lock",
        metavar="J1,J2",
        default=None,
        help="joints of the robot file to lock at 0 (a URDF's joints off the chain to --ee "
        "are locked anyway)",
    )
    g.add_argument(
        "--q0",
        metavar="DEG,...",
        default=None,
        help="start configuration of a robot file [deg], one value per joint (default: the "
        "zero pose, joints whose range excludes 0 at mid-range)",
    )


def resolve_robot(args, dt: float = 1e-3) -> str:
    """The robot the flags name: a registered one, or a robot file loaded and registered
    (under its file's stem). Returns its registry name; ``ValueError`` for bad flags."""
    import numpy as np

    from .. import robots

    files = [f for f in ("urdf", "mjcf") if getattr(args, f) is not None]
    if args.robot is not None and files:
        raise ValueError(f"give --robot or --{files[0]}, not both")
    if len(files) == 2:
        raise ValueError("give --urdf or --mjcf, not both")
    extra = {"urdf": "--ee", "mjcf": "--site"}
    for f, flag in extra.items():
        if getattr(args, flag[2:]) is not None and f not in files:
            raise ValueError(f"{flag} goes with --{f}")
    if not files:
        for flag in ("lock", "q0"):
            if getattr(args, flag) is not None:
                raise ValueError(f"--{flag} goes with a robot file (--urdf or --mjcf)")
        name = args.robot or "arm3"
        robots.get(name)  # a clear error for an unknown name or a missing extra
        return name
    f = files[0]
    point = getattr(args, extra[f][2:])
    if point is None:
        raise ValueError(f"--{f} needs {extra[f]} NAME (the end-effector)")
    lock = tuple(x.strip() for x in (args.lock or "").split(",") if x.strip())
    q0_deg = None
    if args.q0 is not None:
        try:
            q0_deg = np.array([float(x) for x in args.q0.split(",") if x.strip()])
        except ValueError:
            raise ValueError(
                f"--q0 must be a comma list of angles [deg], got {args.q0!r}"
            ) from None
    load = robots.from_urdf if f == "urdf" else robots.from_mjcf
    robot = load(getattr(args, f), point, lock=lock, q0_deg=q0_deg, dt=dt)
    robots.register(robot, replace=True)
    return robot.name


PLANT_HELP = (
    "the plant that differs from the controller's model: key=value,... (e.g. "
    "payload=0:1.5,payload_com=0.1,link_mass=0.1,coulomb=0:0.5,viscous=0:0.1,delay=0:2,"
    "q_counts=2**19,q_noise=1e-5,qd_filter_hz=100) or a .json/.toml file of the same keys; "
    "a:b is a uniform range; torque/rate/speed limits default to the robot's own (see "
    "ppcr_jax.core.plantspec for every key and unit)"
)


def add_plant_arg(p: argparse.ArgumentParser, required: bool = False, what: str = "") -> None:
    """``--plant SPEC`` (``core.plantspec``)."""
    p.add_argument(
        "--plant", metavar="SPEC", default=None, required=required, help=PLANT_HELP + what
    )


def load_plant_spec(text: str):
    """``--plant``: a ``PlantSpec`` from text or a file; ``ValueError`` naming the flag."""
    from ..core import plantspec
    from ..core.types import MAX_DELAY

    try:
        spec = plantspec.load(text)
    except FileNotFoundError as exc:
        raise ValueError(f"--plant: no such file {exc.filename or text!r}") from None
    except ValueError as exc:
        raise ValueError(f"--plant: {exc}") from None
    if spec.max_delay > MAX_DELAY:
        raise ValueError(
            f"--plant: delay must be at most {MAX_DELAY} control periods, got {spec.max_delay}"
        )
    return spec


def plant_defaults(robot) -> dict:
    """The robot's own limits for ``PlantSpec.sample(defaults=...)``."""
    from .. import robots

    lim = robots.limits(robot)
    return {"tau_max": lim.tau_max, "tau_rate": lim.tau_rate, "speed_limit": lim.speed_limit}


STRATEGY_FLAGS = {
    "t_p": "--t-p",
    "t_s": "--t-s",
    "d_r": "--retract",
    "t_r": "--t-r",
    "t_n": "--t-n",
}


def add_strategy_args(p: argparse.ArgumentParser, ranges: bool = False) -> None:
    """Remark 5's post-impact strategy (``core.strategy``): ``--strategy NAME`` and its
    leaves ``--t-p --t-s --retract --t-r --t-n`` (defaults ``core.strategy.DEFAULTS``;
    with ``ranges``, each may be a start:stop:step or a list: a sweep axis)."""
    from ..core.strategy import DEFAULTS, STRATEGIES

    g = p.add_argument_group(
        "post-impact strategy (Remark 5; driven by the law's own reaction mode |xi_i| >= 1)"
    )
    g.add_argument(
        "--strategy",
        default=None,
        help=f"{' | '.join(STRATEGIES)}: none = the paper's law (default); stop = once the "
        "reaction mode has lasted T_p, the path's time scaling ramps 1 -> 0 over T_s; "
        "retract = stop, then p_d backs off along the path by d_r over T_r",
    )
    helps = {
        "t_p": "reaction-mode time before the stop [s]",
        "t_s": "the stop's (and a resumption's) ramp [s]",
        "d_r": "retraction distance along the path [m] (retract)",
        "t_r": "the retraction's duration [s] (retract)",
        "t_n": "nominal-mode time before resuming the path [s] (inf: never)",
    }
    for leaf, flag in STRATEGY_FLAGS.items():
        g.add_argument(
            flag,
            dest=f"strategy_{leaf}",
            type=str if ranges else float,
            default=None,
            help=f"{helps[leaf]} (default {DEFAULTS[leaf]:g}"
            + ("; a range or list sweeps it)" if ranges else ")"),
        )


def strategy_from_args(args, dtype=None):
    """(name, ``core.strategy.Strategy`` or None) from the strategy flags; ``ValueError``
    naming the flag (an unknown name, a leaf flag without a strategy; the values are
    checked against the scenario where the rollout is built: ``core.strategy.validate``)."""
    from ..core import strategy

    name = getattr(args, "strategy", None) or "none"
    if name not in strategy.STRATEGIES:
        raise ValueError(
            f"--strategy must be one of {', '.join(strategy.STRATEGIES)}, got {name!r}"
        )
    given = {
        leaf: getattr(args, f"strategy_{leaf}")
        for leaf in STRATEGY_FLAGS
        if getattr(args, f"strategy_{leaf}", None) is not None
    }
    if name == "none":
        if given:
            flag = STRATEGY_FLAGS[next(iter(given))]
            raise ValueError(f"{flag} goes with --strategy stop|retract")
        return name, None
    if name == "stop":
        for leaf in ("d_r", "t_r"):
            if leaf in given:
                raise ValueError(f"{STRATEGY_FLAGS[leaf]} goes with --strategy retract")
    return name, strategy.default(dtype, **given)


def add_engine_arg(p: argparse.ArgumentParser) -> None:
    """``--engine auto|chain|mjx`` (``Config.engine``)."""
    p.add_argument(
        "--engine",
        default="auto",
        help="auto (default: the chain engine where the model allows it, else MJX) | chain | "
        "mjx; every JSON output names the engine that ran",
    )


def check_engine(name: str) -> str:
    from ..core.types import ENGINES

    if name not in ENGINES:
        raise ValueError(f"--engine must be one of {', '.join(ENGINES)}, got {name!r}")
    return name


def engine_name(m, name: str) -> str:
    """The engine ``--engine name`` runs on model ``m`` ("chain" or "mjx")."""
    from ..engine import backends

    return backends.resolve(m, check_engine(name))


def engine_ran(m, name: str) -> str | None:
    """The engine that the rollouts of model ``m`` under ``Config.engine == name`` ran on,
    as the loop built it (``engine.loop.engine_ran``), for the JSON outputs; None where
    none ran in this process."""
    from ..engine import loop

    return loop.engine_ran(m, name)


def warn_loop_limits(lim: dict | None, who: str, whose: str) -> None:
    """One stderr line when ``lim`` (``analysis.loop_limits`` / ``theorem1.
    sampled_loop_limits``) is beyond a limit: ``who`` ("these gains", "the grid's gains")
    and ``whose`` ("the spec's", "the plant's") delay. Nothing when within or None."""
    import sys

    if lim is None or lim["within"]:
        return
    sys.stderr.write(
        f"ppcr: warning: {who} are beyond a sampled-loop limit for {whose} delay of "
        f"{lim['max_delay']} period(s) (inner loop {lim['inner_loop_ratio']:.3g}, limit "
        f"{lim['inner_loop_limit']:.3g}; outer {lim['discretisation_ratio']:.3g}, limit "
        f"{lim['discretisation_limit']:.3g}): the delayed plants may ring or diverge "
        "(ppcr tune --plant enforces these limits)\n"
    )


# The rotation gain flags of ``--task pose``: argparse dest -> (flag, law.Gains field, unit).
ROT_FLAGS = {
    "k_rot": ("--k-rot", "k", "rad/s"),
    "ks_rot": ("--ks-rot", "k_s", "1/s"),
    "rho0_rot": ("--rho0-rot", "rho0", "rad"),
    "rho_inf_rot": ("--rho-inf-rot", "rho_inf", "rad"),
    "l_rot": ("--l-rot", "l", "1/s"),
}


def add_task_args(p: argparse.ArgumentParser) -> None:
    """``--task position|pose``, the rotation gain flags (``--k-rot --ks-rot --rho0-rot
    --rho-inf-rot --l-rot``, pose only) and ``--posture K_N`` (either task)."""
    g = p.add_argument_group(
        "task (issue 28): position = the paper's 3-D law; pose = position and orientation "
        "(one funnel per rotation axis, R_d = the hand's orientation at q0)"
    )
    g.add_argument(
        "--task",
        default=None,
        help="position (default) | pose (arms with >= 6 joints; rotation gains default to "
        "robots.pose_defaults.rot_gains: rho0 20 mrad, rho_inf 2 mrad, k_s 6 /s, l the "
        "position's, k the largest 0.05 rad/s step within theorem1's discretisation limit)",
    )
    for dest, (flag, field, unit) in ROT_FLAGS.items():
        g.add_argument(
            flag,
            dest=dest,
            type=float,
            default=None,
            help=f"{field} of the rotation axes [{unit}] (--task pose)",
        )
    g.add_argument(
        "--posture",
        metavar="K_N",
        type=float,
        default=None,
        help="the null-space posture term q_r' += (I - J+J) k_n (q0 - q), k_n [1/s] >= 0 "
        "(either task; default none)",
    )


def task_from_args(args) -> str:
    """The ``--task`` name ("position" | "pose"); ``ValueError`` for an unknown one, a
    rotation gain flag without ``--task pose`` or a ``--posture`` that is not a finite
    k_n ≥ 0 (checked before anything is built)."""
    import math

    from ..names import TASKS

    k_n = getattr(args, "posture", None)
    if k_n is not None and not (math.isfinite(k_n) and k_n >= 0):
        raise ValueError(f"--posture must be a finite k_n >= 0 [1/s], got {k_n}")
    task = getattr(args, "task", None) or "position"
    if task not in TASKS:
        raise ValueError(f"--task must be one of {', '.join(TASKS)}, got {task!r}")
    if task != "pose":
        for dest, (flag, _, _) in ROT_FLAGS.items():
            if getattr(args, dest, None) is not None:
                raise ValueError(f"{flag} goes with --task pose (rotation gains)")
    return task


def task_arguments(args, robot, dt: float, q0=None) -> dict:
    """The task flags as the numpy controller's arguments (no JAX): {"task_kind",
    "rot_gains" ({k [rad/s], ks [1/s], rho0, rho_inf [rad], l [1/s]} or None), "rd"
    ((3, 3) or None), "k_n" ([1/s] or None), "q_n" ((nv,) or None)}. Pose: the rotation
    gains of ``robots.pose_defaults.rot_gains(robot, dt)`` overridden by the flags given,
    R_d = the hand's orientation at ``q0`` (default the robot's; MuJoCo C
    ``mj_kinematics``); ``--posture K_N``: k_n toward q0. ``ValueError`` naming the flag:
    those of ``task_from_args``, pose on an arm with < 6 joints, ρ0 of a rotation axis not
    above |e_o,i(0)| (the initial orientation error; 0 when R_d = R_e(q0)), rotation gains
    that ``control.pose.rot_gains`` refuses or beyond theorem1's discretisation limit
    k·π²·dt/(4ρ∞) ≤ 1."""
    import math

    import numpy as np

    from .. import robots
    from ..control import pose as pose_np
    from ..control import so3 as so3_np
    from ..core import theorem1
    from ..robots import pose_defaults

    task = task_from_args(args)
    rb = robots.get(robot)
    q0 = np.asarray(rb.q0 if q0 is None else q0, dtype=float)
    k_n = getattr(args, "posture", None)
    out = {
        "task_kind": task,
        "rot_gains": None,
        "rd": None,
        "k_n": None if k_n is None else float(k_n),
        "q_n": None if k_n is None else q0.copy(),
    }
    if task != "pose":
        return out
    nv = len(rb.kv_pattern)
    if nv < 6:
        raise ValueError(
            f"--task pose needs an arm with at least 6 joints (a 6-D task; rank J < 6 "
            f"otherwise): {rb.name} has {nv}; use --task position"
        )
    g = pose_defaults.rot_gains(rb, dt)
    for dest, (flag, field, _) in ROT_FLAGS.items():
        v = getattr(args, dest, None)
        if v is not None:
            if not math.isfinite(v):
                raise ValueError(f"{flag} must be finite, got {v}")
            g[field] = v
    rd = pose_defaults.site_rotation(rb, q0)
    e0 = np.abs(so3_np.log_map(pose_defaults.site_rotation(rb, q0) @ rd.T))
    if not np.all(g["rho0"] > e0):
        raise ValueError(
            f"--rho0-rot must be above the initial orientation error |e_o(0)| = "
            f"{e0.max():.3g} rad, got {g['rho0']:g} rad"
        )
    rot = {"k": g["k"], "ks": g["k_s"], "rho0": g["rho0"], "rho_inf": g["rho_inf"], "l": g["l"]}
    try:
        pose_np.rot_gains(rot)
    except ValueError as exc:
        raise ValueError(f"rotation gains (--k-rot ... --l-rot): {exc}") from None
    r = float(theorem1.discretisation_ratio(g["k"], g["rho_inf"], dt))
    if r > theorem1.DISCRETISATION_LIMIT:
        raise ValueError(
            f"--k-rot / --rho-inf-rot: k*pi^2*dt/(4*rho_inf) = {r:.3g} is above theorem1's "
            f"discretisation limit {theorem1.DISCRETISATION_LIMIT:g} at dt = {dt:g} s (the "
            f"loop rings): k_rot <= {g['k'] * theorem1.DISCRETISATION_LIMIT / r:.4g} rad/s"
        )
    return {**out, "rot_gains": rot, "rd": rd}


def apply_task(params, args, robot, dt: float):
    """(``params`` with ``Params.rot`` and ``Params.posture`` from the task flags
    (``task_arguments`` at ``params.q0``), the task name for ``Config.task``)."""
    import jax.numpy as jnp

    from ..core import law
    from ..core.types import Posture, Rotation

    a = task_arguments(args, robot, dt, q0=params.q0)
    dtype = jnp.asarray(params.gains.k).dtype
    if a["k_n"] is not None:
        post = Posture(k_n=jnp.asarray(a["k_n"], dtype), q_n=jnp.asarray(a["q_n"], dtype))
        params = params._replace(posture=post)
    g = a["rot_gains"]
    if g is not None:
        fields = {"k": "k", "k_s": "ks", "rho0": "rho0", "rho_inf": "rho_inf", "l": "l"}
        gains = law.Gains(**{f: jnp.asarray(g[key], dtype) for f, key in fields.items()})
        params = params._replace(rot=Rotation(gains=gains, rd=jnp.asarray(a["rd"], dtype)))
    return params, a["task_kind"]


def task_dict(params, task: str) -> dict:
    """The task, rotation gains and posture of ``params`` for the JSON outputs."""
    out = {"task": task}
    if params.rot is not None:
        g = params.rot.gains
        out["rot_gains"] = {f: float(getattr(g, f)) for f in g._fields}
    if params.posture is not None:
        out["posture_k_n"] = float(params.posture.k_n)
    return out
