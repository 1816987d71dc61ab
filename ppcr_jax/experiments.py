"""The paper's experiments, built on ``sim`` and ``metrics`` (what the CLI calls).

``stiffness_curve``: the Fig. 6 experiment — a batch of end-effector force pulses along
one axis, the apparent stiffness F_E/max|e| and the mode of each, the nominal-mode
threshold refined by batched bisection, and the median stiffness of each plateau.

``STIFFNESS_DEFAULTS``: the per-robot defaults of ``ppcr stiffness`` — arm3: the paper's
Fig. 6 (x-pulses of 5-60 N in 1 N steps, 3 s, full feed-forward (28), mode from the
force axis); lwr4plus: the paper's section 4.2 push test (+y pushes of 5-60 N in 5 N
steps, 1.5 s, the experimental gravity-only feed-forward, mode from any axis: a y-push
leaves the funnel through x first, see ``ppcr_jax.lwr``).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from . import metrics, robots, sim

__all__ = [
    "AXES",
    "MODE_AXES",
    "STIFFNESS_DEFAULTS",
    "StiffnessResult",
    "parse_range",
    "setup",
    "stiffness_curve",
    "wall_params",
]

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
# The paper's reaction plateau is read at F_E >= 30 N (well past the threshold).
REACTION_MIN_FORCE_N = 30.0
# How a rollout's mode is read: "axis" = |ξ| on the force axis only (the paper's Fig. 6,
# arm3), "any" = any |ξ_i| (the LWR4+, whose y-pushes leave the funnel through x first).
MODE_AXES = ("axis", "any")

# The paper's spring wall (Fig. 8; ``reproduce`` and ``sweep``'s "wall" scenario): stiffness
# [N/m], the time at which p_d reaches the surface [s], how long the wall stays [s].
WALL_STIFFNESS = 1000.0
WALL_CONTACT_T = 1.0
WALL_DURATION = 0.5

# ``ppcr stiffness`` defaults per robot: forces (parse_range text) [N], axis, duration [s],
# feed-forward variant (``sim.FEEDFORWARDS``), mode axes. The pulse timing and gains are
# those of ``sim.default_params(robot)`` (arm3: 0.95-1.05 s; lwr4plus: 0.5-0.8 s, 30 1/s
# edges, the paper's 4.2 gains and K_v = diag(25, 50, 25, 25, 2.5, 0.25, 0.025)).
STIFFNESS_DEFAULTS = {
    "arm3": {
        "forces": "5:61:1",
        "axis": "x",
        "duration": 3.0,
        "feedforward": "full",
        "mode_axes": "axis",
    },
    "lwr4plus": {
        "forces": "5:61:5",
        "axis": "y",
        "duration": 1.5,
        "feedforward": "gravity",
        "mode_axes": "any",
    },
}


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


def wall_params(p: sim.Params) -> sim.Params:
    """``p`` with the spring wall instead of the pulse: WALL_STIFFNESS [N/m] on the
    half-space x < x_w, x_w = p_dx(WALL_CONTACT_T) (where the desired path is then),
    present from t = 0 to WALL_CONTACT_T + WALL_DURATION [s]."""
    x_w = float(sim.quintic(WALL_CONTACT_T, p.task)[0][0])
    return sim.replace(
        p,
        **{
            "impact.amplitude": 0.0,
            "wall.stiffness": WALL_STIFFNESS,
            "wall.point": np.array([x_w, 0.0, 0.0]),
            "wall.normal": np.array([1.0, 0.0, 0.0]),
            "wall.t_on": 0.0,
            "wall.t_off": WALL_CONTACT_T + WALL_DURATION,
        },
    )


def setup(robot: str = "arm3", dt: float = 1e-3, dtype=jnp.float64, substeps: int = 1):
    """(mjx model, default params, site) for ``robot`` at control period ``dt`` [s]."""
    spec = robots.spec(robot)
    m = sim.make_model(robots.load(robot), dtype, dt=dt, substeps=substeps)
    return m, sim.default_params(robot, dtype), spec.site


@dataclasses.dataclass
class StiffnessResult:
    """Result of ``stiffness_curve``.

    forces (n,) [N]; max_abs_xi, max_abs_e (n,) [–, m] on the force axis after onset;
    max_abs_xi_all (n,) [–]: max over axes and the whole run of |ξ_i|;
    stiffness (n,) [N/m]; modes (n,) "nominal"/"reaction" (from ``mode_axes``);
    diverged (n,) bool; threshold_N (refined, ``tol`` N) and its bracket;
    K_nominal_N_per_m (median over nominal forces), K_reaction_N_per_m (median over the
    forces ≥ 30 N whose force axis has left its funnel, |ξ| ≥ 1; over all of those if
    none is that large); mode_axes ("axis" or "any"); n_rollouts.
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
    max_abs_xi_all: np.ndarray = None
    mode_axes: str = "axis"

    def rows(self) -> list[dict]:
        """One dict per force: F_N, max_abs_xi (force axis), max_abs_xi_all (any axis),
        max_abs_e_m, K_N_per_m, mode, diverged."""
        xa = self.max_abs_xi if self.max_abs_xi_all is None else self.max_abs_xi_all
        return [
            {
                "F_N": float(f),
                "max_abs_xi": float(x),
                "max_abs_xi_all": float(xx),
                "max_abs_e_m": float(e),
                "K_N_per_m": float(k),
                "mode": md,
                "diverged": bool(dv),
            }
            for f, x, xx, e, k, md, dv in zip(
                self.forces,
                self.max_abs_xi,
                xa,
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
    feedforward: str = "full",
    mode_axes: str = "axis",
) -> StiffnessResult:
    """Fig. 6: pulses of amplitude ``forces`` along ``axis``; stiffness, modes, threshold.

    Args:
      m: mjx model (control period = opt.timestep·substeps).
      params: unbatched ``sim.Params`` (its impact timing is kept; amplitude/direction set).
      forces: (n,) pulse amplitudes F_E [N], n ≥ 2, increasing.
      axis: "x", "y", "z" or a (3,) unit vector.
      duration: simulated time [s], > the pulse's end t_off; tol: threshold resolution [N].
      feedforward: ``sim.Config.feedforward`` ("full" = law (28); "gravity" = the paper's
        experimental u = −K_v s_q + G).
      mode_axes: "axis" (reaction mode when |ξ| on the force axis reaches 1; the paper's
        Fig. 6) or "any" (when any |ξ_i| does; the threshold is then the first force
        that takes any axis out of its funnel). ``max_abs_xi_all`` spans the whole run, so
        "any" assumes the arm is inside its funnel before the pulse (true for the
        defaults: e(0) inside ρ0 and, on the LWR4+, e(0) = 0).
    Returns:
      ``StiffnessResult``. Threshold bisection reuses the compiled batch of size n.
    """
    forces = np.asarray(forces, dtype=float)
    if forces.ndim != 1 or forces.size < 2 or np.any(np.diff(forces) <= 0):
        raise ValueError("forces must be an increasing 1-D list of at least 2 values")
    if np.any(forces <= 0):
        raise ValueError(f"forces must be > 0 N, got {forces[forces <= 0]}")
    if isinstance(axis, str) and axis not in AXES:
        raise ValueError(f"axis must be one of {sorted(AXES)}, got {axis!r}")
    direction = np.asarray(AXES[axis] if isinstance(axis, str) else axis, dtype=float)
    if mode_axes not in MODE_AXES:
        raise ValueError(f"mode_axes must be one of {MODE_AXES}, got {mode_axes!r}")
    t_off = float(np.max(np.asarray(params.impact.t_off)))
    if not duration > t_off:
        raise ValueError(f"duration must be > the pulse's end t_off = {t_off:g} s, got {duration}")
    dt = float(np.asarray(m.opt.timestep)) * substeps
    cfg = sim.Config(
        n_steps=int(round(duration / dt)),
        substeps=substeps,
        controller=controller,
        feedforward=feedforward,
        record="summary",
        site=site,
    )
    n = forces.size
    base = sim.replace(params, **{"impact.direction": direction})
    batch = sim.broadcast(base, n)

    def run(f):
        p = sim.replace(batch, **{"impact.amplitude": f})
        return sim.rollout_batch(m, p, cfg).summary

    def mode_xi(summary):
        return np.asarray(summary.max_abs_xi if mode_axes == "axis" else summary.max_abs_xi_all)

    s = run(forces)
    xi = np.asarray(s.max_abs_xi)
    xi_all = np.asarray(s.max_abs_xi_all)
    xi_mode = mode_xi(s)
    e = np.asarray(s.max_abs_e)
    lo, hi = metrics.threshold_from_grid(forces, xi_mode)
    n_roll = n
    if np.isfinite(hi) and lo > 0:
        lo, hi, extra = metrics.bisect_threshold(
            lambda f: mode_xi(run(f)), lo, hi, batch=n, tol=tol
        )
        n_roll += extra
    K = forces / e
    modes = [metrics.mode_name(x) for x in xi_mode]
    nom = xi_mode < 1.0
    out = xi >= 1.0  # the force axis has left its funnel
    react = out & (forces >= REACTION_MIN_FORCE_N)
    if not react.any():
        react = out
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
        max_abs_xi_all=xi_all,
        mode_axes=mode_axes,
    )
