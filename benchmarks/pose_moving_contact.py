#!/usr/bin/env python
"""The LWR4+ moving contact (the paper's section 4.2) with the position task and with the
pose task + posture term (issue 28): what the whole pose changes on the wrist.

The scenario is ``scenarios.moving_contact`` as ``ppcr_jax.paper.section42`` runs it (2 s
quintic from the paper's q(0) into a person's back: ISO/TS 15066 back, 35 N/mm, 40 kg,
retreating; 3 s at 1 ms, controller "proposed", chain engine, float64), for each
feed-forward of ``--feedforwards`` (default "gravity", the paper's experimental variant
that the reproduction report's joint-6 fold is quoted for, and "full"), with

* ``position``: the paper's law on p_e only (today; ``Params.rot``/``posture`` None);
* ``pose``: ``Config.task = "pose"`` with rotation gains k = 0.8 rad/s, k_s = 6 /s,
  ρ0 = 20 mrad, ρ∞ = 2 mrad, l as the position's (r = kπ²dt/(4ρ∞) = 0.99 ≤ 1 at the
  LWR4+'s 1 ms), R_d = R_e(q(0)) (the hand keeps its start orientation along the path),
  posture k_n = 1 /s toward q(0).

Printed per (feed-forward, task): the largest joint-6 excursion max_t |q6(t) − q6(0)| and
its range max q6 − min q6 [deg] (the report quotes the range), the hand's largest rotation
max_t |log(R_e(t) R_e(0)ᵀ)| [deg] (MuJoCo C kinematics), the peak contact force ‖F‖ [N],
the largest |q̇_j| [rad/s] and |u_j| [N·m] over the joints, the reaction time and the
final |e| [m] (``section42.moving_metrics``).

Usage::

    python benchmarks/pose_moving_contact.py [--feedforwards gravity,full] [--out PATH]
        [--note TEXT]

Writes one JSON object to ``--out`` (default
benchmarks/results/pose-moving-contact-<date>.json).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import sys
import time

ROT = dict(k=0.8, k_s=6.0, rho0=0.02, rho_inf=0.002)  # rotation gains (r = 0.99 at 1 kHz)
K_N = 1.0  # posture gain [1/s]
JOINT = 5  # joint 6 (0-based)


def _site_rotation(mj, d, sid, q):
    """R_e(q) (3, 3) by MuJoCo C."""
    import mujoco

    d.qpos[:] = q
    mujoco.mj_kinematics(mj, d)
    return d.site_xmat[sid].reshape(3, 3).copy()


def _rotation_deg(mj, d, sid, q, r0):
    """|log(R_e(q) R0ᵀ)| [deg] by MuJoCo C (matrix → quaternion → rotation vector)."""
    import mujoco
    import numpy as np

    quat, res = np.zeros(4), np.zeros(3)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(_site_rotation(mj, d, sid, q) @ r0.T).ravel())
    mujoco.mju_quat2Vel(res, quat, 1.0)
    return float(np.degrees(np.linalg.norm(res)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--feedforwards", default="gravity,full")
    ap.add_argument("--out", default=None)
    ap.add_argument("--note", default="")
    a = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import mujoco
    import numpy as np

    from ppcr_jax import engine
    from ppcr_jax.core import law, types
    from ppcr_jax.paper import section42
    from ppcr_jax.scenarios import moving_contact

    robot = section42.ROBOT
    m = section42.make_model(jnp.float64)
    base = moving_contact.build(robot, jnp.float64)
    q0 = np.asarray(base.q0, float)
    mj = robot.load()
    d = mujoco.MjData(mj)
    sid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, robot.site)
    r0 = _site_rotation(mj, d, sid, q0)
    pose = base._replace(
        rot=types.Rotation(gains=law.Gains(**ROT, l=float(base.gains.l)), rd=r0),
        posture=types.Posture(k_n=K_N, q_n=q0),
    )
    pose = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), pose)
    t_start = time.perf_counter()
    rows = []
    for ff in a.feedforwards.split(","):
        cfg0 = section42.config(ff, engine="chain")
        for task, p in (("position", base), ("pose", pose)):
            cfg = dataclasses.replace(cfg0, task=task)
            t0 = time.perf_counter()
            out = jax.tree_util.tree_map(np.asarray, engine.rollout(m, p, cfg))
            o = out.obs
            q6 = np.degrees(o.q[:, JOINT])
            rot = [_rotation_deg(mj, d, sid, q, r0) for q in o.q]
            mm = section42.moving_metrics(o)
            row = dict(
                feedforward=ff,
                task=task,
                joint6_max_excursion_deg=float(np.abs(q6 - np.degrees(q0[JOINT])).max()),
                joint6_range_deg=float(np.ptp(q6)),
                hand_max_rotation_deg=float(max(rot)),
                hand_final_rotation_deg=float(rot[-1]),
                peak_force_N=mm["peak_force_N"],
                first_peak_N=mm.get("first_peak_N"),
                late_peak_force_N=mm.get("late_peak_force_N"),
                max_abs_qd_rad_s=mm["max_abs_qd_rad_s"],
                max_abs_u_Nm=mm["max_abs_u_Nm"],
                max_abs_qd_per_joint_rad_s=mm["max_abs_qd_per_joint_rad_s"],
                max_abs_u_per_joint_Nm=mm["max_abs_u_per_joint_Nm"],
                reaction_time_s=mm["reaction_time_s"],
                final_abs_e_m=mm["final_abs_e_m"],
                diverged=bool(np.asarray(out.summary.diverged)),
                wall_s=time.perf_counter() - t0,
            )
            rows.append(row)
            print(
                f"[{ff} ff, {task:8s}] joint 6: max |q6 - q6(0)| "
                f"{row['joint6_max_excursion_deg']:6.1f} deg (range "
                f"{row['joint6_range_deg']:6.1f}); hand rotation max "
                f"{row['hand_max_rotation_deg']:6.2f} deg (end {row['hand_final_rotation_deg']:.3f}"
                f"); peak force {row['peak_force_N']:6.1f} N (late {row['late_peak_force_N']:.1f})"
                f"; max |qd| {row['max_abs_qd_rad_s']:.1f} rad/s, max |u| "
                f"{row['max_abs_u_Nm']:.0f} N·m; reaction {row['reaction_time_s']:.3f} s; "
                f"final |e| {row['final_abs_e_m']:.1e} m",
                flush=True,
            )
    today = datetime.date.today().isoformat()
    res = dict(
        benchmark="pose_moving_contact",
        date=today,
        note=a.note,
        robot=robot.name,
        engine="chain",
        dtype="float64",
        rotation_gains=ROT,
        k_n=K_N,
        q0_deg=np.degrees(q0).tolist(),
        wall_s=time.perf_counter() - t_start,
        rows=rows,
    )
    out_path = a.out or os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "results", f"pose-moving-contact-{today}.json"
    )
    with open(out_path, "w") as f:
        json.dump(res, f, indent=1)
        f.write("\n")
    print(f"wrote {out_path} ({res['wall_s']:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
