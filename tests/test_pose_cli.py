"""Issue 28 stage 2 on the command line: ``--task pose``, the rotation gain flags,
``--posture``, ``--point``/``--torque``, and the hand's rotation in ``ppcr stiffness``.

* bad input: one line on stderr, exit 2, through ``cli.main`` in this process (the cases
  fail before anything compiles, or after building only a model);
* the robots' default rotation gains: within theorem1's discretisation limit at the
  command's dt (0.8 rad/s at 1 kHz: stage 1's finding);
* the rotation metric against MuJoCo C's own quaternion log;
* ``scenarios.params(point=, torque=)`` sets ``Impact.point``/``torque``;
* ``ppcr deploy --task pose --sim`` runs (numpy controller, no compile);
* (slow) ``ppcr stiffness --robot panda --task pose --forces 14,40 --json``: the hand's
  rotation 1 s after the pulse ≤ 0.05°, while the position task leaves it > 0.5°.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
from ppcr_cli import run_main

from ppcr_jax import robots, scenarios
from ppcr_jax.analysis import rotation_metrics
from ppcr_jax.core import theorem1
from ppcr_jax.robots import pose_defaults

# The acceptance: the hand's rotation 1 s after the pulse [deg] (pose task).
MAX_ROT_AFTER_DEG = 0.05
# The position task on the Panda leaves the hand rotated (2.5° after 14 N, 6.9° after
# 40 N with its derived gains); a fix that also held the position task's hand would be a
# different law, so this bound says the "before" number is measured, not zero.
MIN_ROT_BEFORE_DEG = 0.5
# θ against MuJoCo C's quaternion route (float64 atan2 forms): a few ulp of θ.
ANGLE_ATOL = 1e-13


def _one_line(res, words):
    assert res.returncode == 2, (res.returncode, res.stderr)
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ppcr: error:") and words in err[0], err


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--robot", "arm3", "--task", "pose"], "at least 6 joints"),
        (["--robot", "arm3", "--task", "spin"], "--task must be one of position, pose"),
        (["--robot", "arm3", "--k-rot", "0.5"], "--k-rot goes with --task pose"),
        (["--robot", "arm3", "--rho0-rot", "0.1"], "--rho0-rot goes with --task pose"),
        (["--robot", "arm3", "--posture", "-1"], "--posture must be a finite k_n >= 0"),
        (["--robot", "arm3", "--point", "0.1,0"], "--point must be three"),
        (["--robot", "arm3", "--torque", "a,b,c"], "--torque must be three"),
        (["--robot", "arm3", "--region", "hand", "--speed", "0.2", "--task", "pose"], "6 joints"),
        (["--robot", "lwr4plus", "--task", "pose", "--plot", "x"], "--plot goes with --task"),
        (["--robot", "lwr4plus", "--task", "pose", "--rho0-rot", "0"], "--rho0-rot must be"),
        (["--robot", "lwr4plus", "--task", "pose", "--k-rot", "2"], "discretisation limit"),
        (["--robot", "lwr4plus", "--task", "pose", "--l-rot", "-1"], "rotation gains"),
    ],
    ids=lambda v: "_".join(v) if isinstance(v, list) else None,
)
def test_bad_input_is_one_line(argv, words, capsys):
    _one_line(run_main("stiffness", *argv, capsys=capsys), words)


def test_default_rotation_gains_within_the_discretisation_limit():
    for dt, k in ((1e-3, 0.8), (5e-4, 1.0), (2e-3, 0.4)):
        g = pose_defaults.rot_gains("lwr4plus", dt)
        assert g["k"] == pytest.approx(k, abs=1e-12), (dt, g)
        r = float(theorem1.discretisation_ratio(g["k"], g["rho_inf"], dt))
        assert r <= theorem1.DISCRETISATION_LIMIT
        assert g["rho0"] > g["rho_inf"] > 0 and g["l"] == robots.get("lwr4plus").gains["l"]


def test_rotation_angle_matches_mujoco():
    """θ of ``rotation_metrics`` (from q by mj_kinematics, and from a pose e) against
    |mju_quat2Vel(mju_mat2Quat(R_e R_dᵀ))| at random configurations of the LWR4+."""
    rb = robots.get("lwr4plus")
    mj = rb.load()
    rng = np.random.default_rng(11)
    q0 = np.asarray(rb.q0, float)
    rd = pose_defaults.site_rotation(rb, q0)
    qs = q0 + rng.normal(scale=0.3, size=(5, q0.size))
    theta = rotation_metrics.rotation_angles(model=mj, site=rb.site, q=qs, rd=rd)
    ref = []
    for q in qs:
        R = pose_defaults.site_rotation(rb, q) @ rd.T
        quat, vel = np.zeros(4), np.zeros(3)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R).reshape(9))
        mujoco.mju_quat2Vel(vel, quat, 1.0)
        ref.append(np.linalg.norm(vel))
    np.testing.assert_allclose(theta, ref, rtol=0, atol=ANGLE_ATOL)
    assert np.all(theta > 1e-3)  # a real rotation was measured
    e = np.zeros((2, 3, 6))
    e[..., 3:] = [0.0, 0.3, 0.4]
    np.testing.assert_allclose(rotation_metrics.rotation_angles(obs_e=e), 0.5, atol=1e-15)
    s = rotation_metrics.rotation_summary(np.radians([[0.0, 2.0, 1.0]]), np.arange(3.0), 1.5)
    assert s["max_deg"] == [2.0] and s["after_deg"] == [1.0] and s["t_after_s"] == 2.0


def test_scenario_point_and_torque():
    p = scenarios.params("push", "lwr4plus", point=[0.0, 0.0, 0.1], torque=[0.0, 1.0, 0.0])
    np.testing.assert_array_equal(np.asarray(p.impact.point), [0.0, 0.0, 0.1])
    np.testing.assert_array_equal(np.asarray(p.impact.torque), [0.0, 1.0, 0.0])
    plain = scenarios.params("push", "lwr4plus")
    assert plain.impact.point is None and plain.impact.torque is None
    with pytest.raises(ValueError, match="no force pulse"):
        scenarios.params("partial_gravity", "lwr4plus", point=[0.0, 0.0, 0.1])
    with pytest.raises(ValueError, match="point must be 3 finite"):
        scenarios.params("pulse", "lwr4plus", point=[0.0, np.nan, 0.1])


def _gains_file(tmp_path):
    rb = robots.get("lwr4plus")
    g = {"k": 0.3, "ks": 5.0, "rho_inf": 1e-3, "kv": 1.0, "l": 20.0, "rho0": 0.02}
    path = tmp_path / "g.json"
    path.write_text(json.dumps({"format": "ppcr-gains/1", "robot": "lwr4plus", "dt": 1e-3,
                                "scenario": "push", "gains": g,
                                "kv_vector": rb.kv_vector(1.0).tolist()}))  # fmt: skip
    return path


def test_deploy_task_pose_sim_runs(tmp_path, capsys):
    """``ppcr deploy --task pose --posture 1 --sim`` over the LWR4+'s 40 N push (0.5-0.8 s,
    weak test gains: reaction mode): no fault, the rotation axes reported (the push turns
    the hand ~0.1 rad at its peak; finite and well below a fold)."""
    gains = _gains_file(tmp_path)
    argv = ["deploy", "--gains", str(gains), "--sim", "--no-pace", "--json", "--duration", "1"]
    res = run_main(*argv, "--task", "pose", "--posture", "1", capsys=capsys)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["task"] == "pose" and out["posture_k_n"] == 1.0 and out["faults"] == 0
    assert out["steps"] == 1000 and 0 < out["max_abs_e_rot_rad"] < 0.5
    for bad, words in (
        (["--k-rot", "1"], "--k-rot goes with --task pose"),
        (["--task", "pose", "--law", "impedance"], "--task pose runs --law proposed only"),
        (["--task", "pose", "--franka"], "go with --sim"),
    ):
        _one_line(run_main(*argv, *bad, capsys=capsys), words)


@pytest.mark.slow
def test_stiffness_pose_keeps_the_hand_orientation(capsys):
    """The Panda's stiffness test at 14 and 40 N (0.3 s x-pulses): with ``--task pose
    --posture 1`` the hand's rotation 1 s after the pulse is ≤ MAX_ROT_AFTER_DEG; the
    position task (``--rotation``) leaves it > MIN_ROT_BEFORE_DEG."""
    base = ["stiffness", "--robot", "panda", "--forces", "14,40", "--engine", "chain", "--json"]
    rows = {}
    runs = (("pose", ["--task", "pose", "--posture", "1"]), ("position", ["--rotation"]))
    for name, extra in runs:
        res = run_main(*base, *extra, capsys=capsys)
        assert res.returncode == 0, res.stderr
        out = json.loads(res.stdout)
        assert out["task"] == name
        rows[name] = out["rows"]
    t_off = robots.get("panda").stiffness.t_off
    for r in rows["pose"]:
        assert r["rot_after_t_s"] == pytest.approx(t_off + 1.0)
        assert r["rot_after_deg"] <= MAX_ROT_AFTER_DEG, r
        assert r["max_abs_xi_rot"] < 1.0, r  # below the torque threshold: inside its funnel
    for r in rows["position"]:
        assert r["rot_after_deg"] > MIN_ROT_BEFORE_DEG, r
        assert "max_abs_xi_rot" not in r


def test_task_flags_give_the_same_controller_arguments_both_ways():
    """``cli.common.task_arguments`` (numpy, what ``ppcr deploy`` passes) equals what
    ``control.params_arguments`` reads from ``apply_task``'s Params (what the JAX side
    runs): task kind, rotation gains, R_d = R_e(q0), posture."""
    import argparse

    from ppcr_jax.cli import common
    from ppcr_jax.control import params_arguments

    p = argparse.ArgumentParser()
    common.add_task_args(p)
    args = p.parse_args(["--task", "pose", "--k-rot", "0.5", "--posture", "2"])
    rb = robots.get("lwr4plus")
    numpy_side = common.task_arguments(args, rb.name, 1e-3)
    params, task = common.apply_task(rb.params(), args, rb.name, 1e-3)
    jax_side = params_arguments(params)
    assert task == "pose" == numpy_side["task_kind"] == jax_side["task_kind"]
    assert numpy_side["rot_gains"] == {
        k: float(np.asarray(v)) for k, v in jax_side["rot_gains"].items()
    }
    assert numpy_side["rot_gains"]["k"] == 0.5 and numpy_side["rot_gains"]["ks"] == 6.0
    np.testing.assert_array_equal(numpy_side["rd"], jax_side["rd"])
    np.testing.assert_array_equal(numpy_side["rd"], pose_defaults.site_rotation(rb))
    assert numpy_side["k_n"] == jax_side["k_n"] == 2.0
    np.testing.assert_array_equal(numpy_side["q_n"], jax_side["q_n"])


@pytest.mark.slow
def test_sweep_runs_the_pose_task(tmp_path, capsys):
    """``ppcr sweep --task pose --posture 1`` runs the pose task: its stored config names it,
    and the hand's position error differs from the same grid's position-task sweep (a runner
    that dropped the task would store identical numbers)."""
    from ppcr_jax.sweep import dataset as sweep_dataset

    argv = ["sweep", "--robot", "panda", "--force", "14,40", "--no-progress", "--json"]
    pos, pose = tmp_path / "position.zarr", tmp_path / "pose.zarr"
    assert run_main(*argv[:1], str(pos), *argv[1:], capsys=capsys).returncode == 0
    res = run_main(
        *argv[:1], str(pose), *argv[1:], "--task", "pose", "--posture", "1", capsys=capsys
    )
    assert res.returncode == 0, res.stderr
    a, b = sweep_dataset.open(pos), sweep_dataset.open(pose)
    assert json.loads(b.attrs["config"])["spec"]["task"] == "pose"
    assert np.all(np.isfinite(b.max_abs_e.values))
    assert np.all(a.max_abs_e.values != b.max_abs_e.values)
