"""Issue 28 stage 3: the pose task in the stiffness, robustness and ISO/TS 15066 scenarios.

* the task reaches the rollouts' ``Config`` of ``analysis.stiffness_curve``,
  ``analysis.robustness``, ``analysis.safety.collide`` and ``analysis.clamping.clamp``
  (their ``Config`` builders, no compile) and the position task's ``Config`` is as before;
* ``scenarios.collision``/``clamping`` with a pose ``Params``: R_d = R_e(q_start) and the
  posture's q_n = q_start (e(0) = 0 on all six axes), the position ``Params`` untouched;
* bad input, one line, exit 2 (``cli.main`` in this process, before any compile):
  ``ppcr robustness --task pose --region``, ``--task pose`` on arm3, ``ppcr stiffness
  --region ... --point``;
* (slow) ``ppcr stiffness --robot panda --region hand --speed 0.25 --through 0.05 --task
  pose --posture 1``: the clamping runs, returns to nominal mode and stays inside the hand's
  limits; ``ppcr robustness --robot panda --task pose`` runs and names the task.

The Panda's clamping uses ``--through 0.05``: with the robot's own K_v the default 0.2 m
path starts at q1 = -0.22 rad, where joints 1 and 3 are nearly collinear and
dt·λ_max(M⁻¹K_v) = 2.7 > 2 (the inner loop rings at period 2 and diverges, whatever the
task; ``analysis.check_gains`` checks q0 only, 0.50 there); at 0.05 m it is 0.61.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from ppcr_cli import run_main

from ppcr_jax import analysis, robots
from ppcr_jax.analysis import clamping as aclamp
from ppcr_jax.analysis import robustness as arob
from ppcr_jax.analysis import safety
from ppcr_jax.analysis import stiffness as astiff
from ppcr_jax.core import law, types
from ppcr_jax.robots import pose_defaults
from ppcr_jax.scenarios import clamping, collision

ROBOT = "panda"
DT = 1e-3  # [s]


def _one_line(res, words):
    assert res.returncode == 2, (res.returncode, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("ppcr: error: "), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert res.stdout == ""


def _pose_params(rb):
    """The robot's Params with the default rotation gains (R_d = R_e(q0)) and a posture."""
    p = rb.params()
    q0 = np.asarray(rb.q0, dtype=float)
    g = law.Gains(**pose_defaults.rot_gains(rb, DT))
    rot = types.Rotation(gains=g, rd=pose_defaults.site_rotation(rb, q0))
    return p._replace(rot=rot, posture=types.Posture(k_n=1.0, q_n=q0))


# ------------------------------------------------------------ the task reaches the Config


def test_scenarios_configs_take_the_task(monkeypatch):
    """Each builder's ``Config.task`` is the task given; the default is the position task."""
    rb = robots.get(ROBOT)
    for task in ("position", "pose"):
        assert safety._config(rb, DT, "proposed", "full", "auto", task).task == task
        cfg = aclamp.config(rb, DT, "proposed", "full", "none", 0.05, "auto", task)
        assert cfg.task == task
    assert safety._config(rb, DT, "proposed", "full").task == "position"
    assert aclamp.config(rb, DT, "proposed", "full", "none", 0.05).task == "position"

    su = analysis.setup(ROBOT, "pulse")
    seen = []

    class _Stop(Exception):
        pass

    def fake_rollout_batch(m, params, cfg, **kw):
        seen.append(cfg.task)
        raise _Stop

    for mod in (astiff, arob):
        monkeypatch.setattr(mod, "rollout_batch", fake_rollout_batch)
    for task in ("position", "pose"):
        with pytest.raises(_Stop):
            astiff.stiffness_curve(su.m, su.params, [10.0, 20.0], "x", task=task)
        cfg, _ = arob._config(su, [su.params], None, 0, "auto", task)
        assert cfg.task == task
    with pytest.raises(_Stop):
        astiff.stiffness_curve(su.m, su.params, [10.0, 20.0], "x")
    assert seen == ["position", "pose", "position"]
    assert arob._config(su, [su.params], None, 0, "auto")[0].task == "position"


# ------------------------------------------------ collision geometry with the pose task


def test_collision_params_pose_holds_the_start_orientation():
    """Pose ``Params``: R_d = R_e(q_start), q_n = q_start; position ``Params``: as before."""
    rb = robots.get(ROBOT)
    g = collision.geometry(rb, 0.05)
    pose = clamping.clamping_params(rb, "hand", 0.25, through=0.05, base=_pose_params(rb))
    np.testing.assert_array_equal(np.asarray(pose.q0), g.q_start)
    np.testing.assert_array_equal(
        np.asarray(pose.rot.rd), pose_defaults.site_rotation(rb, g.q_start)
    )
    np.testing.assert_array_equal(np.asarray(pose.posture.q_n), g.q_start)
    # the start is not q0: R_d had to move (else this test would not tell)
    assert np.abs(np.asarray(pose.rot.rd) - pose_defaults.site_rotation(rb)).max() > 1e-3
    plain = clamping.clamping_params(rb, "hand", 0.25, through=0.05)
    assert plain.rot is None and plain.posture is None


# ------------------------------------------------------------------------- bad input

BAD_INPUT = {
    "robustness pose with region": (
        ["robustness", "--robot", ROBOT, "--plant", "payload=0:0.1", "--samples", "1"]
        + ["--task", "pose", "--region", "hand", "--speed", "0.2"],
        ["--region", "--task position"],
    ),
    "robustness pose on arm3": (
        ["robustness", "--robot", "arm3", "--plant", "payload=0:0.1", "--task", "pose"],
        ["--task pose", "6 joints", "arm3"],
    ),
    "robustness rotation gain without pose": (
        ["robustness", "--robot", ROBOT, "--plant", "payload=0:0.1", "--k-rot", "0.5"],
        ["--k-rot", "--task pose"],
    ),
    "clamping with a point": (
        ["stiffness", "--robot", ROBOT, "--region", "hand", "--speed", "0.2"]
        + ["--task", "pose", "--point", "0,0,0.1"],
        ["--point", "--region"],
    ),
}


@pytest.mark.parametrize("case", list(BAD_INPUT))
def test_cli_bad_input_is_one_line(case, capsys, tmp_path):
    argv, words = BAD_INPUT[case]
    _one_line(run_main(*argv, capsys=capsys, cwd=tmp_path), words)


# ------------------------------------------------------------------------------ slow


@pytest.mark.slow
def test_clamping_runs_with_the_pose_task(capsys, tmp_path):
    """The Panda's hand clamped at 0.25 m/s (path 0.05 m on past contact), pose + posture:
    no divergence, inside the hand's limits, back in the nominal mode after the release
    (measured: transient 187 N, quasi-static 102 N; position + posture: 206 N, 318 N)."""
    argv = ["stiffness", "--robot", ROBOT, "--region", "hand", "--speed", "0.25"]
    argv += ["--through", "0.05", "--posture", "1", "--json"]
    out = {}
    for task in ("position", "pose"):
        res = run_main(*argv, "--task", task, capsys=capsys, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        out[task] = json.loads(res.stdout)
    pose = out["pose"]
    assert pose["task"] == "pose" and pose["rot_gains"]["k"] == 0.8
    assert pose["posture_k_n"] == 1.0
    row = pose["rows"][0]
    assert not row["diverged"] and row["returned"] and row["inside"], row
    ref = out["position"]["rows"][0]
    assert not ref["diverged"]
    assert row["t_contact"] == ref["t_contact"]  # the same path and body
    assert row["quasi_static_N"] != ref["quasi_static_N"]  # and another law


@pytest.mark.slow
def test_robustness_runs_with_the_pose_task(capsys, tmp_path):
    """``ppcr robustness --task pose`` on 2 Panda plants: finite thresholds, the task in
    the JSON."""
    argv = ["robustness", "--robot", ROBOT, "--plant", "payload=0:0.3", "--samples", "2"]
    argv += ["--forces", "5:30:5", "--task", "pose", "--json"]
    res = run_main(*argv, capsys=capsys, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert d["task"] == "pose" and "rot_gains" in d
    thr = np.asarray(d["per_plant"]["threshold_N"], float)
    assert thr.shape == (2,) and np.all(thr > 0) and not any(d["per_plant"]["diverged"])


# ------------------------------------------------------------- a pose gains file's task


def _namespace(**given):
    import argparse

    from ppcr_jax.cli.common import ROT_FLAGS

    fields = {"task": None, "posture": None, **{dest: None for dest in ROT_FLAGS}}
    return argparse.Namespace(**{**fields, **given})


POSE_FILE = {
    "task": "pose",
    "rot_gains": {"k": 0.75, "k_s": 5.0, "rho0": 0.03, "rho_inf": 0.0025, "l": 20.0},
    "posture_k_n": 1.5,
}


def test_a_pose_gains_file_gives_its_task_rotation_gains_and_posture():
    """``ppcr stiffness/robustness --gains FILE`` (``_apply_file_task``): a pose file's
    task, rotation gains and posture fill the flags not given; flags win; ``--task
    position`` runs the position gains alone; a position file leaves the task alone."""
    from ppcr_jax.cli.stiffness import _apply_file_task

    a = _namespace()
    _apply_file_task(a, POSE_FILE)
    assert a.task == "pose" and a.posture == 1.5
    assert (a.k_rot, a.ks_rot, a.rho0_rot, a.rho_inf_rot, a.l_rot) == (
        0.75,
        5.0,
        0.03,
        0.0025,
        20.0,
    )
    a = _namespace(k_rot=0.5, posture=0.0)
    _apply_file_task(a, POSE_FILE)
    assert a.task == "pose" and a.k_rot == 0.5 and a.ks_rot == 5.0 and a.posture == 0.0
    a = _namespace(task="position")
    _apply_file_task(a, POSE_FILE)
    assert a.task == "position" and a.k_rot is None and a.posture is None
    a = _namespace()
    _apply_file_task(a, {"gains": {}})  # format 1: the position task, no posture
    assert a.task is None and a.k_rot is None and a.posture is None
