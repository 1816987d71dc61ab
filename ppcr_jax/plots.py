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
    """Fig. 6: K = F_E/max|e| [N/m] (log scale) against F_E, coloured by mode, with the
    threshold and both plateaus' medians; inset-free, a second panel shows max |ξ|."""
    f = np.asarray(result.forces)
    K = np.asarray(result.stiffness)
    nom = np.asarray(result.max_abs_xi) < 1.0
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    a.semilogy(f, K, "k-", lw=0.8)
    a.semilogy(f[nom], K[nom], "o", color="tab:blue", ms=4, label="nominal mode")
    a.semilogy(f[~nom], K[~nom], "s", color="tab:red", ms=4, label="reaction mode")
    a.axvline(result.threshold_N, color="0.4", ls=":",
              label=f"threshold {result.threshold_N:.1f} N")
    a.axhline(result.K_nominal_N_per_m, color="tab:blue", ls="--", lw=0.8,
              label=f"median nominal {result.K_nominal_N_per_m:,.0f} N/m")
    a.axhline(result.K_reaction_N_per_m, color="tab:red", ls="--", lw=0.8,
              label=f"median reaction {result.K_reaction_N_per_m:,.0f} N/m")
    a.set_ylabel("apparent stiffness [N/m]")
    a.legend(fontsize=8)
    a.set_title(title)
    b.semilogy(f, np.asarray(result.max_abs_xi), "k.-")
    b.axhline(1.0, color="r", ls="--", lw=0.8, label=r"$|\xi| = 1$ (funnel boundary)")
    b.set_xlabel("pulse amplitude $F_E$ [N]")
    b.set_ylabel(r"max $|\xi|$ on the force axis")
    b.legend(fontsize=8)
    return save(fig, path)
