"""Issue 28: ``ppcr tune --task pose`` (``tuning.pose``) and the gains file's pose fields.

* bad input: one line, exit 2, through ``cli.main`` in this process (every case fails
  before anything compiles);
* a format-2 pose gains file written by hand: ``Controller.from_gains`` runs the pose task
  with the file's rotation gains, R_d and posture (no flags), ``task_kind="position"``
  overrides it; bad pose fields are refused naming the field;
* (slow) the Panda tuned to (14 N, 1,200 N/m) and a rotational target (1 N·m, 10 N·m/rad at
  2 N·m): both groups inside the acceptance, the binding constraints named per group, and
  the saved file deploys without flags.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from ppcr_cli import run_main

from ppcr_jax.core import gainsfile

TUNE = ["tune", "--threshold", "14", "--stiffness", "1200"]


def _one_line(res, words):
    assert res.returncode == 2, (res.returncode, res.stderr)
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ppcr: error:") and words in err[0], err


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--robot", "arm3", "--task", "pose", "--torque-threshold", "1", "--rot-stiffness",
          "5"], "at least 6 joints"),
        (["--robot", "panda", "--rot-stiffness", "5"], "--rot-stiffness goes with --task pose"),
        (["--robot", "panda", "--torque-threshold", "1"], "--torque-threshold goes with --task"),
        (["--robot", "panda", "--ref-torque", "2"], "--ref-torque goes with --task pose"),
        (["--robot", "panda", "--k-rot", "0.5"], "--k-rot goes with --task pose"),
        (["--robot", "panda", "--task", "pose"], "--task pose needs --torque-threshold"),
        (["--robot", "panda", "--task", "pose", "--torque-threshold", "-1", "--rot-stiffness",
          "5"], "--torque-threshold must be a finite number > 0"),
        (["--robot", "panda", "--task", "pose", "--torque-threshold", "1", "--rot-stiffness",
          "5", "--region", "hand", "--speed", "0.2"], "--region goes without --task pose"),
    ],
    ids=lambda v: "_".join(v) if isinstance(v, list) else None,
)  # fmt: skip
def test_bad_input_is_one_line(argv, words, capsys):
    _one_line(run_main(*TUNE, *argv, capsys=capsys), words)


ROT = {"k": 0.8, "k_s": 6.0, "rho0": 0.02, "rho_inf": 0.002, "l": 20.0}


def _pose_file(tmp_path, **over):
    from ppcr_jax.robots import pose_defaults

    d = {
        "format": gainsfile.GAINS_FORMAT,
        "robot": "panda",
        "dt": 1e-3,
        "scenario": "pulse",
        "axis": "x",
        "gains": {"k": 0.3, "ks": 5.0, "rho_inf": 0.002, "kv": 200.0, "l": 20.0, "rho0": 0.02},
        "task": "pose",
        "rot_gains": ROT,
        "rd": pose_defaults.site_rotation("panda").tolist(),
        "posture_k_n": 1.0,
    }
    d.update(over)
    path = tmp_path / "pose.json"
    path.write_text(json.dumps(d))
    return path


def test_pose_file_deploys_its_task(tmp_path):
    from ppcr_jax import robots
    from ppcr_jax.deploy import Controller
    from ppcr_jax.robots import pose_defaults

    path = _pose_file(tmp_path)
    ctrl = Controller.from_gains(path)
    ref = Controller(
        "panda",
        {"k": 0.3, "ks": 5.0, "rho_inf": 0.002, "l": 20.0, "rho0": 0.02},
        robots.get("panda").kv_vector(200.0),
        (robots.get("panda").hold_point(),) * 2 + (1.0,),
        1e-3,
        robots.get("panda").stiffness.feedforward,
        float(robots.get("panda").damping),
        task_kind="pose",
        rot_gains={"k": 0.8, "ks": 6.0, "rho0": 0.02, "rho_inf": 0.002, "l": 20.0},
        rd=pose_defaults.site_rotation("panda"),
        k_n=1.0,
        q_n=np.asarray(robots.get("panda").q0, float),
    )
    pos = Controller.from_gains(path, task_kind="position")
    q = np.asarray(robots.get("panda").q0, float) + 0.01
    qd = np.full(q.shape, 0.05)
    u, u_ref, u_pos = (c.step(0.1, q, qd) for c in (ctrl, ref, pos))
    assert ctrl.e.shape == (6,) and pos.e.shape == (3,)
    np.testing.assert_array_equal(u, u_ref)  # the file's task = the same arguments by hand
    assert np.abs(u - u_pos).max() > 1e-6  # ... and not the position task


@pytest.mark.parametrize(
    "over, words",
    [
        ({"task": "spin"}, "task must be position or pose"),
        ({"rot_gains": {"k": 1.0}}, "task pose needs finite rot_gains"),
        ({"rd": [[1, 0], [0, 1]]}, "task pose needs rd"),
        ({"posture_k_n": -1}, "posture_k_n must be a number >= 0"),
        ({"task": "position"}, "rot_gains goes with task pose"),
        ({"format": "ppcr-gains/3"}, "is not a ppcr gains file"),
    ],
    ids=lambda v: "_".join(map(str, v)) if isinstance(v, dict) else None,
)
def test_bad_pose_fields_name_the_field(tmp_path, over, words):
    with pytest.raises(ValueError, match=words):
        gainsfile.load(_pose_file(tmp_path, **over))


@pytest.mark.slow
def test_panda_pose_tune_meets_both_groups(tmp_path, capsys):
    """The Panda (pulse scenario): (14 N, 1,200 N/m) and (1 N·m, 10 N·m/rad at 2 N·m),
    posture 1 /s; then the saved file deploys as the pose task without flags."""
    path = tmp_path / "pose.json"
    res = run_main(
        *TUNE,
        "--robot", "panda", "--tune", "k,ks,rho_inf,kv", "--theorem1", "dynamic-ks",
        "--task", "pose", "--torque-threshold", "1", "--rot-stiffness", "10",
        "--ref-torque", "2", "--posture", "1", "--rounds", "2",
        "--save", str(path), "--json", "--quiet",
        capsys=capsys,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    a = out["achieved"]
    print({k: a[k] for k in a if k != "per_axis"}, out["rot_gains"], out["seconds"])
    assert abs(a["threshold_N"] - 14.0) <= 1.0
    assert abs(a["K_reaction_N_per_m"] / 1200.0 - 1) <= 0.05
    assert abs(a["torque_threshold_Nm"] / 1.0 - 1) <= 0.05
    assert abs(a["K_rot_Nm_per_rad"] / 10.0 - 1) <= 0.05
    d = gainsfile.load(path)
    assert d["format"] == "ppcr-gains/2" and gainsfile.task_of(d) == "pose"
    assert d["rot_gains"] == out["rot_gains"] and d["posture_k_n"] == 1.0
    from ppcr_jax.deploy import Controller

    ctrl = Controller.from_gains(path)
    assert ctrl.pose and ctrl.ref is not None
    dep = run_main(
        "deploy", "--gains", str(path), "--sim", "--duration", "0.2", "--no-pace", "--json",
        capsys=capsys,
    )  # fmt: skip
    assert dep.returncode == 0, dep.stderr
    out = json.loads(dep.stdout)
    assert out["task"] == "pose" and out["posture_k_n"] == 1.0 and out["faults"] == 0
    assert out["max_abs_e_rot_rad"] < ROT["rho0"]
