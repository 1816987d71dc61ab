"""Front end: ``tune`` (dispatch to a tuner) and ``resimulate`` (independent check)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .. import analysis
from ..core import checks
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
    robot="arm3",
    scenario: str = "pulse",
    dt: float = 1e-3,
    duration: float | None = None,
    m=None,
    axis: str | None = None,
):
    """Independent check of tuned gains: a fresh ``analysis.stiffness_curve`` sweep.

    Runs the scenario's stiffness test on ``robot`` (name or ``Robot``) over its full
    horizon (``duration`` [s] overrides it), forces = the robot's ``stiffness.forces``
    plus ``f_ref`` unless given [N], threshold refined to 0.1 N, with ``gains`` ({k, ks,
    rho_inf, kv, l}; kv a scale on the robot's K_v pattern; names left out keep the
    robot's values), pulses along ``axis`` (default: the robot's stiffness axis).
    Returns (threshold_N, K at f_ref [N/m], ``StiffnessResult``).
    """
    su = analysis.setup(robot, scenario, dt, jnp.float64)
    m = su.m if m is None else m
    given = {name: float(v) for name, v in gains.items() if name in GAINS}
    params = gains_params(su.params, given, np.asarray(su.robot.kv_pattern, dtype=float))
    if forces is None:
        forces = checks.parse_range(su.robot.stiffness.forces, "forces")
    forces = np.union1d(np.asarray(forces, dtype=float), [f_ref])
    res = analysis.stiffness_curve(
        m,
        params,
        forces,
        axis or su.robot.stiffness.axis,
        site=su.site,
        duration=su.duration if duration is None else duration,
        feedforward=su.feedforward,
        mode_axes=su.mode_axes,
    )
    i = int(np.flatnonzero(forces == f_ref)[0])
    return float(res.threshold_N), float(res.stiffness[i]), res


def tune(m, problem: Problem, method: str = "grad", **kwargs) -> TuneResult:
    """Run ``tune_grad`` or ``tune_grid`` (``method`` in ``METHODS``)."""
    if method not in METHODS:
        raise ValueError(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    return (tune_grad if method == "grad" else tune_grid)(m, problem, **kwargs)
