"""The paper's experiments, built on ``sim`` and ``metrics`` (what the CLI calls).

``stiffness_curve``: the Fig. 6 experiment — a batch of end-effector force pulses along
one axis, the apparent stiffness F_E/max|e| and the mode of each, the nominal-mode
threshold refined by batched bisection, and the median stiffness of each plateau.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from . import metrics, robots, sim

__all__ = ["AXES", "StiffnessResult", "parse_range", "setup", "stiffness_curve"]

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
# The paper's reaction plateau is read at F_E >= 30 N (well past the threshold).
REACTION_MIN_FORCE_N = 30.0


def parse_range(text: str, name: str = "range") -> np.ndarray:
    """Parse ``start:stop:step`` (stop exclusive, like ``numpy.arange``) or ``a,b,c``.

    Raises ``ValueError`` naming ``name`` for malformed or empty ranges.
    """
    text = str(text).strip()
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if step <= 0:
                raise ValueError(f"{name}: step must be > 0 in {text!r}")
            vals = np.arange(start, stop - 1e-9 * step, step)
        else:
            vals = np.array([float(p) for p in text.split(",") if p.strip()])
    except ValueError as exc:
        if str(exc).startswith(name):
            raise
        raise ValueError(
            f"{name} must be start:stop:step or a comma list of numbers, got {text!r}"
        ) from None
    if vals.size == 0:
        raise ValueError(f"{name} is empty: {text!r}")
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"{name} must be finite, got {text!r}")
    return vals


def setup(robot: str = "arm3", dt: float = 1e-3, dtype=jnp.float64, substeps: int = 1):
    """(mjx model, default params, site) for ``robot`` at control period ``dt`` [s]."""
    spec = robots.spec(robot)
    m = sim.make_model(robots.load(robot), dtype, dt=dt, substeps=substeps)
    return m, sim.default_params(robot, dtype), spec.site


@dataclasses.dataclass
class StiffnessResult:
    """Result of ``stiffness_curve``.

    forces (n,) [N]; max_abs_xi, max_abs_e (n,) [–, m] on the force axis after onset;
    stiffness (n,) [N/m]; modes (n,) "nominal"/"reaction"; diverged (n,) bool;
    threshold_N (refined, ``tol`` N) and its bracket; K_nominal_N_per_m (median over
    nominal forces), K_reaction_N_per_m (median over reaction forces ≥ 30 N; over all
    reaction forces if none is that large); n_rollouts.
    """

    forces: np.ndarray
    max_abs_xi: np.ndarray
    max_abs_e: np.ndarray
    stiffness: np.ndarray
    modes: list
    diverged: np.ndarray
    threshold_N: float
    threshold_bracket: tuple
    K_nominal_N_per_m: float
    K_reaction_N_per_m: float
    n_rollouts: int

    def rows(self) -> list[dict]:
        """One dict per force: F_N, max_abs_xi, max_abs_e_m, K_N_per_m, mode, diverged."""
        return [
            {
                "F_N": float(f),
                "max_abs_xi": float(x),
                "max_abs_e_m": float(e),
                "K_N_per_m": float(k),
                "mode": md,
                "diverged": bool(dv),
            }
            for f, x, e, k, md, dv in zip(
                self.forces,
                self.max_abs_xi,
                self.max_abs_e,
                self.stiffness,
                self.modes,
                self.diverged,
                strict=True,
            )
        ]


def _median(x):
    x = np.asarray(x, dtype=float)
    return float(np.median(x)) if x.size else float("nan")


def stiffness_curve(
    m,
    params: sim.Params,
    forces,
    axis="x",
    *,
    duration: float = 3.0,
    controller="proposed",
    site: str = "ee",
    tol: float = 0.1,
    substeps: int = 1,
) -> StiffnessResult:
    """Fig. 6: pulses of amplitude ``forces`` along ``axis``; stiffness, modes, threshold.

    Args:
      m: mjx model (control period = opt.timestep·substeps).
      params: unbatched ``sim.Params`` (its impact timing is kept; amplitude/direction set).
      forces: (n,) pulse amplitudes F_E [N], n ≥ 2, increasing.
      axis: "x", "y", "z" or a (3,) unit vector.
      duration: simulated time [s]; tol: threshold resolution [N].
    Returns:
      ``StiffnessResult``. Threshold bisection reuses the compiled batch of size n.
    """
    forces = np.asarray(forces, dtype=float)
    if forces.ndim != 1 or forces.size < 2 or np.any(np.diff(forces) <= 0):
        raise ValueError("forces must be an increasing 1-D list of at least 2 values")
    if np.any(forces <= 0):
        raise ValueError(f"forces must be > 0 N, got {forces[forces <= 0]}")
    direction = np.asarray(AXES[axis] if isinstance(axis, str) else axis, dtype=float)
    if isinstance(axis, str) and axis not in AXES:
        raise ValueError(f"axis must be one of {sorted(AXES)}, got {axis!r}")
    dt = float(np.asarray(m.opt.timestep)) * substeps
    cfg = sim.Config(
        n_steps=int(round(duration / dt)),
        substeps=substeps,
        controller=controller,
        record="summary",
        site=site,
    )
    n = forces.size
    base = sim.replace(params, **{"impact.direction": direction})
    batch = sim.broadcast(base, n)

    def run(f):
        p = sim.replace(batch, **{"impact.amplitude": f})
        return sim.rollout_batch(m, p, cfg).summary

    s = run(forces)
    xi = np.asarray(s.max_abs_xi)
    e = np.asarray(s.max_abs_e)
    lo, hi = metrics.threshold_from_grid(forces, xi)
    n_roll = n
    if np.isfinite(hi) and lo > 0:
        lo, hi, extra = metrics.bisect_threshold(
            lambda f: np.asarray(run(f).max_abs_xi), lo, hi, batch=n, tol=tol
        )
        n_roll += extra
    K = forces / e
    modes = [metrics.mode_name(x) for x in xi]
    nom = xi < 1.0
    react = ~nom & (forces >= REACTION_MIN_FORCE_N)
    if not react.any():
        react = ~nom
    return StiffnessResult(
        forces=forces,
        max_abs_xi=xi,
        max_abs_e=e,
        stiffness=K,
        modes=modes,
        diverged=np.asarray(s.diverged),
        threshold_N=lo,
        threshold_bracket=(lo, hi),
        K_nominal_N_per_m=_median(K[nom]),
        K_reaction_N_per_m=_median(K[react]),
        n_rollouts=n_roll,
    )
