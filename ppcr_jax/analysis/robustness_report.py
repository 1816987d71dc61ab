"""The robustness report: ``robustness.md`` + ``robustness.json`` + figures (histograms of
the threshold and of K(F_ref) with the targets, and the threshold over payload mass ×
delay) from a ``RobustnessResult``."""

from __future__ import annotations

import pathlib
import textwrap

import numpy as np

from ..core import jsonio
from . import plotting
from .robustness import QUANTILES, RobustnessResult

__all__ = ["figures", "markdown", "write_report"]


def figures(res: RobustnessResult, folder) -> list[str]:
    """Write the two PNGs (histograms, the payload × delay map) into ``folder``; returns
    their paths."""
    folder = pathlib.Path(folder)
    t = res.targets
    ok = ~res.diverged
    paths = []
    fig, ax = plotting.subplots(1, 2, figsize=(10, 3.8))
    ax[0].hist(res.threshold_N[ok], bins=24, color="tab:blue", alpha=0.8)
    ax[0].set_xlabel("threshold [N] (largest force that stays nominal)")
    ax[0].set_ylabel("plants")
    if t is not None and t.threshold_N is not None:
        ax[0].axvline(t.threshold_N, color="k", ls="--", label=f"target {t.threshold_N:g} N")
        ax[0].axvline(t.threshold_N - t.threshold_tol_N, color="tab:red", ls=":", label="− tol")
        ax[0].legend(fontsize=8)
    ax[1].hist(res.K_ref_N_per_m[ok], bins=24, color="tab:orange", alpha=0.8)
    ax[1].set_xlabel(f"K({res.f_ref:g} N) [N/m]")
    if t is not None and t.stiffness_N_per_m is not None:
        K = t.stiffness_N_per_m
        ax[1].axvline(K, color="k", ls="--", label=f"target {K:g} N/m")
        for s in (1 - t.stiffness_tol, 1 + t.stiffness_tol):
            ax[1].axvline(K * s, color="tab:red", ls=":")
        ax[1].legend(fontsize=8)
    title = f"{res.robot}: {res.n} sampled plants ({res.spec_text or 'spec'})"
    fig.suptitle(textwrap.fill(title, 150), fontsize=8)
    paths.append(plotting.save(fig, folder / "robustness_hist.png"))

    fig, ax = plotting.subplots(figsize=(6.4, 4.2))
    P = res.plants
    rng = np.random.default_rng(0)  # jitter only, so that equal delays do not overlap
    y = np.asarray(P.delay, float) + rng.uniform(-0.15, 0.15, res.n)
    sc = ax.scatter(
        np.asarray(P.payload_mass), y, c=res.threshold_N, cmap="viridis", s=18, edgecolor="none"
    )
    bad = ~res.meets()
    if bad.any():
        ax.scatter(
            np.asarray(P.payload_mass)[bad], y[bad], facecolor="none", edgecolor="tab:red", s=40
        )
    fig.colorbar(sc, ax=ax, label="threshold [N]")
    ax.set_xlabel("payload mass [kg] (unknown to the controller)")
    ax.set_ylabel("control delay [periods] (jittered)")
    ax.set_yticks(range(int(np.max(np.asarray(P.delay), initial=0)) + 1))
    ax.set_title("threshold over payload × delay (red rings: miss the targets)", fontsize=9)
    paths.append(plotting.save(fig, folder / "robustness_map.png"))
    if res.collision is not None:
        paths.append(_collision_figure(res, folder))
    return [str(p) for p in paths]


def _collision_figure(res: RobustnessResult, folder):
    """Peak transient and quasi-static force per plant over its payload mass, with the
    region's limits."""
    c = res.collision
    mt = c.metrics
    x = np.asarray(res.plants.payload_mass)
    fig, ax = plotting.subplots(1, 2, figsize=(10, 3.8))
    for a, y, lim, name in (
        (ax[0], mt.peak_transient_N, c.F_T_N, "peak transient force [N]"),
        (ax[1], mt.quasi_static_N, c.F_qs_N, "quasi-static force [N]"),
    ):
        a.scatter(x[c.inside], y[c.inside], s=14, color="tab:blue", label="inside")
        a.scatter(x[~c.inside], y[~c.inside], s=18, color="tab:red", label="outside")
        if lim is not None:
            a.axhline(lim, color="k", ls="--", label=f"limit {lim:g} N")
        a.set_xlabel("payload mass [kg]")
        a.set_ylabel(name)
        a.legend(fontsize=8)
    fig.suptitle(
        f"{res.robot}: {c.contact} {c.region_name.lower()} at {c.speed_m_per_s:g} m/s over "
        f"{c.n} plants",
        fontsize=9,
    )
    return plotting.save(fig, pathlib.Path(folder) / "robustness_collision.png")


def _row(name, d, fmt):
    if d.get("worst") is None:
        return f"| {name} | – | – | – | – | – |"
    cells = [format(d["worst"], fmt)] + [
        format(d[f"q{int(round(q * 100)):02d}"], fmt) for q in QUANTILES
    ]
    return f"| {name} | " + " | ".join(cells) + f" | {format(d['max'], fmt)} |"


def markdown(res: RobustnessResult, figs=()) -> str:
    s = res.stats()
    t = res.targets
    lines = [
        f"# Robustness of the gains on {res.robot}",
        "",
        f"- plants: {res.n} sampled from `{res.spec_text}`",
        f"- test: {res.scenario}, {res.axis}-pulses {res.forces.min():g}–{res.forces.max():g} N, "
        f"K read at F_ref = {res.f_ref:g} N; {res.n_rollouts} rollouts",
        f"- gains: {', '.join(f'{k} = {v}' for k, v in res.gains.items())}; "
        f"K_v = {np.round(res.kv, 4).tolist()}",
    ]
    if t is not None:
        parts = []
        if t.threshold_N is not None:
            parts.append(f"threshold ≥ {t.threshold_N:g} − {t.threshold_tol_N:g} N")
        if t.stiffness_N_per_m is not None:
            parts.append(f"K within ±{100 * t.stiffness_tol:g} % of {t.stiffness_N_per_m:g} N/m")
        lines.append("- targets: " + ", ".join(parts))
    lines += [
        "",
        "| quantity | worst¹ | 5 % | median | 95 % | max |",
        "|---|---|---|---|---|---|",
        _row("threshold [N]", s["threshold_N"], ".2f"),
        _row(f"K({res.f_ref:g} N) [N/m]", s["K_ref_N_per_m"], ",.0f"),
        _row("tracking error [m]", s["tracking_m"], ".2e"),
        _row("torque saturation [s]", s["saturation_time_s"], ".3f"),
        "",
        "¹ worst: the lowest threshold, the stiffest K, the largest error and saturation time.",
        "",
        f"- meeting the targets: **{100 * s['fraction_meeting_targets']:.1f} %**",
        f"- no nominal mode at all (leave the funnel with no impact): "
        f"{100 * s['fraction_no_nominal_mode']:.1f} %",
        f"- over a joint speed limit: {100 * s['fraction_over_speed']:.1f} %; diverged: "
        f"{100 * s['fraction_diverged']:.1f} %",
    ]
    lim = res.loop_limits
    if lim is not None:
        verdict = (
            "within both" if lim["within"] else "**beyond a limit**: the loop may ring or diverge"
        )
        lines.append(
            f"- sampled-loop limits for a delay of {lim['max_delay']} period(s): inner loop "
            f"dt·λ_max(M⁻¹K_v) = {lim['inner_loop_ratio']:.3g} (limit "
            f"{lim['inner_loop_limit']:.3g}), outer loop kπ²dt/(4ρ∞) = "
            f"{lim['discretisation_ratio']:.3g} (limit {lim['discretisation_limit']:.3g}): "
            f"{verdict}"
        )
    fail = res.failing()
    if fail:
        lines += ["", f"## Plants that miss the targets ({len(fail)})", ""]
        lines += ["| plant | threshold [N] | K [N/m] | payload [kg] | com [m] | delay |"]
        lines += ["|---|---|---|---|---|---|"]
        for r in fail[:40]:
            com = ", ".join(f"{v:.3f}" for v in r["payload_com_m"])
            lines.append(
                f"| {r['plant']} | {r['threshold_N']:.2f} | {r['K_ref_N_per_m']:,.0f} | "
                f"{r['payload_kg']:.2f} | ({com}) | {r['delay_periods']} |"
            )
        if len(fail) > 40:
            lines.append(f"| … {len(fail) - 40} more in robustness.json | | | | | |")
    if res.collision is not None:
        lines += _collision_md(res)
    if figs:
        lines += ["", "## Figures", ""] + [
            f"![{pathlib.Path(p).stem}]({pathlib.Path(p).name})" for p in figs
        ]
    return "\n".join(lines) + "\n"


def _collision_md(res: RobustnessResult) -> list[str]:
    c = res.collision
    s = c.stats()
    ft = "not permissible" if c.F_T_N is None else f"{c.F_T_N:g} N"
    lines = [
        "",
        f"## ISO/TS 15066 collision: {c.contact} {c.region_name.lower()} at "
        f"{c.speed_m_per_s:g} m/s",
        "",
        f"- limits: transient F_T = {ft}, quasi-static F_qs = {c.F_qs_N:g} N",
        "",
        "| quantity | worst¹ | 5 % | median | 95 % | max |",
        "|---|---|---|---|---|---|",
        _row("peak transient force [N]", s["peak_transient_N"], ".1f"),
        _row("quasi-static force [N]", s["quasi_static_N"], ".1f"),
        _row("reflected mass m_R [kg]", s["reflected_mass_kg"], ".3f"),
        _row("Annex A rigid-robot speed [m/s]", s["v_rigid_m_per_s"], ".3f"),
        "",
        "¹ worst: the largest force and m_R, the lowest rigid-robot speed.",
        "",
        f"- m_R of the nominal model: {s['reflected_mass_nominal_kg']:.3f} kg (without the "
        "payload the rigid-robot speed comes out optimistic)",
        f"- inside both limits: **{100 * s['fraction_inside']:.1f} %**; no contact: "
        f"{100 * s['fraction_no_contact']:.1f} %; diverged: {100 * s['fraction_diverged']:.1f} %",
    ]
    fail = c.failing(res.plants)
    if fail:
        lines += ["", f"### Plants outside the limits ({len(fail)})", ""]
        lines += ["| plant | transient [N] | quasi-static [N] | payload [kg] | delay | why |"]
        lines += ["|---|---|---|---|---|---|"]
        for r in fail[:40]:
            lines.append(
                f"| {r['plant']} | {r['peak_transient_N']:.1f} | {r['quasi_static_N']:.1f} | "
                f"{r['payload_kg']:.2f} | {r['delay_periods']} | {r['why']} |"
            )
        if len(fail) > 40:
            lines.append(f"| … {len(fail) - 40} more in robustness.json | | | | | |")
    return lines


def write_report(res: RobustnessResult, folder) -> dict:
    """Write ``robustness.md``, ``robustness.json`` and the figures into ``folder``;
    returns the JSON dict (with the paths under ``files``)."""
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    figs = figures(res, folder)
    out = res.to_dict()
    out["files"] = [str(folder / "robustness.md"), str(folder / "robustness.json"), *figs]
    (folder / "robustness.md").write_text(markdown(res, figs))
    (folder / "robustness.json").write_text(jsonio.dumps(out, indent=1) + "\n")
    return out
