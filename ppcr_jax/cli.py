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
    g = p.add_argument_group("gains (defaults: the paper's section 4.1)")
    g.add_argument("--k", type=float, default=None, help="k of (27) [m/s] (0.3)")
    g.add_argument("--ks", type=float, default=None, help="k_s [1/s] (5)")
    g.add_argument("--rho0", type=float, default=None, help="rho_0 [m] (0.02)")
    g.add_argument("--rho-inf", type=float, default=None, help="rho_inf [m] (1e-3)")
    g.add_argument("--l", type=float, default=None, help="l [1/s] (20)")
    g.add_argument("--kv", type=float, default=None, help="K_v = kv*I [N m s/rad] (15)")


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

        upd["kv"] = np.full(np.shape(params.kv), args.kv)
    return sim.replace(params, **upd) if upd else params


def cmd_stiffness(args) -> int:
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
    m, params, site = ex.setup(args.robot, dt=args.dt, dtype=dtype)
    params = _apply_gains(params, args)
    law.validate_gains(params.gains)
    res = ex.stiffness_curve(m, params, forces, args.axis, site=site, duration=args.duration)
    out = {
        "threshold_N": res.threshold_N,
        "threshold_bracket_N": list(res.threshold_bracket),
        "K_nominal_N_per_m": res.K_nominal_N_per_m,
        "K_reaction_N_per_m": res.K_reaction_N_per_m,
        "rollouts": res.n_rollouts,
        "rows": res.rows(),
    }
    if args.plot:
        sel = [
            float(np.clip(10.0, forces[0], forces[-1])),
            float(np.clip(40.0, forces[0], forces[-1])),
        ]
        cfg = sim.Config(n_steps=int(round(args.duration / args.dt)), site=site)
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
        paths = [
            plots.fig_errors(cases, os.path.join(args.plot, "fig4_errors.png")),
            plots.fig_efforts(cases, os.path.join(args.plot, "fig5_efforts.png")),
            plots.fig_stiffness(res, os.path.join(args.plot, "fig6_stiffness.png")),
        ]
        out["figures"] = [str(p) for p in paths]
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{'F_E [N]':>8} {'max|xi|':>9} {'max|e| [m]':>11} {'K [N/m]':>10}  mode")
        for r in out["rows"]:
            flag = "  DIVERGED" if r["diverged"] else ""
            print(
                f"{r['F_N']:8.2f} {r['max_abs_xi']:9.3f} {r['max_abs_e_m']:11.3e} "
                f"{r['K_N_per_m']:10.1f}  {r['mode']}{flag}"
            )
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
    s = sub.add_parser("stiffness", help="apparent stiffness vs impact force (paper Fig. 6)")
    s.add_argument("--forces", default="5:61:1", help="start:stop:step or list [N]")
    s.add_argument("--axis", default="x", help="x, y or z")
    s.add_argument("--robot", default="arm3", help="arm3 or lwr4plus")
    s.add_argument("--dt", type=float, default=1e-3, help="control period [s]")
    s.add_argument("--duration", type=float, default=3.0, help="simulated time [s]")
    s.add_argument("--precision", choices=("float64", "float32"), default="float64")
    _gain_args(s)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--plot", metavar="DIR", default=None, help="write Figs. 4-6 as PNG")
    s.set_defaults(func=cmd_stiffness)
    r = sub.add_parser("reproduce", help="the paper's simulation section: figures + report")
    r.add_argument("--out", default="ppcr-reproduction", help="output folder")
    r.add_argument("--quick", action="store_true", help="coarse grids (about 2 min)")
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
