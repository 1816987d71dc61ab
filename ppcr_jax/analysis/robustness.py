"""Robustness of given gains over sampled plants (``core.plantspec``): the stiffness test of
a robot on N perturbed plants at once, with each plant's threshold, K(F_ref), tracking
error, torque saturation and speed flags, and their distribution.

One compiled program runs the whole test: the grid of N plants × n forces in chunks of
``BISECT_PER_PLANT`` forces (``engine.rollout_batch`` with ``Params.plant`` batched), and
the thresholds of all plants are refined together by the same batched bisection as
``stiffness_curve`` (each round evaluates ``BISECT_PER_PLANT`` forces inside every plant's
bracket, in the same program). A plant that leaves its funnel before any pulse
(max |ξ_i| ≥ 1 for t < t_on) has no nominal mode: its threshold is 0.

Units: N, m, s, N/m.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import plant as plant_core
from ..core.types import AXES, MODE_AXES, Config, Params, replace
from ..engine import rollout_batch
from . import metrics
from .stiffness import Setup, loop_limits

__all__ = [
    "QUANTILES",
    "RobustnessResult",
    "Targets",
    "robustness",
    "robustness_many",
]

# The quantiles every report states (5 %, median, 95 %).
QUANTILES = (0.05, 0.5, 0.95)
# Rollouts end this long after the pulse unless a duration is given: max|e| and max|ξ| peak
# by t_off + 0.1 s in every case seen (the tuner's horizon, ``tuning.problem``).
HORIZON_AFTER_PULSE_S = 0.3
# Forces per plant in each batch (the grid's chunks and each bisection round, one compiled
# batch of N × this): a 5 N grid step closes to 0.1 N in three rounds.
BISECT_PER_PLANT = 4
# From this many (gain set, plant) rows on, a bisection round runs only the rows whose
# bracket is still open, padded up to R/2^k rows (k ≤ ``BUCKET_HALVINGS``) so that a few
# compiled batch sizes serve every round: a robust search's 81 × 32 rows often have a
# sixth of them open (the LWR4+'s: 423 of 2,592), and a 7-DOF batch of all of them costs
# ~40 s a round on 2 cores against one ~10 s compile per size. Below it (the tests' and
# a single robustness call's few plants) every round runs all rows: one program.
BUCKET_MIN_ROWS = 512
BUCKET_HALVINGS = 3
# Default tolerances of the targets: threshold ≥ target − 1 N, K within ±10 %.
THRESHOLD_TOL_N = 1.0
STIFFNESS_TOL_REL = 0.10


@dataclasses.dataclass(frozen=True)
class Targets:
    """What each plant must meet: threshold ≥ ``threshold_N`` − ``threshold_tol_N`` and
    |K(F_ref)/``stiffness_N_per_m`` − 1| ≤ ``stiffness_tol`` (either may be None)."""

    threshold_N: float | None = None
    stiffness_N_per_m: float | None = None
    threshold_tol_N: float = THRESHOLD_TOL_N
    stiffness_tol: float = STIFFNESS_TOL_REL

    def meets(self, threshold, K) -> np.ndarray:
        ok = np.ones(np.shape(threshold), bool)
        if self.threshold_N is not None:
            ok &= np.asarray(threshold) >= self.threshold_N - self.threshold_tol_N
        if self.stiffness_N_per_m is not None:
            K_t = self.stiffness_N_per_m  # |K − K_t| ≤ tol·K_t, a few ulps of slack at ±tol
            ok &= np.abs(np.asarray(K) - K_t) <= self.stiffness_tol * K_t * (1.0 + 1e-12)
        return ok


@dataclasses.dataclass
class RobustnessResult:
    """Per-plant results (arrays of length N) and what they were computed for.

    threshold_N: the largest nominal force (0: no nominal mode; the grid's largest force
    when every force stayed nominal, flagged by ``threshold_open``); K_ref_N_per_m:
    F_ref / max |e·n| at F_ref; reaction_at_ref: whether F_ref left the funnel;
    tracking_m: max ‖e‖∞ after the funnel's transient, before the pulse;
    saturation_time_s: the longest torque-saturation time over the forces; over_speed,
    diverged, no_nominal_mode (bool). ``plants``: the sampled ``Plant`` (numpy leaves).
    """

    robot: str
    scenario: str
    axis: str
    f_ref: float
    forces: np.ndarray
    gains: dict
    kv: list
    plants: plant_core.Plant
    threshold_N: np.ndarray
    threshold_open: np.ndarray
    K_ref_N_per_m: np.ndarray
    reaction_at_ref: np.ndarray
    tracking_m: np.ndarray
    saturation_time_s: np.ndarray
    over_speed: np.ndarray
    diverged: np.ndarray
    no_nominal_mode: np.ndarray
    n_rollouts: int
    targets: Targets | None = None
    spec: dict | None = None
    spec_text: str = ""
    collision: object = None  # analysis.collision_robustness.CollisionRobustness, or None
    # The gains' sampled-loop ratios against the limits for the plants' largest delay
    # (``stiffness.loop_limits``); None when not computed.
    loop_limits: dict | None = None

    @property
    def n(self) -> int:
        return int(self.threshold_N.size)

    def meets(self) -> np.ndarray:
        """Per plant: meets the targets (all True without targets); diverged never does."""
        ok = ~self.diverged
        if self.targets is not None:
            ok &= self.targets.meets(self.threshold_N, self.K_ref_N_per_m)
        return ok

    def stats(self) -> dict:
        """Worst case, quantiles and the fraction meeting the targets (JSON-ready)."""

        def dist(x, worst):
            x = np.asarray(x, float)[~self.diverged]
            if not x.size:
                return {"worst": None}
            out = {"worst": float(worst(x)), "min": float(x.min()), "max": float(x.max())}
            for q in QUANTILES:
                out[f"q{int(round(q * 100)):02d}"] = float(np.quantile(x, q))
            return out

        return {
            "n_plants": self.n,
            "threshold_N": dist(self.threshold_N, np.min),
            "K_ref_N_per_m": dist(self.K_ref_N_per_m, np.max),
            "tracking_m": dist(self.tracking_m, np.max),
            "saturation_time_s": dist(self.saturation_time_s, np.max),
            "fraction_no_nominal_mode": float(np.mean(self.no_nominal_mode)),
            "fraction_over_speed": float(np.mean(self.over_speed)),
            "fraction_diverged": float(np.mean(self.diverged)),
            "fraction_meeting_targets": float(np.mean(self.meets())),
        }

    def failing(self) -> list[dict]:
        """The plants that miss the targets (or diverged), with what they are."""
        rows = []
        P = self.plants
        for i in np.flatnonzero(~self.meets()):
            rows.append(
                {
                    "plant": int(i),
                    "threshold_N": float(self.threshold_N[i]),
                    "K_ref_N_per_m": float(self.K_ref_N_per_m[i]),
                    "payload_kg": float(P.payload_mass[i]),
                    "payload_com_m": [float(v) for v in P.payload_com[i]],
                    "delay_periods": int(P.delay[i]),
                    "no_nominal_mode": bool(self.no_nominal_mode[i]),
                    "diverged": bool(self.diverged[i]),
                }
            )
        return rows

    def to_dict(self) -> dict:
        t = self.targets
        return {
            "robot": self.robot,
            "scenario": self.scenario,
            "axis": self.axis,
            "f_ref_N": self.f_ref,
            "forces_N": self.forces.tolist(),
            "gains": self.gains,
            "kv": self.kv,
            "plant_spec": self.spec,
            "plant_spec_text": self.spec_text,
            "targets": None if t is None else dataclasses.asdict(t),
            "stats": self.stats(),
            "rollouts": self.n_rollouts,
            "failing": self.failing(),
            "per_plant": {
                "threshold_N": self.threshold_N.tolist(),
                "threshold_open": self.threshold_open.tolist(),
                "K_ref_N_per_m": self.K_ref_N_per_m.tolist(),
                "reaction_at_ref": self.reaction_at_ref.tolist(),
                "tracking_m": self.tracking_m.tolist(),
                "saturation_time_s": self.saturation_time_s.tolist(),
                "over_speed": self.over_speed.tolist(),
                "diverged": self.diverged.tolist(),
                "payload_kg": np.asarray(self.plants.payload_mass).tolist(),
                "payload_com_m": np.asarray(self.plants.payload_com).tolist(),
                "delay_periods": np.asarray(self.plants.delay).tolist(),
            },
            "collision": None if self.collision is None else self.collision.to_dict(self.plants),
            "loop_limits": self.loop_limits,
        }


def _bucket(n: int, R: int) -> int:
    """The smallest of R, ⌈R/2⌉, ⌈R/4⌉, … (``BUCKET_HALVINGS`` halvings) that holds n."""
    size = R
    for _ in range(BUCKET_HALVINGS):
        half = -(-size // 2)
        if half < n:
            break
        size = half
    return size


def _take(tree, idx):
    return jax.tree_util.tree_map(lambda x: x[idx], tree)


def robustness(
    su: Setup,
    params: Params,
    plants: plant_core.Plant,
    *,
    forces=None,
    axis: str | None = None,
    f_ref: float = 40.0,
    duration: float | None = None,
    tol: float = 0.1,
    max_delay: int = 0,
    targets: Targets | None = None,
    engine: str = "auto",
    progress=None,
    task: str = "position",
) -> RobustnessResult:
    """The stiffness test of ``su`` (robot × scenario) with ``params``'s gains on each of
    the N ``plants``.

    Args:
      su: ``analysis.setup(robot, scenario, dt)``.
      params: unbatched ``Params`` (the gains to test; its ``plant`` is ignored).
      plants: a ``Plant`` with leaves of leading axis N (``PlantSpec.sample``).
      forces: (n,) increasing pulse amplitudes [N] (default: the robot's stiffness test);
        F_ref is added if missing.
      axis: "x" | "y" | "z" (default: the robot's); f_ref [N]: where K is read.
      duration [s]: default the pulse's end + ``HORIZON_AFTER_PULSE_S`` (or the
        scenario's horizon if shorter); tol [N]: threshold resolution.
      max_delay: ``Config.max_delay`` (≥ the plants' largest delay).
      targets: ``Targets`` for ``meets``/``failing``; engine: ``Config.engine``.
      progress: an optional callable(str) told of each stage.
      task: ``Config.task`` ("position" | "pose": ``params.rot`` set, e.g. by
        ``cli.common.apply_task``; the mode then from the force axis or any of six axes).
    Returns:
      ``RobustnessResult``.
    """
    return robustness_many(
        su,
        [params],
        plants,
        forces=forces,
        axis=axis,
        f_ref=f_ref,
        duration=duration,
        tol=tol,
        max_delay=max_delay,
        targets=targets,
        engine=engine,
        progress=progress,
        task=task,
    )[0]


class _Rows:
    """The batch's R = G·N rows (gain set g, plant n at row g·N + n) and their rollouts.

    ``run`` rolls out (n, b) forces of n rows (default: all R) in one ``rollout_batch``
    call; ``rollouts`` counts them (padding included, ``robustness_many`` takes the grid's
    padding off)."""

    def __init__(self, su: Setup, params_seq, P: plant_core.Plant, cfg: Config, axis: str):
        self.su, self.cfg = su, cfg
        self.P = P
        self.N = int(np.shape(P.payload_mass)[0])
        self.G = len(params_seq)
        self.R = self.G * self.N
        self.dtype = jnp.asarray(params_seq[0].kv).dtype
        direction = np.asarray(AXES[axis])
        bases = [
            replace(p._replace(plant=None), **{"impact.direction": direction}) for p in params_seq
        ]
        self.base = jax.tree_util.tree_map(lambda *x: np.stack([np.asarray(v) for v in x]), *bases)
        self.rollouts = 0
        self._batches = {}  # b -> the Params of all R rows, b forces each

    def gather(self, rows):
        """The batch's ``Params`` of ``rows`` (n,) (gain set and plant per row)."""
        N = self.N
        bt = jax.tree_util.tree_map(lambda x: jnp.asarray(x[rows // N]), self.base)
        plant = jax.tree_util.tree_map(lambda x: jnp.asarray(x[rows % N], self.dtype), self.P)
        return bt._replace(plant=plant)

    def run(self, F, rows=None):
        """Roll out the (n, b) forces [N] of ``rows`` (default: all R); (summary, plant
        summary) with leaves (n, b, ...)."""
        n, b = F.shape
        R = self.R
        if rows is None:
            if b not in self._batches:
                self._batches[b] = self.gather(np.repeat(np.arange(R), b))
            pb, size = self._batches[b], R
        else:
            size = _bucket(n, R)
            pad = np.concatenate([rows, np.full(size - n, rows[0])])
            F = np.concatenate([F, np.broadcast_to(F[:1], (size - n, b))])
            pb = self.gather(np.repeat(pad, b))
        p = replace(pb, **{"impact.amplitude": jnp.asarray(np.ravel(F), self.dtype)})
        out = rollout_batch(self.su.m, p, self.cfg)
        self.rollouts += size * b
        return jax.tree_util.tree_map(
            lambda x: np.asarray(x).reshape((size, b) + np.shape(x)[1:])[:n],
            (out.summary, out.plant),
        )

    def mode_xi(self, s):
        """The max |ξ| that decides the mode: on the axis, or over all axes (``mode_axes``)."""
        return s.max_abs_xi if self.su.mode_axes == "axis" else s.max_abs_xi_all


class _Brackets(NamedTuple):
    """Per row (R,): the threshold's bracket [lo, hi] [N] (hi = inf: every force nominal;
    0, 0: no nominal mode), whether the row diverged and whether it left its funnel
    before the pulse (no nominal mode); lo, hi and diverged are refined in place."""

    lo: np.ndarray
    hi: np.ndarray
    diverged: np.ndarray
    no_nominal: np.ndarray


def _force_grid(rb, forces, f_ref: float):
    """The test's increasing forces [N] with F_ref on them, and F_ref's index."""
    from ..core.checks import parse_range

    grid = parse_range(rb.stiffness.forces, "forces") if forces is None else forces
    grid = np.unique(np.append(np.asarray(grid, float), float(f_ref)))
    if np.any(grid <= 0):
        raise ValueError(f"forces must be > 0 N, got {grid[grid <= 0]}")
    return grid, int(np.flatnonzero(grid == float(f_ref))[0])


def _config(su: Setup, params_seq, duration, max_delay: int, engine: str, task: str = "position"):
    """The rollouts' summary ``Config`` and their duration [s]: to the pulse's end +
    ``HORIZON_AFTER_PULSE_S`` (or ``duration``), for the plants' largest delay, with
    ``Config.task = task``."""
    t_off = max(float(np.max(np.asarray(p.impact.t_off))) for p in params_seq)
    duration = float(duration or min(su.duration, t_off + HORIZON_AFTER_PULSE_S))
    if not duration > t_off:
        raise ValueError(f"duration must be > the pulse's end t_off = {t_off:g} s, got {duration}")
    cfg = Config(
        n_steps=int(round(duration / su.dt)),
        record="summary",
        site=su.robot.site,
        feedforward=su.feedforward,
        max_delay=int(max_delay),
        engine=engine,
        task=task,
    )
    return cfg, duration


def _run_grid(rows: _Rows, grid, b: int):
    """Every row on the whole grid, in chunks of ``b`` forces (the last padded with the
    largest force), so the grid and the bisection share one compiled program (a 7-DOF
    float64 compile is ~20 s cold on 2 cores); (summary, plant summary) of (R, n_f)."""
    n_f = grid.size
    n_chunks = -(-n_f // b)
    padded = np.append(grid, np.full(n_chunks * b - n_f, grid[-1]))
    R = rows.R
    cols = [padded[j * b : (j + 1) * b] for j in range(n_chunks)]
    chunks = [rows.run(np.broadcast_to(c, (R, b))) for c in cols]
    rows.rollouts -= R * (n_chunks * b - n_f)  # the padding is not a rollout of the test
    return jax.tree_util.tree_map(lambda *x: np.concatenate(x, axis=1)[:, :n_f], *chunks)


def _grid_brackets(rows: _Rows, grid, s, ps) -> _Brackets:
    """Each row's bracket on the grid (``metrics.threshold_from_grid``); a row out of its
    funnel before the pulse has no nominal mode: [0, 0]."""
    xi = rows.mode_xi(s)
    R = rows.R
    no_nominal = (ps.max_abs_xi_before >= 1.0).any(axis=1)
    lo = np.zeros(R)
    hi = np.full(R, np.inf)
    for i in range(R):
        lo[i], hi[i] = metrics.threshold_from_grid(grid, xi[i])
    lo[no_nominal] = 0.0
    hi[no_nominal] = 0.0
    return _Brackets(lo, hi, s.diverged.any(axis=1), no_nominal)


def _bisection_forces(br: _Brackets, active, grid, b: int, R: int):
    """The rows of a bisection round (n,), their (n, b) forces [N] — b equally spaced
    inside each open bracket, lo + (hi − lo)·(i/(b + 1)) — and whether they are a subset:
    from ``BUCKET_MIN_ROWS`` rows on only the open ones (``_Rows.run`` pads them to a
    bucket size), else all R (one program; the closed rows rerun the grid's first forces).
    ``metrics.bisect_threshold`` rounds the same points as ((hi − lo)·i)/(b + 1), an ulp
    apart: this order is kept so that the recorded thresholds stay bit for bit."""
    k = np.arange(1, b + 1) / (b + 1)
    lo, hi = br.lo, br.hi
    if R >= BUCKET_MIN_ROWS:
        act = np.flatnonzero(active)
        return act, lo[act, None] + (hi - lo)[act, None] * k, True
    width = np.where(active, hi - lo, 0.0)
    F = np.where(active[:, None], lo[:, None] + width[:, None] * k, grid[:b])
    return np.arange(R), F, False


def _narrow(br: _Brackets, active, act, F, xi, div) -> None:
    """Intersect each open row's bracket with the bracket of the threshold on its own b
    forces (``metrics.threshold_from_grid``: its nominal–reaction step, its largest force
    when all stay nominal); a row that diverged on any of them is marked."""
    for j_, i in enumerate(act):
        if not active[i]:
            continue
        br.diverged[i] |= div[j_]
        lo_f, hi_f = metrics.threshold_from_grid(F[j_], xi[j_])
        br.lo[i] = max(br.lo[i], lo_f)  # lo_f = 0 when the first force reacts: lo stays
        br.hi[i] = min(br.hi[i], hi_f)  # hi_f = inf when none reacts: hi stays


def _bisect(rows: _Rows, br: _Brackets, grid, b: int, tol: float, say) -> None:
    """Refine every open bracket to ≤ ``tol`` [N] at once: ``metrics.bisect_threshold``'s
    rounds (b forces inside the bracket, until hi − lo ≤ tol) for all rows in one batch."""
    rounds = 0
    while True:
        active = np.isfinite(br.hi) & (br.hi - br.lo > tol) & ~br.diverged
        if not active.any():
            return
        rounds += 1
        say(f"bisection round {rounds}: {int(active.sum())} brackets wider than {tol:g} N")
        act, F, subset = _bisection_forces(br, active, grid, b, rows.R)
        sb, _ = rows.run(F, act if subset else None)
        _narrow(br, active, act, F, rows.mode_xi(sb), sb.diverged.any(axis=1))


def _results(rows: _Rows, params_seq, grid, j_ref, f_ref, axis, s, ps, br, max_delay, targets):
    """One ``RobustnessResult`` per gain set, over its N rows."""
    su, N, G = rows.su, rows.N, rows.G
    rb = su.robot
    e_ref = s.max_abs_e[:, j_ref]
    K_ref = np.where(e_ref > 0, f_ref / np.where(e_ref > 0, e_ref, 1.0), np.inf)
    out = []
    limits = {}
    for g, params in enumerate(params_seq):
        sl = slice(g * N, (g + 1) * N)
        key = (np.asarray(params.kv).tobytes(), float(params.gains.k), float(params.gains.rho_inf))
        if key not in limits:
            limits[key] = loop_limits(rb, params, su.dt, max_delay)
        gn = params.gains
        out.append(
            RobustnessResult(
                robot=rb.name,
                scenario=su.scenario.name,
                axis=axis,
                f_ref=float(f_ref),
                forces=grid,
                gains={f: np.asarray(getattr(gn, f)).tolist() for f in gn._fields},
                kv=np.asarray(params.kv).tolist(),
                plants=rows.P,
                threshold_N=br.lo[sl],
                threshold_open=~np.isfinite(br.hi[sl]),
                K_ref_N_per_m=K_ref[sl],
                reaction_at_ref=s.max_abs_xi[sl, j_ref] >= 1.0,
                tracking_m=ps.max_abs_e_settled[sl, 0],
                saturation_time_s=ps.saturation_time[sl].max(axis=1),
                over_speed=ps.over_speed[sl].any(axis=1),
                diverged=br.diverged[sl],
                no_nominal_mode=br.no_nominal[sl],
                n_rollouts=rows.rollouts // G,
                targets=targets,
                loop_limits=limits[key],
            )
        )
    return out


def robustness_many(
    su: Setup,
    params_seq,
    plants: plant_core.Plant,
    *,
    forces=None,
    axis: str | None = None,
    f_ref: float = 40.0,
    duration: float | None = None,
    tol: float = 0.1,
    max_delay: int = 0,
    targets: Targets | None = None,
    engine: str = "auto",
    progress=None,
    task: str = "position",
) -> list[RobustnessResult]:
    """``robustness`` of G gain sets on the same N plants, as one batch of G × N × forces:
    the tuners' batch of gains × plants (one compiled program for the grid and every
    bisection round, whatever the gains).

    Args:
      params_seq: a sequence of G unbatched ``Params`` that differ only in their leaves
        (gains, K_v, rotation gains, ...); their ``plant`` is ignored. The rest as
        ``robustness``.
    Returns:
      a list of G ``RobustnessResult``, one per gain set, each over all N plants.
    """
    params_seq = list(params_seq)
    if not params_seq:
        raise ValueError("params_seq must hold at least one Params")
    axis = axis or su.robot.stiffness.axis
    if axis not in AXES:
        raise ValueError(f"axis must be one of x, y, z, got {axis!r}")
    if su.mode_axes not in MODE_AXES:
        raise ValueError(f"mode_axes must be one of {MODE_AXES}, got {su.mode_axes!r}")
    grid, j_ref = _force_grid(su.robot, forces, f_ref)
    P = jax.tree_util.tree_map(np.asarray, plants)
    plant_core.validate(P, int(su.m.nv), max_delay, su.dt)
    cfg, duration = _config(su, params_seq, duration, max_delay, engine, task)
    rows = _Rows(su, params_seq, P, cfg, axis)
    say = progress or (lambda msg: None)
    who = f"{rows.G} gain sets x {rows.N} plants" if rows.G > 1 else f"{rows.N} plants"
    say(f"{who} x {grid.size} forces = {rows.R * grid.size} rollouts of {duration:g} s")
    b = min(BISECT_PER_PLANT, grid.size)  # every batch is b forces wide: one program
    s, ps = _run_grid(rows, grid, b)
    br = _grid_brackets(rows, grid, s, ps)
    _bisect(rows, br, grid, b, tol, say)
    return _results(rows, params_seq, grid, j_ref, f_ref, axis, s, ps, br, max_delay, targets)
