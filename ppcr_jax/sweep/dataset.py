"""A sweep on disk as an ``xarray.Dataset`` (``open``), its reductions and its maps (``plot``).

``threshold``: the largest grid force that stays nominal; ``reaction_stiffness``: the
median reaction-mode stiffness; ``plot`` draws both over the swept gains.
"""

from __future__ import annotations

import itertools
import json
import pathlib

import numpy as np

from . import store
from .spec import AXIS_LABELS, AXIS_UNITS, GAIN_AXES, VARIABLES, SweepSpec


def open(out):  # noqa: A001 — ``sweep.open(OUT)`` is the documented entry point
    """The sweep in ``out`` as an ``xarray.Dataset``.

    One dimension per swept parameter (``axes`` order), coordinates = the values (with
    units), the variables of ``VARIABLES`` (with units); attrs: ``config`` (JSON of the
    resolved configuration), ``ppcr_jax_version``, ``complete`` (all chunks done) and
    ``chunks_done``. Points of chunks not yet done hold the fill values (NaN, mode −1).
    """
    import xarray as xr
    import zarr

    out = pathlib.Path(out)
    cfg = store.read_config(out)
    root = zarr.open_group(str(out), mode="r")
    spec = SweepSpec.from_dict(cfg["spec"], validate=False)
    dims = spec.dims
    inner = spec.inner_dims
    lead = ("controller",) if "controller" in spec.axes else ()
    stored_dims = lead + inner
    stored_shape = (cfg["n_groups"],) * bool(lead) + spec.inner_shape
    data = {}
    for name, (_, _, units, desc) in VARIABLES.items():
        a = np.asarray(root[name][:]).reshape(stored_shape)
        data[name] = xr.Variable(stored_dims, a, {"units": units, "long_name": desc}).transpose(
            *dims
        )
    coords = {
        d: xr.Variable((d,), spec.axes[d], {"units": AXIS_UNITS[d], "long_name": AXIS_LABELS[d]})
        for d in dims
    }
    done = np.asarray(root["done"][:], dtype=bool)
    attrs = {
        "config": json.dumps(cfg),
        "ppcr_jax_version": str(root.attrs.get("ppcr_jax_version")),
        "scenario": spec.scenario,
        "n_steps": spec.n_steps,
        "complete": int(done.all()),
        "chunks_done": int(done.sum()),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def threshold(ds, gain_dims):
    """Largest grid force before the first non-nominal one, reduced (min) over the dims
    other than ``gain_dims`` and force (0 if the smallest force already reacts)."""
    ds = ds.sortby("force")
    f = ds["force"].values
    nominal = (ds["mode"] == 0) & ~ds["diverged"]
    nom = nominal.transpose(..., "force").values
    react = ~nom
    j = np.argmax(react, axis=-1)
    thr = np.where(react.any(axis=-1), np.where(j > 0, f[np.maximum(j - 1, 0)], 0.0), f[-1])
    import xarray as xr

    rest = [d for d in nominal.dims if d != "force"]
    t = xr.DataArray(
        thr,
        dims=rest,
        coords={d: ds[d] for d in rest},
        attrs={"units": "N", "long_name": "largest nominal grid force"},
    )
    other = [d for d in rest if d not in gain_dims]
    return t.min(other) if other else t


def reaction_stiffness(ds, gain_dims):
    """Median reaction-mode stiffness [N/m] (not diverged), over the dims other than
    ``gain_dims``."""
    K = ds["stiffness"].where((ds["mode"] == 1) & ~ds["diverged"])
    other = [d for d in K.dims if d not in gain_dims]
    return K.median(other, skipna=True) if other else K


def _label(ds, d):
    u = ds[d].attrs.get("units", AXIS_UNITS.get(d, ""))
    return f"{AXIS_LABELS.get(d, d)} [{u}]" if u else AXIS_LABELS.get(d, d)


def _heatmap(da, xd, yd, ds, title, cbar, path):
    from ..analysis import plotting

    da = da.transpose(yd, xd)
    fig, ax = plotting.subplots(figsize=(5.6, 4.4))
    im = ax.imshow(da.values, origin="lower", aspect="auto", cmap="viridis")
    xs, ys = ds[xd].values, ds[yd].values
    step = lambda n: max(1, n // 8)  # noqa: E731
    ax.set_xticks(range(0, len(xs), step(len(xs))))
    ax.set_xticklabels([f"{v:g}" for v in xs[:: step(len(xs))]])
    ax.set_yticks(range(0, len(ys), step(len(ys))))
    ax.set_yticklabels([f"{v:g}" for v in ys[:: step(len(ys))]])
    ax.set_xlabel(_label(ds, xd))
    ax.set_ylabel(_label(ds, yd))
    ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax, label=cbar)
    return plotting.save(fig, path)


def _line(da, xd, ds, title, ylabel, path):
    from ..analysis import plotting

    fig, ax = plotting.subplots(figsize=(5.6, 3.8))
    ax.plot(ds[xd].values, da.values, "o-")
    ax.set_xlabel(_label(ds, xd))
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    return plotting.save(fig, path)


def plot(ds, out_dir) -> list[pathlib.Path]:
    """Threshold and stiffness maps of a sweep Dataset as PNGs in ``out_dir``.

    For each pair of swept gains (``GAIN_AXES``): ``threshold_<a>_<b>.png`` — the largest
    grid force that stays nominal (needs a force axis; min over the other dimensions) —
    and ``stiffness_<a>_<b>.png`` — the median reaction-mode stiffness (median over the
    forces and the other dimensions). With one swept gain the maps are curves over it;
    with none, ``stiffness_force.png`` is K vs F_E. Returns the paths written.
    """
    out_dir = pathlib.Path(out_dir)
    dims = ds["mode"].dims
    gains = [d for d in dims if d in GAIN_AXES]
    has_f = "force" in dims
    paths = []
    thr_lbl, k_lbl = "nominal threshold F* [N]", "median reaction stiffness [N/m]"
    if len(gains) >= 2:
        for a, b in itertools.combinations(gains, 2):
            if has_f:
                paths.append(
                    _heatmap(
                        threshold(ds, (a, b)),
                        a,
                        b,
                        ds,
                        "largest force staying nominal",
                        thr_lbl,
                        out_dir / f"threshold_{a}_{b}.png",
                    )
                )
            paths.append(
                _heatmap(
                    reaction_stiffness(ds, (a, b)),
                    a,
                    b,
                    ds,
                    "median reaction-mode stiffness",
                    k_lbl,
                    out_dir / f"stiffness_{a}_{b}.png",
                )
            )
    elif len(gains) == 1:
        (a,) = gains
        if has_f:
            paths.append(
                _line(
                    threshold(ds, (a,)),
                    a,
                    ds,
                    "largest force staying nominal",
                    thr_lbl,
                    out_dir / f"threshold_{a}.png",
                )
            )
        paths.append(
            _line(
                reaction_stiffness(ds, (a,)),
                a,
                ds,
                "median reaction-mode stiffness",
                k_lbl,
                out_dir / f"stiffness_{a}.png",
            )
        )
    elif has_f:
        K = ds["stiffness"].where(~ds["diverged"])
        other = [d for d in K.dims if d != "force"]
        K = K.median(other) if other else K
        paths.append(
            _line(
                K,
                "force",
                ds,
                "apparent stiffness",
                "K = F_E / max|e| [N/m]",
                out_dir / "stiffness_force.png",
            )
        )
    return paths
