"""``ppcr tune --save FILE`` and ``ppcr stiffness --gains FILE``: the tuned gains survive
a file, and an independent ``ppcr stiffness`` run re-simulates them to the issue's
acceptance (threshold within 1 N, stiffness within 5 % of the targets).

The default run covers the 3-DOF arm (20 N, 650 N/m; ≈ 40 s: two fresh processes, each
compiling its own programs); the LWR4+ push and the Panda hand case are ``slow``.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from ppcr_jax.tuning.safety import GAINS_FORMAT

ACCEPT_THRESHOLD_N = 1.0  # the acceptance of a re-simulated result
ACCEPT_STIFFNESS_REL = 0.05


def _ppcr(*args, env):
    r = subprocess.run(
        [sys.executable, "-m", "ppcr_jax.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    return r


def _tune_then_resimulate(tmp_path, env, tune_flags, stiffness_flags, targets):
    path = tmp_path / "gains.json"
    t = _ppcr("tune", *tune_flags, "--save", str(path), "--json", "--quiet", env=env)
    assert t.returncode in (0, 1), t.stderr
    tuned = json.loads(t.stdout)
    saved = json.loads(path.read_text())
    assert saved["format"] == GAINS_FORMAT
    assert saved["gains"] == tuned["gains"] and saved["targets"] == tuned["targets"]
    assert {"discretisation", "inner_loop", "remark2"} <= set(saved["margins"])
    # every limit holds (Theorem 1's other disturbance models may not: they are reported)
    assert all(v["margin"] >= 0 for k, v in saved["margins"].items() if "theorem1" not in k)
    s = _ppcr("stiffness", "--gains", str(path), *stiffness_flags, "--json", env=env)
    assert s.returncode == 0, s.stderr
    sim = json.loads(s.stdout)
    # the file's gains are the ones simulated (kv as the scale on the robot's pattern)
    g = saved["gains"]
    assert sim["gains"]["k"] == g["k"] and sim["gains"]["k_s"] == g["ks"]
    assert sim["kv"] == pytest.approx(saved["kv_vector"], rel=1e-12)
    F_ref = targets["f_ref_N"]
    K = next(r["K_N_per_m"] for r in sim["rows"] if r["F_N"] == F_ref)
    print(
        f"{saved['robot']}: tuned {tuned['achieved']}; re-simulated threshold "
        f"{sim['threshold_N']:.3f} N, K({F_ref:g} N) {K:.1f} N/m"
    )
    return tuned, saved, sim, K


def test_arm3_saved_gains_resimulate_to_the_targets(tmp_path, user_env):
    targets = {"threshold_N": 20.0, "K_reaction_N_per_m": 650.0, "f_ref_N": 40.0}
    tuned, saved, sim, K = _tune_then_resimulate(
        tmp_path,
        user_env(),
        ["--threshold", "20", "--stiffness", "650"],
        ["--forces", "16,17,18,19,20,21,22,23,24,25,40"],
        targets,
    )
    assert tuned["feasible"]
    assert saved["robot"] == "arm3" and saved["scenario"] == "pulse" and saved["dt"] == 1e-3
    assert abs(sim["threshold_N"] - 20.0) <= ACCEPT_THRESHOLD_N
    assert abs(K / 650.0 - 1) <= ACCEPT_STIFFNESS_REL
