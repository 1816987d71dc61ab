"""What the commands share: the one-line-error parser, the gain flags, JSON output."""

from __future__ import annotations

import argparse
import json
import math
import sys

__all__ = ["Parser", "add_gain_args", "apply_gains", "dumps", "parse_kv"]

KV_HELP = (
    "K_v [N m s/rad]: one number s gives K_v = s * the robot's K_v pattern (arm3: pattern I, "
    "default s = 15; lwr4plus: pattern diag(25,50,25,25,2.5,0.25,0.025), default s = 1); a "
    "comma list of one value per joint gives diag(list)"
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


def _strict(x):
    """NaN/inf → None (strict JSON has neither)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _strict(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_strict(v) for v in x]
    return x


def dumps(obj) -> str:
    """Strict JSON: non-finite floats are written as ``null``."""
    return json.dumps(_strict(obj), allow_nan=False)
