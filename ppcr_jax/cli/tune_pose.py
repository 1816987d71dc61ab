"""``ppcr tune --task pose``: the rotation targets' checks, the posture term on a problem,
and the pose tune of both groups (``ppcr_jax.tuning.pose``), printed and saved."""

from __future__ import annotations

import math

from .common import dumps, engine_ran, resolve_robot
from .tune_files import _add_fields, _pose_fields, _save


def _check_task_args(args) -> str:
    """The task ("position" | "pose"); the rotation targets go with --task pose, which needs
    both (ValueError, one line, before anything is built)."""

    from .common import task_from_args

    task = task_from_args(args)
    given = [
        f
        for f, v in (
            ("--torque-threshold", args.torque_threshold),
            ("--rot-stiffness", args.rot_stiffness),
            ("--ref-torque", args.ref_torque),
        )
        if v is not None
    ]
    if task != "pose":
        if given:
            raise ValueError(f"{given[0]} goes with --task pose (the rotation targets)")
        return task
    if args.torque_threshold is None or args.rot_stiffness is None:
        raise ValueError("--task pose needs --torque-threshold N_M and --rot-stiffness N_M_PER_RAD")
    if not (isinstance(args.rounds, int) and args.rounds >= 1):
        raise ValueError(f"--rounds must be >= 1, got {args.rounds}")
    for f, v in (
        ("--torque-threshold", args.torque_threshold),
        ("--rot-stiffness", args.rot_stiffness),
    ):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{f} must be a finite number > 0, got {v}")
    return task


def _with_posture(problem, k_n: float):
    """``problem`` with the posture term k_n [1/s] toward q0 in its rollouts' params."""
    import dataclasses

    import jax.numpy as jnp

    from ..core.types import Posture

    p = problem.params
    post = Posture(k_n=jnp.float64(k_n), q_n=jnp.asarray(p.q0, jnp.float64))
    return dataclasses.replace(problem, params=p._replace(posture=post))


def _tune_pose(args) -> int:
    """``ppcr tune --task pose``: both groups (``tuning.pose.tune_pose``), printed, saved."""
    from ..tuning import pose as tpose
    from ..tuning import setup
    from .common import check_engine, task_arguments

    robot = resolve_robot(args, args.dt)
    pk = task_arguments(args, robot, args.dt)  # the rotation flags, checked (>= 6 joints)
    g = pk["rot_gains"]
    rot0 = {"k": g["k"], "k_s": g["ks"], "rho0": g["rho0"], "rho_inf": g["rho_inf"], "l": g["l"]}
    pp = tpose.make_pose_problem(
        args.threshold,
        args.stiffness,
        args.torque_threshold,
        args.rot_stiffness,
        ref_torque=args.ref_torque,
        robot=robot,
        rot_gains=rot0,
        posture_k_n=args.posture,
        tune=args.tune,
        f_ref=args.f_ref,
        scenario=args.scenario,
        dt=args.dt,
        theorem1=args.theorem1,
        axis=args.axis,
        engine=check_engine(args.engine),
    )
    m = setup(pp.position.robot, pp.position.dt)
    kw = {"max_iter": args.max_iter, "optimizer": args.optimizer} if args.method == "grad" else {}
    res = tpose.tune_pose(m, pp, args.method, rounds=args.rounds, **kw)
    out = res.to_dict()
    if args.save:
        _save(args, pp.position, out)
        _add_fields(args.save, _pose_fields(out, pp.axes))
    if args.json:
        print(dumps({**out, "engine": engine_ran(m, args.engine)}))
        return 0 if res.feasible else 1
    a, t = res.achieved, res.targets
    print(
        f"{pp.position.robot.name} / {pp.position.scenario} (pose task): method {res.method}, "
        f"{args.rounds} rounds: {'FEASIBLE' if res.feasible else 'INFEASIBLE'}"
    )
    print("position gains: " + ", ".join(f"{k} = {v:.6g}" for k, v in res.gains.items()))
    print("rotation gains: " + ", ".join(f"{k} = {v:.6g}" for k, v in res.rot_gains.items()))
    print(
        f"threshold {a['threshold_N']:.3f} N (target {t['threshold_N']:g}); K at "
        f"{t['f_ref_N']:g} N {a['K_reaction_N_per_m']:.1f} N/m (target "
        f"{t['K_reaction_N_per_m']:g})"
    )
    print(
        f"torque threshold {a['torque_threshold_Nm']:.4g} N*m (target "
        f"{t['torque_threshold_Nm']:g}); K_rot at {t['ref_torque_Nm']:g} N*m "
        f"{a['K_rot_Nm_per_rad']:.4g} N*m/rad (target {t['K_rot_Nm_per_rad']:g})"
    )
    for c in res.binding_constraints:
        print(f"binding ({c['group']}): {c['name']}: {c['message']}")
    for group, cs in res.active.items():
        for c in cs:
            print(f"active ({group}): {c['name']}: {c['message']}")
    print(f"{res.seconds:.1f} s")
    return 0 if res.feasible else 1
