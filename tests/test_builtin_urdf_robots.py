"""The real arms built in from ``example-robot-data`` (Franka Panda, UR5) through the command
line a user runs: ``ppcr stiffness --robot panda|ur5 --json`` shows the two regimes of the
law with gains derived for the arm (printed with their reasons), and the Panda's URDF given
as a file (``--urdf … --ee panda_hand --q0 …``) gives the same JSON.

The regimes are checked against the law's own closed forms, not against numbers this code
produced: the threshold exceeds the design threshold Theorem 1 was sized for (the
steady-state Δ is conservative for a 0.3 s push), and K_nominal/K_reaction ≥ 10.
"""

from __future__ import annotations

import json

import pytest
from ppcr_cli import run_ppcr

from ppcr_jax import robots
from ppcr_jax.robots import derive, panda

# Two regimes: a funnel an order of magnitude stiffer than the reaction (the bar).
MIN_REGIME_RATIO = 10.0
# Each run compiles a 7-DOF (6-DOF) rollout and sweeps 12 pushes: ~20 s on the 2-core VM.
RUN_TIMEOUT_S = 300
# The tuner's acceptance of a result (issue 6): threshold ±1 N, stiffness ±5 %.
TUNE_ACCEPT_THRESHOLD_N = 1.0
TUNE_ACCEPT_STIFFNESS_REL = 0.05


def _ppcr(*argv) -> dict:
    out = run_ppcr("stiffness", *argv, "--json", timeout=RUN_TIMEOUT_S)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.fixture(scope="module")
def panda_json():
    return _ppcr("--robot", "panda")


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_two_regimes_and_derived_gains(name, panda_json):
    res = panda_json if name == "panda" else _ppcr("--robot", name)
    assert not any(r["diverged"] for r in res["rows"])
    assert res["threshold_N"] > derive.DESIGN_THRESHOLD_N
    assert res["K_nominal_N_per_m"] / res["K_reaction_N_per_m"] >= MIN_REGIME_RATIO
    # The derived gains are printed with their reasons and satisfy the limits they name.
    notes = "\n".join(res["robot_notes"])
    for word in ("derived defaults", "Theorem 1", "discretisation", "inner-loop"):
        assert word in notes
    g = res["gains"]
    assert g["k"] > 0 and g["rho0"] > g["rho_inf"] > 0
    assert g["k"] * 3.141592653589793**2 * 1e-3 / (4 * g["rho_inf"]) <= 1.0


def test_urdf_file_gives_the_same_json(panda_json):
    path = robots.example_robot_data(panda.URDF)
    q0 = ",".join(f"{v:g}" for v in panda.Q0_DEG)
    res = _ppcr("--urdf", str(path), "--ee", panda.EE, "--q0", q0)
    assert res == panda_json


def test_missing_extra_names_it(monkeypatch):
    """Without example-robot-data, asking for the Panda says which extra to install."""
    import importlib.metadata as md

    def absent(name):
        raise md.PackageNotFoundError(name)

    monkeypatch.setattr(md, "distribution", absent)
    with pytest.raises(ValueError, match=r'pip install -e "\.\[robots\]"'):
        panda.build()


def test_sweep_runs_on_the_panda(tmp_path):
    out = run_ppcr(
        "sweep", str(tmp_path / "p.zarr"), "--robot", "panda", "--force", "10,40",
        "--duration", "1.0", "--no-progress", "--json", timeout=RUN_TIMEOUT_S,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    from ppcr_jax import sweep

    ds = sweep.open(tmp_path / "p.zarr")
    assert ds.mode.values.tolist() == [0, 1]  # 10 N nominal, 40 N reaction (threshold ~26 N)
    assert not ds.diverged.any() and bool((ds.stiffness > 0).all())


@pytest.mark.slow
def test_tune_runs_on_the_panda():
    """~1-2 min: the tuner on the Panda at (30 N, 2,500 N/m) meets the stiffness, but
    Theorem 1 at the target (the default "dynamic-ks") keeps k so high that the threshold
    lands above 31 N (measured 31.84 N): reported infeasible, exit 1, binding "theorem1",
    with finite gains and achieved values."""
    out = run_ppcr(
        "tune", "--robot", "panda", "--threshold", "30", "--stiffness", "2500", "--json",
        "--quiet", timeout=RUN_TIMEOUT_S,
    )  # fmt: skip
    assert out.returncode == 1, out.stderr
    res = json.loads(out.stdout)
    assert res["feasible"] is False and res["binding_constraint"] == "theorem1", res
    vals = [*res["gains"].values(), *res["achieved"].values()]
    assert all(isinstance(v, float) and v == v and abs(v) < float("inf") for v in vals)
    a = res["achieved"]
    assert a["threshold_N"] > 30.0 + TUNE_ACCEPT_THRESHOLD_N, a  # why it is infeasible
    assert abs(a["K_reaction_N_per_m"] / 2500.0 - 1.0) <= TUNE_ACCEPT_STIFFNESS_REL, a
