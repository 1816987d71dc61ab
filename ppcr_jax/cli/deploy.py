"""``ppcr deploy``: the tuned controller outside JAX (``ppcr_jax.deploy.Controller``) in
closed loop with a MuJoCo C plant paced at the control rate (``--sim``), with its
step-latency statistics.

``--franka`` (a Panda gains file): the same through the Franka adapter
(``deploy.franka.FrankaAdapter``: pylibfranka's torque callback, τ − G, libfranka's rate
limiter) against ``SimFrankaRobot`` — the callback a real arm runs, timed. ``--robot-ip
HOST``: that callback on a real arm through pylibfranka (an optional extra; without it,
one line and exit 2). The adapter is chosen by the flag, not by the file's robot, so
``ppcr deploy --gains panda.json --sim`` is the plain controller as before."""

from __future__ import annotations

from .common import add_task_args, dumps, task_arguments, task_from_args


def add_parser(sub) -> None:
    s = sub.add_parser(
        "deploy",
        help="run a gains file's controller (numpy on MuJoCo C) at the control rate",
        description="Run the proposed law of a ppcr tune --save file outside JAX: --sim runs "
        "it against a MuJoCo C plant of the same robot, paced at the file's control period, "
        "holding p_e(q0) with the robot's stiffness-test pulse, and prints step latency.",
    )
    s.add_argument("--gains", metavar="FILE", required=True, help="a ppcr tune --save file")
    s.add_argument("--sim", action="store_true", help="against a MuJoCo C plant")
    s.add_argument(
        "--franka",
        action="store_true",
        help="through the Franka adapter (pylibfranka's torque callback; a Panda gains file)",
    )
    s.add_argument(
        "--robot-ip",
        metavar="HOST",
        default=None,
        help="a real Franka arm through pylibfranka (pip install ppcr_jax[franka]); holds "
        "the arm's start for --duration",
    )
    s.add_argument(
        "--law",
        choices=("proposed", "impedance", "switched"),
        default="proposed",
        help="the law (proposed; the impedance baselines take the robot's K_p defaults)",
    )
    s.add_argument("--duration", type=float, default=3.0, help="simulated time [s] (3)")
    s.add_argument("--force", type=float, default=40.0, help="the pulse's amplitude [N] (40)")
    s.add_argument("--no-pace", action="store_true", help="run as fast as possible")
    s.add_argument("--no-limits", action="store_true", help="no torque / rate limits")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    add_task_args(s)
    s.set_defaults(func=cmd_deploy)


def _check_run_args(args) -> None:
    """One-line errors for the arm choice, the run's duration and the pulse's force."""
    import math

    if args.sim and args.robot_ip:
        raise ValueError("--sim and --robot-ip: a simulated or a real arm, not both")
    if not (args.sim or args.robot_ip):
        raise ValueError("--sim is required (or --robot-ip HOST for a real Franka arm)")
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration must be > 0 s, got {args.duration}")
    if not (math.isfinite(args.force) and args.force >= 0):
        raise ValueError(f"--force must be >= 0 N, got {args.force}")


def cmd_deploy(args) -> int:
    import math
    import time

    import mujoco
    import numpy as np

    from .. import robots
    from ..core import gainsfile
    from ..core.types import AXES

    _check_run_args(args)
    task = task_from_args(args)
    if args.robot_ip:
        from ..deploy.franka import _pylibfranka

        _pylibfranka()  # one line (ValueError) before anything is built
    d_file = gainsfile.load(args.gains)
    from_file = args.task is None and args.posture is None  # the file's task and posture
    if from_file:
        task = gainsfile.task_of(d_file)
    if args.franka or args.robot_ip:
        if task != "position" or args.posture is not None:
            raise ValueError("--task pose / --posture go with --sim (not the Franka adapter yet)")
        if from_file and d_file.get("posture_k_n") is not None:
            raise ValueError(
                f"--gains: {args.gains} has a posture term; it goes with --sim (not the "
                "Franka adapter yet)"
            )
        return _franka(args, d_file)
    if from_file:
        k_n = d_file.get("posture_k_n")
        pose_kw = {"task_kind": task, "k_n": None if k_n is None else float(k_n)}
    else:
        pose_kw = task_arguments(args, d_file["robot"], float(d_file["dt"]))
    if task == "pose" and args.law != "proposed":
        raise ValueError(f"--task pose runs --law proposed only, got {args.law!r}")
    ctrl = _controller(args, d_file, pose_kw)
    rb = robots.get(d_file["robot"])
    st = rb.stiffness
    direction = np.asarray(AXES[d_file.get("axis") or st.axis], float)
    m = rb.load()
    m.opt.timestep = ctrl.dt
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(rb.q0, float)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    J = np.zeros((3, m.nv))
    n = int(round(args.duration / ctrl.dt))
    lat = np.zeros(n)
    overrun = 0
    e_max = 0.0
    e_rot_max = 0.0
    faults = 0
    t_next = time.perf_counter()
    for i in range(n):
        t = i * ctrl.dt
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, J, None, sid)
        f = (
            0.5
            * args.force
            * (math.tanh(st.steepness * (t - st.t_on)) - math.tanh(st.steepness * (t - st.t_off)))
        )
        F = f * direction
        t0 = time.perf_counter_ns()
        tau = ctrl.step(t, d.qpos, d.qvel, F)
        lat[i] = (time.perf_counter_ns() - t0) / 1e3
        faults += ctrl.fault is not None
        e_max = max(e_max, float(np.abs(ctrl.e[:3]).max()))
        if task == "pose":
            e_rot_max = max(e_rot_max, float(np.abs(ctrl.e[3:]).max()))
        d.ctrl[:] = tau
        d.qfrc_applied[:] = J.T @ F
        mujoco.mj_step(m, d)
        if not args.no_pace:
            t_next += ctrl.dt
            now = time.perf_counter()
            if now > t_next:
                overrun += 1
                t_next = now
            else:
                while time.perf_counter() < t_next:
                    pass
    out = {
        "robot": rb.name,
        "gains": str(args.gains),
        "steps": n,
        "period_us": ctrl.dt * 1e6,
        "latency_us": _latency_us(lat),
        "overruns": overrun if not args.no_pace else None,
        "max_abs_e_m": e_max,
        "faults": faults,
        "limits": not args.no_limits,
        "law": args.law,
        "task": task,
        "max_abs_e_rot_rad": e_rot_max if task == "pose" else None,
        "posture_k_n": pose_kw["k_n"],
    }
    if args.json:
        print(dumps(out))
    else:
        lt = out["latency_us"]
        print(
            f"{rb.name} ({task} task): {n:,} periods of {ctrl.dt * 1e3:g} ms against a "
            "MuJoCo C plant "
            f"({'paced' if not args.no_pace else 'unpaced'}); Controller.step median "
            f"{lt['median']:.1f} us, p99 {lt['p99']:.1f} us, max {lt['max']:.1f} us"
            + (f"; {overrun} overruns" if not args.no_pace else "")
        )
        print(f"max |e_i| {e_max:.3e} m under a {args.force:g} N pulse; {faults} faulted steps")
        if task == "pose":
            print(f"max |e_o,i| {e_rot_max:.3e} rad (rotation axes)")
    return 0


def _controller(args, d_file, pose_kw):
    """The file's controller (``Controller.from_gains``: the file's task, rotation gains, R_d
    and posture when no task flag is given); with ``--task pose`` or
    ``--posture``, the same arguments (the file's gains, K_v, dt, strategy; hold p_e(q0);
    the robot's feed-forward and λ) plus the pose task's and posture's (``pose_kw``:
    ``cli.common.task_arguments``)."""
    from .. import robots
    from ..deploy import Controller

    lim = not args.no_limits
    if args.task is None and args.posture is None:  # the file's task, rotation gains, posture
        return Controller.from_gains(args.gains, limits=lim, law=args.law)
    if pose_kw["task_kind"] == "position" and pose_kw["k_n"] is None:
        return Controller.from_gains(args.gains, limits=lim, law=args.law, task_kind="position")
    rb = robots.get(d_file["robot"])
    g = d_file["gains"]
    st = d_file.get("strategy") or {"name": "none"}
    p = rb.hold_point()
    return Controller(
        rb,
        g,
        d_file.get("kv_vector") or rb.kv_vector(float(g["kv"])),
        (p, p, 1.0),
        float(d_file["dt"]),
        rb.stiffness.feedforward,
        float(rb.damping),
        1.0,
        lim,
        st["name"],
        {k: v for k, v in st.items() if k != "name"},
        args.law,
        None,
        **pose_kw,
    )


def _latency_us(lat) -> dict:
    """Median, p99 and max of the step latencies ``lat`` [µs]."""
    import numpy as np

    return {
        "median": float(np.median(lat)),
        "p99": float(np.percentile(lat, 99)),
        "max": float(lat.max()),
    }


def _franka(args, d_file) -> int:
    """--franka / --robot-ip: the Franka adapter's callback, in simulation or on the arm."""
    import math

    import numpy as np

    from .. import robots
    from ..core.types import AXES
    from ..deploy.franka import (
        FrankaAdapter,
        SimFrankaRobot,
        SimTorques,
        control_loop,
        run_real,
    )

    if d_file["robot"] != "panda":
        raise ValueError(
            f"--franka: {args.gains} holds gains of robot {d_file['robot']!r}; the Franka "
            "adapter drives the Panda"
        )
    lim = not args.no_limits
    adapter = FrankaAdapter.from_gains(args.gains, law=args.law, limit_rate=lim, saturate=lim)
    dt = adapter.ctrl.dt
    lat = np.full(int(round(args.duration / dt)) + 2, np.nan)
    if args.robot_ip:
        try:
            n = run_real(adapter, args.robot_ip, args.duration, lat)
        except Exception as exc:  # libfranka's (network, reflex, realtime): one line
            if not type(exc).__module__.startswith("pylibfranka"):
                raise
            msg = " ".join(str(exc).split())
            raise ValueError(f"--robot-ip {args.robot_ip}: {type(exc).__name__}: {msg}") from None
        overruns, target = None, f"Franka arm at {args.robot_ip}"
    else:
        st = robots.get("panda").stiffness
        direction = np.asarray(AXES[d_file.get("axis") or st.axis], float)
        s, A = st.steepness, args.force

        def force(t, p):
            return (
                0.5 * A * (math.tanh(s * (t - st.t_on)) - math.tanh(s * (t - st.t_off)))
            ) * direction

        robot = SimFrankaRobot("panda", dt=dt, force=force, pace=not args.no_pace)
        n = control_loop(adapter, robot, SimTorques, args.duration, lat)
        overruns = robot.overruns if not args.no_pace else None
        target = "SimFrankaRobot (MuJoCo C plant, " + ("paced)" if not args.no_pace else "unpaced)")
    lat = lat[: min(n, len(lat))]
    out = {
        "robot": "panda",
        "gains": str(args.gains),
        "adapter": "franka",
        "target": "real" if args.robot_ip else "sim",
        "steps": n,
        "period_us": dt * 1e6,
        "latency_us": _latency_us(lat),
        "overruns": overruns,
        "max_abs_e_m": adapter.max_abs_e,
        "faults": adapter.faults,
        "rate_limited_periods": adapter.rate_limited_periods,
        "saturated_periods": adapter.saturated_periods,
        "limits": lim,
        "law": args.law,
    }
    if args.json:
        print(dumps(out))
    else:
        lt = out["latency_us"]
        print(
            f"panda via the Franka adapter: {n:,} periods of {dt * 1e3:g} ms against {target}; "
            f"callback median {lt['median']:.1f} us, p99 {lt['p99']:.1f} us, "
            f"max {lt['max']:.1f} us" + (f"; {overruns} overruns" if overruns is not None else "")
        )
        print(
            f"max |e_i| {adapter.max_abs_e:.3e} m"
            + (f" under a {args.force:g} N pulse" if not args.robot_ip else "")
            + f"; {adapter.faults} faulted, {adapter.rate_limited_periods} rate-limited, "
            f"{adapter.saturated_periods} saturated periods"
        )
    return 0
