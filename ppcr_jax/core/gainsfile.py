"""The gains file: the contract between the tuner (``ppcr tune --save``), ``ppcr
stiffness --gains``, ``ppcr robustness --gains`` and the deployed controller
(``ppcr_jax.deploy``). JSON, written by ``tuning.safety.save_gains``; ``load`` is its one
validator (``ValueError`` naming the file and the field, one line).

Format ``ppcr-gains/2`` (issue 28; ``ppcr-gains/1`` files load unchanged, as the position
task): ``robot`` (a registered name) or ``robot_file`` ({urdf | mjcf,
...}); ``dt`` [s]; ``scenario``; ``axis``; ``gains`` {k [m/s], ks [1/s], rho_inf [m], kv
(a scale on the robot's K_v pattern), l [1/s], rho0 [m]}; ``kv_vector`` (K_v's diagonal
[N·m·s/rad]); ``targets``, ``achieved``, ``feasible``, ``binding_constraints``,
``margins``; ``safety`` (the region tuning, or null); ``strategy`` (Remark 5's
post-impact strategy {name, t_p, t_s, d_r, t_r, t_n}, or null); ``robust`` (only from a
robust tune, ``ppcr tune --plant``: the plants' verdict, statistics and spec; ``feasible``
is then theirs, ``achieved`` the last round's nominal tune on the model); ``task``
("position" | "pose"; absent: "position"); for "pose" ``rot_gains`` {k [rad/s], k_s [1/s],
rho0, rho_inf [rad], l [1/s]} (the rotation axes' ``law.Gains``) and ``rd`` (3 × 3, R_d in
the world frame); ``posture_k_n`` [1/s] (the posture term toward the robot's q0, or
null/absent: none) for either task. ``task_of(d)`` reads the task. No JAX, no MuJoCo here.
"""

from __future__ import annotations

import json
import math

__all__ = ["FORMATS", "GAINS_FORMAT", "ROT_GAIN_NAMES", "load", "task_of"]

GAINS_FORMAT = "ppcr-gains/2"
FORMATS = ("ppcr-gains/1", GAINS_FORMAT)  # the formats ``load`` reads (1: position only)
ROT_GAIN_NAMES = ("k", "k_s", "rho0", "rho_inf", "l")  # ``law.Gains`` fields


def task_of(d: dict) -> str:
    """The task of a loaded gains file: "position" (format 1, or no ``task``) or "pose"."""
    return d.get("task") or "position"


def _number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def load(path) -> dict:
    """Read a gains file written by ``tuning.safety.save_gains``; ``ValueError`` naming the file and
    the field for anything a re-simulation cannot use."""
    try:
        with open(path) as f:
            d = json.load(f)
    except IsADirectoryError:
        raise ValueError(f"--gains: {path} is a folder, not a gains file") from None
    except OSError as exc:
        raise ValueError(f"--gains: cannot read {path}: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"--gains: {path} is not JSON ({exc})") from None
    if not isinstance(d, dict) or d.get("format") not in FORMATS:
        raise ValueError(f"--gains: {path} is not a ppcr gains file (format {GAINS_FORMAT!r})")
    g = d.get("gains")
    names = ("k", "ks", "rho_inf", "kv", "l", "rho0")
    if not isinstance(g, dict) or not all(_number(g.get(k)) for k in names):
        raise ValueError(f"--gains: {path} has no finite k, ks, rho_inf, kv, l, rho0")
    if not (_number(d.get("dt")) and d["dt"] > 0):
        raise ValueError(f"--gains: {path}: dt must be a number > 0 s, got {d.get('dt')!r}")
    if not isinstance(d.get("scenario"), str):
        raise ValueError(f"--gains: {path}: scenario must be a name, got {d.get('scenario')!r}")
    src = d.get("robot_file")
    if src is not None and not (
        isinstance(src, dict)
        and (isinstance(src.get("urdf"), str) or isinstance(src.get("mjcf"), str))
    ):
        raise ValueError(f"--gains: {path}: robot_file must name a urdf or mjcf path")
    if src is None and not isinstance(d.get("robot"), str):
        raise ValueError(f"--gains: {path}: robot must be a robot's name, got {d.get('robot')!r}")
    if d.get("axis") is not None and d["axis"] not in ("x", "y", "z"):
        raise ValueError(f"--gains: {path}: axis must be x, y or z, got {d['axis']!r}")
    _check_task(path, d)
    st = d.get("strategy")
    if st is not None:
        from ..core.strategy import DEFAULTS, STRATEGIES

        if not isinstance(st, dict) or st.get("name") not in STRATEGIES:
            raise ValueError(
                f"--gains: {path}: strategy must be {{name: {' | '.join(STRATEGIES)}, ...}}"
            )
        for k in DEFAULTS:
            v = st.get(k)
            if v is not None and not (_number(v) or v == math.inf):
                raise ValueError(f"--gains: {path}: strategy.{k} must be a number, got {v!r}")
    return d


def _check_task(path, d: dict) -> None:
    """The task fields of a format-2 file (``ValueError`` naming the field)."""
    task = task_of(d)
    if task not in ("position", "pose"):
        raise ValueError(f"--gains: {path}: task must be position or pose, got {task!r}")
    k_n = d.get("posture_k_n")
    if k_n is not None and not (_number(k_n) and k_n >= 0):
        raise ValueError(f"--gains: {path}: posture_k_n must be a number >= 0, got {k_n!r}")
    if task == "position":
        if d.get("rot_gains") is not None:
            raise ValueError(f"--gains: {path}: rot_gains goes with task pose")
        return
    g = d.get("rot_gains")
    if not isinstance(g, dict) or not all(_number(g.get(k)) for k in ROT_GAIN_NAMES):
        raise ValueError(
            f"--gains: {path}: task pose needs finite rot_gains {', '.join(ROT_GAIN_NAMES)}"
        )
    rd = d.get("rd")
    if not (
        isinstance(rd, list)
        and len(rd) == 3
        and all(isinstance(r, list) and len(r) == 3 and all(map(_number, r)) for r in rd)
    ):
        raise ValueError(f"--gains: {path}: task pose needs rd, a 3 x 3 rotation (rows)")
