"""``ppcr tune --save FILE`` and ``ppcr stiffness --gains FILE``: the tuned gains survive
a file, and an independent ``ppcr stiffness`` run re-simulates them to the issue's
acceptance (threshold within 1 N, stiffness within 5 % of the targets).

The default run covers the 3-DOF arm (20 N, 650 N/m; ≈ 40 s: two fresh processes, each
compiling its own programs); the LWR4+ push and the Panda hand case are ``slow``.
"""

from __future__ import annotations

import json
import math

import pytest
from ppcr_cli import run_ppcr

from ppcr_jax.analysis import safety
from ppcr_jax.scenarios import collision
from ppcr_jax.tuning.safety import GAINS_FORMAT

ACCEPT_THRESHOLD_N = 1.0  # the acceptance of a re-simulated result
ACCEPT_STIFFNESS_REL = 0.05


def _ppcr(*args, env):
    return run_ppcr(*args, env=env)


def _tune_then_resimulate(tmp_path, env, tune_flags, stiffness_flags, targets):
    path = tmp_path / "gains.json"
    t = _ppcr("tune", *tune_flags, "--save", str(path), "--json", "--quiet", env=env)
    # every case here is a feasible target pair (each caller asserts ``feasible``): exit 0
    assert t.returncode == 0, t.stderr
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


def test_region_limit_below_the_reflected_inertia_is_infeasible(tmp_path, user_env):
    """A clamped hand at 3 m/s: the arm's own reflected mass already gives more than
    F_T = 280 N at any gains → exit 1, binding constraint named, and the closest point is
    the tuned gains' simulated limit speed, below the inertia bound."""
    r = _ppcr(
        "tune", "--threshold", "20", "--stiffness", "650", "--region", "hand",
        "--speed", "3", "--json", "--quiet", env=user_env(),
    )  # fmt: skip
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    assert not out["feasible"] and out["binding_constraint"] == "region_transient_inertia"
    prior = out["safety"]["prior"][0]["detail"]
    assert prior["F_inertia_N"] > prior["F_T_N"] == 280.0
    # closed form: v = F_T / sqrt(m_R K) for the clamped hand (μ = m_R)
    v_bound = prior["speed_bound_m_per_s"]
    assert v_bound == pytest.approx(280.0 / (prior["m_R_kg"] * 75_000.0) ** 0.5, rel=1e-12)
    v_ok = prior["closest_speed_m_per_s"]
    assert 0 < v_ok < v_bound
    c = out["safety"]["collision"]  # the tuned gains at that speed, inside the limits
    assert c["speed"] == pytest.approx(v_ok)
    assert c["peak_transient_N"] <= 280.0 and c["quasi_static_N"] <= 140.0


def test_transient_excess_gives_the_closest_speed_and_keeps_the_stiffness(user_env):
    """Just below the inertia bound (the prior passes) the controller's push puts the
    clamped hand's peak above F_T: reported as ``region_transient`` with the tuned gains'
    limit speed, after one round — the stiffness target is not lowered for a transient
    excess (it would not move the peak)."""
    g = collision.geometry("arm3")
    m_R = safety.reflected_mass("arm3", g.q_contact, g.direction)
    speed = 0.99 * 280.0 / math.sqrt(m_R * 75_000.0)
    r = _ppcr(
        "tune", "--threshold", "20", "--stiffness", "650", "--region", "hand",
        "--speed", f"{speed:.6f}", "--json", "--quiet", env=user_env(),
    )  # fmt: skip
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    s = out["safety"]
    assert out["binding_constraint"] == "region_transient" and not s["prior"]
    assert len(s["rounds"]) == 1 and s["collision"]["peak_transient_N"] > 280.0
    closest = out["binding_constraints"][0]["detail"]["closest_speed_m_per_s"]
    assert 0 < closest < speed and closest == s["v_max_m_per_s"]
    assert out["achieved"]["K_reaction_N_per_m"] == pytest.approx(650.0, rel=ACCEPT_STIFFNESS_REL)
    print(
        f"arm3 clamped hand at {speed:.4f} m/s: peak {s['collision']['peak_transient_N']:.1f} N;"
        f" inside up to {closest:.4f} m/s"
    )


# ------------------------------------------------------------- the robots (slow)


@pytest.mark.slow
def test_lwr4plus_push_saved_gains_resimulate(tmp_path, user_env):
    """The paper's robot on its push test at (25 N, 850 N/m), K_v a scale on the paper's
    pattern, grid tuner (the gradient tuner stays in another basin: tuning/README.md)."""
    targets = {"threshold_N": 25.0, "K_reaction_N_per_m": 850.0, "f_ref_N": 40.0}
    tuned, saved, sim, K = _tune_then_resimulate(
        tmp_path,
        user_env(),
        ["--robot", "lwr4plus", "--scenario", "push", "--threshold", "25", "--stiffness",
         "850", "--tune", "k,ks,rho_inf,kv", "--method", "grid"],
        [],
        targets,
    )  # fmt: skip
    assert tuned["feasible"] and saved["scenario"] == "push"
    assert abs(sim["threshold_N"] - 25.0) <= ACCEPT_THRESHOLD_N
    assert abs(K / 850.0 - 1) <= ACCEPT_STIFFNESS_REL


@pytest.mark.slow
def test_lwr4plus_30N_700_is_infeasible_with_the_binding_constraint(user_env):
    r = _ppcr(
        "tune", "--robot", "lwr4plus", "--scenario", "push", "--threshold", "30",
        "--stiffness", "700", "--tune", "k,ks,rho_inf,kv", "--method", "grid", "--json",
        "--quiet", env=user_env(),
    )  # fmt: skip
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    assert not out["feasible"] and out["binding_constraint"]
    print("lwr4plus 30 N / 700 N/m: closest", out["achieved"], out["binding_constraints"])


@pytest.mark.slow
def test_panda_hand_case(tmp_path, user_env):
    """The Panda worked example: 14 N / 1,200 N/m (derived defaults 26.4 N / 3,243 N/m),
    clamped hand at 0.3 m/s: peak transient ≤ 280 N and quasi-static ≤ 140 N; the saved
    gains re-simulated by ``ppcr stiffness --gains``; the report's table."""
    report = tmp_path / "report"
    targets = {"threshold_N": 14.0, "K_reaction_N_per_m": 1200.0, "f_ref_N": 40.0}
    tuned, saved, sim, K = _tune_then_resimulate(
        tmp_path,
        user_env(),
        ["--robot", "panda", "--threshold", "14", "--stiffness", "1200", "--tune",
         "k,ks,rho_inf,kv", "--region", "hand", "--speed", "0.3", "--maximize", "speed",
         "--report", str(report)],
        [],
        targets,
    )  # fmt: skip
    assert tuned["feasible"], tuned["binding_constraints"]
    assert abs(sim["threshold_N"] - 14.0) <= ACCEPT_THRESHOLD_N
    assert abs(K / 1200.0 - 1) <= ACCEPT_STIFFNESS_REL
    c = tuned["safety"]["collision"]
    assert c["peak_transient_N"] <= 280.0 and c["quasi_static_N"] <= 140.0
    assert tuned["safety"]["v_max_m_per_s"] >= 0.3
    # the same collision re-simulated by MuJoCo C with a numpy controller (the oracle)
    import jax.numpy as jnp
    import numpy as np

    from ppcr_jax import robots
    from ppcr_jax.core.types import replace
    from ppcr_jax.oracle import mjc

    rb = robots.get("panda")
    g = saved["gains"]
    base = replace(
        rb.params(jnp.float64),
        **{"gains.k": g["k"], "gains.k_s": g["ks"], "gains.rho_inf": g["rho_inf"],
           "gains.l": g["l"], "gains.rho0": g["rho0"], "kv": np.asarray(saved["kv_vector"])},
    )  # fmt: skip
    p = collision.collision_params(rb, "hand", 0.3, "clamped", base=base)
    n = collision.n_steps(0.3, 1e-3)
    ref = mjc.rollout(rb.load(), p, n, site=rb.site, feedforward=rb.stiffness.feedforward)
    hit = safety.contact_metrics(ref["t"], ref["force"][None], ref["xi"][None])
    print(
        f"panda hand 0.3 m/s, MuJoCo C: peak {hit.peak_transient_N[0]:.1f} N, "
        f"quasi-static {hit.quasi_static_N[0]:.1f} N"
    )
    assert hit.peak_transient_N[0] <= 280.0 and hit.quasi_static_N[0] <= 140.0
    # MJX (the tuner) and MuJoCo C agree on the peak (oracle tolerance of the scenario)
    assert hit.peak_transient_N[0] == pytest.approx(c["peak_transient_N"], rel=1e-6)
    assert {"safety.md", "safety.json", "safety_force.png"} <= {p.name for p in report.iterdir()}
    table = json.loads((report / "safety.json").read_text())["speed_table"]
    assert len([r for r in table if r["F_T_N"]]) >= 3


def test_a_robust_tunes_file_carries_the_plants_verdict(tmp_path):
    """``save_gains`` of a robust tune (``ppcr tune --plant --save``) keeps the plants'
    verdict: ``robust`` as given and ``feasible`` from it, not the last nominal round's."""
    from ppcr_jax.core import gainsfile
    from ppcr_jax.tuning import make_problem
    from ppcr_jax.tuning.safety import save_gains

    problem = make_problem(20.0, 650.0, robot="arm3")
    g = {"k": 0.2, "ks": 0.5, "rho_inf": 1e-3, "kv": 1.0, "l": 20.0, "rho0": 3e-3}
    robust = {"feasible": True, "quantile": 0.95, "plant_spec": {"payload": [0.0, 0.2]}}
    nominal = {
        "gains": g,
        "targets": {"threshold_N": 20.0, "K_reaction_N_per_m": 650.0, "f_ref_N": 40.0},
        "achieved": {"threshold_N": 27.0, "K_reaction_N_per_m": 600.0},
        "feasible": False,  # the nominal round at the moved goals
        "robust": robust,
    }
    path = save_gains(tmp_path / "g.json", problem, nominal)
    d = gainsfile.load(path)
    assert d["robust"] == robust
    assert d["feasible"] is True
    assert d["achieved"] == nominal["achieved"]


def test_a_format_1_file_loads_unchanged_as_the_position_task(tmp_path):
    """A file in the old format (``ppcr-gains/1``, before issue 28's task fields), written by
    hand: it loads as written, reads as the position task, and deploys as one."""
    import numpy as np

    from ppcr_jax.core import gainsfile
    from ppcr_jax.deploy import Controller

    old = {
        "format": "ppcr-gains/1",
        "robot": "lwr4plus",
        "dt": 1e-3,
        "scenario": "push",
        "axis": "y",
        "gains": {"k": 0.4, "ks": 5.0, "rho_inf": 0.005, "kv": 1.0, "l": 20.0, "rho0": 0.05},
        "kv_vector": [25.0, 50.0, 25.0, 25.0, 2.5, 0.25, 0.025],
        "strategy": None,
    }
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    assert gainsfile.GAINS_FORMAT == "ppcr-gains/2"
    d = gainsfile.load(path)
    assert d == old and gainsfile.task_of(d) == "position"
    ctrl = Controller.from_gains(path)
    assert not ctrl.pose and ctrl.ref is None  # the paper's path, no posture
    q = np.zeros(7) + 0.1
    ctrl.step(0.0, q, np.zeros(7))
    assert ctrl.e.shape == (3,)
