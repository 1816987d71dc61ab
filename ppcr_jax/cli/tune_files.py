"""``ppcr tune``'s gains-file output: the file with the tuned gains and the robot's source,
and the fields format 2 adds (the task, the rotation group, the posture k_n)."""

from __future__ import annotations


def _robot_source(args):
    import os

    for f, point in (("urdf", "ee"), ("mjcf", "site")):
        if getattr(args, f) is not None:
            return {
                f: os.path.abspath(getattr(args, f)),
                point: getattr(args, point),
                "lock": args.lock,
                "q0": args.q0,
            }
    return None


def _save(args, problem, result: dict) -> None:
    from ..tuning.safety import save_gains

    path = save_gains(args.save, problem, result, _robot_source(args))
    if not args.json:
        print(f"wrote {path}")


def _add_fields(path, fields: dict) -> None:
    """Add ``fields`` to the gains file at ``path`` (format 2: the task, the rotation group,
    the posture k_n, and for the pose task both groups' targets and achieved values)."""
    import json

    from ..core import jsonio

    with open(path) as f:
        d = json.load(f)
    d.update(fields)
    with open(path, "w") as f:
        f.write(jsonio.dumps(d, indent=1) + "\n")


def _pose_fields(out: dict, rd) -> dict:
    """The pose task's fields of the gains file."""
    return {
        "task": "pose",
        "rot_gains": out["rot_gains"],
        "rd": [[float(x) for x in row] for row in rd],
        "posture_k_n": out["posture_k_n"],
        "targets": out["targets"],
        "achieved": out["achieved"],
        "feasible": out["feasible"],
        "binding_constraints": out["binding_constraints"],
    }
