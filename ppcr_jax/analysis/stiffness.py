"""The stiffness curve: the one threshold search every caller uses.

``stiffness_curve``: a batch of end-effector force pulses along one axis, the apparent
stiffness F_E/max|e| and the mode of each, the nominal-mode threshold refined by batched
bisection (``metrics.bisect_threshold``), and the median stiffness of each plateau (the
paper's Fig. 6 on arm3; section 4.2's push test on the LWR4+). ``curve_from_summary``
turns any batch's summary fields into that ``StiffnessResult`` (grid threshold, medians)
and ``refine_threshold`` bisects its threshold; ``stiffness_curve`` is the two on its own
batch, ``paper.section42`` the two on its scenario batch.

Diverged rollouts (``Summary.diverged``) are flagged, never summarised: the plateau
medians are taken over the other rollouts, and the threshold (and its bracket) is NaN when
a rollout at or below the bracket's upper end diverged — its mode is unknown, so the first
reaction force is too — or when a bisection rollout diverged. ``setup`` builds the model
and ``Params`` of a robot × scenario; ``check_gains`` refuses gains the sampled loop cannot
run (the discretisation and inner-loop limits) before anything is simulated.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .. import robots, scenarios
from ..core import law, theorem1
from ..core.types import AXES, MODE_AXES, Config, Params, broadcast, replace
from ..engine import make_model, rollout_batch
from . import metrics

__all__ = [
    "REACTION_MIN_FORCE_N",
    "Setup",
    "StiffnessResult",
    "check_gains",
    "curve_from_summary",
    "loop_limits",
    "refine_threshold",
    "setup",
    "stiffness_curve",
]

# The paper's reaction plateau is read at F_E >= 30 N (well past the threshold).
REACTION_MIN_FORCE_N = 30.0


@dataclasses.dataclass(frozen=True)
class Setup:
    """What a command needs to simulate ``scenario`` on ``robot`` (from ``setup``).

    robot: ``robots.Robot``; scenario: ``scenarios.Scenario``; m: ``mjx.Model`` at the
    control period dt [s]; params: the scenario's unbatched ``Params``; site: end-effector
    site; duration [s], feedforward, mode_axes: the scenario's defaults for this robot.
    """

    robot: robots.Robot
    scenario: scenarios.Scenario
    m: object
    params: Params
    dt: float
    duration: float
    feedforward: str
    mode_axes: str

    @property
    def site(self) -> str:
        return self.robot.site


def setup(
    robot="arm3",
    scenario="pulse",
    dt: float = 1e-3,
    dtype=jnp.float64,
    substeps: int = 1,
    *,
    t_on=None,
    t_off=None,
    device=None,
) -> Setup:
    """Model, ``Params`` and defaults of ``scenario`` on ``robot`` at control period ``dt``.

    Raises ``ValueError`` for an unknown robot/scenario, a scenario that does not support
    the robot, or dt ≤ 0."""
    rb = robots.get(robot)
    sc = scenarios.get(scenario)
    sc.check(rb)
    if not dt > 0:
        raise ValueError(f"dt must be > 0 s, got {dt}")
    m = make_model(rb.load(), dtype, dt=dt, substeps=substeps, device=device)
    p = scenarios.params(sc, rb, dtype, t_on=t_on, t_off=t_off)
    return Setup(
        robot=rb,
        scenario=sc,
        m=m,
        params=p,
        dt=float(dt),
        duration=float(sc.duration(rb)),
        feedforward=sc.feedforward(rb),
        mode_axes=sc.mode_axes(rb),
    )


def check_gains(robot, params: Params, dt: float, controller: str = "proposed") -> None:
    """Refuse gains the sampled closed loop cannot run, before simulating anything.

    Checks ``law.validate_gains``, K_v > 0, the outer loop's discretisation limit
    k·π²·dt/(4ρ∞) ≤ 1 (``theorem1.check_discretisation``) and the inner loop's
    dt·λ_max(M⁻¹K_v) ≤ 1 at the start configuration q0 (``theorem1.check_inner_loop``,
    M from MuJoCo C). Host-side; leaves may carry a leading batch axis (every row is
    checked). Raises ``ValueError`` naming the parameter and the value that works.
    """
    rb = robots.get(robot)
    law.validate_gains(params.gains)
    kv = np.atleast_2d(np.asarray(params.kv, dtype=float))
    if not np.all(kv > 0):
        raise ValueError(f"kv must be > 0, got kv = {np.asarray(params.kv)}")
    if controller == "proposed":
        theorem1.check_discretisation(params.gains.k, params.gains.rho_inf, dt)
    for kv_i, M in _rows_kv_m(rb, params, kv):
        theorem1.check_inner_loop(kv_i, M, dt)


def _rows_kv_m(rb, params: Params, kv):
    """(K_v (nv,), M(q0) (nv, nv)) per row of ``params`` (M from MuJoCo C, one per q0)."""
    q0 = np.atleast_2d(np.asarray(params.q0, dtype=float))
    Ms = {}
    for i in range(max(kv.shape[0], q0.shape[0])):
        q = q0[min(i, q0.shape[0] - 1)]
        key = q.tobytes()
        if key not in Ms:
            Ms[key] = rb.inertia(q)
        yield kv[min(i, kv.shape[0] - 1)], Ms[key]


def loop_limits(robot, params: Params, dt: float, max_delay: int = 0) -> dict:
    """The sampled-loop ratios of ``params``' gains against the limits for a control delay
    of up to ``max_delay`` periods (``core.theorem1.sampled_loop_limits``; M(q0) of the
    controller's model). ``check_gains`` refuses gains beyond the delay-free limits; these
    are what a delayed plant needs, and a plant-aware command reports them (the gains may
    still run there — that is what it measures). Rows of a batched ``params``: the worst.

    Returns: {"max_delay", "discretisation_ratio", "discretisation_limit",
    "inner_loop_ratio", "inner_loop_limit", "within"}."""
    rb = robots.get(robot)
    kv = np.atleast_2d(np.asarray(params.kv, dtype=float))
    k = np.ravel(np.asarray(params.gains.k, dtype=float))
    rho_inf = np.ravel(np.asarray(params.gains.rho_inf, dtype=float))
    rows = [
        theorem1.sampled_loop_limits(
            k[i % k.size], rho_inf[i % rho_inf.size], kv_i, M, dt, max_delay
        )
        for i, (kv_i, M) in enumerate(_rows_kv_m(rb, params, kv))
    ]
    worst = max(rows, key=lambda r: r["inner_loop_ratio"] / r["inner_loop_limit"])
    return {
        **worst,
        "discretisation_ratio": max(r["discretisation_ratio"] for r in rows),
        "within": all(r["within"] for r in rows),
    }


@dataclasses.dataclass
class StiffnessResult:
    """Result of ``stiffness_curve`` / ``curve_from_summary``.

    forces (n,) [N]; max_abs_xi, max_abs_e (n,) [–, m] on the force axis after onset;
    max_abs_xi_all (n,) [–]: max over axes and the whole run of |ξ_i|;
    stiffness (n,) [N/m]; modes (n,) "nominal"/"reaction" (from ``mode_axes``);
    diverged (n,) bool; threshold_N (the grid's, or refined to ``tol`` N) and its bracket
    (NaN when a diverged rollout decides it, see the module docstring);
    K_nominal_N_per_m (median over nominal forces), K_reaction_N_per_m (median over the
    forces ≥ 30 N whose force axis has left its funnel, |ξ| ≥ 1; over all of those if
    none is that large), both over the rollouts that did not diverge (NaN if none is
    left); mode_axes ("axis" or "any"); n_rollouts.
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
    params: Params,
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
    max_delay: int = 0,
    strategy: str = "none",
    engine: str = "auto",
    task: str = "position",
) -> StiffnessResult:
    """Fig. 6: pulses of amplitude ``forces`` along ``axis``; stiffness, modes, threshold.

    Args:
      m: mjx model (control period = opt.timestep·substeps).
      params: unbatched ``Params`` (its impact timing is kept; amplitude/direction set).
      forces: (n,) pulse amplitudes F_E [N], n ≥ 2, increasing.
      axis: "x", "y", "z" or a (3,) unit vector.
      duration: simulated time [s], > the pulse's end t_off; tol: threshold resolution [N].
      feedforward: ``Config.feedforward`` ("full" = law (28); "gravity" = the paper's
        experimental u = −K_v s_q + G).
      mode_axes: "axis" (reaction mode when |ξ| on the force axis reaches 1; the paper's
        Fig. 6) or "any" (when any |ξ_i| does; the threshold is then the first force
        that takes any axis out of its funnel). ``max_abs_xi_all`` spans the whole run, so
        "any" assumes the arm is inside its funnel before the pulse (true for the
        defaults: e(0) inside ρ0 and, on the LWR4+, e(0) = 0).
      max_delay: ``Config.max_delay`` for a perturbed plant in ``params.plant`` (≥ its
        delay).
      strategy: ``Config.strategy`` (Remark 5's post-impact strategy, with
        ``params.strategy``); a pulse shorter than its T_p never triggers it.
      engine: ``Config.engine`` ("auto" | "chain" | "mjx").
      task: ``Config.task``: "position" (the paper's law) or "pose" (``params.rot`` set,
        e.g. by ``cli.common.apply_task``; ξ and e have six axes, the mode from the force
        axis or, with ``mode_axes="any"``, any of the six; max|e| stays on the force axis).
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
    cfg = Config(
        n_steps=int(round(duration / dt)),
        substeps=substeps,
        controller=controller,
        feedforward=feedforward,
        record="summary",
        site=site,
        max_delay=max_delay,
        strategy=strategy,
        engine=engine,
        task=task,
    )
    n = forces.size
    base = replace(params, **{"impact.direction": direction})
    batch = broadcast(base, n)

    def run(f):
        p = replace(batch, **{"impact.amplitude": f})
        return rollout_batch(m, p, cfg).summary

    def mode_xi(summary):
        return np.asarray(summary.max_abs_xi if mode_axes == "axis" else summary.max_abs_xi_all)

    s = run(forces)
    res = curve_from_summary(
        forces, s.max_abs_xi, s.max_abs_xi_all, s.max_abs_e, s.diverged, mode_axes
    )

    def evaluate(f):
        s = run(f)
        return mode_xi(s), np.asarray(s.diverged)

    return refine_threshold(res, evaluate, batch=n, tol=tol)


def curve_from_summary(
    forces, max_abs_xi, max_abs_xi_all, max_abs_e, diverged, mode_axes: str = "axis"
) -> StiffnessResult:
    """The stiffness curve of a batch of pulses from its summary fields (host-side).

    Args:
      forces: (n,) increasing pulse amplitudes F_E [N].
      max_abs_xi, max_abs_e: (n,) max |ξ·n| [–] and |e·n| [m] on the force axis after
        onset (``Summary.max_abs_xi``/``max_abs_e``).
      max_abs_xi_all: (n,) max over axes and times of |ξ_i| (``Summary.max_abs_xi_all``).
      diverged: (n,) bool (``Summary.diverged``).
      mode_axes: "axis" (the mode from ``max_abs_xi``) or "any" (from ``max_abs_xi_all``).
    Returns:
      ``StiffnessResult`` with the grid's threshold (``metrics.threshold_from_grid``:
      threshold_N = the bracket's lower end) and the plateau medians over the rollouts
      that did not diverge; n_rollouts = n.
    """
    if mode_axes not in MODE_AXES:
        raise ValueError(f"mode_axes must be one of {MODE_AXES}, got {mode_axes!r}")
    forces = np.asarray(forces, dtype=float)
    xi = np.asarray(max_abs_xi, dtype=float)
    xi_all = np.asarray(max_abs_xi_all, dtype=float)
    e = np.asarray(max_abs_e, dtype=float)
    dv = np.asarray(diverged, dtype=bool)
    xi_mode = xi if mode_axes == "axis" else xi_all
    lo, hi = metrics.threshold_from_grid(forces, xi_mode)
    if dv[forces <= hi].any():
        lo = hi = float("nan")
    K = forces / e
    ok = ~dv
    nom = (xi_mode < 1.0) & ok
    out = (xi >= 1.0) & ok  # the force axis has left its funnel
    react = out & (forces >= REACTION_MIN_FORCE_N)
    if not react.any():
        react = out
    return StiffnessResult(
        forces=forces,
        max_abs_xi=xi,
        max_abs_e=e,
        stiffness=K,
        modes=[metrics.mode_name(x) for x in xi_mode],
        diverged=dv,
        threshold_N=lo,
        threshold_bracket=(lo, hi),
        K_nominal_N_per_m=_median(K[nom]),
        K_reaction_N_per_m=_median(K[react]),
        n_rollouts=forces.size,
        max_abs_xi_all=xi_all,
        mode_axes=mode_axes,
    )


def refine_threshold(result: StiffnessResult, evaluate, batch: int, tol: float):
    """``result`` with its grid threshold refined by batched bisection to ``tol`` [N].

    Args:
      result: from ``curve_from_summary``.
      evaluate: forces (batch,) [N] → (max |ξ| of the result's mode axes (batch,),
        diverged (batch,) bool); one call of a compiled batch of size ``batch``.
      batch: forces per call; tol: final bracket width [N].
    Returns:
      a new ``StiffnessResult`` (threshold_N = the refined bracket's lower end,
      n_rollouts increased); ``result`` itself when the bracket is open (all nominal, all
      reaction, or NaN). The threshold is NaN when a bisection rollout diverged.
    """
    lo, hi = result.threshold_bracket
    if not (np.isfinite(hi) and lo > 0):
        return result
    any_diverged = False

    def xi_of(f):
        nonlocal any_diverged
        x, dv = evaluate(f)
        any_diverged |= bool(np.any(dv))
        return x

    lo, hi, extra = metrics.bisect_threshold(xi_of, lo, hi, batch=batch, tol=tol)
    if any_diverged:
        lo = hi = float("nan")
    return dataclasses.replace(
        result,
        threshold_N=lo,
        threshold_bracket=(lo, hi),
        n_rollouts=result.n_rollouts + extra,
    )
