"""The paper's figures (matplotlib, PNG): section 4.1's Figs. 2-9 and the tracking plot,
section 4.2's Figs. 10, 13, 14 and the LWR4+ stiffness curve. Every function writes one
file and returns its path; inputs are numpy arrays, ``Obs`` of one rollout, or results of
``analysis`` and ``paper.section41``/``section42``.

Importing this module selects no matplotlib backend: the figures are bare
``matplotlib.figure.Figure`` objects rendered by the Agg canvas in
``analysis.plotting.save``, so they are written headless while an interactive session
keeps its own pyplot backend.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..analysis.plotting import save
from ..analysis.plotting import subplots as _subplots
from ..core import law, theorem1
from . import numbers

__all__ = [
    "fig_curve",
    "fig_efforts",
    "fig_errors",
    "fig_invariant_set",
    "fig_moving_force",
    "fig_moving_path",
    "fig_partial_gravity",
    "fig_push",
    "fig_rho_sweep",
    "fig_stiffness",
    "fig_tracking",
    "fig_transform",
    "fig_wall",
    "save",
]

_AX_COLORS = {"x": "tab:blue", "y": "tab:green", "z": "black"}


def fig_errors(cases, path, title="Position error responses (paper Fig. 4)"):
    """Fig. 4: e_x, e_y, e_z [mm] and ±ρ with the force pulse, one panel per case.

    Args: cases: list of (label, obs) with ``obs`` an ``Obs`` of one rollout (numpy).
    """
    fig, axes = _subplots(len(cases), 1, figsize=(7, 3.0 * len(cases)), squeeze=False)
    for ax, (label, o) in zip(axes[:, 0], cases, strict=True):
        t = np.asarray(o.t)
        for i, c in enumerate("xyz"):
            ax.plot(t, 1e3 * np.asarray(o.e)[:, i], color=_AX_COLORS[c], label=f"$e_{c}$")
        rho = 1e3 * np.asarray(o.rho)[:, 0]
        ax.plot(t, rho, "r--", lw=0.8, label=r"$\pm\rho(t)$")
        ax.plot(t, -rho, "r--", lw=0.8)
        ax2 = ax.twinx()
        ax2.plot(t, np.linalg.norm(np.asarray(o.force), axis=1), color="0.6", lw=0.8)
        ax2.set_ylabel("pulse |F| [N]", color="0.4")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("error [mm]")
        ax.set_title(label)
        ax.legend(loc="upper right", fontsize=8)
    axes[0, 0].figure.suptitle(title)
    return save(fig, path)


def fig_efforts(cases, path, title="Control efforts (paper Fig. 5)"):
    """Fig. 5: commanded joint torques u_j [N·m] over time, one panel per case."""
    fig, axes = _subplots(len(cases), 1, figsize=(7, 3.0 * len(cases)), squeeze=False)
    for ax, (label, o) in zip(axes[:, 0], cases, strict=True):
        u = np.asarray(o.u)
        for j in range(u.shape[1]):
            ax.plot(np.asarray(o.t), u[:, j], label=f"$u_{j + 1}$")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("torque [N m]")
        ax.set_title(label)
        ax.legend(loc="upper right", fontsize=8, ncol=min(u.shape[1], 4))
    fig.suptitle(title)
    return save(fig, path)


def fig_stiffness(result, path, title="Apparent stiffness vs impact force (paper Fig. 6)"):
    """Fig. 6: K = F_E/max|e| [N/m] (log scale) against F_E, coloured by mode
    (``result.modes``), with the threshold and both plateaus' medians; a second panel
    shows max |ξ| on the force axis (and over all axes when the modes were read from any
    axis, ``result.mode_axes == "any"``, as on the LWR4+)."""
    f = np.asarray(result.forces)
    K = np.asarray(result.stiffness)
    nom = np.asarray(result.modes) == "nominal"
    any_axis = result.mode_axes == "any"
    fig, (a, b) = _subplots(2, 1, figsize=(7, 6), sharex=True)
    a.semilogy(f, K, "k-", lw=0.8)
    a.semilogy(f[nom], K[nom], "o", color="tab:blue", ms=4, label="nominal mode")
    a.semilogy(f[~nom], K[~nom], "s", color="tab:red", ms=4, label="reaction mode")
    a.axvline(
        result.threshold_N, color="0.4", ls=":", label=f"threshold {result.threshold_N:.1f} N"
    )
    a.axhline(
        result.K_nominal_N_per_m,
        color="tab:blue",
        ls="--",
        lw=0.8,
        label=f"median nominal {result.K_nominal_N_per_m:,.0f} N/m",
    )
    a.axhline(
        result.K_reaction_N_per_m,
        color="tab:red",
        ls="--",
        lw=0.8,
        label=f"median reaction {result.K_reaction_N_per_m:,.0f} N/m",
    )
    a.set_ylabel("apparent stiffness [N/m]")
    a.legend(fontsize=8)
    a.set_title(title)
    b.semilogy(f, np.asarray(result.max_abs_xi), "k.-", label="force axis")
    if any_axis:
        b.semilogy(
            f, np.asarray(result.max_abs_xi_all), ".--", color="0.5", label="any axis (mode)"
        )
    b.axhline(1.0, color="r", ls="--", lw=0.8, label=r"$|\xi| = 1$ (funnel boundary)")
    b.set_xlabel("pulse amplitude $F_E$ [N]")
    b.set_ylabel(r"max $|\xi|$" + (" (mode from any axis)" if any_axis else " on the force axis"))
    b.legend(fontsize=8)
    return save(fig, path)


def fig_transform(path, kinds=("sine", "cubic")):
    """Fig. 2: the saturated transformation T(ξ) for each kind."""
    xi = np.linspace(-2, 2, 801)
    fig, ax = _subplots(figsize=(6, 4))
    for k in kinds:
        ax.plot(xi, np.asarray(law.transform(jnp.asarray(xi), k)), label=f"T(ξ), {k}")
    ax.axvspan(-1, 1, color="0.93", label="D = (−1, 1) nominal")
    ax.set_xlabel("ξ = e/ρ")
    ax.set_ylabel("T(ξ)")
    ax.set_title("Saturated transformation (paper Fig. 2)")
    ax.legend(fontsize=8)
    return save(fig, path)


def fig_invariant_set(path, delta_over_k=0.5, kind="sine"):
    """Fig. 3: V(ξ), |h(ξ)|, the level Δ/k and the invariant set D0 = {|ξ| ≤ ζ2}."""
    xi = np.linspace(-1.5, 1.5, 1201)
    z1, z2 = theorem1.invariant_set(delta_over_k, 1.0, kind)
    fig, ax = _subplots(figsize=(6, 4))
    ax.plot(xi, np.asarray(law.potential(jnp.asarray(xi), kind)), label="V(ξ)")
    ax.plot(xi, np.abs(np.asarray(law.h(jnp.asarray(xi), kind))), label="|h(ξ)|")
    ax.axhline(delta_over_k, color="tab:red", ls="--", lw=0.8, label=f"Δ/k = {delta_over_k:g}")
    ax.axvspan(
        -float(z2),
        float(z2),
        color="tab:green",
        alpha=0.15,
        label=f"D0 = {{|ξ| ≤ ζ2 = {float(z2):.3f}}}",
    )
    for z in (float(z1), float(z2)):
        ax.axvline(z, color="tab:green", lw=0.6)
        ax.axvline(-z, color="tab:green", lw=0.6)
    ax.set_xlabel("ξ")
    ax.set_title(f"Potential, |h| and invariant set (paper Fig. 3), ζ1 = {float(z1):.3f}")
    ax.legend(fontsize=8)
    return save(fig, path)


def fig_partial_gravity(o_full, o_part, f_dist, path):
    """Fig. 7: errors with 0.6·G (solid) vs full G (dashed) and ±ρ; Cartesian disturbance."""
    fig, (a, b) = _subplots(2, 1, figsize=(7, 6), sharex=True)
    t = np.asarray(o_part.t)
    for i, c in enumerate("xyz"):
        a.plot(t, 1e3 * np.asarray(o_part.e)[:, i], color=_AX_COLORS[c], label=f"$e_{c}$, 0.6 G")
        a.plot(t, 1e3 * np.asarray(o_full.e)[:, i], color=_AX_COLORS[c], ls="--", lw=0.8)
    rho = 1e3 * np.asarray(o_part.rho)[:, 0]
    a.plot(t, rho, "r:", t, -rho, "r:")
    a.set_ylim(-3 * rho[-1] - 0.5, 3 * rho[-1] + 0.5)
    a.set_ylabel("error [mm]")
    a.set_title("Partial gravity compensation (paper Fig. 7); dashed: full G, dotted: ±ρ")
    a.legend(fontsize=8)
    for i, c in enumerate("xyz"):
        b.plot(t, f_dist[:, i], color=_AX_COLORS[c], label=f"$F_{c}$")
    b.set_xlabel("t [s]")
    b.set_ylabel("Cartesian disturbance [N]")
    b.legend(fontsize=8)
    return save(fig, path)


def fig_wall(runs, path):
    """Fig. 8: interaction force with the spring wall [N] for each controller."""
    styles = ["k-", "r-", "b-", "b--"]
    fig, ax = _subplots(figsize=(7, 4))
    for (label, o), st in zip(runs.items(), styles, strict=False):
        ax.plot(np.asarray(o.t), np.linalg.norm(np.asarray(o.force), axis=1), st, label=label)
    ax.set_xlim(0.9, 1.6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("interaction force [N]")
    ax.set_title("Impact with a 1000 N/m spring wall (paper Fig. 8)")
    ax.legend(fontsize=8)
    return save(fig, path)


def fig_rho_sweep(rows, o_switch, path):
    """Fig. 9: wall interaction force for several ρ∞, with the ideal switch for reference."""
    fig, (a, b) = _subplots(1, 2, figsize=(10, 4))
    for r in rows:
        a.plot(r["_t"], r["_f"], label=f"ρ∞ = {r['rho_inf']:g} (dt = {r['dt_s']:g} s)")
    a.plot(
        np.asarray(o_switch.t),
        np.linalg.norm(np.asarray(o_switch.force), axis=1),
        "k--",
        lw=0.8,
        label="ideal switch (0.001 s)",
    )
    a.set_xlim(0.95, 1.25)
    a.set_xlabel("t [s]")
    a.set_ylabel("interaction force [N]")
    a.set_title("Proposed law, different ρ∞ (paper Fig. 9)")
    a.legend(fontsize=7)
    rho = [r["rho_inf"] for r in rows]
    b.semilogx(rho, [r["first_peak_N"] for r in rows], "o-", label="first peak [N]")
    b2 = b.twinx()
    b2.semilogx(
        rho,
        [1e3 * (r["first_peak_time_s"] - 1.0) for r in rows],
        "s--",
        color="tab:orange",
        label="time after 1 s [ms]",
    )
    b.set_xlabel("ρ∞ [m]")
    b.set_ylabel("first peak [N]")
    b2.set_ylabel("first-peak time − 1 s [ms]", color="tab:orange")
    b.set_title("first force peak vs ρ∞")
    return save(fig, path)


def fig_tracking(o_prop, o_imp, t_tr, path):
    """Tracking without impact: ‖e‖∞ of the proposed law vs the 660 N/m impedance."""
    fig, ax = _subplots(figsize=(7, 4))
    for o, lab in ((o_prop, "proposed law"), (o_imp, "impedance, K_p = 660 N/m")):
        ax.semilogy(np.asarray(o.t), np.abs(np.asarray(o.e)).max(axis=1) + 1e-12, label=lab)
    ax.semilogy(np.asarray(o_prop.t), np.asarray(o_prop.rho)[:, 0], "r--", lw=0.8, label="ρ(t)")
    ax.axvline(t_tr, color="0.5", ls=":", label=f"end of transient {t_tr:.2f} s")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max_i |e_i| [m]")
    ax.set_title("Tracking without impact")
    ax.legend(fontsize=8)
    return save(fig, path)


# ------------------------------------------------------------- section 4.2 (LWR4+)


def fig_push(obs: dict, path, small: float, large: float, t_on: float, duration: float):
    """Paper Fig. 10: push force F_y [N] (top) and errors e_x, e_y, e_z [mm] with ±ρ
    (bottom), small push (left) and large push (right); solid: gravity-only feed-forward,
    dashed: full. ``obs[(ff, F)]`` is an ``Obs`` of one rollout (numpy); small, large [N]
    the two push magnitudes, t_on [s] their onset and duration [s] their length."""
    fig, axes = _subplots(2, 2, figsize=(10, 6), sharex=True)
    cols = {"x": "tab:blue", "y": "tab:green", "z": "black"}
    for j, F in enumerate((small, large)):
        for ff, ls in (("gravity", "-"), ("full", "--")):
            if (ff, F) not in obs:
                continue
            o = obs[(ff, F)]
            keep = (o.t >= t_on - 0.2) & (o.t <= t_on + 1.7)
            t = o.t[keep]
            axes[0, j].plot(t, o.force[keep, 1], color="0.3", ls=ls, label=f"F_y ({ff})")
            for i, c in enumerate("xyz"):
                axes[1, j].plot(
                    t, 1e3 * o.e[keep, i], color=cols[c], ls=ls, label=f"$e_{c}$ ({ff})"
                )
        rho = 1e3 * obs[("gravity", F)].rho[keep, 0]
        axes[1, j].plot(t, rho, "r:", lw=1, label=r"$\pm\rho$")
        axes[1, j].plot(t, -rho, "r:", lw=1)
        axes[0, j].set_title(f"{F:g} N push along y ({duration:g} s)")
        axes[0, j].set_ylabel("force [N]")
        axes[1, j].set_ylabel("error [mm]")
        axes[1, j].set_xlabel("t [s]")
        if F == large:
            axes[1, j].set_ylim(-1e3 * 0.12, 1e3 * 0.12)
        axes[1, j].legend(fontsize=7, ncol=2, loc="lower right")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("LWR4+ stationary push test (paper Fig. 10)")
    return save(fig, path)


def fig_curve(curves: dict, path, duration: float):
    """K = F/max|e_y| [N/m] (log) vs push magnitude, both variants, modes marked, with the
    paper's two figures. ``curves[ff]``: section 4.2's curve dict of one feed-forward
    variant (``forces_N``, ``K_N_per_m``, ``max_abs_xi_all``, ``max_abs_xi_y``);
    duration [s] of the pushes."""
    fig, ax = _subplots(figsize=(7, 4))
    for ff, mk in (("gravity", "o"), ("full", "s")):
        if ff not in curves:
            continue
        c = curves[ff]
        f, K = np.asarray(c["forces_N"]), np.asarray(c["K_N_per_m"])
        nom = np.asarray(c["max_abs_xi_all"]) < 1
        y_out = np.asarray(c["max_abs_xi_y"]) >= 1
        mixed = ~nom & ~y_out
        ax.semilogy(f, K, "-", color="0.6", lw=0.8)
        ax.semilogy(f[nom], K[nom], mk, color="tab:blue", ms=4, label=f"nominal ({ff})")
        ax.semilogy(f[y_out], K[y_out], mk, color="tab:red", ms=4, label=f"reaction ({ff})")
        if mixed.any():
            ax.semilogy(
                f[mixed],
                K[mixed],
                mk,
                color="tab:orange",
                ms=4,
                label=f"x out of its funnel, y in ({ff})",
            )
    for val, lab in (
        (numbers.LWR_K_NOMINAL_N_PER_M, "paper nominal"),
        (numbers.LWR_K_REACTION_N_PER_M, "paper reaction"),
    ):
        ax.axhline(val, color="k", ls=":", lw=0.8)
        ax.text(f[0], val * 1.1, lab, fontsize=7)
    ax.set_xlabel("push magnitude F_E along y [N]")
    ax.set_ylabel("apparent stiffness F_E / max|e_y| [N/m]")
    ax.set_title(f"LWR4+ apparent stiffness ({duration:g} s pushes)")
    ax.legend(fontsize=7)
    return save(fig, path)


def fig_moving_path(o_prop, o_imp, path, impedance_kp: float):
    """Paper Fig. 13: flange position p(t) and desired p_d(t) per axis [m], proposed law
    (``o_prop``) and the impedance of K_p = ``impedance_kp`` [N/m] (``o_imp``)."""
    fig, axes = _subplots(3, 1, figsize=(7, 7), sharex=True)
    for i, c in enumerate("xyz"):
        axes[i].plot(o_prop.t, o_prop.pd[:, i], "k--", lw=1, label="$p_d$")
        axes[i].plot(o_prop.t, o_prop.p[:, i], color="tab:blue", label="proposed (gravity ff)")
        axes[i].plot(
            o_imp.t,
            o_imp.p[:, i],
            color="tab:red",
            lw=0.8,
            label=f"impedance {impedance_kp:,.0f} N/m",
        )
        axes[i].set_ylabel(f"{c} [m]")
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("LWR4+ moving contact with a person's back: position (paper Fig. 13)")
    return save(fig, path)


def fig_moving_force(runs: dict, path):
    """Paper Fig. 14: contact force components and ‖F‖ [N] (top, with the ISO/TS 15066
    back limits), errors e [mm] with ±ρ (middle), |ξ| max over axes (bottom)."""
    fig, axes = _subplots(3, 1, figsize=(8, 8), sharex=True)
    colors = {
        "proposed, gravity ff": "tab:blue",
        "proposed, full ff": "tab:green",
        "impedance": "tab:red",
    }
    for name, o in runs.items():
        c = colors.get(name, None)
        axes[0].plot(o.t, np.linalg.norm(o.force, axis=1), color=c, label=f"‖F‖ {name}")
        if name != "impedance":
            for i, ls in zip(range(3), ("-", "--", ":"), strict=True):
                axes[1].plot(
                    o.t, 1e3 * o.e[:, i], color=c, ls=ls, lw=0.9, label=f"$e_{'xyz'[i]}$ {name}"
                )
            axes[2].plot(o.t, np.abs(o.xi).max(axis=1), color=c, label=name)
    o = next(iter(runs.values()))
    axes[1].plot(o.t, 1e3 * o.rho[:, 0], "r:", lw=1)
    axes[1].plot(o.t, -1e3 * o.rho[:, 0], "r:", lw=1)
    axes[0].axhline(numbers.ISO_BACK_TRANSIENT_N, color="k", ls="--", lw=0.8)
    axes[0].axhline(numbers.ISO_BACK_QUASI_STATIC_N, color="k", ls=":", lw=0.8)
    axes[0].text(
        o.t[0], numbers.ISO_BACK_TRANSIENT_N * 1.02, "ISO/TS 15066 back, transient", fontsize=7
    )
    axes[0].text(o.t[0], numbers.ISO_BACK_QUASI_STATIC_N * 1.02, "quasi-static", fontsize=7)
    axes[2].axhline(1.0, color="k", ls=":", lw=0.8)
    axes[2].set_yscale("log")
    axes[0].set_ylabel("contact force [N]")
    axes[1].set_ylabel("error [mm]")
    axes[2].set_ylabel(r"max$_i$ |ξ_i|")
    axes[2].set_xlabel("t [s]")
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=6, ncol=2)
    axes[2].legend(fontsize=7)
    fig.suptitle("LWR4+ moving contact: forces and errors (paper Figs. 13-14)")
    return save(fig, path)
