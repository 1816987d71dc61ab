"""The clamping scenario's metrics (``scenarios.clamping``): forces over time against a
region's ISO/TS 15066 limits, with and without Remark 5's post-impact strategy.

``ClampingMetrics``   per rollout: the transient peak, the quasi-static force (its maximum
                      after the transient window and its value at the release), the time
                      until it falls below F_qs for good, the return to nominal mode.
``clamping_metrics``  the metrics from traces (‖F‖, reaction-mode flags).
``clamp``             batched rollouts of the clamping at several speeds (one compiled
                      program per controller and strategy, ``BATCH`` at a time).

Units: N, m, s.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .. import robots
from ..core import iso15066
from ..core.types import Config, Params, replace
from ..scenarios import clamping, collision
from . import safety

__all__ = [
    "BATCH",
    "SPEED_MIN",
    "ClampingMetrics",
    "clamp",
    "clamping_metrics",
    "max_speed",
    "plot_forces",
]

# The slowest speed a clamping search tries [m/s]: the 0.2 m path then lasts 15 s (17 s
# simulated); one horizon for every speed of a search shares one compiled program.
SPEED_MIN = 0.05
BATCH = safety.BATCH
CONTACT_FORCE_N = 1e-9  # first contact: ‖F‖ above this (the spring is exactly 0 off contact)


@dataclasses.dataclass(frozen=True)
class ClampingMetrics:
    """Per rollout, arrays of shape (B,):

    speed [m/s]; t_contact [s] (NaN: never touched); t_release [s] (first contact + the
    hold); peak_transient_N (max ‖F‖ over the first ``collision.TRANSIENT_S`` of contact);
    quasi_static_N (max ‖F‖ from the end of that window to the release; ISO's
    quasi-static phase); quasi_static_end_N (‖F‖ at the last period before the release);
    t_below_qs_s (from first contact to the instant after which ‖F‖ ≤ F_qs until the
    release; NaN: still above at the release); return_time_s (from the end of contact to
    the last period in reaction mode; NaN: still in reaction mode at the end); returned,
    diverged (bool).
    """

    speed: np.ndarray
    t_contact: np.ndarray
    t_release: np.ndarray
    peak_transient_N: np.ndarray
    quasi_static_N: np.ndarray
    quasi_static_end_N: np.ndarray
    t_below_qs_s: np.ndarray
    return_time_s: np.ndarray
    returned: np.ndarray
    diverged: np.ndarray

    def inside(self, region: iso15066.Region) -> np.ndarray:
        """(B,) bool: transient peak ≤ F_T and quasi-static ≤ F_qs, touched, not diverged."""
        return safety.inside(self, region)

    def row(self, i: int) -> dict:
        return safety.row(self, i)


def clamping_metrics(t, fmag, react, hold, F_qs, diverged=None, speed=None) -> ClampingMetrics:
    """``ClampingMetrics`` from traces.

    Args:
      t: (S,) [s]; fmag: (B, S) ‖F‖ [N]; react: (B, S) bool (max_i |ξ_i| ≥ 1); hold: (B,)
      or () the release after first contact [s] (``clamping.release_time``); F_qs: the
      region's quasi-static limit [N]; diverged: (B,) bool; speed: (B,) [m/s] (recorded).
    """
    fmag = np.asarray(fmag, dtype=float)
    react = np.asarray(react, bool)
    B, S = fmag.shape
    t = np.asarray(t, dtype=float).reshape(S)
    hold = np.broadcast_to(np.asarray(hold, dtype=float), (B,))
    keys = ("t_contact", "t_release", "peak", "qs", "qs_end", "below", "ret")
    out = {k: np.full(B, np.nan) for k in keys}
    returned = np.zeros(B, bool)
    for b in range(B):
        idx = np.flatnonzero(fmag[b] > CONTACT_FORCE_N)
        if idx.size == 0:
            continue
        tc, te = t[idx[0]], t[idx[-1]]
        tr = tc + hold[b]
        clamped = (t >= tc) & (t < tr)
        qs = clamped & (t >= tc + collision.TRANSIENT_S)
        out["t_contact"][b], out["t_release"][b] = tc, tr
        out["peak"][b] = fmag[b, (t >= tc) & (t < tc + collision.TRANSIENT_S)].max()
        out["qs"][b] = fmag[b, qs].max() if qs.any() else 0.0
        last = np.flatnonzero(clamped)[-1]
        out["qs_end"][b] = fmag[b, last]
        above = np.flatnonzero(clamped & (fmag[b] > F_qs))
        if above.size == 0:
            out["below"][b] = 0.0
        elif above[-1] < last:
            out["below"][b] = t[above[-1] + 1] - tc
        late = react[b] & (t >= te)
        if not late.any():
            out["ret"][b], returned[b] = 0.0, True
        elif not react[b, -1]:
            out["ret"][b], returned[b] = t[late][-1] - te, True
    return ClampingMetrics(
        speed=np.full(B, np.nan) if speed is None else np.asarray(speed, dtype=float),
        t_contact=out["t_contact"],
        t_release=out["t_release"],
        peak_transient_N=out["peak"],
        quasi_static_N=out["qs"],
        quasi_static_end_N=out["qs_end"],
        t_below_qs_s=out["below"],
        return_time_s=out["ret"],
        returned=returned,
        diverged=np.zeros(B, bool) if diverged is None else np.asarray(diverged, bool),
    )


def config(
    robot,
    dt: float,
    controller: str,
    feedforward: str,
    strategy: str,
    through: float,
    engine: str = "auto",
    task: str = "position",
):
    """The one ``Config`` of a clamping search (the horizon of ``SPEED_MIN``), with
    ``Config.task = task``."""
    return Config(
        n_steps=clamping.n_steps(SPEED_MIN, dt, through),
        controller=controller,
        feedforward=feedforward,
        record="full",
        site=robots.get(robot).site,
        strategy=strategy,
        engine=engine,
        task=task,
    )


def clamp(
    m,
    robot,
    base: Params,
    speeds,
    region: str,
    *,
    dt: float,
    through: float = clamping.THROUGH_M,
    strategy: str = "none",
    controller: str = "proposed",
    feedforward: str | None = None,
    kp: float | None = None,
    axis: str | None = None,
    traces: bool = False,
    engine: str = "auto",
    task: str = "position",
):
    """Clamp ``region`` at each of ``speeds`` [m/s] with ``base``'s gains, K_v and
    (``strategy`` not "none") ``base.strategy``.

    ``m``: the robot's model at control period ``dt`` [s]; ``controller``: "proposed" or
    "impedance" (K_p = ``kp`` [N/m]). Rows run ``BATCH`` at a time on one program whose
    horizon is ``SPEED_MIN``'s. Diverged rollouts are flagged, never NaN. ``task``:
    ``Config.task`` ("pose": ``base.rot`` set, the proposed law only; R_d and the
    posture's q_n are the path start's, ``scenarios.collision``).
    Returns ``ClampingMetrics``; with ``traces``, (metrics, t (S,) [s], ‖F‖ (B, S) [N],
    reaction flags (B, S)).
    Raises:
      ValueError: a speed below ``SPEED_MIN``, an unknown region, a bad --through, a
        strategy without its leaves.
    """
    rb = robots.get(robot)
    reg = iso15066.region(region)
    v = collision.check_speed(speeds)
    d = clamping.check_through(through)
    if np.any(v < SPEED_MIN * (1 - 1e-9)):
        raise ValueError(f"--speed must be >= {SPEED_MIN:g} m/s here, got {v.min():g}")
    ff = feedforward or rb.stiffness.feedforward
    cfg = config(rb, dt, controller, ff, strategy, d, engine, task)
    rows = []
    for V in v:
        p = clamping.clamping_params(rb, region, float(V), through=d, base=base, axis=axis)
        if kp is not None:
            p = replace(p, **{"impedance.kp_high": kp, "impedance.delay": 1e9})
        rows.append(p)
    t = np.arange(cfg.n_steps) * dt
    fmag, react, div = safety.run_rows(m, rows, cfg, safety._trace)
    hold = np.array([clamping.release_time(float(V), d) for V in v])
    res = clamping_metrics(t, fmag, react, hold, reg.F_qs, div, v)
    return (res, t, fmag, react) if traces else res


def max_speed(m, robot, base: Params, region: str, **kw):
    """(v_max [m/s], the ``ClampingMetrics`` row at v_max or None): the largest speed in
    [``SPEED_MIN``, ``safety.SPEED_MAX``] below which every tested speed's clamping of
    ``region`` stays inside its limits (``safety.search_speed``: 16 geometric speeds, then
    2 × 16 linear ones, ≈ 0.2 %); ``kw`` go to ``clamp`` (dt, through, strategy, ...)."""
    reg = iso15066.region(region)
    return safety.search_speed(lambda v: clamp(m, robot, base, v, region, **kw), reg, lo=SPEED_MIN)


def plot_forces(t, forces: dict, region: str, path, title: str = "", t_release=None):
    """‖F‖(t) [N] of several clamping runs (``forces``: label → (S,) trace) against the
    region's F_T and F_qs, time from the first contact; writes a PNG at ``path``."""
    from . import plotting

    reg = iso15066.region(region)
    t = np.asarray(t, dtype=float)
    fig, ax = plotting.subplots(figsize=(7.5, 4.2))
    first = min(
        (
            t[np.flatnonzero(np.asarray(f) > CONTACT_FORCE_N)[0]]
            for f in forces.values()
            if np.any(np.asarray(f) > CONTACT_FORCE_N)
        ),
        default=0.0,
    )
    for label, f in forces.items():
        ax.plot(t - first, np.asarray(f), label=label)
    if reg.F_T is not None:
        ax.axhline(reg.F_T, color="k", ls="--", lw=0.8, label=f"F_T = {reg.F_T:g} N")
    ax.axhline(reg.F_qs, color="k", ls=":", lw=0.8, label=f"F_qs = {reg.F_qs:g} N")
    ax.axvline(collision.TRANSIENT_S, color="0.6", lw=0.6)
    if t_release is not None:
        ax.axvline(t_release - first, color="0.3", lw=0.6, ls="-.", label="release")
    right = None if t_release is None else t_release - first + clamping.AFTER_RELEASE_S
    ax.set_xlim(-0.1, right)
    ax.set_xlabel("time since first contact [s] (grey: end of the transient phase)")
    ax.set_ylabel("contact force |F| [N]")
    ax.set_title(title or f"{reg.name} clamped", fontsize=10)
    ax.legend(fontsize=8)
    return plotting.save(fig, path)
