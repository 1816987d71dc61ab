"""Figures (matplotlib, PNG) equivalent to the paper's. Every function writes one file
and returns its path; inputs are numpy arrays or results of ``experiments``."""

from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["fig_errors", "fig_efforts", "fig_stiffness", "save"]

_AX_COLORS = {"x": "tab:blue", "y": "tab:green", "z": "black"}


def save(fig, path) -> pathlib.Path:
    """Save ``fig`` to ``path`` (PNG, 130 dpi), close it, return the path."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def fig_errors(cases, path, title="Position error responses (paper Fig. 4)"):
    """Fig. 4: e_x, e_y, e_z [mm] and ±ρ with the force pulse, one panel per case.

    Args: cases: list of (label, obs) with ``obs`` a ``sim.Obs`` of one rollout (numpy).
    """
    fig, axes = plt.subplots(len(cases), 1, figsize=(7, 3.0 * len(cases)), squeeze=False)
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
    fig, axes = plt.subplots(len(cases), 1, figsize=(7, 3.0 * len(cases)), squeeze=False)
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
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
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
    import jax.numpy as jnp

    from . import law

    xi = np.linspace(-2, 2, 801)
    fig, ax = plt.subplots(figsize=(6, 4))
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
    import jax.numpy as jnp

    from . import law

    xi = np.linspace(-1.5, 1.5, 1201)
    z1, z2 = law.invariant_set(delta_over_k, 1.0, kind)
    fig, ax = plt.subplots(figsize=(6, 4))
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
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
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
    fig, ax = plt.subplots(figsize=(7, 4))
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
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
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
    fig, ax = plt.subplots(figsize=(7, 4))
    for o, lab in ((o_prop, "proposed law"), (o_imp, "impedance, K_p = 660 N/m")):
        ax.semilogy(np.asarray(o.t), np.abs(np.asarray(o.e)).max(axis=1) + 1e-12, label=lab)
    ax.semilogy(np.asarray(o_prop.t), np.asarray(o_prop.rho)[:, 0], "r--", lw=0.8, label="ρ(t)")
    ax.axvline(t_tr, color="0.5", ls=":", label=f"end of transient {t_tr:.2f} s")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max_i |e_i| [m]")
    ax.set_title("Tracking without impact")
    ax.legend(fontsize=8)
    return save(fig, path)
