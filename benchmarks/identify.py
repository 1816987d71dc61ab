"""Identification wall time and accuracy (``ppcr_jax.ident``) on 20 s logs at 1 kHz
recorded from hidden MuJoCo C plants (``ident.record``).

Default: the Panda and the LWR4+, payload 1.7 kg at (0.03, −0.02, 0.08) m with principal
moments (2, 3, 1)e-3 kg·m², viscous 0.02–0.1 N·m·s/rad and Coulomb 0.1–0.5 N·m per joint
(seeded), a 1-period delay, q noise 1e-5 rad, the default smooth-Coulomb width
(0.02 rad/s; the LWR4+'s light last link, h·c/(w·M₇₇) ≈ 12, sticks since the plant's
friction slope is implicit) and the LWR4+ once more at 0.1 rad/s.

``--sweep``: issue 21's range on both arms — payload 0.5 and 3 kg (com (0.03, −0.02,
0.08) and (−0.02, 0.04, 0.06) m), delay 0 and 2 periods, each plant's friction drawn
from its own seed, the default width — and whether each meets the acceptance (mass
within 3 %, com within 5 mm, friction within 10 %, delay exact).

Prints the estimates against the truth and the fit's wall time (recording not counted).

Usage: python benchmarks/identify.py [--sweep] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

COM_A = (0.03, -0.02, 0.08)
COM_B = (-0.02, 0.04, 0.06)
WIDE = 0.1  # [rad/s] a wider smooth Coulomb, the slope 5× less steep
MASS_REL, COM_TOL_M, FRICTION_REL = 0.03, 5e-3, 0.10  # the acceptance


def _one(name, mass, com, delay, width, seed):
    from ppcr_jax import robots
    from ppcr_jax.core import plant as cp
    from ppcr_jax.ident import identify, record

    nv = robots.get(name).load().nv
    rng = np.random.default_rng(seed)
    wk = {} if width is None else {"friction_width": width}
    P = cp.ideal(nv, np.float64, payload_mass=mass, payload_com=np.array(com),
                 payload_inertia=np.array([2e-3, 3e-3, 1e-3]),
                 viscous=rng.uniform(0.02, 0.1, nv), coulomb=rng.uniform(0.1, 0.5, nv),
                 delay=float(delay), q_noise=1e-5, **wk)  # fmt: skip
    P = type(P)(*(np.asarray(x, float) for x in P))
    log = record.record(name, P, duration=20.0)
    t0 = time.perf_counter()
    res = identify(name, log, max_delay=2, friction_width=width)
    wall = time.perf_counter() - t0
    r = {
        "robot": name,
        "payload_kg": mass,
        "true_delay": int(delay),
        "friction_width": round(float(P.friction_width), 6),
        "wall_s": wall,
        "mass_rel_err": res.payload_mass / mass - 1,
        "com_err_m": float(np.linalg.norm(res.payload_com - np.asarray(P.payload_com))),
        "delay": res.delay,
        "viscous_rel_err": (res.viscous / P.viscous - 1).tolist(),
        "coulomb_rel_err": (res.coulomb / P.coulomb - 1).tolist(),
        "residual_rms_Nm": res.residual_rms.tolist(),
        "unidentified": res.unidentified,
    }
    r["meets"] = bool(
        abs(r["mass_rel_err"]) <= MASS_REL
        and r["com_err_m"] <= COM_TOL_M
        and r["delay"] == r["true_delay"]
        and max(map(abs, r["viscous_rel_err"] + r["coulomb_rel_err"])) <= FRICTION_REL
    )
    return r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--sweep", action="store_true", help="payload 0.5/3 kg x delay 0/2")
    a = ap.parse_args(argv)
    if a.sweep:
        cases = [
            (name, mass, com, delay, None, seed)
            for name in ("panda", "lwr4plus")
            for seed, (mass, com, delay) in enumerate(
                [(0.5, COM_A, 0), (0.5, COM_B, 2), (3.0, COM_A, 2), (3.0, COM_B, 0)], start=10
            )
        ]
    else:
        cases = [
            ("panda", 1.7, COM_A, 1, None, 3),
            ("lwr4plus", 1.7, COM_A, 1, None, 3),
            ("lwr4plus", 1.7, COM_A, 1, WIDE, 3),
        ]
    rows = [_one(*c) for c in cases]
    if a.json:
        print(json.dumps(rows, indent=1))
    else:
        for r in rows:
            print(
                f"{r['robot']} {r['payload_kg']:g} kg, delay {r['true_delay']} "
                f"(w {r['friction_width']:g} rad/s): fit {r['wall_s']:.2f} s; "
                f"mass {100 * r['mass_rel_err']:+.3f} %, "
                f"com {1e3 * r['com_err_m']:.3f} mm, delay {r['delay']}; viscous "
                + " ".join(f"{100 * e:+.0f}%" for e in r["viscous_rel_err"])
                + "; Coulomb "
                + " ".join(f"{100 * e:+.1f}%" for e in r["coulomb_rel_err"])
                + ("" if r["meets"] else "  [does not meet the acceptance]")
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
