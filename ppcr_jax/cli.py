"""``ppcr`` — the command line. Thin: parse, call the library, print or write.

Bad input prints one line ``ppcr: error: ...`` on stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        sys.stderr.write(f"ppcr: error: {message}\n")
        raise SystemExit(2)


# XLA's CPU fusion emitters make MJX's kinematics of the 7-link LWR4+ ~350x slower
# (508 ms vs 2.1 ms per call, measured); read by XLA when its backend starts.
XLA_CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"


def _xla_flags():
    if XLA_CPU_FLAG not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + XLA_CPU_FLAG).strip()


def _jax_setup(precision: str = "float64"):
    _xla_flags()
    import jax

    if precision == "float64":
        jax.config.update("jax_enable_x64", True)
    cache = os.environ.get("PPCR_JAX_CACHE", os.path.expanduser("~/.cache/ppcr_jax"))
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return jax


def _gain_args(p: argparse.ArgumentParser):
    g = p.add_argument_group(
        "gains (defaults: the robot's paper case, sim.default_params: arm3 section 4.1, "
        "lwr4plus section 4.2)"
    )
    g.add_argument("--k", type=float, default=None, help="k of (27) [m/s] (arm3 0.3, lwr 0.4)")
    g.add_argument("--ks", type=float, default=None, help="k_s [1/s] (arm3 5, lwr 3)")
    g.add_argument("--rho0", type=float, default=None, help="rho_0 [m] (arm3 0.02, lwr 0.01)")
    g.add_argument("--rho-inf", type=float, default=None, help="rho_inf [m] (arm3 1e-3, lwr 5e-3)")
    g.add_argument("--l", type=float, default=None, help="l [1/s] (20)")
    g.add_argument(
        "--kv",
        default=None,
        help="joint damping K_v [N m s/rad]: one number v gives K_v = v*I (every joint), a "
        "comma list of one value per joint gives diag(list) (arm3: 15 = 15*I; lwr4plus: "
        "25,50,25,25,2.5,0.25,0.025, the paper's 4.2 diagonal)",
    )


def _parse_kv(text: str, nv: int):
    import numpy as np

    try:
        vals = np.array([float(v) for v in str(text).split(",") if v.strip()])
    except ValueError:
        raise ValueError(
            f"--kv must be a number or a comma list of numbers, got {text!r}"
        ) from None
    if vals.size == 1:
        return np.full(nv, vals[0])
    if vals.size != nv:
        raise ValueError(
            f"--kv needs 1 value (K_v = v*I) or {nv} (one per joint), got {vals.size}: {text!r}"
        )
    return vals


def _apply_gains(params, args):
    from . import sim

    table = {
        "k": "gains.k",
        "ks": "gains.k_s",
        "rho0": "gains.rho0",
        "rho_inf": "gains.rho_inf",
        "l": "gains.l",
    }
    upd = {path: getattr(args, a) for a, path in table.items() if getattr(args, a) is not None}
    if args.kv is not None:
        import numpy as np

        upd["kv"] = _parse_kv(args.kv, int(np.shape(params.kv)[0]))
    return sim.replace(params, **upd) if upd else params


def _stiffness_defaults(args):
    """Fill the robot-specific defaults (``experiments.STIFFNESS_DEFAULTS``) left unset."""
    from . import experiments as ex

    d = ex.STIFFNESS_DEFAULTS[args.robot]
    for name in ("forces", "axis", "duration", "feedforward"):
        if getattr(args, name) is None:
            setattr(args, name, d[name])
    return d["mode_axes"]


def cmd_stiffness(args) -> int:
    mode_axes = _stiffness_defaults(args)
    _jax_setup(args.precision)
    import jax.numpy as jnp
    import numpy as np

    from . import experiments as ex
    from . import law, plots, sim

    forces = ex.parse_range(args.forces, "--forces")
    if args.axis not in ex.AXES:
        raise ValueError(f"--axis must be one of x, y, z, got {args.axis!r}")
    dtype = jnp.float64 if args.precision == "float64" else jnp.float32
    if args.dt <= 0:
        raise ValueError(f"--dt must be > 0 s, got {args.dt}")
    if not args.duration > 0:
        raise ValueError(f"--duration must be > 0 s, got {args.duration}")
    m, params, site = ex.setup(args.robot, dt=args.dt, dtype=dtype)
    params = _apply_gains(params, args)
    law.validate_gains(params.gains)
    t_off = float(params.impact.t_off)
    if not args.duration > t_off:
        raise ValueError(
            f"--duration must be longer than the pulse (it ends at {t_off:g} s on "
            f"{args.robot}), got {args.duration:g} s"
        )
    sim.check_discretisation(params.gains.k, params.gains.rho_inf, args.dt)
    res = ex.stiffness_curve(
        m,
        params,
        forces,
        args.axis,
        site=site,
        duration=args.duration,
        feedforward=args.feedforward,
        mode_axes=mode_axes,
    )
    out = {
        "threshold_N": res.threshold_N,
        "threshold_bracket_N": list(res.threshold_bracket),
        "K_nominal_N_per_m": res.K_nominal_N_per_m,
        "K_reaction_N_per_m": res.K_reaction_N_per_m,
        "rollouts": res.n_rollouts,
        "rows": res.rows(),
        "robot": args.robot,
        "axis": args.axis,
        "feedforward": args.feedforward,
        "mode_axes": mode_axes,
        "duration_s": args.duration,
        "kv": np.asarray(params.kv).tolist(),
    }
    if args.plot:
        sel = [
            float(np.clip(10.0, forces[0], forces[-1])),
            float(np.clip(40.0, forces[0], forces[-1])),
        ]
        cfg = sim.Config(
            n_steps=int(round(args.duration / args.dt)), site=site, feedforward=args.feedforward
        )
        batch = sim.replace(
            sim.broadcast(sim.replace(params, **{"impact.direction": ex.AXES[args.axis]}), 2),
            **{"impact.amplitude": np.array(sel)},
        )
        obs = sim.rollout_batch(m, batch, cfg).obs
        import jax

        cases = [
            (
                f"F_E = {f:g} N ({res.modes[int(np.argmin(np.abs(forces - f)))]} mode)",
                jax.tree_util.tree_map(lambda x, i=i: np.asarray(x[i]), obs),
            )
            for i, f in enumerate(sel)
        ]
        if args.robot == "arm3":
            titles = (
                "Position error responses (paper Fig. 4)",
                "Control efforts (paper Fig. 5)",
                "Apparent stiffness vs impact force (paper Fig. 6)",
            )
        else:
            what = f"{args.robot}, {args.axis}-push, {args.feedforward} feed-forward"
            titles = (
                f"Position errors ({what}; cf. paper Fig. 10)",
                f"Control efforts ({what})",
                f"Apparent stiffness vs push force ({what})",
            )
        paths = [
            plots.fig_errors(cases, os.path.join(args.plot, "fig4_errors.png"), titles[0]),
            plots.fig_efforts(cases, os.path.join(args.plot, "fig5_efforts.png"), titles[1]),
            plots.fig_stiffness(res, os.path.join(args.plot, "fig6_stiffness.png"), titles[2]),
        ]
        out["figures"] = [str(p) for p in paths]
    if args.json:
        print(json.dumps(out))
    else:
        by = "any axis" if mode_axes == "any" else "the force axis"
        print(
            f"{args.robot}: {args.axis}-pulses, {args.feedforward} feed-forward, "
            f"{args.duration:g} s, mode from {by}"
        )
        print(
            f"{'F_E [N]':>8} {'max|xi|':>9} {'max|xi_i|':>10} {'max|e| [m]':>11} "
            f"{'K [N/m]':>10}  mode"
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
            f"F >= {ex.REACTION_MIN_FORCE_N:g} N): {res.K_reaction_N_per_m:,.0f} N/m"
        )
        for p in out.get("figures", []):
            print(f"wrote {p}")
    return 0


def cmd_reproduce(args) -> int:
    _jax_setup("float64")
    import pathlib

    from . import reproduce

    out = pathlib.Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    mt = reproduce.run(out, quick=args.quick, progress=not args.no_progress)
    print((out / "report.md").read_text())
    print(f"wrote {out}/ (figures, metrics.json, report.md) in {mt['seconds']:.0f} s")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="ppcr", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    from . import sweep as _sweep  # imports no JAX: --devices must act before JAX starts

    _sweep.add_parser(sub)
    from . import tuning as _tuning  # imports JAX lazily, on the first tuning call

    _tuning.add_parser(sub)
    s = sub.add_parser(
        "stiffness",
        help="apparent stiffness vs impact force (paper Fig. 6; LWR4+: section 4.2)",
        description="Apparent stiffness F_E/max|e| vs pulse amplitude, modes and the "
        "nominal-mode threshold. Defaults depend on --robot: arm3 = the paper's Fig. 6 "
        "(x-pulses 5:61:1 N at 0.95-1.05 s, 3 s, full feed-forward (28), mode from the "
        "force axis); lwr4plus = the section 4.2 push test (y-pushes 5:61:5 N at 0.5-0.8 s "
        "holding p_d = [-0.431, 0.6, 0.5] m, 1.5 s, gravity-only feed-forward "
        "u = -K_v s_q + G, mode from any axis).",
    )
    s.add_argument("--robot", default="arm3", choices=("arm3", "lwr4plus"), help="robot")
    s.add_argument(
        "--forces", default=None, help="start:stop:step or list [N] (arm3 5:61:1, lwr 5:61:5)"
    )
    s.add_argument("--axis", default=None, help="x, y or z (arm3 x, lwr4plus y)")
    s.add_argument("--dt", type=float, default=1e-3, help="control period [s]")
    s.add_argument(
        "--duration", type=float, default=None, help="simulated time [s] (arm3 3, lwr 1.5)"
    )
    s.add_argument(
        "--feedforward",
        choices=("full", "gravity"),
        default=None,
        help="full = law (28); gravity = the paper's experimental u = -K_v s_q + G "
        "(default: arm3 full, lwr4plus gravity)",
    )
    s.add_argument("--precision", choices=("float64", "float32"), default="float64")
    _gain_args(s)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--plot", metavar="DIR", default=None, help="write Figs. 4-6 as PNG")
    s.set_defaults(func=cmd_stiffness)
    r = sub.add_parser(
        "reproduce", help="the paper's sections 4.1 and 4.2 (simulated LWR4+): figures + report"
    )
    r.add_argument("--out", default="ppcr-reproduction", help="output folder")
    r.add_argument(
        "--quick",
        action="store_true",
        help="coarse grids; LWR4+ with the gravity-only feed-forward alone (about 2-3 min)",
    )
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_reproduce)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        sys.stderr.write(f"ppcr: error: {exc}\n")
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
