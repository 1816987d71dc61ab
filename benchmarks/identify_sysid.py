"""Our identification (``ppcr_jax.ident.identify``) next to ``mujoco.sysid`` on the same
logs (issue 21's acceptance): estimates, errors and fit wall time of both, per robot, log
and starting point.

The logs (``ident.record``, 20 s at 1 kHz from the hidden MuJoCo C plant): a 1.7 kg
payload at (0.03, −0.02, 0.08) m in the site (flange) frame with principal moments
(2, 3, 1)e-3 kg·m², a 1-period command delay and q noise 1e-5 rad (the issue's reference
setting; log "payload"), and the same plus viscous 0.02–0.1 N·m·s/rad and Coulomb 0.1–0.5
N·m per joint (seeded as ``benchmarks/identify.py``; log "friction").

``mujoco.sysid`` is set up the way a user would: the robot's own MjSpec (the MJCF file, or
for the URDF-built Panda the spec ``robots.from_urdf`` compiles), a welded "payload" body
at the site whose mass and centre of mass (``ipos``) are the parameters and whose inertia
is a fixed guess (1e-3 kg·m² about each axis; not fitted), jointpos/jointvel sensors read
with ``TimeSeries.from_names``, the logged commanded torque shifted by the known delay as
the control (the delay is *given*, not found), 0.2 s windows each started from the logged
(q, q̇), ``optimize(optimizer="mujoco")`` (finite-difference Gauss–Newton over MuJoCo C
rollouts, on all cores). On the friction log it also fits each joint's ``damping`` (exactly
our viscous term: the robots' Euler integrator has implicit damping off) and
``frictionloss`` — MuJoCo's dry friction, a soft constraint (so constraints are switched on
and joint limits off in that model), not our smooth τ_c·tanh(q̇/w): sysid cannot express
the tanh model, frictionloss is its nearest member. Two starts: payload mass 1.0 kg with
the centre of mass exactly 0, and with it 1 cm off 0 (friction guesses 0.1 each).

Ours: ``identify(robot, log, max_delay=2)`` — payload (10 inertial parameters), friction
and the delay searched over 0..2, one linear least-squares solve per candidate delay; no
starting point.

Wall time is the fit alone (recording and setup excluded). Prints a table; ``--json``
prints the rows as JSON instead; ``--save DIR`` also writes DIR/sysid.json and
DIR/sysid.txt. sysid stops at ``--max-iters`` Gauss–Newton iterations (default 6; each
costs one residual evaluation per parameter + 1, more where steps are rejected). The whole
script took 605–662 s on the 2-core VM under load 1.5–5 (results/identify/sysid.json),
the zero starts about half of sysid's time; ``--starts 1cm`` is the quick run.

Usage: python benchmarks/identify_sysid.py [--robots panda,lwr4plus] [--logs payload,friction]
       [--starts zero,1cm] [--max-iters 6] [--json] [--save benchmarks/results/identify]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import pathlib
import platform
import re
import time

import numpy as np

TRUE_MASS = 1.7  # [kg]
TRUE_COM = (0.03, -0.02, 0.08)  # [m], site frame
TRUE_INERTIA = (2e-3, 3e-3, 1e-3)  # [kg·m²], principal, about the com
GUESS_INERTIA = 1e-3  # [kg·m²] sysid's fixed payload inertia (each principal axis)
DELAY = 1  # [periods]
Q_NOISE = 1e-5  # [rad]
WINDOW_S = 0.2  # sysid's rollout windows [s]
STARTS = {"zero": (0.0, 0.0, 0.0), "1cm": (0.01, 0.0, 0.0)}  # the com guesses [m]
MASS_GUESS = 1.0  # [kg]
FRICTION_GUESS = 0.1  # damping [N·m·s/rad] and frictionloss [N·m] guess, every joint


def robot_spec(name: str):
    """The robot's MjSpec, the one its ``Robot.load()`` model is compiled from: the MJCF
    file, or (a URDF robot: the ``Robot`` keeps only the compiled model) the spec that
    ``robots.from_urdf`` builds, caught at its compile call."""
    import mujoco

    from ppcr_jax import robots
    from ppcr_jax.robots import loaders

    rb = robots.get(name)
    if isinstance(rb.mjcf, (str, pathlib.Path)) and "<mujoco" not in str(rb.mjcf):
        return mujoco.MjSpec.from_file(str(rb.mjcf))
    import importlib

    build = importlib.import_module(f"ppcr_jax.robots.{name}").build
    caught, compile_ = [], loaders._compile

    def catch(spec, where):
        caught.append(spec)
        return compile_(spec, where)

    loaders._compile = catch
    try:
        build()
    finally:
        loaders._compile = compile_
    return caught[-1]


def sysid_spec(name: str, friction: bool):
    """(spec, joint names): the robot + a payload body at the site + joint sensors."""
    import mujoco

    from ppcr_jax import robots

    rb = robots.get(name)
    spec = robot_spec(name)
    site = spec.site(rb.site)
    body = site.parent.add_body(name="payload", pos=site.pos, quat=site.quat)
    body.explicitinertial = True
    body.mass = MASS_GUESS
    body.ipos = [0.0, 0.0, 0.0]
    body.inertia = [GUESS_INERTIA] * 3
    joints = [j.name for j in spec.joints]
    for kind, suffix in (
        (mujoco.mjtSensor.mjSENS_JOINTPOS, "pos"),
        (mujoco.mjtSensor.mjSENS_JOINTVEL, "vel"),
    ):
        for j in joints:
            spec.add_sensor(
                name=f"{j}_{suffix}", type=kind, objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=j
            )
    if friction:  # frictionloss is a constraint: constraints on, limits off
        spec.option.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    return spec, joints


def sysid_params(joints, com0, friction: bool):
    from mujoco import sysid

    p = sysid.ParameterDict()

    def set_mass(s, par):
        s.body("payload").mass = par.value[0]

    def set_com(s, par):
        s.body("payload").ipos = par.value

    p.add(sysid.Parameter("payload_mass", MASS_GUESS, 0.0, 10.0, modifier=set_mass))
    p.add(
        sysid.Parameter(
            "payload_com", np.asarray(com0, float), [-0.3] * 3, [0.3] * 3, modifier=set_com
        )
    )
    if friction:
        n = len(joints)

        def set_damping(s, par):
            for j, v in zip(joints, par.value, strict=True):
                s.joint(j).damping[0] = v  # (linear, higher-order) coefficients

        def set_frictionloss(s, par):
            for j, v in zip(joints, par.value, strict=True):
                s.joint(j).frictionloss = v

        g = np.full(n, FRICTION_GUESS)
        p.add(sysid.Parameter("damping", g, np.zeros(n), np.full(n, 1.0), modifier=set_damping))
        p.add(
            sysid.Parameter(
                "frictionloss", g, np.zeros(n), np.full(n, 2.0), modifier=set_frictionloss
            )
        )
    return p


def sysid_sequences(name, spec, log, delay: int):
    """ModelSequences of ``WINDOW_S`` windows, each from the logged (q, q̇) at its start,
    the commanded τ shifted by ``delay`` periods as the control."""
    from mujoco import sysid

    model = spec.compile()
    ctrl = np.concatenate([np.repeat(log.tau[:1], delay, 0), log.tau[: log.tau.shape[0] - delay]])
    sens = np.hstack([log.q, log.dq])
    t = log.t
    w = int(round(WINDOW_S / log.dt))
    x0s, cts, sts = [], [], []
    for s in range(0, t.size - w, w):
        x0 = sysid.create_initial_state(model, log.q[s], log.dq[s])
        x0[0] = t[s]  # the state's time: the window's predicted samples carry the log's times
        x0s.append(x0)
        cts.append(sysid.TimeSeries(t[s : s + w + 1], ctrl[s : s + w + 1]))
        sts.append(sysid.TimeSeries.from_names(t[s : s + w + 1], sens[s : s + w + 1], model))
    return sysid.ModelSequences(name, spec, [f"w{i}" for i in range(len(x0s))], x0s, cts, sts)


def run_sysid(name, log, friction: bool, start: str, max_iters: int) -> dict:
    from mujoco import sysid

    spec, joints = sysid_spec(name, friction)
    params = sysid_params(joints, STARTS[start], friction)
    ms = sysid_sequences(name, spec, log, DELAY)
    rf = sysid.build_residual_fn(models_sequences=[ms])
    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):  # absl's comparison table
        opt, _ = sysid.optimize(
            initial_params=params,
            residual_fn=rf,
            optimizer="mujoco",
            max_iters=max_iters,
            output=buf,
            verbose=False,
        )
    wall = time.perf_counter() - t0
    text = buf.getvalue()
    it = re.findall(r"^iter:\s*(\d+)", text, re.M)
    nres = re.findall(r"Residual evals: (\d+)", text)
    term = [ln for ln in text.splitlines() if ln.startswith("Terminated")]
    out = {
        "mass": float(opt["payload_mass"].value[0]),
        "com": opt["payload_com"].value.tolist(),
        "delay": DELAY,
        "delay_found": False,
        "wall_s": wall,
        "iterations": int(it[-1]) + 1 if it else 0,
        "residual_evals": int(nres[-1]) if nres else None,
        "terminated": term[-1] if term else "",
        "windows": len(ms.measured_rollout),
        "trace": [ln for ln in text.splitlines() if ln.startswith(("iter:", "Terminated"))],
    }
    if friction:
        out["viscous"] = opt["damping"].value.tolist()
        out["coulomb"] = opt["frictionloss"].value.tolist()
    return out


def run_ours(name, log) -> dict:
    from ppcr_jax.ident import identify

    t0 = time.perf_counter()
    res = identify(name, log, max_delay=2)
    wall = time.perf_counter() - t0
    return {
        "mass": res.payload_mass,
        "com": np.asarray(res.payload_com).tolist(),
        "delay": res.delay,
        "delay_found": True,
        "wall_s": wall,
        "iterations": None,
        "solves": len(res.delay_rss),  # one linear least squares per candidate delay
        "viscous": res.viscous.tolist(),
        "coulomb": res.coulomb.tolist(),
        "unidentified": res.unidentified,
    }


def plant(nv: int, friction: bool):
    from ppcr_jax.core import plant as cp

    rng = np.random.default_rng(3)  # as benchmarks/identify.py
    visc, coul = rng.uniform(0.02, 0.1, nv), rng.uniform(0.1, 0.5, nv)
    extra = dict(viscous=visc, coulomb=coul) if friction else {}
    P = cp.ideal(
        nv,
        np.float64,
        payload_mass=TRUE_MASS,
        payload_com=np.array(TRUE_COM),
        payload_inertia=np.array(TRUE_INERTIA),
        delay=float(DELAY),
        q_noise=Q_NOISE,
        **extra,
    )
    return type(P)(*(np.asarray(x) for x in P))


def errors(row: dict, P, friction: bool) -> dict:
    e = {
        "mass_err_pct": 100.0 * (row["mass"] / TRUE_MASS - 1.0),
        "com_err_mm": 1e3 * float(np.linalg.norm(np.asarray(row["com"]) - np.asarray(TRUE_COM))),
    }
    for k, truth in (("viscous", P.viscous), ("coulomb", P.coulomb)):
        if friction and row.get(k) is not None:
            e[f"{k}_max_rel_err"] = float(np.max(np.abs(np.asarray(row[k]) / truth - 1.0)))
        else:
            e[f"{k}_max_rel_err"] = None
        if not friction and row.get(k) is not None:  # the truth is 0: the largest estimate
            e[f"{k}_max_abs"] = float(np.max(np.abs(row[k])))
    return e


def table(rows) -> str:
    head = (
        "method",
        "robot",
        "log",
        "start",
        "mass err %",
        "com err mm",
        "delay",
        "viscous max|rel|",
        "Coulomb max|rel|",
        "fit s",
        "iterations",
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def f(x, fmt):
        return "—" if x is None else format(x, fmt)

    for r in rows:
        it = r.get("iterations")
        if it is None:
            its = f"{r['solves']} linear solves"
        else:  # a residual evaluation: one rollout of every window
            its = f"{it} ({r['residual_evals']} residual evals)"
        if r.get("capped"):
            its += ", cap"
        delay = f"{r['delay']} (found)" if r["delay_found"] else f"{r['delay']} (given)"
        lines.append(
            "| "
            + " | ".join(
                [
                    r["method"],
                    r["robot"],
                    r["log"],
                    r["start"],
                    f(r["mass_err_pct"], "+.3f"),
                    f(r["com_err_mm"], ".3f"),
                    delay,
                    f(r["viscous_max_rel_err"], ".3f"),
                    f(r["coulomb_max_rel_err"], ".3f"),
                    f(r["wall_s"], ".2f"),
                    its,
                ]
            )
            + " |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", default="panda,lwr4plus")
    ap.add_argument("--logs", default="payload,friction")
    ap.add_argument("--starts", default="zero,1cm")
    ap.add_argument(
        "--max-iters",
        type=int,
        default=6,
        help="sysid's iteration cap (the Gauss-Newton steps of mujoco.minimize)",
    )
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--save", default=None, help="write DIR/sysid.json and DIR/sysid.txt")
    a = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)  # the plant's numbers at full precision
    import mujoco

    from ppcr_jax import robots
    from ppcr_jax.ident import record

    load0 = os.getloadavg()
    t_all = time.perf_counter()
    rows = []
    for name in a.robots.split(","):
        nv = robots.get(name).load().nv
        for lg in a.logs.split(","):
            friction = lg == "friction"
            P = plant(nv, friction)
            log = record.record(name, P, duration=20.0)
            r = {"method": "ppcr identify", "robot": name, "log": lg, "start": "—"}
            r.update(run_ours(name, log))
            r.update(errors(r, P, friction))
            rows.append(r)
            for st in a.starts.split(","):
                r = {"method": "mujoco.sysid", "robot": name, "log": lg, "start": st}
                r.update(run_sysid(name, log, friction, st, a.max_iters))
                r["capped"] = "maximum iterations" in r["terminated"]
                r.update(errors(r, P, friction))
                rows.append(r)
                if not a.json:
                    print(
                        f"  {name} {lg} {st}: sysid {r['wall_s']:.1f} s, {r['terminated']}",
                        flush=True,
                    )
    meta = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "mujoco": mujoco.__version__,
        "load_average_start": load0,
        "load_average_end": os.getloadavg(),
        "script_wall_s": time.perf_counter() - t_all,
        "sysid_max_iters": a.max_iters,
        "sysid_setup": {
            "window_s": WINDOW_S,
            "payload_inertia_fixed": GUESS_INERTIA,
            "mass_guess": MASS_GUESS,
            "com_guesses": STARTS,
            "friction_guess": FRICTION_GUESS,
            "delay_given": DELAY,
            "optimizer": "mujoco",
            "n_threads": os.cpu_count(),
        },
        "truth": {
            "mass": TRUE_MASS,
            "com": TRUE_COM,
            "inertia": TRUE_INERTIA,
            "delay": DELAY,
            "q_noise": Q_NOISE,
        },
    }
    text = table(rows)
    foot = (
        f"load average {load0[0]:.2f} at the start, {meta['load_average_end'][0]:.2f} at the "
        f"end; whole script {meta['script_wall_s']:.0f} s; sysid capped at {a.max_iters} "
        "iterations"
    )
    if a.json:
        print(json.dumps({"meta": meta, "rows": rows}, indent=1))
    else:
        print(text)
        print(foot)
    if a.save:
        out = pathlib.Path(a.save)
        out.mkdir(parents=True, exist_ok=True)
        (out / "sysid.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
        (out / "sysid.txt").write_text(text + "\n" + foot + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
