"""Checks of the KUKA LWR4+ MJCF asset (ppcr_jax/robots/assets/lwr4plus.xml).

* kinematics against an independent numpy implementation of the standard DH table;
* inertials against ppcr_jax/data/lwr4plus.json (AUTh values; sources in
  ppcr_jax/data/SOURCES.md);
* dynamics (mass matrix, gravity) of MuJoCo C against Pinocchio's MJCF loader;
* the paper's section 4.2 configurations, and a position IK that makes the stationary
  push test's (q, p_d) pair consistent.
"""

from __future__ import annotations

import importlib.resources
import json

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from lwr4plus_dh import dh_fk

from ppcr_jax import robots
from ppcr_jax.robots.ik import ik_position, site_position
from ppcr_jax.scenarios import moving_contact

# The package's copy of the LWR4+ data (installed with it, so these tests always run).
JSON_RESOURCE = importlib.resources.files("ppcr_jax") / "data" / "lwr4plus.json"

JOINT_NAMES = tuple(f"j{i}" for i in range(1, 8))
LIMITS_RAD = np.array([2.96706, 2.0944] * 3 + [2.96706])  # +-170 / +-120 deg, AUTh digits

# FK: both sides are 7 products of exact rotations/translations in float64 (~1e-15 m).
FK_TOL_M = 1e-12
# Same, for the entries of the rotation matrices (dimensionless).
FK_TOL_ROT = 1e-12
# Masses are copied from the JSON digit by digit; only float summation error remains.
MASS_TOL_KG = 1e-12
# The JSON's DERIVED moving-mass total is printed to 5 decimals (13.71026 kg).
JSON_TOTAL_TOL_KG = 1e-5
# COM positions are copied digit by digit; MuJoCo keeps them as written (float64 parse).
COM_TOL_M = 1e-15
# Principal moments: MuJoCo re-diagonalises the fullinertia (eigen-solver round-off).
PRINCIPAL_RTOL = 1e-9
# The XML's fullinertia entries are the JSON's DERIVED values rounded to 12 significant digits.
INERTIA_TOL = 1e-13
# Pinocchio vs MuJoCo C: same rigid-body model, different algorithms (CRBA/RNEA vs
# MuJoCo's composite-rigid-body + inertia diagonalisation), agree to ~1e-15 in practice.
DYN_TOL = 1e-9
# The brief's "paper q gives p ~= [-0.431, 0.001, 0.160]" is quoted to 1 mm; allow 5 mm.
PAPER_FK_TOL_M = 5e-3
# IK must put the flange on p_d to better than this [m].
IK_POS_TOL_M = 1e-9
# First-order optimality of min ||q - q_paper|| on the constraint manifold [rad].
IK_NULL_TOL = 1e-8
# Joint 7 does not move the flange origin (zero Jacobian column), so it enters only
# through ||q - q_paper||: it ends at q_paper's value to the IK's null_tol (1e-9 rad).
IK_J7_TOL = 1e-9
# Two converged IK solutions' distances to q_paper are compared up to this slack [rad]
# (each is a stationary point to IK_NULL_TOL; 1e-9 is far below the 0.1 rad scale of a
# different local minimum).
IK_DIST_SLACK = 1e-9
# IK from q_true + 0.2 rad with q_rest = q_true stops at pos_tol 1e-11 m / null_tol
# 1e-9 rad; through the Jacobian's conditioning at q_true that leaves < 1e-7 rad [rad].
IK_RECOVER_TOL = 1e-7
# Bodies of the MJCF besides the world: the fixed base and the 7 links.
N_BODIES = 8

# Paper, section 4.2 (deg / m).
Q_PUSH_DEG = np.array([-7.03, 44.45, 7.789, -113.26, -8.54, 21.27, -8.99])
P_PUSH_PAPER = np.array([-0.431, 0.6, 0.5])  # stated p_d of the stationary push test
P_PUSH_FK_EXPECTED = np.array([-0.431, 0.001, 0.160])  # what standard kinematics gives
Q0_MOVING_DEG = np.array([0.0, 30.0, 9.0, -60.0, -14.0, 22.0, -9.0])
P0_MOVING_PAPER = np.array([-0.668, -0.058, 0.626])  # stated p(0) of the moving contact
# The stated p(0) is ~10.2 mm from our flange, almost all of it (10.16 mm) along the
# flange z axis, i.e. like a ~1 cm tool/sensor offset beyond the flange; allow 12 mm.
P0_PAPER_TOL_M = 12e-3

N_FK_SAMPLES = 50
N_DYN_SAMPLES = 20


# ----------------------------------------------------------------------------- helpers


def random_q(model: mujoco.MjModel, n: int, seed: int) -> np.ndarray:
    """``n`` configurations drawn uniformly inside the joint ranges, shape (n, nq)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1], size=(n, model.nq))


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return robots.get("lwr4plus").load()


@pytest.fixture(scope="module")
def lwr_json() -> dict:
    return json.loads(JSON_RESOURCE.read_text(encoding="utf-8"))


def moving_bodies(data: dict) -> list[dict]:
    return [b for b in data["auth_mujoco_model"]["bodies"] if b["joint"] is not None]


# ----------------------------------------------------------------------------- structure


def test_structure(model):
    assert (model.nq, model.nv, model.nu) == (7, 7, 7)
    names = tuple(model.joint(i).name for i in range(model.njnt))
    assert names == JOINT_NAMES
    assert np.all(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    np.testing.assert_array_equal(model.jnt_range, np.stack([-LIMITS_RAD, LIMITS_RAD], 1))
    assert np.all(model.jnt_limited == 1)
    assert np.all(model.dof_damping == 0) and np.all(model.dof_armature == 0)
    assert np.all(model.dof_frictionloss == 0)
    # Torque motors, gear 1, unlimited, joint i -> actuator i.
    np.testing.assert_array_equal(model.actuator_trnid[:, 0], np.arange(7))
    np.testing.assert_array_equal(model.actuator_gear[:, 0], np.ones(7))
    assert np.all(model.actuator_ctrllimited == 0)
    assert model.opt.timestep == 0.001
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    np.testing.assert_array_equal(model.opt.gravity, [0.0, 0.0, -9.81])
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)
    assert robots.get("lwr4plus").site == "flange"
    assert robots.get("lwr4plus").mjcf.name == "lwr4plus.xml"


def test_limits_are_not_enforced(model):
    """Constraints are disabled: a configuration beyond the limits creates no rows."""
    data = mujoco.MjData(model)
    data.qpos[:] = 1.5 * LIMITS_RAD
    mujoco.mj_forward(model, data)
    assert data.nefc == 0
    assert data.ncon == 0


# ----------------------------------------------------------------------------- kinematics


def test_flange_at_zero(model):
    """At q = 0 the arm is straight up: flange at 0.3105 + 0.4 + 0.39 + 0.078 = 1.1785 m."""
    p = site_position(model, "flange", np.zeros(7))
    np.testing.assert_allclose(p, [0.0, 0.0, 1.1785], rtol=0, atol=FK_TOL_M)


def test_fk_matches_standard_dh(model):
    """Site ``flange`` == DH frame 7, position AND orientation, with q_DH = q_MJCF.

    The constant rotation between the DH flange frame and the MJCF site frame is the
    identity (checked here entry by entry), so no extra transform is needed.
    """
    data = mujoco.MjData(model)
    sid = model.site("flange").id
    for q in random_q(model, N_FK_SAMPLES, seed=0):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        T = dh_fk(q)
        np.testing.assert_allclose(data.site_xpos[sid], T[:3, 3], rtol=0, atol=FK_TOL_M)
        R = data.site_xmat[sid].reshape(3, 3)
        np.testing.assert_allclose(R, T[:3, :3], rtol=0, atol=FK_TOL_ROT)


# ----------------------------------------------------------------------------- inertials


def test_bodies_match_json(model, lwr_json):
    """The JSON and the MJCF have the same bodies, in the same order (the loops below
    compare body by body, so an empty or shorter list would make them vacuous)."""
    names = [b["name"] for b in lwr_json["auth_mujoco_model"]["bodies"]]
    assert len(names) == N_BODIES
    assert names == [model.body(i).name for i in range(1, model.nbody)]
    assert len(moving_bodies(lwr_json)) == model.njnt


def test_moving_mass_matches_json(model, lwr_json):
    masses = [b["inertial"]["mass"] for b in moving_bodies(lwr_json)]
    assert len(masses) == 7
    moving = model.body_mass[model.body("lwr_arm_1_link").id :].sum()
    assert abs(moving - sum(masses)) <= MASS_TOL_KG
    total = lwr_json["auth_mujoco_model"]["derived_totals"]["moving_mass_links1to7_kg"]
    assert abs(moving - total) <= JSON_TOTAL_TOL_KG


def test_inertials_match_json(model, lwr_json):
    """Mass, COM and the full tensor (body axes) of every link equal the AUTh values."""
    for b in lwr_json["auth_mujoco_model"]["bodies"]:
        i = model.body(b["name"]).id
        ine = b["inertial"]
        assert model.body_mass[i] == ine["mass"]
        np.testing.assert_allclose(model.body_ipos[i], ine["pos"], rtol=0, atol=COM_TOL_M)
        # MuJoCo stores principal moments + the principal-frame quaternion.
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, model.body_iquat[i])
        R = R.reshape(3, 3)
        full = R @ np.diag(model.body_inertia[i]) @ R.T
        f = ine["fullinertia_in_body_frame_DERIVED"]
        expected = np.array(
            [
                [f["ixx"], f["ixy"], f["ixz"]],
                [f["ixy"], f["iyy"], f["iyz"]],
                [f["ixz"], f["iyz"], f["izz"]],
            ]
        )
        np.testing.assert_allclose(full, expected, rtol=0, atol=INERTIA_TOL, err_msg=b["name"])
        np.testing.assert_allclose(
            np.sort(model.body_inertia[i]), np.sort(ine["diaginertia"]), rtol=PRINCIPAL_RTOL
        )


def test_joint_axes_and_offsets_match_json(model, lwr_json):
    """AUTh axes; AUTh offsets except link 1 -> 2 (0.2 -> 0.2005, base-to-A2 0.3105 m)."""
    bodies = lwr_json["auth_mujoco_model"]["bodies"]
    for b in bodies:
        i = model.body(b["name"]).id
        pos = np.array(b["pos"], dtype=float)
        if b["name"] == "lwr_arm_2_link":
            assert pos[2] == 0.2
            pos[2] = 0.2005
        np.testing.assert_array_equal(model.body_pos[i], pos)
        np.testing.assert_array_equal(model.body_quat[i], [1.0, 0.0, 0.0, 0.0])
    for k, b in enumerate(moving_bodies(lwr_json)):
        np.testing.assert_array_equal(model.jnt_axis[k], b["joint"]["axis"])
        np.testing.assert_allclose(model.jnt_range[k], b["joint"]["range"], rtol=0, atol=0)


# ----------------------------------------------------------------------------- Pinocchio


def test_pinocchio_matches_mujoco(model):
    pmodel = pin.buildModelFromMJCF(str(robots.get("lwr4plus").mjcf))
    # No floating root joint, same joints in the same order, 1 dof each.
    assert (pmodel.nq, pmodel.nv) == (7, 7)
    assert tuple(pmodel.names)[1:] == JOINT_NAMES
    assert [pmodel.joints[k].idx_v for k in range(1, 8)] == list(range(7))
    np.testing.assert_allclose(pmodel.lowerPositionLimit, -LIMITS_RAD, rtol=0, atol=0)
    # Pinocchio does not read <option gravity>; use MuJoCo's (checked in test_structure).
    pmodel.gravity.linear = np.array(model.opt.gravity)
    pdata = pmodel.createData()
    fid = pmodel.getFrameId("flange")
    data = mujoco.MjData(model)
    M_mj = np.zeros((7, 7))
    for q in random_q(model, N_DYN_SAMPLES, seed=1):
        data.qpos[:] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, M_mj)  # signature (m, d, dst) in 3.17
        M_pin = np.array(pin.crba(pmodel, pdata, q))
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T  # older Pinocchio fills the upper part
        np.testing.assert_allclose(M_pin, M_mj, rtol=0, atol=DYN_TOL)
        g_pin = pin.computeGeneralizedGravity(pmodel, pdata, q)
        np.testing.assert_allclose(g_pin, data.qfrc_bias, rtol=0, atol=DYN_TOL)
        pin.framesForwardKinematics(pmodel, pdata, q)
        oMf = pdata.oMf[fid]
        np.testing.assert_allclose(oMf.translation, data.site_xpos[0], rtol=0, atol=FK_TOL_M)
        np.testing.assert_allclose(
            oMf.rotation, data.site_xmat[0].reshape(3, 3), rtol=0, atol=FK_TOL_ROT
        )


# ----------------------------------------------------------------------------- paper, 4.2


def test_paper_push_q_does_not_reach_stated_target(model):
    """The paper's push q puts the flange at ~[-0.431, 0.001, 0.160], not at p_d."""
    p = site_position(model, "flange", np.deg2rad(Q_PUSH_DEG))
    print(f"FK(q_push paper) = {np.array2string(p, precision=5)} m")
    np.testing.assert_allclose(p, P_PUSH_FK_EXPECTED, rtol=0, atol=PAPER_FK_TOL_M)
    # (That p is far from P_PUSH_PAPER follows from the line above: the two constants are
    # 0.69 m apart. The IK test below shows P_PUSH_PAPER is nevertheless reachable.)


def test_ik_reaches_push_target_near_paper_q(model):
    q_paper = np.deg2rad(Q_PUSH_DEG)
    res = ik_position(model, "flange", P_PUSH_PAPER, q_init=q_paper, q_rest=q_paper)
    print(
        f"IK q_push = {np.array2string(np.rad2deg(res.q), precision=3)} deg, "
        f"||q - q_paper|| = {np.linalg.norm(res.q - q_paper):.4f} rad, "
        f"{res.iterations} iterations"
    )
    assert res.converged
    p = site_position(model, "flange", res.q)
    assert np.linalg.norm(p - P_PUSH_PAPER) <= IK_POS_TOL_M
    assert np.all(np.abs(res.q) < LIMITS_RAD)
    # Stationary point of ||q - q_paper|| on {q : p(q) = p_d}: no feasible descent left.
    assert res.null_residual <= IK_NULL_TOL
    # Joint 7 does not move the flange origin, so the minimum-distance solution keeps it.
    assert abs(res.q[6] - q_paper[6]) < IK_J7_TOL
    # A local minimum: perturbing within the constraint manifold (re-solve from a
    # perturbed start) does not give a closer solution.
    rng = np.random.default_rng(2)
    n_converged = 0
    for _ in range(3):
        q_start = np.clip(q_paper + rng.normal(0.0, 0.3, 7), -LIMITS_RAD, LIMITS_RAD)
        other = ik_position(model, "flange", P_PUSH_PAPER, q_init=q_start, q_rest=q_paper)
        if other.converged:
            n_converged += 1
            dist = np.linalg.norm(other.q - q_paper)
            assert dist >= np.linalg.norm(res.q - q_paper) - IK_DIST_SLACK
    assert n_converged > 0  # otherwise the comparison above checked nothing


def test_ik_recovers_reachable_target(model):
    """IK from a perturbed start reaches the FK of a known configuration."""
    q_true = np.deg2rad(Q0_MOVING_DEG)
    p_true = site_position(model, "flange", q_true)
    res = ik_position(model, "flange", p_true, q_init=q_true + 0.2, q_rest=q_true)
    assert res.converged
    assert np.linalg.norm(site_position(model, "flange", res.q) - p_true) <= IK_POS_TOL_M
    # q_true itself is feasible and at distance 0 from q_rest: IK must return it.
    np.testing.assert_allclose(res.q, q_true, rtol=0, atol=IK_RECOVER_TOL)


def test_paper_moving_contact_q0(model):
    q0 = np.deg2rad(moving_contact.Q0_DEG)
    np.testing.assert_allclose(q0, np.deg2rad(Q0_MOVING_DEG))
    p = site_position(model, "flange", q0)
    print(
        f"FK(q0 moving contact) = {np.array2string(p, precision=5)} m, paper p(0) = "
        f"{P0_MOVING_PAPER} m, |diff| = {1e3 * np.linalg.norm(p - P0_MOVING_PAPER):.2f} mm"
    )
    # the independent reference: the standard DH chain at the same q (FK_TOL_M)
    np.testing.assert_allclose(p, dh_fk(q0)[:3, 3], rtol=0, atol=FK_TOL_M)
    assert np.linalg.norm(p - P0_MOVING_PAPER) <= P0_PAPER_TOL_M
