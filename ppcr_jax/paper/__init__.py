"""The paper's sections 4.1 and 4.2, its figures and the report: the only place that holds
the paper's stated numbers (``numbers``).

``numbers``    what the paper states (and the ISO/TS 15066 limits the report uses)
``figures``    the figures (matplotlib, PNG; no backend selected at import)
``section41``  section 4.1 on the 3-DOF arm (Figs. 2-9, tracking)
``section42``  section 4.2 on the simulated KUKA LWR4+ (push test, moving contact)
``report``     report.md from the metrics and ``numbers``

``run(out)`` writes to ``out`` (default ``./ppcr-reproduction``): ``fig2_transform.png`` …
``fig9_rho_inf.png``, ``tracking.png``, the LWR4+ figures ``lwr_fig10_push.png``,
``lwr_stiffness.png``, ``lwr_fig13_path.png``, ``lwr_fig14_force.png``, ``metrics.json``
(the LWR4+ keys are ``lwr.*``) and ``report.md``. ``quick=True`` shrinks the force grids
and the ρ∞ sweep and runs the LWR4+ with the paper's gravity-only feed-forward alone (the
full run adds the full feed-forward (28), a 2.5 N push grid and the thresholds' bisection).
Enable float64 before calling it (``runtime.configure("float64")``).
"""

from __future__ import annotations

import json
import pathlib
import time

from . import figures, numbers, report, section41, section42

__all__ = [
    "LWR_FEEDFORWARDS_QUICK",
    "figures",
    "numbers",
    "report",
    "run",
    "section41",
    "section42",
]

# --quick runs the LWR4+ only with the paper's experimental feed-forward: "full" is one
# more 7-DOF program to compile (≈ 1-2 min on a busy 2-core CPU).
LWR_FEEDFORWARDS_QUICK = ("gravity",)


class _Progress:
    def __init__(self, total, enabled=True):
        from tqdm import tqdm

        self.bar = tqdm(total=total, disable=not enabled, unit="stage", leave=True)

    def step(self, what):
        self.bar.set_description(what)
        self.bar.update(1)

    def close(self):
        self.bar.close()


def run(
    out="ppcr-reproduction", quick: bool = False, progress: bool = True, engine: str = "auto"
) -> dict:
    """Run the paper's sections 4.1 and 4.2 (simulated LWR4+) and write the figures,
    ``metrics.json`` and ``report.md`` to ``out``.

    Args:
      out: output folder (created). quick: small grids and the LWR4+ with the
        gravity-only feed-forward alone (≈ 1-3 min, cold caches).
      progress: show a progress bar on stderr.
      engine: ``Config.engine`` of every rollout: "auto" (the chain engine on both arms),
        "chain" or "mjx"; the metrics name the one that ran (``engine``, ``lwr.engine``).
    Returns:
      the metrics dict (also in ``out/metrics.json``); the LWR4+ keys start ``lwr.``;
      ``seconds`` is the run's wall time [s].
    """
    t_start = time.time()
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ffs = LWR_FEEDFORWARDS_QUICK if quick else section42.FEEDFORWARDS
    bar = _Progress(section41.n_stages(quick) + len(ffs) + 2, progress)
    try:
        mt = section41.reproduce_section(out, quick=quick, progress=bar.step, engine=engine)
        mt.update(
            section42.reproduce_section(
                out, quick=quick, progress=bar.step, feedforwards=ffs, engine=engine
            )
        )
    finally:
        bar.close()
    mt["seconds"] = time.time() - t_start
    (out / "metrics.json").write_text(json.dumps(mt, indent=2))
    (out / "report.md").write_text(report.report(mt))
    return mt
