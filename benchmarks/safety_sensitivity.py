"""Which gains move the collision forces: the Panda's derived gains, one gain changed at
a time, a clamped hand at 0.1 m/s (``scenarios.collision``). Backs the design of
``tuning.safety`` (the quasi-static force follows k_s and K_v — the gains that set the
reaction stiffness — not k or ρ∞). Prints the peak transient and quasi-static forces and
their ratios to the derived gains' values.

Usage: python benchmarks/safety_sensitivity.py [ROBOT] [SPEED]   (default panda 0.1)
"""

from __future__ import annotations

import sys

import jax

import ppcr_jax  # noqa: F401  (the XLA CPU flag before JAX starts)

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from ppcr_jax import engine, robots  # noqa: E402
from ppcr_jax.analysis import safety  # noqa: E402
from ppcr_jax.core.types import replace  # noqa: E402


def main(robot="panda", speed=0.1) -> int:
    rb = robots.get(robot)
    m = engine.make_model(rb.load(), jnp.float64, dt=1e-3)
    base = rb.params(jnp.float64)
    g = rb.gains
    cases = {
        "derived": {},
        "k x 1/2": {"gains.k": g["k"] / 2},
        "k x 3/4": {"gains.k": g["k"] * 0.75},
        "rho_inf x 1.5": {"gains.rho_inf": g["rho_inf"] * 1.5},
        "k_s x 3": {"gains.k_s": 3 * g["k_s"]},
        "k_s x 1/3": {"gains.k_s": g["k_s"] / 3},
        "K_v x 1/2": {"kv": np.asarray(base.kv) / 2},
        "l = 1": {"gains.l": 1.0},
    }
    ref = None
    print(f"{robot}, clamped hand at {speed:g} m/s (peak transient, quasi-static [N]; ratio)")
    for name, upd in cases.items():
        r = safety.collide(m, rb, replace(base, **upd), [float(speed)], "hand", dt=1e-3)
        pt, qs = float(r.peak_transient_N[0]), float(r.quasi_static_N[0])
        ref = ref or (pt, qs)
        print(f"  {name:>14}: {pt:8.1f} ({pt / ref[0]:.3f})  {qs:8.1f} ({qs / ref[1]:.3f})")
    return 0


if __name__ == "__main__":
    args = sys.argv[1:]
    raise SystemExit(main(args[0] if args else "panda", float(args[1]) if len(args) > 1 else 0.1))
