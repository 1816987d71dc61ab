"""``--engine auto|chain|mjx`` on the commands, and the engine that ran in their JSON.

The two engines are independent implementations of the same closed loop (each
oracle-tested against MuJoCo C elsewhere); here the CLI must run the one asked for, say
so, and give the same science. The label is the engine the loop built (``engine.loop.
engine_ran``), not the resolver's answer: a request silently built into the other engine
shows in the JSON (``test_the_label_is_the_engine_that_ran``)."""

from __future__ import annotations

import json

import pytest

from ppcr_jax import cli

# chain vs MJX on the same rollouts: both agree with MuJoCo C to ≤ 2.4e-11 relative
# (tests/test_chain_engine.py), so their thresholds (bisected to 0.1 N on the same grid)
# and stiffnesses agree to far below this.
ENGINE_REL = 1e-8


def _json(capsys, argv):
    assert cli.main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_stiffness_runs_the_engine_asked_for(capsys):
    base = ["stiffness", "--forces", "5,10,20,40", "--json"]
    auto = _json(capsys, base)
    chain = _json(capsys, [*base, "--engine", "chain"])
    mjx = _json(capsys, [*base, "--engine", "mjx"])
    assert (auto["engine"], chain["engine"], mjx["engine"]) == ("chain", "chain", "mjx")
    assert mjx["threshold_N"] == pytest.approx(chain["threshold_N"], rel=ENGINE_REL)
    for a, b in zip(chain["rows"], mjx["rows"], strict=True):
        assert a["K_N_per_m"] == pytest.approx(b["K_N_per_m"], rel=ENGINE_REL)


def test_sweep_records_and_prints_the_engine(tmp_path, capsys):
    out = tmp_path / "s.zarr"
    argv = ["sweep", str(out), "--force", "5,40", "--engine", "mjx", "--no-progress", "--json"]
    summary = _json(capsys, argv)
    assert summary["engine"] == "mjx"
    from ppcr_jax.sweep import dataset

    assert json.loads(dataset.open(out).attrs["config"])["spec"]["engine"] == "mjx"


@pytest.mark.parametrize("command", ["stiffness", "sweep", "tune", "robustness", "reproduce"])
def test_bad_engine_is_one_line_naming_the_flag(tmp_path, capsys, command):
    argv = {
        "stiffness": ["stiffness", "--forces", "5,10"],
        "sweep": ["sweep", str(tmp_path / "s.zarr"), "--force", "5,10"],
        "tune": ["tune", "--threshold", "20", "--stiffness", "650"],
        "robustness": ["robustness", "--plant", "payload=0:1"],
        "reproduce": ["reproduce", "--quick", "--out", str(tmp_path / "r")],
    }[command]
    rc = cli.main([*argv, "--engine", "warp"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0] == "ppcr: error: --engine must be one of auto, mjx, chain, got 'warp'", err


def test_the_label_is_the_engine_that_ran(monkeypatch, capsys):
    """A silent fallback (every request built into the chain engine) is what the JSON says."""
    from ppcr_jax.engine import backends, loop

    monkeypatch.setattr(backends, "make", lambda m, cfg: backends.Chain(m, cfg.site))
    loop.clear_cache()  # retrace: the cached programs were built by the real make
    try:
        out = _json(capsys, ["stiffness", "--forces", "5,10", "--json", "--engine", "mjx"])
    finally:
        loop.clear_cache()  # no program built by the fallback outlives the test
    assert out["engine"] == "chain"
