"""``ppcr deploy``: the tuned controller outside JAX (``ppcr_jax.deploy.Controller``) in
closed loop with a MuJoCo C plant paced at the control rate (``--sim``), with its
step-latency statistics. (The pylibfranka adapter for a real Franka arm is not built.)"""

from __future__ import annotations

from .common import dumps


def add_parser(sub) -> None:
    s = sub.add_parser(
        "deploy",
        help="run a gains file's controller (numpy on MuJoCo C) at the control rate",
        description="Run the proposed law of a ppcr tune --save file outside JAX: --sim runs "
        "it against a MuJoCo C plant of the same robot, paced at the file's control period, "
        "holding p_e(q0) with the robot's stiffness-test pulse, and prints step latency.",
    )
    s.add_argument("--gains", metavar="FILE", required=True, help="a ppcr tune --save file")
    s.add_argument("--sim", action="store_true", help="against a MuJoCo C plant (required)")
    s.add_argument("--duration", type=float, default=3.0, help="simulated time [s] (3)")
    s.add_argument("--force", type=float, default=40.0, help="the pulse's amplitude [N] (40)")
    s.add_argument("--no-pace", action="store_true", help="run as fast as possible")
    s.add_argument("--no-limits", action="store_true", help="no torque / rate limits")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_deploy)


def cmd_deploy(args) -> int:
    import math
    import time

    import mujoco
    import numpy as np

    from .. import robots
    from ..core import gainsfile
    from ..core.types import AXES
    from ..deploy import Controller

    if not args.sim:
        raise ValueError("--sim is required: the pylibfranka adapter for a real arm is not built")
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration must be > 0 s, got {args.duration}")
    if not (math.isfinite(args.force) and args.force >= 0):
        raise ValueError(f"--force must be >= 0 N, got {args.force}")
    d_file = gainsfile.load(args.gains)
    ctrl = Controller.from_gains(args.gains, limits=not args.no_limits)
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
        t0 = time.perf_counter_ns()
        tau = ctrl.step(t, d.qpos, d.qvel)
        lat[i] = (time.perf_counter_ns() - t0) / 1e3
        faults += ctrl.fault is not None
        e_max = max(e_max, float(np.abs(ctrl.e).max()))
        d.ctrl[:] = tau
        d.qfrc_applied[:] = J.T @ (f * direction)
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
        "latency_us": {
            "median": float(np.median(lat)),
            "p99": float(np.percentile(lat, 99)),
            "max": float(lat.max()),
        },
        "overruns": overrun if not args.no_pace else None,
        "max_abs_e_m": e_max,
        "faults": faults,
        "limits": not args.no_limits,
    }
    if args.json:
        print(dumps(out))
    else:
        lt = out["latency_us"]
        print(
            f"{rb.name}: {n:,} periods of {ctrl.dt * 1e3:g} ms against a MuJoCo C plant "
            f"({'paced' if not args.no_pace else 'unpaced'}); Controller.step median "
            f"{lt['median']:.1f} us, p99 {lt['p99']:.1f} us, max {lt['max']:.1f} us"
            + (f"; {overrun} overruns" if not args.no_pace else "")
        )
        print(f"max |e_i| {e_max:.3e} m under a {args.force:g} N pulse; {faults} faulted steps")
    return 0
