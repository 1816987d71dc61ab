"""ppcr_jax.sweep: grids → zarr → xarray, chunking, resume after SIGKILL, 2 processes.

Every sweep here is tiny (a handful of rollouts × 300 steps, the pulse moved to
0.05–0.10 s). In this process they share two compiled programs (batch 4 and batch 2 of
the proposed law, plus batch 2 of the impedance controller); the SIGKILL test runs one
subprocess on 2 CPU devices, the distributed test two processes on loopback.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import xarray as xr
import zarr

from ppcr_jax import __version__, analysis, cli, engine, robots, sweep
from ppcr_jax.core import types
from ppcr_jax.oracle import mjc
from ppcr_jax.sweep import dataset as sweep_dataset
from ppcr_jax.sweep import store as sweep_store

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COMMON = dict(duration=0.3, pulse_t_on=0.05, pulse_t_off=0.1)
CLI_COMMON = ["--duration", "0.3", "--pulse-on", "0.05", "--pulse-off", "0.1", "--no-progress"]
G1 = {"k": [0.2, 0.3], "force": [10.0, 25.0, 40.0]}
# Programs compiled for different batch sizes may round differently (XLA vectorises each
# on its own): measured 7e-15 relative on max|e|; 1e-12 still fails on any real change.
BATCH_ROUNDOFF_RTOL = 1e-12
# max|ξ| of the sweep (MJX/chain, float64) vs MuJoCo C: the same closed loop in another
# order of arithmetic: measured 2.7e-13 relative on G1; 1e-8 still fails on any change of
# the law or the plant.
ORACLE_XI_REL = 1e-8
# A point's max|ξ| must be this far from the mode's edge 1 for the two codes' round-off
# to be unable to classify it differently (G1's points: ≥ 0.64 away).
MODE_MARGIN = 1e-3


def spec_of(axes, **kw):
    return sweep.SweepSpec(axes=axes, **{**COMMON, **kw})


def run_to(tmp_path, name, axes, chunk, **kw):
    out = tmp_path / name
    res = sweep.run(spec_of(axes, **kw), out, chunk=chunk, progress=False)
    return out, res


@pytest.fixture(scope="module")
def g1(tmp_path_factory):
    """G1 = k × force (2 × 3) in chunks of 4: two chunks, the last one padded."""
    out, res = run_to(tmp_path_factory.mktemp("g1"), "g1.zarr", G1, chunk=4)
    return out, res, sweep.open(out)


@pytest.fixture(scope="module")
def g1_mujoco_c():
    """{(k, F): (MuJoCo C's closed loop as ``oracle.mjc.rollout`` returns it, the pulse's
    unit axis)} at G1's points: numpy controller, no compiled program (≈ 0.4 s)."""
    su = analysis.setup("arm3", "pulse", 1e-3)
    mj = robots.get("arm3").load()
    n = np.asarray(su.params.impact.direction, float)
    out = {}
    for k in G1["k"]:
        for f in G1["force"]:
            p = types.replace(
                su.params,
                **{
                    "impact.t_on": COMMON["pulse_t_on"],
                    "impact.t_off": COMMON["pulse_t_off"],
                    "impact.amplitude": f,
                    "gains.k": k,
                },
            )
            ref = mjc.rollout(mj, p, 300, site=su.site, feedforward=su.feedforward)
            out[(k, f)] = (ref, n)
    return out


def direct(points, batch):
    """Independent reference: engine.rollout_batch on (k, F) points, ``batch`` at a time."""
    su = analysis.setup("arm3", "pulse", 1e-3)
    m, p, site = su.m, su.params, su.site
    p = types.replace(p, **{"impact.t_on": 0.05, "impact.t_off": 0.1})
    cfg = types.Config(n_steps=300, record="summary", site=site)
    rows = []
    for i in range(0, len(points), batch):
        pts = points[i : i + batch]
        pad = pts + [pts[-1]] * (batch - len(pts))
        k, f = np.array(pad).T
        pb = types.replace(types.broadcast(p, batch), **{"gains.k": k, "impact.amplitude": f})
        s = engine.rollout_batch(m, pb, cfg).summary
        rows += [{n: np.asarray(getattr(s, n))[j] for n in s._fields} for j in range(len(pts))]
    return rows


# ---------------------------------------------------------------------------- dataset


def test_dataset_dims_coords_attrs(g1):
    out, res, ds = g1
    assert dict(ds.sizes) == {"k": 2, "force": 3}
    np.testing.assert_array_equal(ds.k.values, [0.2, 0.3])
    np.testing.assert_array_equal(ds.force.values, [10.0, 25.0, 40.0])
    assert ds.force.attrs["units"] == "N" and ds.k.attrs["units"] == "m/s"
    assert set(ds.data_vars) == set(sweep.VARIABLES)
    assert ds.stiffness.attrs["units"] == "N/m" and ds.return_time.attrs["units"] == "s"
    assert ds.mode.dtype == np.int8 and ds.diverged.dtype == bool
    assert ds.attrs["ppcr_jax_version"] == __version__ and ds.attrs["complete"] == 1
    cfg = json.loads(ds.attrs["config"])
    assert cfg["chunk"] == 4 and cfg["n_chunks"] == 2 and cfg["n_steps"] == 300
    assert cfg["spec"]["axes"] == [["k", [0.2, 0.3]], ["force", [10.0, 25.0, 40.0]]]
    assert sweep.SweepSpec.from_dict(cfg["spec"]) == spec_of(G1)
    assert res["computed_rollouts"] == 6 and res["computed_chunks"] == [0, 1]
    # zarr chunks == sweep chunks
    root = zarr.open_group(str(out), mode="r")
    assert root["max_abs_e"].chunks == (1, 4) and root["done"][:].all()
    assert not ds.diverged.any()


def test_mode_and_return_time_equal_mujoco_c(g1, g1_mujoco_c):
    """The mode and return-time arrays against MuJoCo C's closed loop at each point, read
    off its ξ trace with numpy (mode: max |ξ·n| from the pulse's onset ≥ 1; return time:
    0 if no |ξ_i| ever reaches 1, inf if one still does at the last step)."""
    _, _, ds = g1
    mode = np.zeros((2, 3), np.int8)
    ret = np.zeros((2, 3))
    for i, k in enumerate(G1["k"]):
        for j, f in enumerate(G1["force"]):
            ref, n = g1_mujoco_c[(k, f)]
            assert not ref["diverged"]
            xi_axis = np.abs(ref["xi"] @ n)[ref["t"] >= COMMON["pulse_t_on"]].max()
            # the classification is far from its edge, so round-off cannot flip it
            assert abs(xi_axis - 1.0) > MODE_MARGIN, (k, f, xi_axis)
            assert float(ds.max_abs_xi.sel(k=k, force=f)) == pytest.approx(
                xi_axis, rel=ORACLE_XI_REL
            )
            mode[i, j] = xi_axis >= 1.0
            react = np.flatnonzero(np.max(np.abs(ref["xi"]), axis=1) >= 1.0)
            if react.size == 0:
                ret[i, j] = 0.0
            elif react[-1] == len(ref["t"]) - 1:
                ret[i, j] = np.inf
            else:
                ret[i, j] = max(0.0, ref["t"][react[-1]] - COMMON["pulse_t_off"])
    np.testing.assert_array_equal(ds.mode.values, mode)
    np.testing.assert_array_equal(ds.return_time.values, ret)
    # and both modes occur (a grid all in one mode would check little)
    assert 0 < mode.sum() < mode.size


def test_values_equal_direct_rollouts(g1):
    _, _, ds = g1
    pts = [(k, f) for k in G1["k"] for f in G1["force"]]
    rows = direct(pts[:4], 4) + direct(pts[2:], 4)[2:]
    for (k, f), r in zip(pts, rows, strict=True):
        pt = ds.sel(k=k, force=f)
        assert float(pt.max_abs_e) == r["max_abs_e"]
        assert float(pt.max_abs_xi) == r["max_abs_xi"]
        assert float(pt.peak_force) == r["peak_force"]
        assert float(pt.stiffness) == f / r["max_abs_e"]
        assert int(pt.mode) == int(r["max_abs_xi"] >= 1)
        last = r["last_reaction_t"]
        ret = np.inf if last >= 0.299 - 1e-9 else max(0.0, last - 0.1) if last >= 0 else 0.0
        assert float(pt.return_time) == ret
        assert bool(pt.diverged) == bool(r["diverged"])
        assert bool(pt.singular) == bool(r["singular"])


def test_chunking_and_padding_do_not_change_values(tmp_path, g1):
    axes = {"force": G1["force"]}  # k = 0.3 (the default): 3 points
    one, r1 = run_to(tmp_path, "one.zarr", axes, chunk=4)  # one chunk, 1 padding
    two, r2 = run_to(tmp_path, "two.zarr", axes, chunk=2)  # 2 chunks, the last padded
    assert (r1["n_chunks"], r2["n_chunks"]) == (1, 2)
    a, b = sweep.open(one), sweep.open(two)
    ref = g1[2].sel(k=0.3, drop=True)
    for name in sweep.VARIABLES:
        for x, y in ((a, b), (a, ref)):
            if x[name].dtype.kind == "f":
                # A different batch size is a different XLA program, which may vectorise
                # (and so round) differently: float64 round-off only; flags exactly.
                np.testing.assert_allclose(
                    x[name].values, y[name].values, rtol=BATCH_ROUNDOFF_RTOL, err_msg=name
                )
            else:
                np.testing.assert_array_equal(x[name].values, y[name].values, err_msg=name)


# An impact this large throws the arm past MAX_JOINT_SPEED: the rollout diverges.
DIVERGING_FORCE_N = 1e7


def test_diverged_rollout_flagged_rest_unchanged(tmp_path, g1):
    forces = [10.0, 40.0, DIVERGING_FORCE_N]
    out, res = run_to(tmp_path, "div.zarr", {"k": [0.3], "force": forces}, chunk=4)
    ds = sweep.open(out)
    np.testing.assert_array_equal(ds.diverged.values, [[False, False, True]])
    assert res["n_diverged"] == 1
    ok = ds.sel(k=0.3, drop=True).sel(force=[10.0, 40.0])
    ref = g1[2].sel(k=0.3, force=[10.0, 40.0], drop=True)
    for name in sweep.VARIABLES:
        np.testing.assert_array_equal(ok[name].values, ref[name].values, err_msg=name)


def test_scenarios_and_controller_axis(tmp_path, g1):
    out, _ = run_to(tmp_path, "pg.zarr", {"k": [0.2, 0.3]}, chunk=2, scenario="partial_gravity")
    pg = sweep.open(out)
    assert pg.attrs["scenario"] == "partial_gravity"
    assert np.all(np.isnan(pg.stiffness)) and np.all(pg.peak_force == 0)
    assert not pg.diverged.any()
    out, _ = run_to(tmp_path, "wall.zarr", {"k": [0.2, 0.3]}, chunk=2, scenario="wall")
    wall = sweep.open(out)  # 0.3 s: the arm has not reached the wall (at ≈ 1 s) yet
    assert np.all(wall.peak_force == 0) and not wall.diverged.any()
    # controller axis: one group per controller; chunks never mix them
    out, res = run_to(
        tmp_path,
        "ctrl.zarr",
        {"controller": ["impedance", "proposed"], "force": [10.0, 40.0]},
        chunk=2,
    )
    ds = sweep.open(out)
    assert ds.controller.values.tolist() == ["impedance", "proposed"]
    assert res["n_chunks"] == 2 and not ds.diverged.any()
    prop = ds.sel(controller="proposed", drop=True)
    ref = g1[2].sel(k=0.3, force=[10.0, 40.0], drop=True)
    for name in sweep.VARIABLES:
        np.testing.assert_array_equal(prop[name].values, ref[name].values, err_msg=name)
    imp = ds.sel(controller="impedance")
    # categorical pulse axis: the x pulses are the ones of G1
    out, _ = run_to(tmp_path, "axis.zarr", {"axis": ["x", "z"], "force": [10.0, 40.0]}, chunk=2)
    ax = sweep.open(out)
    assert ax.axis.values.tolist() == ["x", "z"] and not ax.diverged.any()
    for name in sweep.VARIABLES:
        np.testing.assert_array_equal(ax[name].sel(axis="x").values, ref[name].values)
    assert np.all(ax.max_abs_e.sel(axis="z").values != ref.max_abs_e.values)
    assert np.all(imp.max_abs_e.values != prop.max_abs_e.values)
    # K = 28,000 N/m impedance: apparent stiffness of the same order
    assert np.all((imp.stiffness > 5e3) & (imp.stiffness < 1e5))


# ---------------------------------------------------------------------------- resume


_KILL_CHILD = textwrap.dedent("""
    import os, sys, time
    import jax
    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_compilation_cache_dir", os.environ["PPCR_JAX_CACHE"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    from ppcr_jax import sweep
    spec = sweep.SweepSpec(duration=0.3, pulse_t_on=0.05, pulse_t_off=0.1,
                           axes={"k": [0.2, 0.25, 0.3], "force": [10.0, 25.0, 40.0, 55.0]})
    sweep.run(spec, sys.argv[1], chunk=2, progress=False, callback=lambda i: time.sleep(1.0))
""")


def test_sigkill_then_resume_is_identical(tmp_path):
    axes = {"k": [0.2, 0.25, 0.3], "force": [10.0, 25.0, 40.0, 55.0]}
    ref_out, _ = run_to(tmp_path, "ref.zarr", axes, chunk=2)  # uninterrupted, 6 chunks
    out = tmp_path / "killed.zarr"
    # same device set as the reference (XLA may round differently for another batch
    # split: sharding over 2 devices is checked to rounding in test_sharded_over_2_devices)
    child = subprocess.Popen(
        [sys.executable, "-c", _KILL_CHILD, str(out)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 150
        n_done = 0
        while time.monotonic() < deadline and child.poll() is None:
            if (out / "zarr.json").exists():
                n_done = int(sweep_store.done_flags(out).sum())
                if n_done:
                    break
            time.sleep(0.02)
        assert n_done >= 1, child.stderr.read().decode() if child.poll() is not None else ""
        child.send_signal(signal.SIGKILL)
        child.wait(30)
    finally:
        if child.poll() is None:
            child.kill()
    done = sweep_store.done_flags(out)
    assert 1 <= done.sum() < done.size  # killed mid-way
    # a chunk whose data landed but whose marker did not: must be recomputed
    first_todo = int(np.flatnonzero(~done)[0])
    zarr.open_array(str(out / "max_abs_e"), mode="r+")[0, 2 * first_todo : 2 * first_todo + 2] = -1
    with pytest.raises(ValueError, match="exists; pass --resume"):
        sweep.run(spec_of(axes), out, progress=False)
    with pytest.raises(ValueError, match="different sweep"):
        sweep.run(
            spec_of({**axes, "force": [10.0, 25.0, 40.0, 56.0]}), out, resume=True, progress=False
        )
    res = sweep.run(spec_of(axes), out, resume=True, progress=False)
    assert res["computed_chunks"] == np.flatnonzero(~done).tolist()
    assert res["computed_rollouts"] == 2 * int((~done).sum())
    assert res["skipped_chunks"] == int(done.sum())
    xr.testing.assert_identical(sweep.open(out), sweep.open(ref_out))
    again = sweep.run(spec_of(axes), out, resume=True, progress=False)
    assert again["computed_rollouts"] == 0 and again["skipped_chunks"] == 6


# ------------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"axes": {"gain": [1.0]}}, "unknown sweep parameter 'gain'"),
        ({"axes": {"k": []}}, "k is empty"),
        ({"axes": {"k": [0.3, -0.1]}}, "k must be > 0"),
        ({"axes": {"l": [0.0]}}, "l must be > 0"),
        ({"axes": {"ks": [-1.0]}}, "ks must be >= 0"),
        ({"axes": {"kv": [15.0, 0.0]}}, "kv must be > 0"),
        ({"axes": {"kv": [15.0, 60.0]}}, "too stiff for dt = 0.001 s"),
        ({"scenario": "moving_contact"}, "does not support robot 'arm3'"),
        ({"axes": {"force": [-5.0]}}, "force must be >= 0"),
        ({"axes": {"force": [5.0, 5.0]}}, "force has duplicate"),
        ({"axes": {"force": [np.nan]}}, "force values must be finite"),
        ({"axes": {"axis": ["x", "w"]}}, "axis must be among"),
        ({"axes": {"controller": ["pid"]}}, "controller must be among"),
        ({"axes": {"rho0": [0.02, 5e-4]}}, "rho0 must be > rho_inf"),
        ({"axes": {"rho_inf": [1e-3, 0.05]}}, "rho0 must be > rho_inf"),
        ({"axes": {"k": [0.3, 5.0]}}, "dt = 0.001 s is too coarse"),
        ({"axes": {"force": [10.0]}, "scenario": "wall"}, "force can only be swept"),
        ({"scenario": "moon"}, "scenario must be one of"),
        ({"precision": "float16"}, "precision must be one of"),
        ({"dt": 0.0}, "dt must be > 0"),
        ({"duration": -1.0}, "duration must be > 0"),
        ({"pulse_t_on": 0.2, "pulse_t_off": 0.1}, "pulse_t_off must be > pulse_t_on"),
        ({"axes": {"plant": [0, 1]}}, "the plant axis needs a plant spec"),
        ({"axes": {"plant": [0.5]}, "plant": {"payload_mass": [0, 1]}}, "plant must be a whole"),
        ({"plant": {"paylod": 1}}, "plant: .*paylod"),
        ({"plant": {}, "plant_seed": -1}, "plant_seed must be an int >= 0"),
    ],
)
def test_bad_spec(kw, match):
    with pytest.raises(ValueError, match=match):
        sweep.SweepSpec(**kw)


def test_budget_and_existing_output(tmp_path):
    spec = spec_of({"force": [10.0, 20.0]})
    pl = sweep.plan(spec, "4GiB", 1)
    assert pl.chunk == 2 and pl.n_chunks == 1 and pl.bytes_per_chunk <= 4 * 2**30
    assert "2 rollouts" in pl.describe()
    small = sweep.plan(spec, 3 * pl.bytes_per_rollout // 2, 1)  # room for one
    assert small.chunk == 1 and small.n_chunks == 2
    with pytest.raises(ValueError, match="cannot hold one rollout per device"):
        sweep.plan(spec, "1kB", 1)
    with pytest.raises(ValueError, match="max_memory must be a size"):
        sweep.plan(spec, "lots", 1)
    with pytest.raises(ValueError, match="devices = 64"):
        sweep.plan(spec, "4GiB", 64)
    assert sweep.parse_bytes("512MiB") == 512 * 2**20 and sweep.parse_bytes("1e9") == 10**9
    (tmp_path / "taken").mkdir()
    with pytest.raises(ValueError, match="exists; pass --resume"):
        sweep.run(spec, tmp_path / "taken", progress=False)
    with pytest.raises(ValueError, match="not a ppcr sweep store"):
        sweep.run(spec, tmp_path / "taken", resume=True, progress=False)


def _cli(argv) -> int:
    try:
        return cli.main(["sweep", *argv])
    except SystemExit as exc:  # argparse errors (cli._Parser: one line, status 2)
        return exc.code


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--k", "-1"], "k must be > 0, got k = -1"),
        (["--force", "5:1:1"], "--force is empty"),
        (["--force", "a:b:c"], "--force must be start:stop:step"),
        (["--k", "1:2:0"], "--k: step must be > 0 in '1:2:0'"),
        (["--axis", "q"], "axis must be among x, y, z, got 'q'"),
        (["--max-memory", "1kB"], "cannot hold one rollout per device"),
        (["--scenario", "wall", "--force", "10"], "force can only be swept"),
        (["--precision", "half"], "--precision must be"),
        (["--bogus", "1"], "unrecognized arguments: --bogus 1"),
        (["--coordinator", "127.0.0.1:1"], "--coordinator needs --num-processes"),
        (["--plant-samples", "4"], "--plant-samples goes with --plant"),
        (["--plant", "payload=0:1", "--plant-samples", "0"], "--plant-samples must be >= 1"),
        (["--plant", "payload=-1"], "--plant: payload"),
        (["--plant", "delay=0:40"], "--plant: delay must be at most"),
    ],
)
def test_cli_bad_input_exit_2(tmp_path, capsys, argv, match):
    rc = _cli([str(tmp_path / "o.zarr"), *CLI_COMMON, *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("ppcr: error:") and match in err[0], err
    # the line names the flag or parameter it refused (the swept name for an axis value)
    flag = next(a for a in argv if a.startswith("--"))
    assert flag in err[0] or flag[2:].replace("-", "_") in err[0], (flag, err)
    assert not (tmp_path / "o.zarr").exists()


def test_cli_existing_output_exit_2(tmp_path, capsys):
    (tmp_path / "o.zarr").mkdir()
    rc = _cli([str(tmp_path / "o.zarr"), *CLI_COMMON, "--force", "10,20"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "exists; pass --resume" in err[0]
    assert err[0].startswith(f"ppcr: error: {tmp_path / 'o.zarr'} exists"), err  # names it


def test_cli_run_json_and_plot(tmp_path, capsys, g1):
    out = tmp_path / "cli.zarr"
    rc = cli.main(
        [
            "sweep",
            str(out),
            *CLI_COMMON,
            "--k",
            "0.2,0.3",
            "--force",
            "10,25,40",
            "--chunk",
            "4",
            "--plot",
            str(tmp_path / "figs"),
            "--json",
        ]
    )
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "sweep: 6 rollouts (2 x 3) x 300 steps in 2 chunks of 4" in cap.err
    res = json.loads(cap.out)
    assert res["n_rollouts"] == 6 and res["computed_rollouts"] == 6
    names = sorted(os.path.basename(p) for p in res["figures"])
    assert names == ["stiffness_k.png", "threshold_k.png"]
    assert all(os.path.getsize(p) > 1000 for p in res["figures"])
    xr.testing.assert_identical(sweep.open(out), g1[2])


def test_plot_gain_pair_maps(tmp_path, g1):
    ds = g1[2].expand_dims(ks=[5.0]).transpose("k", "ks", "force")  # a second gain
    paths = sweep.plot(ds, tmp_path)
    assert sorted(p.name for p in paths) == ["stiffness_k_ks.png", "threshold_k_ks.png"]
    thr = sweep_dataset.threshold(ds, ("k", "ks"))
    # by hand from the mode array (checked against MuJoCo C above): the largest force
    # before the first reacting one, 0 if the smallest force reacts
    for k in G1["k"]:
        modes = ds.mode.sel(k=k, ks=5.0).values
        first = int(np.argmax(modes == 1)) if (modes == 1).any() else len(modes)
        expect = G1["force"][first - 1] if first > 0 else 0.0
        assert float(thr.sel(k=k, ks=5.0)) == expect, (k, modes)


# ------------------------------------------------------------ 2 devices, 2 processes


_SWEEP_MAIN = "import sys; from ppcr_jax import cli; sys.exit(cli.main(['sweep', *sys.argv[1:]]))"


def test_sharded_over_2_devices(tmp_path):
    """--devices 2 (XLA_FLAGS set by the CLI before JAX starts): the batch is sharded over
    a 2-device mesh; values equal the 1-device run to rounding, flags exactly."""
    axes = {"k": [0.2, 0.3], "force": [10.0, 40.0]}
    ref = sweep.open(run_to(tmp_path, "one.zarr", axes, chunk=2)[0])
    out = tmp_path / "two_dev.zarr"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    p = subprocess.run(
        [
            sys.executable,
            "-c",
            _SWEEP_MAIN,
            str(out),
            *CLI_COMMON,
            "--k",
            "0.2,0.3",
            "--force",
            "10,40",
            "--chunk",
            "2",
            "--devices",
            "2",
            "--json",
        ],
        cwd=ROOT,
        capture_output=True,
        env=env,
        timeout=170,
    )
    assert p.returncode == 0, p.stderr.decode()[-3000:]
    assert "on 2 device(s)" in p.stderr.decode()
    ds = sweep.open(out)
    assert ds.attrs["config"] == ref.attrs["config"]
    for name in sweep.VARIABLES:
        if ds[name].dtype.kind == "f":
            np.testing.assert_allclose(ds[name], ref[name], rtol=1e-12, err_msg=name)
        else:
            np.testing.assert_array_equal(ds[name], ref[name], err_msg=name)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_on_loopback_equal_one(tmp_path):
    axes = {"k": [0.2, 0.3], "force": [10.0, 40.0]}
    ref_out, _ = run_to(tmp_path, "one.zarr", axes, chunk=2)
    out = tmp_path / "two.zarr"
    addr = f"127.0.0.1:{_free_port()}"
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-c",
                _SWEEP_MAIN,
                str(out),
                *CLI_COMMON,
                "--k",
                "0.2,0.3",
                "--force",
                "10,40",
                "--chunk",
                "2",
                "--json",
                "--coordinator",
                addr,
                "--num-processes",
                "2",
                "--process-id",
                str(i),
            ],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=dict(os.environ),
        )
        for i in range(2)
    ]
    outs = []
    try:
        for p in procs:
            so, se = p.communicate(timeout=170)
            assert p.returncode == 0, se.decode()[-3000:]
            outs.append(json.loads(so.decode().strip().splitlines()[-1]))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    assert sorted(o["process"] for o in outs) == [0, 1]
    assert [o["computed_rollouts"] for o in outs] == [2, 2]  # chunk i → process i % 2
    xr.testing.assert_identical(sweep.open(out), sweep.open(ref_out))


# ---------------------------------------------------------------------------- plant axis

# The sweep's perturbed rollouts against MuJoCo C (oracle/mjc) with the same sampled plant:
# the bound of test_plant's oracle check (noise drawn the same on both sides).
PLANT_TOL_M = 1e-6
PLANT_SPEC = "payload=0:0.4,payload_com=0.05,coulomb=0:0.1,delay=0:2,q_noise=1e-5,seed=3"


def test_loop_limits_of_the_grid_for_the_plants_delay():
    """``SweepSpec.loop_limits``: the grid's largest k and kv and smallest ρ∞ against the
    limits for the plant's largest delay — the same ratios as ``analysis.loop_limits`` of
    those gains as ``Params`` (another path to them), beyond the 2-period limit, inside the
    delay-free one (which construction enforces)."""
    from ppcr_jax.core import plantspec

    axes = {"force": [25.0], "k": [0.2, 0.3], "rho_inf": [0.005, 0.01], "kv": [10.0, 15.0]}
    spec = spec_of(axes, plant=plantspec.parse("delay=0:2").to_dict())
    lim = spec.loop_limits
    su = analysis.setup("arm3", "pulse", 1e-3)
    rb = robots.get("arm3")
    worst = types.replace(su.params, **{"gains.k": 0.3, "gains.rho_inf": 0.005})
    worst = worst._replace(kv=np.asarray(rb.kv_vector(15.0)))
    ref = analysis.loop_limits(rb, worst, 1e-3, max_delay=2)
    assert lim == ref and lim["max_delay"] == 2
    assert lim["within"] is not analysis.loop_limits(rb, worst, 1e-3)["within"]


def test_plant_axis_equals_mujoco_c_per_sample(tmp_path):
    """A force × plant sweep: each point's max|e| on the pulse axis equals MuJoCo C's
    closed loop with sample k of the spec (``sweep.plants``), and the samples differ."""
    from ppcr_jax.core import plantspec

    spec = spec_of(
        {"force": [25.0], "plant": [0, 1, 2]}, plant=plantspec.parse(PLANT_SPEC).to_dict()
    )
    sweep.run(spec, tmp_path / "pl.zarr", progress=False)
    ds = sweep.open(tmp_path / "pl.zarr")
    assert ds["max_abs_e"].dims == ("force", "plant")
    pl = sweep.plants(spec)
    assert len(set(np.asarray(pl.payload_mass).tolist())) == 3
    assert spec.max_delay == 2 and sweep.SweepSpec.from_dict(spec.to_dict()) == spec
    su = analysis.setup("arm3", "pulse", 1e-3)
    p = types.replace(
        su.params, **{"impact.t_on": 0.05, "impact.t_off": 0.1, "impact.amplitude": 25.0}
    )
    mj = robots.get("arm3").load()
    n = np.asarray(p.impact.direction, float)
    for k in range(3):
        one = p._replace(plant=type(pl)(*(np.asarray(x)[k] for x in pl)))
        ref = mjc.rollout(mj, one, 300, site=su.site)
        on = int(round(0.05 / 1e-3))
        e_ref = np.max(np.abs(ref["e"][on:] @ n))
        assert abs(float(ds.max_abs_e.sel(force=25.0, plant=k)) - e_ref) <= PLANT_TOL_M, k
