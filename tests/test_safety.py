"""ISO/TS 15066 collisions: the region table, the rigid-robot formula, the collision
scenario against MuJoCo C and Annex A's closed form, the metrics, and the CLI's errors.

Independent references: the data file read directly (not through ``core.iso15066``),
the data file's own worked example of the speed formula, Pinocchio's M(q) and J(q) for
the reflected mass, MuJoCo C's closed loop for the scenario, Annex A's energy balance
for the free-body peak force, and hand-made traces for the metrics.
"""

from __future__ import annotations

import importlib.resources
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest
from pinocchio_terms import pinocchio_model
from ppcr_cli import run_main, run_ppcr

from ppcr_jax import engine, robots
from ppcr_jax.analysis import safety
from ppcr_jax.core import iso15066, types
from ppcr_jax.oracle import mjc
from ppcr_jax.scenarios import collision

jax.config.update("jax_enable_x64", True)

# Closed loop MJX vs MuJoCo C: the same float64 arithmetic in a different order; the
# other oracle tests see ≤ 1e-13 m over 1-3 s, so 1e-6 m / 1e-6 relative force (the
# issue's bar) leaves six orders for the contact's stiff spring (75 kN/m).
ORACLE_TOL_M = 1e-6
ORACLE_FORCE_REL = 1e-6
# Reflected mass and the rigid-formula speed against a hand computation from Pinocchio's
# M and J: two float64 rigid-body codes on the same model differ by round-off only
# (measured: m_R 1.3e-16 arm3, 2.4e-15 LWR4+, 1.5e-15 Panda; the speed ≤ 1.1e-15), so
# 1e-9 leaves six orders for summation order and fails on any modelling difference.
HAND_REL = 1e-9
# Free-body contact: Annex A's energy balance ½μv² = F²/(2K) ignores what the controller
# pushes during the ≈ 8 ms hand contact; measured on arm3 +5.5 % at 0.6 m/s to +7.8 % at
# 0.1 m/s (the push is a larger share of a small force; the Panda: +2 % at 1 m/s), so 10 %.
ENERGY_REL = 0.10
# The worked example of the data file (hands, m_R = 8.9 kg → 0.682 m/s) is given to 3
# digits.
EXAMPLE_REL = 2e-3


def _data():
    path = importlib.resources.files("ppcr_jax") / "data" / "iso_ts_15066.json"
    return json.loads(path.read_text())


def test_region_table_is_the_data_file():
    data = {r["body_region"]: r for r in _data()["body_regions"]}
    table = iso15066.regions()
    assert len(table) == 12 == len(data)
    for key, reg in table.items():
        r = data[reg.name]
        assert reg.F_qs == r["max_quasi_static_force_N"]["value"]
        assert reg.K == 1000.0 * r["effective_spring_constant_K_N_per_mm"]["value"]
        assert reg.m_H == r["effective_mass_m_H_kg"]["value"]
        derived = r["transient_contact"]["max_transient_force_N_DERIVED"]
        assert reg.F_T == derived, key
    assert iso15066.region("skull").F_T is None and iso15066.region("face").F_T is None
    assert iso15066.region("hand").F_T == 2 * iso15066.region("hand").F_qs


def test_rigid_formula_worked_example():
    # "hands, F=140 N, k=75000 N/m, m_H=0.6 kg, m_R=8.9 kg -> mu=0.562 kg, v=0.682 m/s"
    text = _data()["pfl_speed_formula"]["value"]
    assert "v=0.682 m/s" in text and "mu=0.562 kg" in text
    assert iso15066.reduced_mass(0.6, 8.9) == pytest.approx(0.562, rel=EXAMPLE_REL)
    assert iso15066.rigid_speed_limit(140, 75_000, 0.6, 8.9) == pytest.approx(
        0.682, rel=EXAMPLE_REL
    )
    v = 0.4
    F = iso15066.rigid_peak_force(v, 75_000, 0.6, 8.9)
    # energy balance: ½ μ v² = F² / (2K)
    assert 0.5 * iso15066.reduced_mass(0.6, 8.9) * v**2 == pytest.approx(F**2 / 150_000)


@pytest.mark.parametrize("bad", ["elbow", "", "Hand"])
def test_unknown_region_names_the_choices(bad):
    with pytest.raises(ValueError, match="--region must be one of skull, face, neck"):
        iso15066.region(bad)


def test_contact_metrics_on_a_hand_made_trace():
    t = np.arange(3000) * 1e-3
    F = np.zeros((1, 3000, 3))
    xi = np.zeros((1, 3000, 3))
    # contact from 0.5 s to 1.6 s: a 200 N spike at 0.6 s, 120 N plateau, 130 N at 1.2 s
    on = (t >= 0.5) & (t < 1.6)
    F[0, on, 0] = 120.0
    F[0, t == t[600], 0] = 200.0
    F[0, t == t[1200], 0] = 130.0
    F[0, t == t[1001], 0] = 150.0  # inside the first 0.5 s (0.5 + 0.5 = 1.0 excluded)
    xi[0, (t >= 0.55) & (t < 1.9), 1] = 1.5  # reaction mode until 1.899 s
    m = safety.contact_metrics(t, F, xi)
    assert m.t_contact[0] == pytest.approx(0.5)
    assert m.peak_transient_N[0] == 200.0
    assert m.quasi_static_N[0] == 150.0
    assert m.t_end_contact[0] == pytest.approx(1.599)
    assert m.return_time_s[0] == pytest.approx(1.899 - 1.599)
    assert m.returned[0]
    xi[0, -1, 1] = 2.0  # still in reaction mode at the end: not returned
    assert not safety.contact_metrics(t, F, xi).returned[0]


def _pin_reflected(name, q, d):
    pm, frame = pinocchio_model(name), robots.get(name).site
    pd = pm.createData()
    Mp = pin.crba(pm, pd, q)
    M = np.triu(Mp) + np.triu(Mp, 1).T
    pin.computeJointJacobians(pm, pd, q)
    pin.updateFramePlacements(pm, pd)
    J = pin.getFrameJacobian(pm, pd, pm.getFrameId(frame), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    Jd = J[:3].T @ d
    return 1.0 / (Jd @ np.linalg.solve(M, Jd))


@pytest.mark.parametrize("name", ["arm3", "lwr4plus", "panda"])
def test_reflected_mass_and_rigid_speed_by_hand(name):
    g = collision.geometry(name)
    m_R = safety.reflected_mass(name, g.q_contact, g.direction)
    m_hand = _pin_reflected(name, g.q_contact, g.direction)
    assert m_R == pytest.approx(m_hand, rel=HAND_REL)
    for key in ("hand", "chest", "back"):
        r = iso15066.region(key)
        mu = 1.0 / (1.0 / r.m_H + 1.0 / m_hand)
        v_hand = r.F_T / math.sqrt(mu * r.K)
        assert iso15066.rigid_speed_limit(r.F_T, r.K, r.m_H, m_R) == pytest.approx(
            v_hand, rel=HAND_REL
        )


def test_geometry_contact_at_the_path_middle():
    rb = robots.get("arm3")
    g = collision.geometry(rb)
    np.testing.assert_allclose(0.5 * (g.p_start + g.p_end), g.p_contact, atol=1e-12)
    np.testing.assert_allclose(rb.hold_point(g.q_start), g.p_start, atol=1e-9)
    np.testing.assert_allclose(rb.hold_point(g.q_contact), g.p_contact, atol=1e-9)
    # the quintic's peak speed is the requested one
    T = collision.path_duration(0.3)
    s = np.linspace(0, 1, 20001)
    path = np.linalg.norm(g.p_end - g.p_start) * (10 * s**3 - 15 * s**4 + 6 * s**5)
    speed = np.max(np.gradient(path, s * T))
    assert speed == pytest.approx(0.3, rel=1e-6)


@pytest.mark.parametrize("bad", [0.0, -0.1, float("nan"), float("inf")])
def test_speed_must_be_positive(bad):
    with pytest.raises(ValueError, match="--speed must be a finite speed > 0 m/s"):
        collision.collision_params("arm3", "hand", bad)


# ------------------------------------------------------------- simulation (one model)

ORACLE_SPEED = 0.25  # [m/s]: contact at 0.375 s, released at 1.375 s
ORACLE_STEPS = 1800  # covers contact, hold, release and 0.4 s of the return


@pytest.fixture(scope="module")
def arm3():
    rb = robots.get("arm3")
    return rb, engine.make_model(rb.load(), jnp.float64, dt=1e-3)


@pytest.mark.parametrize("contact", collision.CONTACTS)
def test_collision_scenario_mjx_vs_mujoco_c(arm3, contact):
    rb, m = arm3
    p = collision.collision_params(rb, "hand", ORACLE_SPEED, contact, jnp.float64)
    cfg = types.Config(n_steps=ORACLE_STEPS, site=rb.site, feedforward=rb.stiffness.feedforward)
    obs = engine.rollout(m, p, cfg).obs
    ref = mjc.rollout(rb.load(), p, ORACLE_STEPS, site=rb.site, feedforward=cfg.feedforward)
    assert not ref["diverged"]
    dp = float(np.max(np.abs(np.asarray(obs.p) - ref["p"])))
    f_peak = float(np.max(np.linalg.norm(ref["force"], axis=1)))
    df = float(np.max(np.abs(np.asarray(obs.force) - ref["force"]))) / f_peak
    ds = float(np.max(np.abs(np.asarray(obs.surface) - ref["surface"])))
    print(f"arm3 collision ({contact}): |dp| {dp:.3g} m, |dF|/F_peak {df:.3g}, |ds| {ds:.3g} m")
    assert dp <= ORACLE_TOL_M and df <= ORACLE_FORCE_REL and ds <= ORACLE_TOL_M
    assert f_peak > 10.0  # the body was hit


@pytest.fixture(scope="module")
def free_hits(arm3):
    rb, m = arm3
    speeds = np.array([0.1, 0.3, 0.6])
    res = safety.collide(m, rb, rb.params(jnp.float64), speeds, "hand", "free", dt=1e-3)
    return rb, speeds, res


def test_free_contact_peak_is_annex_a_energy_balance(free_hits):
    rb, speeds, res = free_hits
    g = collision.geometry(rb)
    m_R = _pin_reflected("arm3", g.q_contact, g.direction)
    hand = iso15066.region("hand")
    for v, F in zip(speeds, res.peak_transient_N, strict=True):
        F_annex = v * math.sqrt(iso15066.reduced_mass(hand.m_H, m_R) * hand.K)
        print(f"free hand at {v} m/s: simulated {F:.2f} N, Annex A {F_annex:.2f} N")
        assert F == pytest.approx(F_annex, rel=ENERGY_REL)
    assert np.all(res.quasi_static_N < 1.0)  # the hand was pushed away: no clamping force
    assert not res.diverged.any()


def test_collide_batch_equals_single_calls(arm3, free_hits):
    rb, speeds, res = free_hits
    _, m = arm3
    one = safety.collide(m, rb, rb.params(jnp.float64), speeds[1:2], "hand", "free", dt=1e-3)
    assert one.peak_transient_N[0] == pytest.approx(res.peak_transient_N[1], rel=1e-12)


# ------------------------------------------------------------------------- CLI errors


def _ppcr(*args, env=None):
    return run_ppcr(*args, env=env, timeout=600)


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--region", "elbow", "--speed", "0.2"], "--region must be one of"),
        (["--region", "hand", "--speed", "0"], "--speed must be a finite speed > 0"),
        (["--region", "hand", "--speed", "-1"], "--speed must be a finite speed > 0"),
        (["--region", "hand"], "--region needs --speed V or --maximize speed"),
        (["--speed", "0.2"], "--speed goes with --region"),
        (["--region", "hand", "--maximize", "force"], "--maximize must be 'speed'"),
        (["--region", "hand", "--speed", "0.2", "--contact", "glued"], "--contact must be"),
        (["--contact", "free"], "--contact goes with --region"),
        (["--region", "hand", "--speed", "0.2", "--regions", "back"], "--regions goes with"),
        (
            ["--region", "hand", "--speed", "0.2", "--report", "/tmp/ppcr-r", "--regions", "foo"],
            "--regions: 'foo' is not a region",
        ),
        (["--region", "hand", "--speed", "0.2", "--report", "/proc/x"], "--report: cannot"),
        (["--save", "/proc/x/gains.json"], "--save: the folder"),
        (["--axis", "w"], "--axis must be one of x, y, z"),
    ],
)
def test_tune_safety_flags_bad_input(flags, message, capsys, tmp_path):
    r = run_main("tune", "--threshold", "20", "--stiffness", "650", *flags, capsys=capsys,
                 cwd=tmp_path)  # fmt: skip
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ppcr: error:") and message in lines[0]


def _gains_file(**change) -> str:
    """A valid arm3 gains file (the paper's gains) with fields changed."""
    d = {
        "format": "ppcr-gains/1",
        "robot": "arm3",
        "robot_file": None,
        "dt": 1e-3,
        "scenario": "pulse",
        "axis": "x",
        "gains": {"k": 0.3, "ks": 4.0, "rho_inf": 1e-3, "kv": 15.0, "l": 20.0, "rho0": 0.02},
    }
    for key, value in change.items():
        if key in d["gains"]:
            d["gains"][key] = value
        else:
            d[key] = value
    return json.dumps(d)


def test_gains_file_of_another_robot_is_refused(tmp_path, capsys):
    path = tmp_path / "gains.json"
    path.write_text(_gains_file())
    r = run_main("stiffness", "--gains", str(path), "--robot", "lwr4plus", capsys=capsys)
    assert r.returncode == 2 and "holds gains of robot 'arm3'" in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    # it names the file's flag, the file and the conflicting flag
    assert lines[0].startswith(f"ppcr: error: --gains: {path} ") and "--robot" in lines[0], lines


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "cannot read"),
        ("not json", "is not JSON"),
        ('{"format": "other"}', "is not a ppcr gains file"),
        ('{"format": "ppcr-gains/1", "gains": {"k": 1}}', "has no finite k, ks"),
        (_gains_file(kv=True), "has no finite k, ks"),
        (_gains_file(dt=None), "dt must be a number > 0"),
        (_gains_file(scenario=None), "scenario must be a name"),
        (_gains_file(robot=None), "robot must be a robot's name"),
        (_gains_file(robot_file="x.urdf"), "robot_file must name a urdf or mjcf"),
        (_gains_file(axis="w"), "axis must be x, y or z"),
    ],
)
def test_stiffness_bad_gains_file(tmp_path, content, message, capsys):
    path = tmp_path / "gains.json"
    if content is not None:
        path.write_text(content)
    r = run_main("stiffness", "--gains", str(path), capsys=capsys, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], r.stderr
    # the line names the flag and the file it refused
    assert lines[0].startswith("ppcr: error: --gains: ") and str(path) in lines[0], lines[0]


# ------------------------------------------------------------ the speed search (synthetic)


class _FakeHits:
    """``collide``'s result for a made-up peak force F(v) (quasi-static 0)."""

    def __init__(self, speeds, force):
        v = np.asarray(speeds, dtype=float)
        n = v.size
        self.m = safety.CollisionMetrics(
            speed=v,
            t_contact=np.ones(n),
            peak_transient_N=np.array([force(x) for x in v]),
            quasi_static_N=np.zeros(n),
            t_end_contact=np.ones(n),
            return_time_s=np.zeros(n),
            returned=np.ones(n, bool),
            diverged=np.zeros(n, bool),
        )


def _fake_collide(force, calls):
    def collide(m, robot, base, speeds, region, contact, **kw):
        calls.append(np.asarray(speeds, dtype=float))
        return _FakeHits(speeds, force).m

    return collide


@pytest.mark.parametrize("v_star", [0.021, 0.5, 1.7])
def test_max_speed_finds_the_crossing(monkeypatch, v_star):
    # hand: F_T = 280 N; F(v) = 280·v/v* crosses at v*
    calls = []
    monkeypatch.setattr(safety, "collide", _fake_collide(lambda v: 280.0 * v / v_star, calls))
    v, row = safety.max_speed(None, "arm3", None, "hand")
    assert v <= v_star and v == pytest.approx(v_star, rel=SPEED_RESOLUTION)
    assert row["peak_transient_N"] <= 280.0 and not row["non_monotone"]
    assert len(calls) == 1 + safety.REFINEMENTS


def test_max_speed_stops_below_the_first_failure(monkeypatch):
    """A jittery force (±6 % teeth, as the control period's sampling gives): the answer
    is below the first failing speed, never an inside speed above a failure."""

    def force(v):
        tooth = 0.06 * math.sin(2 * math.pi * v / 0.004)
        return 280.0 * (v / 0.5) * (1.0 + tooth)

    calls = []
    monkeypatch.setattr(safety, "collide", _fake_collide(force, calls))
    v, row = safety.max_speed(None, "arm3", None, "hand")
    tested = np.concatenate(calls)
    first_fail = min(x for x in tested if force(x) > 280.0)
    assert v < first_fail
    assert all(force(x) <= 280.0 for x in tested if x <= v)
    assert row["non_monotone"]


def test_max_speed_no_speed_and_every_speed(monkeypatch):
    monkeypatch.setattr(safety, "collide", _fake_collide(lambda v: 1e4, []))
    assert safety.max_speed(None, "arm3", None, "hand")[0] == 0.0
    monkeypatch.setattr(safety, "collide", _fake_collide(lambda v: 1.0, []))
    assert safety.max_speed(None, "arm3", None, "hand")[0] == safety.SPEED_MAX
    assert safety.max_speed(None, "arm3", None, "face") == (0.0, None)  # not permissible


# one geometric step (×1.42) split twice into 17 intervals: 0.15 %; 0.3 % leaves room
SPEED_RESOLUTION = 3e-3
