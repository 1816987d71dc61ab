"""A user's own arm as a robot file (``robots.from_mjcf`` / ``robots.from_urdf``, and the
CLI's ``--mjcf/--site``, ``--urdf/--ee``): the files are written here, loaded through the
public API and the ``ppcr`` command line, and compared with references that share no code
with the loaders — MuJoCo C loading the same MJCF directly, Pinocchio building the same
URDF, and numpy on ``mj_fullM``. Bad files must be refused with one line naming the fault
(each refusal through ``cli.main`` in this process, one also in a fresh ``ppcr`` process).
"""

from __future__ import annotations

import json
import math
import subprocess

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from ppcr_cli import run_main, run_ppcr

from ppcr_jax import robots

# ---------------------------------------------------------------------------- the files

# A 3-DOF arm (yaw, two pitches) with torque motors, gear 1. The inertias are rotated
# (fullinertia, quat) so a loader that dropped the inertia frames would not pass. The elbow's
# range excludes 0, so the default q0 puts it at mid-range: that pose holds the arm bent,
# where the tip can move along x (the stretched zero pose could not).
ELBOW_RANGE_RAD = (-2.6, -0.2)
SHOULDER_PITCH_RANGE_RAD = (-1.8, 1.8)
MJCF_SITE = "tool"
# The default q0 the loader documents: 0, with the elbow at the middle of its range.
MJCF_Q0 = (0.0, 0.0, 0.5 * (ELBOW_RANGE_RAD[0] + ELBOW_RANGE_RAD[1]))
MJCF_NAME = "user_arm3"  # the file's stem = the registry name
MJCF_MOTORS = """
  <actuator>
    <motor joint="shoulder_yaw" gear="1"/>
    <motor joint="shoulder_pitch" gear="1"/>
    {elbow_motor}
  </actuator>"""
MJCF_ARM = """<mujoco model="user_arm3">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base_link">
      <joint name="shoulder_yaw" type="hinge" axis="0 0 1" range="-2.5 2.5"/>
      <inertial pos="0 0 0.05" mass="1.2" fullinertia="2e-3 2.5e-3 1.5e-3 1e-4 -2e-4 5e-5"/>
      <body name="upper" pos="0 0 0.1">
        <joint name="shoulder_pitch" type="hinge" axis="0 1 0" range="{sp_lo} {sp_hi}"/>
        <inertial pos="0.15 0.01 0" quat="0.96 0.1 0.2 0.15" mass="0.9"
                  diaginertia="1.2e-3 6e-3 5e-3"/>
        <body name="fore" pos="0.3 0 0">
          <joint name="elbow" type="hinge" axis="0 1 0" range="{el_lo} {el_hi}"/>
          <inertial pos="0.12 0 0.005" mass="0.6" diaginertia="2e-4 3e-3 3e-3"/>
          <site name="tool" pos="0.25 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>{tail}
</mujoco>
"""


def mjcf_arm(elbow_motor: bool = True, extra: str = "") -> str:
    """The arm's MJCF; without the elbow's motor, or with ``extra`` elements appended."""
    motors = MJCF_MOTORS.format(
        elbow_motor='<motor joint="elbow" gear="1"/>' if elbow_motor else ""
    )
    return MJCF_ARM.format(
        sp_lo=SHOULDER_PITCH_RANGE_RAD[0],
        sp_hi=SHOULDER_PITCH_RANGE_RAD[1],
        el_lo=ELBOW_RANGE_RAD[0],
        el_hi=ELBOW_RANGE_RAD[1],
        tail=motors + extra,
    )


# A URDF arm: revolute, revolute (unaligned axis), prismatic on the chain to the tool (a fixed
# joint's link), and a finger's prismatic joint off that chain, which the loader must lock.
# Every inertial has an rpy-rotated frame and off-diagonal products of inertia.
URDF_EE = "tool"
URDF_FINGER = "finger_joint"
URDF_CHAIN = ("j1", "j2", "j3")
URDF_LIMITS = {"j1": (-2.0, 2.0), "j2": (-1.5, 1.5), "j3": (-0.1, 0.2)}
_INERTIA = 'ixx="{a}" iyy="{b}" izz="{c}" ixy="{d}" ixz="{e}" iyz="{f}"'


def _link(name: str, mass: float, xyz: str, rpy: str, scale: float) -> str:
    inertia = _INERTIA.format(
        a=4e-3 * scale, b=5e-3 * scale, c=3e-3 * scale, d=2e-4 * scale, e=-1e-4 * scale,
        f=3e-4 * scale,
    )  # fmt: skip
    return (
        f'  <link name="{name}"><inertial><origin xyz="{xyz}" rpy="{rpy}"/>'
        f'<mass value="{mass}"/><inertia {inertia}/></inertial></link>\n'
    )


def _joint(name, kind, parent, child, xyz, rpy="0 0 0", axis=None, limits=None) -> str:
    out = f'  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
    out += f'<origin xyz="{xyz}" rpy="{rpy}"/>'
    if axis:
        out += f'<axis xyz="{axis}"/>'
    if limits:
        out += f'<limit lower="{limits[0]}" upper="{limits[1]}" effort="50" velocity="2"/>'
    return out + "</joint>\n"


def urdf_arm(root_joint: str = "") -> str:
    """The URDF arm; ``root_joint`` is extra URDF text (links/joints) inserted at the top."""
    return (
        '<robot name="user_urdf_arm">\n'
        + root_joint
        + _link("base_link", 2.0, "0 0 0.03", "0.2 -0.1 0.4", 2.0)
        + _link("link1", 1.0, "0.01 0.02 0.08", "0.3 -0.2 0.5", 1.0)
        + _link("link2", 0.8, "0.12 -0.01 0.02", "-0.4 0.1 0.2", 0.8)
        + _link("link3", 0.5, "0.05 0.01 0.0", "0.1 0.6 -0.3", 0.4)
        + _link("tool", 0.2, "0.02 0 0.01", "0 0.7 0.2", 0.1)
        + _link("finger", 0.1, "0 0.01 0", "0.5 0 0.1", 0.05)
        + _joint("j1", "revolute", "base_link", "link1", "0 0 0.1", "0 0 0.3", "0 0 1",
                 URDF_LIMITS["j1"])
        + _joint("j2", "revolute", "link1", "link2", "0 0.05 0.15", "0.1 0 0", "0 0.6 0.8",
                 URDF_LIMITS["j2"])
        + _joint("j3", "prismatic", "link2", "link3", "0.3 0 0", "0 0.2 0", "1 0 0",
                 URDF_LIMITS["j3"])
        + _joint("tool_mount", "fixed", "link3", "tool", "0.1 0 0", "0 1.2 0")
        + _joint(URDF_FINGER, "prismatic", "link3", "finger", "0.05 0.02 0", "0 0 0", "0 1 0",
                 (0.0, 0.04))
        + "</robot>\n"
    )  # fmt: skip


# ---------------------------------------------------------------------------- tolerances

# Masses and inertias are the file's numbers passed through the same MuJoCo compiler
# (principal axes by the same eigen-solver): equal up to round-off.
MODEL_TOL = 1e-12
# dt·λ_max(M⁻¹K_v) = 0.5 is the derivation's design equation, solved in closed form (one
# scale): it holds to round-off of a 3×3 eigenproblem.
INNER_LOOP_TOL = 1e-9
# M(q) from MuJoCo's CRB and Pinocchio's CRBA: exact algorithms, the same inertials (MuJoCo
# re-expresses them in principal axes, Pinocchio fuses the fixed joint's link): round-off of
# O(1e-15) kg·m² in entries of O(0.1); 1e-9 still fails on any frame or mass error.
PIN_M_TOL = 1e-9
PIN_X_TOL = 1e-12  # [m] the tool frame's position, forward kinematics in both
# Design point of the derived gains (derive.DESIGN_THRESHOLD_N, restated: the test's number).
DESIGN_THRESHOLD_N = 20.0
# The derivation's own design numbers (derive's docstring): dt·λ_max(M⁻¹K_v) = 0.5,
# k·π²·dt/(4ρ∞) = 0.5, Δ(F_d) = 0.8·(π/4)·k, ρ0 = 10ρ∞, k_s = 3 1/s.
INNER_LOOP_TARGET = 0.5
DISCRETISATION_TARGET = 0.5
THEOREM1_MARGIN = 0.8
K_S = 3.0
DESIGN_REL_TOL = 1e-9  # closed-form design equations: round-off only
# Two regimes: the funnel's stiffness at least an order of magnitude above the reaction's.
MIN_REGIME_RATIO = 10.0
# The nominal-mode stiffness vs the law's quasi-static one, (k_s + kπ²/(4ρ∞))/(nᵀJK_v⁻¹Jᵀn):
# the 0.3 s push is long against the inner loop (M/K_v ≈ 2 ms at dt·λ = 0.5) but the funnel
# and J change slightly during it; measured 3.4 % below on this arm. 10 % still fails on a
# wrong K_v, k or ρ∞ (each enters linearly).
K_NOMINAL_REL_TOL = 0.10
STIFFNESS_FORCES = "5,15,30,45"  # [N]: two below, two above the design threshold
STIFFNESS_DURATION_S = 1.0  # the push is 0.5-0.8 s; 1.0 s covers it and its aftermath
DT = 1e-3  # [s] the CLI's default control period
# Timeouts: a stiffness run compiles MJX (~15 s cold on 2 cores); a refusal is an import and
# a file check (~3 s). Generous for a loaded machine, short enough to catch a hang.
STIFFNESS_TIMEOUT_S = 300
REFUSAL_TIMEOUT_S = 120
N_RANDOM_Q = 5
SEED = 20240611


def ppcr(*argv: str, cwd, timeout: float) -> subprocess.CompletedProcess:
    return run_ppcr(*argv, cwd=cwd, timeout=timeout)


def full_m(model: mujoco.MjModel, q) -> np.ndarray:
    d = mujoco.MjData(model)
    d.qpos[:] = np.asarray(q, dtype=float)
    mujoco.mj_forward(model, d)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, M)
    return M


# ---------------------------------------------------------------------------- 1. MJCF


@pytest.fixture(scope="module")
def mjcf_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("mjcf") / f"{MJCF_NAME}.xml"
    path.write_text(mjcf_arm())
    return path


@pytest.fixture(scope="module")
def mjcf_robot(mjcf_file):
    """The arm loaded with ``robots.from_mjcf`` and registered like a built-in one."""
    robot = robots.from_mjcf(mjcf_file, MJCF_SITE)
    robots.register(robot, replace=True)
    yield robot
    robots.unregister(robot.name)


@pytest.fixture(scope="module")
def stiffness_json(mjcf_file):
    res = ppcr(
        "stiffness", "--mjcf", str(mjcf_file), "--site", MJCF_SITE, "--forces",
        STIFFNESS_FORCES, "--duration", str(STIFFNESS_DURATION_S), "--json",
        cwd=mjcf_file.parent, timeout=STIFFNESS_TIMEOUT_S,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    return json.loads(res.stdout)


def test_mjcf_registers_like_a_builtin(mjcf_robot):
    assert mjcf_robot.name == MJCF_NAME
    assert MJCF_NAME in robots.names()
    assert robots.get(MJCF_NAME) is mjcf_robot
    model = robots.get(MJCF_NAME).load()  # contract-checked through the registry
    assert model.nu == model.njnt == 3
    assert model.opt.timestep == DT
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER


# The delayed loop s_{i+1} = s_i − r·s_{i−2} is stable for r below the largest root-free r,
# 2·sin(π/10) = 0.618 (``theorem1``); its limits keep a factor 2 below that and the derived
# targets are half of the limits (as without a delay: 0.5 of the limit 1, of the boundary 2),
# so a quarter of the boundary. Found here by numpy.roots on a grid of this step.
DELAY_ROOT_STEP = 1e-4


def test_mjcf_derived_gains_for_a_two_period_delay(mjcf_file):
    """``from_mjcf(..., max_delay=2)``: both sampled-loop ratios at a quarter of the 2-period
    stability boundary (found by ``numpy.roots``, not from ``theorem1``), the inner ratio by
    a general eigen-solver on MuJoCo C's M(q0); without a delay the defaults are those of
    ``from_mjcf`` alone."""
    base = robots.from_mjcf(mjcf_file, MJCF_SITE)
    assert robots.from_mjcf(mjcf_file, MJCF_SITE, max_delay=0).gains == base.gains
    rb = robots.from_mjcf(mjcf_file, MJCF_SITE, max_delay=2)
    rs = np.arange(DELAY_ROOT_STEP, 1.0, DELAY_ROOT_STEP)
    stable = [np.max(np.abs(np.roots([1.0, -1.0, 0.0, r]))) < 1.0 for r in rs]
    target = 0.25 * float(rs[np.flatnonzero(stable)[-1]])
    M = full_m(rb.load(), rb.q0)
    kv = np.asarray(rb.kv_vector(rb.kv), float)
    r_inner = DT * float(np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(kv))).real))
    g = rb.gains
    r_disc = g["k"] * np.pi**2 * DT / (4.0 * g["rho_inf"])
    for r in (r_inner, r_disc):
        assert r == pytest.approx(target, abs=DELAY_ROOT_STEP), (r, target)
    # The same K_v pattern, scaled down; ρ∞ up by the same factor as K_v is down.
    np.testing.assert_allclose(rb.kv_pattern, base.kv_pattern, rtol=DESIGN_REL_TOL)
    assert rb.kv < base.kv and g["rho_inf"] > base.gains["rho_inf"]
    with pytest.raises(ValueError, match="max_delay must be an int >= 0"):
        robots.from_mjcf(mjcf_file, MJCF_SITE, max_delay=-1)


def test_mjcf_stiffness_cli_two_regimes(stiffness_json, mjcf_robot, mjcf_file):
    out = stiffness_json
    assert out["robot"] == MJCF_NAME
    th, kn, kr = out["threshold_N"], out["K_nominal_N_per_m"], out["K_reaction_N_per_m"]
    report = f"threshold {th} N, K_nominal {kn} N/m, K_reaction {kr} N/m"
    for v in (th, kn, kr, *out["threshold_bracket_N"]):
        assert v is not None and math.isfinite(v), report
    assert kn > 0 and kr > 0, report
    assert kn / kr >= MIN_REGIME_RATIO, report
    # Nominal below, reaction above the threshold, on the grid itself.
    modes = {r["F_N"]: r["mode"] for r in out["rows"]}
    assert modes[5.0] == modes[15.0] == "nominal", modes
    assert modes[30.0] == modes[45.0] == "reaction", modes
    assert not any(r["diverged"] for r in out["rows"])
    lo, hi = out["threshold_bracket_N"]
    assert 15.0 <= lo <= hi <= 30.0, report
    # The derivation is conservative (derive: "the measured threshold lies above F_d").
    assert th >= DESIGN_THRESHOLD_N, report
    # The CLI derived the same defaults as the API from the same file.
    np.testing.assert_allclose(out["kv"], mjcf_robot.kv_vector(), rtol=MODEL_TOL)
    for f, v in mjcf_robot.gains.items():
        assert out["gains"][f] == pytest.approx(v, rel=MODEL_TOL), f
    # The measured nominal stiffness is the law's quasi-static one on x, from the raw model.
    _, jx = raw_m_and_jx(mjcf_file, MJCF_Q0)
    g, kv = out["gains"], np.asarray(out["kv"])
    k_static = (g["k_s"] + g["k"] * np.pi**2 / (4 * g["rho_inf"])) / (jx @ (jx / kv))
    assert kn == pytest.approx(k_static, rel=K_NOMINAL_REL_TOL), report


def raw_m_and_jx(path, q) -> tuple[np.ndarray, np.ndarray]:
    """M(q) and the tool site's x-row of J(q) by MuJoCo C on the file as it is (no loader)."""
    ref = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(ref)
    d.qpos[:] = q
    mujoco.mj_forward(ref, d)
    J = np.zeros((3, ref.nv))
    sid = mujoco.mj_name2id(ref, mujoco.mjtObj.mjOBJ_SITE, MJCF_SITE)
    mujoco.mj_jacSite(ref, d, J, None, sid)
    return full_m(ref, q), J[0]


def test_mjcf_matches_mujoco_c(mjcf_file, mjcf_robot):
    ref = mujoco.MjModel.from_xml_path(str(mjcf_file))  # MuJoCo C, the file as it is
    got = mjcf_robot.load()
    assert got.nq == ref.nq == 3
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_pos"):
        np.testing.assert_allclose(
            getattr(got, field), getattr(ref, field), rtol=0, atol=MODEL_TOL, err_msg=field
        )
    np.testing.assert_array_equal(mjcf_robot.q0, MJCF_Q0)
    # K_v: dt·λ_max(M⁻¹K_v) = 0.5 at q0, M from MuJoCo C on the raw model, numpy eig.
    M, jx = raw_m_and_jx(mjcf_file, MJCF_Q0)
    kv = mjcf_robot.kv_vector()
    lam = np.linalg.eigvals(np.linalg.solve(M, np.diag(kv))).real.max()
    assert DT * lam == pytest.approx(INNER_LOOP_TARGET, rel=INNER_LOOP_TOL)
    np.testing.assert_allclose(kv / kv.max(), np.diag(M) / np.diag(M).max(), rtol=MODEL_TOL)
    # k and ρ∞ from the design equations, with the site Jacobian of the raw model.
    mobility = jx @ (jx / kv)  # nᵀJK_v⁻¹Jᵀn, n = x [m/(N·s)]
    g = mjcf_robot.gains
    assert DESIGN_THRESHOLD_N * mobility == pytest.approx(
        THEOREM1_MARGIN * (np.pi / 4) * g["k"], rel=DESIGN_REL_TOL
    )
    assert g["k"] * np.pi**2 * DT / (4 * g["rho_inf"]) == pytest.approx(
        DISCRETISATION_TARGET, rel=DESIGN_REL_TOL
    )
    assert g["k_s"] == K_S


# ---------------------------------------------------------------------------- 1. URDF


def test_urdf_inertia_matches_pinocchio(tmp_path):
    text = urdf_arm()
    path = tmp_path / "user_urdf_arm.urdf"
    path.write_text(text)
    robot = robots.from_urdf(path, URDF_EE)
    model = robot.load()
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    assert tuple(names) == URDF_CHAIN  # the finger is locked, the fixed joint has no DOF
    assert any(URDF_FINGER in n and "locked" in n for n in robot.notes), robot.notes
    # The tool link (behind the fixed joint) keeps its own body and mass.
    tool = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, URDF_EE)
    assert tool >= 0 and model.body_mass[tool] == pytest.approx(0.2, abs=MODEL_TOL)

    full = pin.buildModelFromXML(text)
    ref = pin.buildReducedModel(full, [full.getJointId(URDF_FINGER)], pin.neutral(full))
    assert tuple(ref.names[1:]) == URDF_CHAIN and ref.nq == model.nq
    data = ref.createData()
    fid = ref.getFrameId(URDF_EE)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, robot.site)
    rng = np.random.default_rng(SEED)
    lo, hi = np.array([URDF_LIMITS[j] for j in URDF_CHAIN]).T
    for q in rng.uniform(lo, hi, size=(N_RANDOM_Q, len(URDF_CHAIN))):
        Mp = pin.crba(ref, data, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T  # crba fills the upper triangle
        np.testing.assert_allclose(robot.inertia(q), Mp, rtol=0, atol=PIN_M_TOL)
        pin.framesForwardKinematics(ref, data, q)
        d = mujoco.MjData(model)
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        np.testing.assert_allclose(
            d.site_xpos[site], data.oMf[fid].translation, rtol=0, atol=PIN_X_TOL
        )


# ---------------------------------------------------------------------------- 2. refusals

FREE_MJCF = """<mujoco><worldbody><body name="a"><freejoint name="drifter"/>
  <inertial pos="0.1 0 0" mass="1" diaginertia="1e-3 1e-3 1e-3"/>
  <body name="b" pos="0.2 0 0"><joint name="j2" axis="0 1 0"/>
    <inertial pos="0.1 0 0" mass="1" diaginertia="1e-3 1e-3 1e-3"/><site name="tip"/></body>
</body></worldbody><actuator><motor joint="j2"/></actuator></mujoco>
"""
TENDON = """
  <tendon><fixed name="coupler">
    <joint joint="shoulder_pitch" coef="1"/><joint joint="elbow" coef="-1"/>
  </fixed></tendon>"""
FLOAT_ROOT = (
    '  <link name="world"/>\n'
    '  <joint name="hover" type="floating"><parent link="world"/><child link="base_link"/>'
    "</joint>\n"
)
# A floating joint between two links of the chain: base_link → float → link1.
FLOAT_MID = urdf_arm().replace(
    '<joint name="j1" type="revolute"><parent link="base_link"/>',
    '<joint name="drift" type="floating"><parent link="base_link"/><child link="mid"/></joint>'
    '<link name="mid"><inertial><mass value="0.3"/>'
    '<inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    '<joint name="j1" type="revolute"><parent link="mid"/>',
)

# id: (file name, file text or None (no file), argv after `stiffness`, words the one line must
# contain, xfail reason or None). FILE in argv is the file's path.
REFUSALS = {
    "urdf-missing": (
        "gone.urdf", None, ["--urdf", "FILE", "--ee", URDF_EE], ["URDF", "not found", "gone.urdf"],
        None,
    ),
    "mjcf-missing": (
        "gone.xml", None, ["--mjcf", "FILE", "--site", "tool"], ["MJCF", "not found", "gone.xml"],
        None,
    ),
    "urdf-unknown-ee": (
        "arm.urdf", urdf_arm(), ["--urdf", "FILE", "--ee", "gripper_tip"],
        ["no link", "'gripper_tip'"], None,
    ),
    "mjcf-freejoint": (
        "free.xml", FREE_MJCF, ["--mjcf", "FILE", "--site", "tip"], ["'drifter'", "free joint"],
        None,
    ),
    "urdf-floating-root": (
        "float_root.urdf", urdf_arm(FLOAT_ROOT), ["--urdf", "FILE", "--ee", URDF_EE],
        ["'hover'", "floating joint"], None,
    ),
    "urdf-floating-mid-chain": (
        "float_mid.urdf", FLOAT_MID, ["--urdf", "FILE", "--ee", URDF_EE],
        ["'drift'", "floating joint"], None,
    ),
    "mjcf-tendon": (
        "tendon.xml", mjcf_arm(extra=TENDON), ["--mjcf", "FILE", "--site", "tool"],
        ["tendon 'coupler'", "not allowed"], None,
    ),
    "mjcf-joint-without-motor": (
        "nomotor.xml", mjcf_arm(elbow_motor=False), ["--mjcf", "FILE", "--site", "tool"],
        ["'elbow'", "no motor"], None,
    ),
    "mjcf-unknown-site": (
        "arm.xml", mjcf_arm(), ["--mjcf", "FILE", "--site", "flange"],
        ["no site", "'flange'"], None,
    ),
    "mjcf-malformed": (
        "broken.xml", mjcf_arm().replace("</body>\n    </body>", "</body>", 1),
        ["--mjcf", "FILE", "--site", "tool"], ["broken.xml", "XML"], None,
    ),
    "urdf-malformed": (
        "broken.urdf", urdf_arm().replace("</robot>", ""), ["--urdf", "FILE", "--ee", URDF_EE],
        ["broken.urdf", "parse"], None,
    ),
    "ee-without-urdf": (
        "unused", None, ["--ee", URDF_EE], ["--ee", "--urdf"], None,
    ),
    "q0-outside-range": (
        "arm.xml", mjcf_arm(), ["--mjcf", "FILE", "--site", "tool", "--q0", "0,120,-80"],
        ["'shoulder_pitch'", "outside its range", "120"], None,
    ),
    "lock-unknown-joint": (
        "arm.xml", mjcf_arm(), ["--mjcf", "FILE", "--site", "tool", "--lock", "wrist"],
        ["lock", "wrist"], None,
    ),
}  # fmt: skip


# The refusal that also runs as a user's shell runs it (a fresh ``ppcr`` interpreter, its real
# stdout/stderr: MuJoCo's XML parser is C code); every refusal runs through ``cli.main``.
IN_A_SHELL = "mjcf-malformed"


def refusal_argv(case, folder) -> list[str]:
    """``stiffness ... --json`` of ``case``, its file (if any) written into ``folder``."""
    fname, text, argv, _, _ = REFUSALS[case]
    if text is not None:
        (folder / fname).write_text(text)
    return ["stiffness", *(str(folder / fname) if a == "FILE" else a for a in argv), "--json"]


def assert_one_line(case, res):
    """Exit status 2, nothing on stdout, one ``ppcr: error:`` line with the case's words."""
    assert "Traceback" not in res.stderr, res.stderr
    assert res.returncode == 2, res.stderr
    assert res.stdout == ""
    lines = res.stderr.splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("ppcr: error:"), lines[0]
    for w in REFUSALS[case][3]:
        assert w in lines[0], (w, lines[0])


@pytest.mark.parametrize(
    "case",
    [
        pytest.param(c, marks=pytest.mark.xfail(strict=True, reason=v[4])) if v[4] else c
        for c, v in REFUSALS.items()
    ],
)
def test_bad_robot_file_is_one_line(case, tmp_path, capsys):
    assert_one_line(case, run_main(*refusal_argv(case, tmp_path), capsys=capsys, cwd=tmp_path))


def test_bad_robot_file_in_a_shell_is_one_line(tmp_path):
    res = ppcr(*refusal_argv(IN_A_SHELL, tmp_path), cwd=tmp_path, timeout=REFUSAL_TIMEOUT_S)
    assert_one_line(IN_A_SHELL, res)
