#!/usr/bin/env python
"""Per-period cost of the pose task (+ posture) against the position task (issue 28).

For each robot (``--robots``, default the 7-DOF arms lwr4plus and panda), dtype
(float64, float32) and batch size (1, 256) this compiles two programs of the chain engine
with the same ``Config`` except ``task`` (controller "proposed", feedforward "full",
``record="summary"``, the robot's force pulse, amplitudes 5..60 N across the batch):

* ``position``: the paper's law (27)-(28) on p_e ∈ ℝ³ (``Params.rot``/``posture`` None);
* ``pose``: the 6-D law with the rotation funnels and the posture term (rotation gains
  k = 0.8 rad/s, k_s = 6 /s, ρ0 = 20 mrad, ρ∞ = 2 mrad, l as the position's; R_d =
  R_e(q0); k_n = 1 /s toward q0), q̈_r from the stage's kinematics and the engine's J̇
  (``engine.controllers.reference_rates``).

µs per env-step = wall seconds of one call of the compiled program / (batch × steps),
after compilation (``jit(...).lower(...).compile()``, timed separately), with
``block_until_ready``; the two programs' calls alternate (position, pose, position, …)
until each has ``--target-s`` seconds of measured work, and the best call of each counts.
``ratio`` = pose / position per-step cost (the issue's target ≤ 1.3× on the 7-DOF arms);
``flops_ratio`` the same ratio of XLA's flop estimates of one period (load-independent).
Alternating keeps both under the same load; on a shared machine compare the ratios, not
absolute figures across runs.

Usage::

    python benchmarks/pose_step.py [--robots lwr4plus,panda] [--dtypes float64,float32]
        [--batches 1,256] [--steps 1000,200] [--target-s 1.0] [--json] [--out PATH]
        [--note TEXT] [--breakdown ROBOT,DTYPE,BATCH [--no-points]]

``--breakdown`` also times the pose law's stages at one point (see ``breakdown``).
Writes one JSON object to ``--out`` (default benchmarks/results/pose-step-<date>.json).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time

from ppcr_jax.runtime import XLA_CPU_FLAG  # noqa: E402  (imports no JAX)

DT = 1e-3  # control period [s]
ROT = dict(k=0.8, k_s=6.0, rho0=0.02, rho_inf=0.002)  # rotation gains (r = 0.99 at 1 kHz)
K_N = 1.0  # posture gain [1/s]
MAX_REPS = 40


def log(*args):
    print(*args, file=sys.stderr, flush=True)


def pose_params(robot, params, dtype):
    """``params`` with the pose task's rotation gains (``ROT``, l as the position's), R_d =
    R_e(q0) (MuJoCo C kinematics) and the posture k_n = ``K_N`` toward q0."""
    import jax
    import jax.numpy as jnp
    import mujoco
    import numpy as np

    from ppcr_jax.core import law, types

    mj = robot.load()
    d = mujoco.MjData(mj)
    q0 = np.asarray(params.q0, float)
    d.qpos[:] = q0
    mujoco.mj_kinematics(mj, d)
    sid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, robot.site)
    rd = d.site_xmat[sid].reshape(3, 3).copy()
    p = params._replace(
        rot=types.Rotation(gains=law.Gains(**ROT, l=float(params.gains.l)), rd=rd),
        posture=types.Posture(k_n=K_N, q_n=q0),
    )
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), p)


def _programs(robot_name, dtype_name, batch, n_steps):
    """{task: (compiled, params, compile_s)} for "position" and "pose"."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from ppcr_jax import engine, robots
    from ppcr_jax.core import types

    r = robots.get(robot_name)
    dtype = getattr(jnp, dtype_name)
    m = engine.make_model(r.load(), dtype, dt=DT)
    base = r.params(dtype)
    amps = np.linspace(5.0, 60.0, batch) if batch > 1 else np.array([10.0])
    out = {}
    for task in ("position", "pose"):
        p = pose_params(r, base, dtype) if task == "pose" else base
        p = types.replace(types.broadcast(p, batch), **{"impact.amplitude": amps})
        cfg = types.Config(
            n_steps=n_steps, record="summary", site=r.site, engine="chain", task=task
        )
        engine.loop._validate(m, p, cfg)  # what rollout_batch checks before its jit
        fn = engine.loop._compiled(m, cfg, batched=True)
        t0 = time.perf_counter()
        lowered = fn.lower(p) if hasattr(fn, "lower") else jax.jit(fn).lower(p)
        compiled = lowered.compile()
        out[task] = (compiled, p, time.perf_counter() - t0)
    return out


def _flops_per_step(compiled, batch):
    """XLA's flop estimate of one period (the scan's body, counted once) per env, a
    load-independent figure beside the timings (``compiled.cost_analysis()``)."""
    ca = compiled.cost_analysis()
    ca = ca[0] if isinstance(ca, list) else ca
    return float(ca.get("flops", float("nan"))) / batch


def point(robot_name, dtype_name, batch, n_steps, target_s):
    """Measure one (robot, dtype, batch): both tasks, alternating calls."""
    import jax
    import numpy as np

    progs = _programs(robot_name, dtype_name, batch, n_steps)
    times = {k: [] for k in progs}
    div = {}
    while min(sum(v) for v in times.values()) < target_s and len(times["pose"]) < MAX_REPS:
        for task, (compiled, p, _) in progs.items():
            t = time.perf_counter()
            out = jax.block_until_ready(compiled(p))
            times[task].append(time.perf_counter() - t)
            div[task] = float(np.mean(np.asarray(out.summary.diverged)))
    us = {k: 1e6 * min(v) / (batch * n_steps) for k, v in times.items()}
    flops = {k: _flops_per_step(c, batch) for k, (c, _, _) in progs.items()}
    res = dict(
        robot=robot_name,
        dtype=dtype_name,
        batch=batch,
        steps=n_steps,
        us_per_env_step={k: us[k] for k in progs},
        ratio=us["pose"] / us["position"],
        flops_per_env_step=flops,
        flops_ratio=flops["pose"] / flops["position"],
        compile_s={k: progs[k][2] for k in progs},
        calls={k: len(v) for k, v in times.items()},
        call_s=times,
        diverged_fraction=div,
    )
    log(
        f"[{robot_name} {dtype_name} batch {batch}] position {us['position']:.2f} µs/step, "
        f"pose {us['pose']:.2f} µs/step: ratio {res['ratio']:.2f}, flops ratio "
        f"{res['flops_ratio']:.2f} (compile "
        f"{progs['position'][2]:.1f} / {progs['pose'][2]:.1f} s)"
    )
    return res


def breakdown(robot_name, dtype_name, batch, reps):
    """Where the pose step's extra time goes (``step_profile.py``'s approach): each stage
    jitted and vmapped over ``batch`` random states near q0, µs per env-step (best of
    ``reps`` calls after compile). Rows: the stage quantities (``stages`` + site + M +
    Cholesky, as the loop computes them once per period); the position law on them;
    ``kinematics_at`` (the kinematics re-evaluated from q, as q̇_r(q, t) does) and its jvp;
    q̇_r(q, t) of the pose + posture task and its jvp; ``eng.jac_dot``; (q̇_r, q̈_r) the
    law's way (``reference_rates``, the stage's kinematics) and through the kinematics
    (``reference_rates_jvp``, the check); the whole pose + posture law; the position task
    + posture (the same path on a 3-D task)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from ppcr_jax import engine, robots
    from ppcr_jax.core import types
    from ppcr_jax.engine import backends, controllers, linalg

    r = robots.get(robot_name)
    dtype = getattr(jnp, dtype_name)
    m = engine.make_model(r.load(), dtype, dt=DT)
    base = r.params(dtype)
    pose = pose_params(r, base, dtype)
    pos_post = pose._replace(rot=None)
    cfg_pos = types.Config(n_steps=1, site=r.site, engine="chain")
    cfg_pose = types.Config(n_steps=1, site=r.site, engine="chain", task="pose")
    eng = backends.make(m, cfg_pos)
    rng = np.random.default_rng(0)
    nv = int(np.asarray(base.q0).shape[0])
    q = jnp.asarray(np.asarray(base.q0) + 0.05 * rng.standard_normal((batch, nv)), dtype)
    qd = jnp.asarray(0.1 * rng.standard_normal((batch, nv)), dtype)

    def prep(qi, qdi):
        d = eng.stages(*eng.state(qi, qdi))
        p_, J = eng.site(d)
        M = eng.mass(d)
        L = linalg.cholesky(M)
        t = jnp.asarray(0.5, dtype)
        st = controllers.State(
            t=t, p=p_, J=J, M=M, L=L, bias=eng.bias(d), q=qi, qd=qdi, t_contact=t
        )
        return d, st

    def law(params, cfg):
        return lambda d, st: controllers.REGISTRY["proposed"](eng, d, st, params, cfg)[0]

    def qr_fn(d, st):
        return controllers.reference_joint_velocity(eng, d, st, pose, cfg_pose, st.q, st.t)[0]

    def qr_jvp(d, st):
        return jax.jvp(
            lambda q_, t_: controllers.reference_joint_velocity(eng, d, st, pose, cfg_pose, q_, t_)[
                0
            ],
            (st.q, st.t),
            (st.qd, jnp.ones_like(st.t)),
        )

    stages = {
        "stages + site + M + chol": lambda d, st: (st.J, st.L, st.bias),
        "position law": law(base, cfg_pos),
        "kinematics_at(q)": lambda d, st: eng.kinematics_at(d, st.q),
        "jvp kinematics_at": lambda d, st: jax.jvp(
            lambda q_: eng.kinematics_at(d, q_), (st.q,), (st.qd,)
        ),
        "pose qr(q, t)": qr_fn,
        "jvp pose qr(q, t)": qr_jvp,
        "eng.jac_dot": lambda d, st: eng.jac_dot(d),
        "pose rates (stage kin.)": lambda d, st: controllers.reference_rates(
            eng, d, st, pose, cfg_pose
        )[:2],
        "pose rates (jvp kin.)": lambda d, st: controllers.reference_rates_jvp(
            eng, d, st, pose, cfg_pose
        )[:2],
        "pose + posture law": law(pose, cfg_pose),
        "position + posture law": law(pos_post, cfg_pos),
    }
    rows = {}
    for name, f in stages.items():

        def one(qi, qdi, f=f, name=name):
            d, st = prep(qi, qdi)
            out = f(d, st)
            return out if name.startswith("stages") else (out, st.J, st.L, st.bias)

        c = jax.jit(jax.vmap(one)).lower(q, qd).compile()
        jax.block_until_ready(c(q, qd))
        best = float("inf")
        for _ in range(reps):
            t0 = time.perf_counter()
            jax.block_until_ready(c(q, qd))
            best = min(best, time.perf_counter() - t0)
        rows[name] = 1e6 * best / batch
    base_us = rows["stages + site + M + chol"]
    log(f"[breakdown {robot_name} {dtype_name} batch {batch}] µs/env-step (incl. the stages):")
    for name, us in rows.items():
        log(f"  {name:28s} {us:8.3f}  (+{us - base_us:.3f} over the stages)")
    return dict(robot=robot_name, dtype=dtype_name, batch=batch, us_per_env_step=rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", default="lwr4plus,panda")
    ap.add_argument("--dtypes", default="float64,float32")
    ap.add_argument("--batches", default="1,256")
    ap.add_argument("--steps", default="1000,200", help="control steps per call, per batch")
    ap.add_argument("--target-s", type=float, default=1.0)
    ap.add_argument("--json", action="store_true", help="print the JSON on stdout")
    ap.add_argument("--out", default=None)
    ap.add_argument("--note", default="", help="free text stored with the results")
    ap.add_argument(
        "--breakdown",
        default="",
        help="robot,dtype,batch: also time the pose law's stages at that point",
    )
    ap.add_argument("--no-points", action="store_true", help="only the --breakdown")
    a = ap.parse_args(argv)
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + XLA_CPU_FLAG).strip()
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_enable_compilation_cache", False)
    batches = [int(b) for b in a.batches.split(",")]
    steps = [int(s) for s in a.steps.split(",")]
    if len(steps) != len(batches):
        ap.error("--steps needs one value per --batches entry")
    t_start = time.perf_counter()
    points = [
        point(rb, dt, b, s, a.target_s)
        for rb in a.robots.split(",")
        for dt in a.dtypes.split(",")
        for b, s in zip(batches, steps, strict=True)
        if not a.no_points
    ]
    bd = None
    if a.breakdown:
        rb, dt, b = a.breakdown.split(",")
        bd = breakdown(rb, dt, int(b), reps=20)
    today = datetime.date.today().isoformat()
    res = dict(
        benchmark="pose_step",
        date=today,
        note=a.note,
        machine=dict(
            platform=platform.platform(),
            cpu_count=os.cpu_count(),
            jax=jax.__version__,
            backend=jax.default_backend(),
        ),
        rotation_gains=ROT,
        k_n=K_N,
        engine="chain",
        target_ratio=1.3,
        wall_s=time.perf_counter() - t_start,
        points=points,
        breakdown=bd,
    )
    out = a.out or os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "results", f"pose-step-{today}.json"
    )
    with open(out, "w") as f:
        json.dump(res, f, indent=1)
        f.write("\n")
    log(f"wrote {out} ({res['wall_s']:.0f} s)")
    print(f"{'robot':10s} {'dtype':8s} {'batch':>5s} {'position':>10s} {'pose':>10s} ratio flops")
    for p in points:
        u = p["us_per_env_step"]
        print(
            f"{p['robot']:10s} {p['dtype']:8s} {p['batch']:5d} {u['position']:8.2f}µs "
            f"{u['pose']:8.2f}µs {p['ratio']:.2f}  {p['flops_ratio']:.2f}"
        )
    if a.json:
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
