"""``ppcr identify`` (the plant from a log: payload, friction, delay) and ``ppcr excite``
(an exciting joint trajectory to record that log along)."""

from __future__ import annotations

import json

from .common import add_robot_args, dumps, resolve_robot


def add_parser(sub) -> None:
    s = sub.add_parser(
        "identify",
        help="identify the plant (payload, friction, delay) from a robot log",
        description="Fit the payload's inertial parameters, the joints' viscous and Coulomb "
        "friction and the control delay to a log (CSV: t, q1..qn, dq1..dqn optional, "
        "tau1..taun = the commanded torque; or NPZ with t, q, tau, dq) by inverse-dynamics "
        "least squares on the robot's model, with standard errors; writes a plant file "
        "that --plant accepts (ppcr_jax.ident.fit).",
    )
    s.add_argument("log", metavar="LOG", help="the log (.csv, .npz or a ROS 2 bag)")
    s.add_argument("--topic", default=None, help="a bag's JointState topic (its first)")
    add_robot_args(s)
    s.add_argument("--fit", default="payload,friction,delay", help="payload,friction,delay")
    s.add_argument("--max-delay", type=int, default=2, help="delays searched: 0..D periods")
    s.add_argument("--cutoff", type=float, default=None, help="low-pass of q and tau [Hz] (10)")
    s.add_argument("--friction-width", type=float, default=None, help="tanh width [rad/s]")
    s.add_argument("--out", metavar="FILE", default=None, help="write the plant file (JSON)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_identify)
    e = sub.add_parser(
        "excite",
        help="an exciting joint trajectory (finite Fourier series) as CSV",
        description="Write a joint trajectory t, q1..qn, dq1..dqn, ddq1..ddqn (finite Fourier "
        "series inside the joint ranges and half the speed limits) to run on the arm and "
        "record a log for ppcr identify (ppcr_jax.ident.excite).",
    )
    add_robot_args(e)
    e.add_argument("--duration", type=float, default=20.0, help="[s] (20)")
    e.add_argument("--dt", type=float, default=1e-3, help="sample period [s] (0.001)")
    e.add_argument("--seed", type=int, default=0, help="the coefficients' seed")
    e.add_argument(
        "--candidates",
        type=int,
        default=16,
        help="draws (seeds seed..seed+N-1) of which the best-conditioned is written (16; 1: "
        "the seed's draw)",
    )
    e.add_argument("--out", metavar="FILE", required=True, help="the CSV to write")
    e.set_defaults(func=cmd_excite)


def cmd_identify(args) -> int:
    from .. import robots
    from ..ident import identify, read
    from ..ident.fit import CUTOFF_HZ

    robot = resolve_robot(args)
    m = robots.get(robot).load()
    names = [m.joint(j).name for j in range(m.njnt)]
    log = read(args.log, topic=args.topic, joint_names=names)
    res = identify(
        robot,
        log,
        args.fit,
        max_delay=args.max_delay,
        cutoff_hz=CUTOFF_HZ if args.cutoff is None else args.cutoff,
        friction_width=args.friction_width,
    )
    out = res.to_dict()
    out["plant_file"] = res.plant_spec()
    if args.out:
        try:
            with open(args.out, "w") as f:
                f.write(json.dumps(out["plant_file"], indent=1) + "\n")
        except OSError as exc:
            raise ValueError(f"--out: cannot write {args.out}: {exc.strerror}") from None
        out["wrote"] = args.out
    if args.json:
        print(dumps(out))
        return 0
    print(f"{res.robot}: {res.samples} samples, fit {','.join(res.fit)}, {res.seconds:.1f} s")
    if res.payload_mass is not None:
        c, cs = res.payload_com, res.payload_com_se
        print(
            f"payload {res.payload_mass:.4g} ± {res.payload_mass_se:.2g} kg, com "
            f"({c[0]:.4f}, {c[1]:.4f}, {c[2]:.4f}) ± ({cs[0]:.1e}, {cs[1]:.1e}, {cs[2]:.1e}) m"
        )
    if res.viscous is not None:
        print("viscous [N m s/rad]: " + ", ".join(f"{v:.3g}" for v in res.viscous))
        print("coulomb [N m]:       " + ", ".join(f"{v:.3g}" for v in res.coulomb))
    print(f"delay {res.delay} periods (residual per delay: "
          + ", ".join(f"{k}: {v:.4g}" for k, v in res.delay_rss.items()) + ")")  # fmt: skip
    print("residual rms per joint [N m]: " + ", ".join(f"{r:.2g}" for r in res.residual_rms))
    for u in res.unidentified:
        print(f"note: {u}")
    if args.out:
        print(f"wrote {args.out}")
    return 0


def cmd_excite(args) -> int:
    import math

    import numpy as np

    from .. import robots
    from ..ident.excite import optimised_trajectory

    if not (isinstance(args.candidates, int) and args.candidates >= 1):
        raise ValueError(f"--candidates must be a whole number >= 1, got {args.candidates}")
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration must be > 0 s, got {args.duration}")
    if not (math.isfinite(args.dt) and args.dt > 0):
        raise ValueError(f"--dt must be > 0 s, got {args.dt}")
    rb = robots.get(resolve_robot(args, args.dt))
    t = np.arange(int(round(args.duration / args.dt))) * args.dt
    q, dq, ddq, info = optimised_trajectory(rb, t, candidates=args.candidates, seed=args.seed)
    n = q.shape[1]
    cols = ["t"] + [f"{p}{k + 1}" for p in ("q", "dq", "ddq") for k in range(n)]
    try:
        np.savetxt(args.out, np.hstack([t[:, None], q, dq, ddq]), delimiter=",",
                   header=",".join(cols), comments="", fmt="%.12g")  # fmt: skip
    except OSError as exc:
        raise ValueError(f"--out: cannot write {args.out}: {exc.strerror}") from None
    print(
        f"wrote {args.out}: {t.size} samples of {rb.name}'s excitation ({args.duration:g} s; "
        f"seed {info['seed']}, the best-conditioned of {args.candidates}: condition "
        f"{info['condition']:.3g}, worst {max(info['conditions']):.3g})"
    )
    return 0
