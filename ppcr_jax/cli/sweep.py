"""``ppcr sweep``: a grid over impact force × gains for any robot × scenario, chunked to
a zarr store (``ppcr_jax.sweep``).

The device count of a CPU is fixed when JAX starts, so ``--devices N`` acts first
(``runtime.set_host_devices``), then ``jax.distributed.initialize`` (``--coordinator``),
then any other JAX use.
"""

from __future__ import annotations

import json

import numpy as np

from .common import (
    ROT_FLAGS,
    STRATEGY_FLAGS,
    add_engine_arg,
    add_plant_arg,
    add_robot_args,
    add_strategy_args,
    add_task_args,
    check_engine,
    load_plant_spec,
    resolve_robot,
    task_from_args,
    warn_loop_limits,
)


def add_parser(subparsers):
    """Register ``ppcr sweep`` on an argparse subparsers object (sets ``func``)."""
    s = subparsers.add_parser(
        "sweep",
        help="batched grid over impact force x gains, chunked to zarr",
        description="Sweep a grid over impact force x gains; results in a zarr store "
        "(open with ppcr_jax.sweep.open). Values: start:stop:step (stop "
        "exclusive) or a comma list. Dimensions in the order: controller, "
        "axis, k, ks, rho0, rho-inf, l, kv, force.",
    )
    s.add_argument("out", metavar="OUT", help="output zarr store (a folder)")
    g = s.add_argument_group("swept parameters (default: --force 5:61:1 for a pulse)")
    g.add_argument("--controller", default=None, help="proposed,impedance,switched")
    g.add_argument("--axis", default=None, help="pulse axis list: x,y,z")
    g.add_argument("--k", default=None, help="k [m/s] (arm3 0.3, lwr4plus 0.4)")
    g.add_argument("--ks", default=None, help="k_s [1/s] (arm3 5, lwr4plus 3)")
    g.add_argument("--rho0", default=None, help="rho_0 [m] (arm3 0.02, lwr4plus 0.01)")
    g.add_argument("--rho-inf", dest="rho_inf", default=None, help="rho_inf [m] (1e-3, 5e-3)")
    g.add_argument("--l", default=None, help="l [1/s] (20)")
    g.add_argument(
        "--kv",
        default=None,
        help="a scale on the robot's K_v pattern, K_v = kv*pattern (arm3: pattern I, 15 = "
        "the paper's 15*I; lwr4plus: pattern diag(25,50,25,25,2.5,0.25,0.025), 1 = the "
        "paper's)",
    )
    g.add_argument("--force", default=None, help="F_E [N], e.g. 5:61:1")
    from .. import scenarios

    s.add_argument(
        "--scenario",
        default="pulse",
        help=f"{', '.join(scenarios.names())} (each brings its own defaults)",
    )
    add_robot_args(s)
    add_plant_arg(
        s,
        what="; every rollout runs the centre plant, or with --plant-samples N the grid "
        "gains a plant axis of N sampled plants",
    )
    s.add_argument(
        "--plant-samples",
        type=int,
        default=None,
        metavar="N",
        help="sweep over N plants sampled from --plant (a 'plant' dimension, indices 0..N-1; "
        "ppcr_jax.sweep.plants(spec) gives their leaves)",
    )
    s.add_argument("--plant-seed", type=int, default=0, help="the plant samples' seed (0)")
    add_strategy_args(s, ranges=True)
    add_engine_arg(s)
    add_task_args(s)
    s.add_argument(
        "--feedforward",
        default=None,
        help="full (law (28)) or gravity (u = -K_v s_q + G, the paper's LWR4+ test); "
        "default: the scenario's for the robot",
    )
    s.add_argument(
        "--duration", type=float, default=None, help="simulated time [s] (scenario's default)"
    )
    s.add_argument("--dt", type=float, default=1e-3, help="control period [s]")
    s.add_argument(
        "--pulse-on", type=float, default=None, help="pulse t_on [s] (robot's stiffness test)"
    )
    s.add_argument(
        "--pulse-off", type=float, default=None, help="pulse t_off [s] (robot's stiffness test)"
    )
    s.add_argument("--precision", default="float64", help="float64 or float32")
    s.add_argument("--max-memory", default="4GiB", help="budget per chunk (4GiB)")
    s.add_argument("--chunk", type=int, default=None, help="rollouts per chunk")
    s.add_argument(
        "--devices",
        type=int,
        default=None,
        help="CPU devices to shard over (sets XLA_FLAGS before JAX starts)",
    )
    s.add_argument("--resume", action="store_true", help="continue a killed sweep in OUT")
    s.add_argument(
        "--plot",
        nargs="?",
        const="",
        default=None,
        metavar="DIR",
        help="write threshold/stiffness maps (PNG) to DIR (default OUT_plots)",
    )
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    d = s.add_argument_group("several processes (jax.distributed)")
    d.add_argument(
        "--coordinator", default=None, metavar="HOST:PORT", help="coordinator address of process 0"
    )
    d.add_argument("--num-processes", type=int, default=None)
    d.add_argument("--process-id", type=int, default=None)
    s.set_defaults(func=cmd_sweep)
    return s


# The default grid when nothing is swept in a scenario with a force pulse [N].
DEFAULT_FORCES = "5:61:1"
_CLI_ORDER = ("controller", "axis", "k", "ks", "rho0", "rho_inf", "l", "kv", "force")


def _parse_range(text: str, flag: str) -> np.ndarray:
    """``checks.parse_range`` with every message naming the flag."""
    from ..core import checks

    try:
        return checks.parse_range(text, flag)
    except ValueError as exc:
        if flag in str(exc):
            raise
        raise ValueError(
            f"{flag} must be start:stop:step or a comma list of numbers, got {text!r}"
        ) from None


def cmd_sweep(args) -> int:
    """``ppcr sweep``. Order matters: XLA_FLAGS (``--devices``), then
    ``jax.distributed.initialize`` (``--coordinator``), then any other JAX use."""
    from .. import runtime
    from ..sweep import SweepSpec, dataset, runner
    from ..sweep.spec import CATEGORICAL, PRECISIONS

    if args.devices is not None:
        runtime.set_host_devices(args.devices)
    if args.coordinator is not None:
        if args.num_processes is None or args.process_id is None:
            raise ValueError("--coordinator needs --num-processes and --process-id")
        import jax

        jax.distributed.initialize(args.coordinator, int(args.num_processes), int(args.process_id))
    elif args.num_processes not in (None, 1):
        raise ValueError("--num-processes > 1 needs --coordinator HOST:PORT")
    if args.precision not in PRECISIONS:
        raise ValueError(f"--precision must be float64 or float32, got {args.precision!r}")
    runtime.configure(args.precision)
    from .. import scenarios

    axes = {}
    for name in _CLI_ORDER:
        text = getattr(args, name)
        if text is None:
            continue
        flag = "--" + name.replace("_", "-")
        if name in CATEGORICAL:
            vals = [v.strip() for v in str(text).split(",") if v.strip()]
            if not vals:
                raise ValueError(f"{flag} is empty: {text!r}")
            axes[name] = vals
        else:
            axes[name] = _parse_range(text, flag)
    if not axes and scenarios.get(args.scenario).force:
        axes["force"] = _parse_range(DEFAULT_FORCES, "--force")
    plant = None if args.plant is None else load_plant_spec(args.plant).to_dict()
    if args.plant_samples is not None:
        if plant is None:
            raise ValueError("--plant-samples goes with --plant")
        if args.plant_samples < 1:
            raise ValueError(f"--plant-samples must be >= 1, got {args.plant_samples}")
        axes["plant"] = np.arange(args.plant_samples, dtype=float)
    if args.plant_seed < 0:
        raise ValueError(f"--plant-seed must be >= 0, got {args.plant_seed}")
    strategy = args.strategy or "none"
    strategy_params = {}
    for leaf, flag in STRATEGY_FLAGS.items():
        text = getattr(args, f"strategy_{leaf}")
        if text is None:
            continue
        if strategy == "none":
            raise ValueError(f"{flag} goes with --strategy stop|retract")
        vals = _parse_range(text, flag)
        if vals.size == 1:
            strategy_params[leaf] = float(vals[0])
        else:
            axes[leaf] = vals
    task = task_from_args(args)
    rot = {f: getattr(args, d) for d, (_, f, _) in ROT_FLAGS.items()}
    rot = {f: v for f, v in rot.items() if v is not None}
    spec = SweepSpec(
        robot=resolve_robot(args, args.dt),
        scenario=args.scenario,
        duration=args.duration,
        dt=args.dt,
        precision=args.precision,
        axes=axes,
        pulse_t_on=args.pulse_on,
        pulse_t_off=args.pulse_off,
        feedforward=args.feedforward,
        plant=plant,
        plant_seed=args.plant_seed,
        strategy=strategy,
        strategy_params=strategy_params or None,
        engine=check_engine(args.engine),
        task=task,
        rot_gains=rot or None,
        posture=args.posture,
    )
    limits = spec.loop_limits if spec.max_delay else None
    warn_loop_limits(limits, "the grid's gains", "the plant's")
    res = runner.run(
        spec,
        args.out,
        max_memory=args.max_memory,
        devices=args.devices,
        resume=args.resume,
        progress=not args.no_progress,
        chunk=args.chunk,
    )
    import jax

    summary = {k: v for k, v in res.items() if k not in ("plan", "computed_chunks")}
    summary["computed_chunks"] = len(res["computed_chunks"])
    summary["process"] = jax.process_index()
    if limits is not None:
        summary["loop_limits"] = limits
    if args.plot is not None and jax.process_index() == 0:
        out_dir = args.plot or f"{str(args.out).rstrip('/')}_plots"
        summary["figures"] = [str(p) for p in dataset.plot(dataset.open(args.out), out_dir)]
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"wrote {res['out']}: {res['n_rollouts']:,} rollouts in {res['n_chunks']} "
            f"chunks ({summary['computed_chunks']} computed, {res['skipped_chunks']} "
            f"already done) in {res['seconds']:.1f} s, "
            f"{res['env_steps_per_s']:,.0f} env-steps/s"
            + (f"; {res['n_diverged']} diverged" if res["n_diverged"] is not None else "")
        )
        for p in summary.get("figures", []):
            print(f"wrote {p}")
    return 0
