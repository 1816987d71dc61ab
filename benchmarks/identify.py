"""Identification wall time and accuracy (``ppcr_jax.ident``) on 20 s logs at 1 kHz
recorded from hidden MuJoCo C plants (``ident.record``): the Panda and the LWR4+, payload
1.7 kg at (0.03, −0.02, 0.08) m with principal moments (2, 3, 1)e-3 kg·m², viscous
0.02–0.1 N·m·s/rad and Coulomb 0.1–0.5 N·m per joint (seeded), a 1-period delay, q noise
1e-5 rad. Prints the estimates against the truth and the fit's wall time (recording not
counted).

Usage: python benchmarks/identify.py [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    from ppcr_jax import robots
    from ppcr_jax.core import plant as cp
    from ppcr_jax.ident import identify, record

    rows = []
    # (robot, the smooth Coulomb width w [rad/s]; None: core.plant's default 0.02): the
    # LWR4+ once more at 0.1 rad/s, where its joint 7 (M77 ~ 0.002 kg·m²) does not chatter
    for name, width in (("panda", None), ("lwr4plus", None), ("lwr4plus", 0.1)):
        nv = robots.get(name).load().nv
        rng = np.random.default_rng(3)
        wk = {} if width is None else {"friction_width": width}
        P = cp.ideal(nv, np.float64, payload_mass=1.7, payload_com=np.array([0.03, -0.02, 0.08]),
                     payload_inertia=np.array([2e-3, 3e-3, 1e-3]),
                     viscous=rng.uniform(0.02, 0.1, nv), coulomb=rng.uniform(0.1, 0.5, nv),
                     delay=1.0, q_noise=1e-5, **wk)  # fmt: skip
        P = type(P)(*(np.asarray(x) for x in P))
        log = record.record(name, P, duration=20.0)
        t0 = time.perf_counter()
        res = identify(name, log, max_delay=2, friction_width=width)
        wall = time.perf_counter() - t0
        rows.append(
            {
                "robot": name,
                "friction_width": round(float(P.friction_width), 6),
                "wall_s": wall,
                "mass_rel_err": res.payload_mass / 1.7 - 1,
                "com_err_m": float(np.linalg.norm(res.payload_com - np.asarray(P.payload_com))),
                "delay": res.delay,
                "viscous_rel_err": (res.viscous / P.viscous - 1).tolist(),
                "coulomb_rel_err": (res.coulomb / P.coulomb - 1).tolist(),
                "residual_rms_Nm": res.residual_rms.tolist(),
                "unidentified": res.unidentified,
            }
        )
    if a.json:
        print(json.dumps(rows, indent=1))
    else:
        for r in rows:
            print(
                f"{r['robot']} (w {r['friction_width']:g} rad/s): fit {r['wall_s']:.2f} s; "
                f"mass {100 * r['mass_rel_err']:+.3f} %, "
                f"com {1e3 * r['com_err_m']:.3f} mm, delay {r['delay']}; viscous "
                + " ".join(f"{100 * e:+.0f}%" for e in r["viscous_rel_err"])
                + "; Coulomb "
                + " ".join(f"{100 * e:+.1f}%" for e in r["coulomb_rel_err"])
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
