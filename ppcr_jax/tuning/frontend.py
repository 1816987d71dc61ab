"""Front end: ``tune`` (dispatch to a tuner) and ``resimulate`` (independent check)."""

from __future__ import annotations

import numpy as np

from ._lazy import experiments, jnp
from .evaluate import gains_params
from .grad import tune_grad
from .grid import tune_grid
from .problem import F_REF_DEFAULT, GAINS, Problem
from .result import TuneResult

METHODS = ("grad", "grid")


def resimulate(
    gains: dict,
    *,
    f_ref: float = F_REF_DEFAULT,
    forces=None,
    robot: str = "arm3",
    dt: float = 1e-3,
    duration: float = 3.0,
    m=None,
):
    """Independent check of tuned gains: a fresh ``experiments.stiffness_curve`` sweep.

    Runs the paper's Fig. 6 experiment (full ``duration``, forces 5:61:1 N plus ``f_ref``
    unless given, threshold refined to 0.1 N) with ``gains`` ({k, ks, rho_inf, kv, l},
    kv uniform). Returns (threshold_N, K at f_ref [N/m], ``StiffnessResult``).
    """
    m_, params, site = experiments.setup(robot, dt=dt, dtype=jnp.float64)
    m = m_ if m is None else m
    kv = np.asarray(params.kv, dtype=float)
    given = {name: float(v) for name, v in gains.items() if name in GAINS}
    params = gains_params(params, given, kv / kv.max())
    if forces is None:
        forces = experiments.parse_range(experiments.STIFFNESS_DEFAULTS[robot]["forces"])
    forces = np.union1d(np.asarray(forces, dtype=float), [f_ref])
    res = experiments.stiffness_curve(m, params, forces, "x", site=site, duration=duration)
    i = int(np.flatnonzero(forces == f_ref)[0])
    return float(res.threshold_N), float(res.stiffness[i]), res


def tune(m, problem: Problem, method: str = "grad", **kwargs) -> TuneResult:
    """Run ``tune_grad`` or ``tune_grid`` (``method`` in ``METHODS``)."""
    if method not in METHODS:
        raise ValueError(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    return (tune_grad if method == "grad" else tune_grid)(m, problem, **kwargs)
