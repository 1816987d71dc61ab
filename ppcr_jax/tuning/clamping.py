"""Safety tuning with Remark 5's post-impact strategy, on the clamping scenario.

The strategy's leaves (T_p, T_s, d_r, T_r, T_n: ``core.strategy``) never act in the
tuner's pulse tests (a brief impact does not trigger the stop; ``core.strategy``'s
docstring gives the measured margin), so the threshold and the reaction stiffness are
tuned as without it, and the leaves are chosen afterwards, against the clamping's
ISO/TS 15066 limits (``analysis.clamping``): ``choose_leaves`` evaluates a grid of the
named leaves (``LEAF_GRID``) with the tuned gains — the largest safe speed with
``maximize``, else the smallest excess over the region's limits at the requested speed —
and keeps the best. The grid is the method: T_p and T_n move an integer count of control
periods (the rollout is piecewise constant in them), so their gradient is zero almost
everywhere; T_s, d_r, T_r are smooth but enter through a max over time.

``Collider`` is what ``tuning.safety.tune_safe`` calls for every collision: the
``collision`` scenario's (``analysis.safety``) or, with a strategy or a ``through``
distance, the clamping's.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from ..analysis import clamping as aclamp
from ..analysis import safety as asafety
from ..core import iso15066
from ..core import strategy as strategy_core
from ..scenarios import clamping, collision

__all__ = ["LEAF_GRID", "Collider", "choose_leaves", "parse_tune", "strategy_columns"]

# Candidate values of each tunable leaf [s or m]. T_p starts at 0.2 s: below it the
# paper's pulses start triggering the stop on arm3 (the longest non-receding reaction
# run of its 0.1 s pulses is 0.127 s), and the tuned threshold and stiffness would no
# longer describe the arm that runs the strategy.
LEAF_GRID = {
    "t_p": (0.2, 0.3, 0.5),
    "t_s": (0.1, 0.2, 0.3, 0.5),
    "d_r": (0.0, 0.01, 0.02, 0.05),
    "t_r": (0.2, 0.5, 1.0),
    "t_n": (0.5, 1.0, math.inf),
}


def parse_tune(names) -> tuple[list[str], list[str]]:
    """(gain names, strategy leaves) of a ``--tune`` list."""
    items = [n.strip() for n in (names.split(",") if isinstance(names, str) else names)]
    leaves = [n for n in items if n in LEAF_GRID]
    return [n for n in items if n and n not in LEAF_GRID], leaves


@dataclasses.dataclass(frozen=True)
class Collider:
    """The collisions of a safety tuning: ``hit(base, speeds)`` → metrics (anything with
    ``inside``/``row``) and ``max_speed(base)`` → (v_max, row).

    strategy: ``Config.strategy``; through [m]: the clamping's distance past first contact
    (None: the ``collision`` scenario, ``contact`` clamped or free, 5 cm deep)."""

    m: object
    robot: object
    region: str
    contact: str
    dt: float
    feedforward: str
    axis: str | None
    strategy: str = "none"
    through: float | None = None
    engine: str = "auto"

    @classmethod
    def make(
        cls, m, robot, region, contact, *, dt, feedforward, axis, strategy, through, engine="auto"
    ):
        """Validated: a strategy or ``through`` needs the clamped contact (the clamping
        scenario; ``through`` defaults to ``clamping.THROUGH_M`` with a strategy)."""
        if strategy not in strategy_core.STRATEGIES:
            raise ValueError(
                f"--strategy must be one of {', '.join(strategy_core.STRATEGIES)}, got {strategy!r}"
            )
        if strategy != "none" or through is not None:
            if contact != "clamped":
                raise ValueError(
                    "--strategy/--through go with --contact clamped (the clamping scenario)"
                )
            through = clamping.check_through(clamping.THROUGH_M if through is None else through)
        return cls(m, robot, region, contact, dt, feedforward, axis, strategy, through, engine)

    @property
    def clamping(self) -> bool:
        return self.through is not None

    @property
    def speed_min(self) -> float:
        return aclamp.SPEED_MIN if self.clamping else asafety.SPEED_MIN

    def hit(self, base, speeds):
        if self.clamping:
            return aclamp.clamp(
                self.m,
                self.robot,
                base,
                speeds,
                self.region,
                dt=self.dt,
                through=self.through,
                strategy=self.strategy,
                feedforward=self.feedforward,
                axis=self.axis,
                engine=self.engine,
            )
        return asafety.collide(
            self.m,
            self.robot,
            base,
            speeds,
            self.region,
            self.contact,
            dt=self.dt,
            feedforward=self.feedforward,
            axis=self.axis,
            engine=self.engine,
        )

    def max_speed(self, base):
        reg = iso15066.region(self.region)
        return asafety.search_speed(lambda v: self.hit(base, v), reg, lo=self.speed_min)

    def describe(self) -> dict:
        return {
            "scenario": "clamping" if self.clamping else "collision",
            "strategy": self.strategy,
            "through_m": self.through,
            "depth_m": self.through if self.clamping else collision.DEPTH_M,
        }


def _excess(reg, row) -> float:
    if row is None or row.get("diverged") or row.get("t_contact") is None:
        return math.inf
    return max(row["peak_transient_N"] / reg.F_T, row["quasi_static_N"] / reg.F_qs)


def choose_leaves(col: Collider, base, leaves, *, speed=None, maximize=False) -> dict:
    """The best strategy leaves on ``LEAF_GRID`` for the gains of ``base`` (its
    ``strategy`` holds the fixed leaves): with ``maximize`` the largest safe speed, else
    the smallest excess max(peak/F_T, quasi-static/F_qs) at ``speed``. Returns {"leaves":
    {name: value}, "objective", "candidates": [...]} (every candidate's leaves and
    objective, for the report)."""
    reg = iso15066.region(col.region)
    if reg.F_T is None:
        raise ValueError(f"--tune {','.join(leaves)}: the {reg.name.lower()} has no F_T")
    grid = [LEAF_GRID[n] for n in leaves]
    cands = []
    for combo in itertools.product(*grid):
        upd = dict(zip(leaves, combo, strict=True))
        sp = base.strategy._replace(
            **{k: np.asarray(v, np.asarray(base.strategy.t_p).dtype) for k, v in upd.items()}
        )
        b = base._replace(strategy=sp)
        if maximize:
            v, row = col.max_speed(b)
            obj = float(v)
        else:
            row = col.hit(b, [speed]).row(0)
            obj = -_excess(reg, row)
        cands.append({"leaves": upd, "objective": obj, "row": row})
    best = max(cands, key=lambda c: c["objective"])
    return {"leaves": best["leaves"], "objective": best["objective"], "candidates": cands}


def strategy_columns(m, problem, base, table, sres) -> None:
    """Add the clamping scenario's limit speeds to each row of a safety report's speed
    table (in place): ``v_clamping_tuned_m_per_s`` (the tuned gains, the paper's law) and
    ``v_clamping_strategy_m_per_s`` (the same gains with ``sres.strategy``)."""
    st = sres.strategy
    leaves = {k: v for k, v in st.items() if k != "name"}
    sp = strategy_core.default(np.asarray(base.kv).dtype, **leaves)
    through = (sres.scenario or {}).get("through_m") or clamping.THROUGH_M
    for row in table:
        if row.get("F_T_N") is None:
            row["v_clamping_tuned_m_per_s"] = row["v_clamping_strategy_m_per_s"] = 0.0
            continue
        for name, key in (
            ("none", "v_clamping_tuned_m_per_s"),
            (st["name"], "v_clamping_strategy_m_per_s"),
        ):
            col = Collider.make(
                m,
                problem.robot,
                row["region"],
                "clamped",
                dt=problem.dt,
                feedforward=problem.cfg.feedforward,
                axis=problem.axis,
                strategy=name,
                through=through,
                engine=problem.cfg.engine,
            )
            b = base._replace(strategy=sp) if name != "none" else base
            v, at = col.max_speed(b)
            row[key] = v
            row[key.replace("_m_per_s", "_at_limit")] = at
