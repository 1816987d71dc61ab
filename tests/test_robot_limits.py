"""``robots.limits``: each robot's joint torque, torque-rate and speed limits, checked against
references that share no code with the loaders: the URDF files parsed here with
``xml.etree`` (Panda, UR5), the LWR4+ datasheet figures typed below, and small MJCF arms
written inline with their torque ranges.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from ppcr_jax import robots
from ppcr_jax.robots import panda, ur5
from ppcr_jax.robots.limits import model_torque_limits
from ppcr_jax.robots.loaders import example_robot_data

# The limits are decimal text parsed to float (or deg·π/180) on both sides; only the last
# bit of a double can differ.
REL_TOL = 1e-12

# KUKA LWR4+ (KUKA manual figures via Piaggio, ppcr_jax/data/SOURCES.md §1 "Limits"),
# typed here from the datasheet values, not read from the JSON the robot module reads.
LWR_TAU_NM = (176, 176, 100, 100, 100, 38, 38)
LWR_SPEED_DEG_S = (110, 110, 128, 128, 204, 184, 184)
# libfranka include/franka/rate_limiting.h, kMaxTorqueRate (nominal) [N·m/s].
PANDA_TAU_RATE = 1000.0
# Franka's published joint speed limits [rad/s]: joints 1-4, 5-7.
PANDA_SPEED = (2.175,) * 4 + (2.61,) * 3


def close(a, b) -> bool:
    return np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=REL_TOL, atol=0.0)


def urdf_reference(robot: robots.Robot, relpath: str):
    """(effort, velocity) per joint of the robot's model, in its joint order, read from the
    URDF file by name."""
    root = ET.parse(example_robot_data(relpath)).getroot()
    by_name = {j.get("name"): j.find("limit") for j in root.findall("joint")}
    model = robot.load()
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    effort = [float(by_name[n].get("effort")) for n in names]
    velocity = [float(by_name[n].get("velocity")) for n in names]
    return effort, velocity


@pytest.mark.parametrize("mod", [panda, ur5], ids=["panda", "ur5"])
def test_urdf_robots_match_their_urdf(mod):
    robot = robots.get(mod.NAME)
    effort, velocity = urdf_reference(robot, mod.URDF)
    lim = robots.limits(robot)
    assert lim.tau_max.shape == lim.speed_limit.shape == (robot.load().nv,)
    assert close(lim.tau_max, effort)
    assert close(lim.speed_limit, velocity)
    assert "URDF" in lim.source


def test_panda_rate_and_speed_limits():
    lim = robots.limits(robots.get("panda"))
    assert close(lim.tau_rate, [PANDA_TAU_RATE] * 7)
    assert "libfranka" in lim.source and "kMaxTorqueRate" in lim.source
    assert close(lim.speed_limit, PANDA_SPEED)


def test_ur5_has_no_rate_limit():
    lim = robots.limits(robots.get("ur5"))
    assert lim.tau_rate is None
    assert "tau_rate: unknown" in lim.source


def test_lwr4plus_datasheet():
    lim = robots.limits(robots.get("lwr4plus"))
    assert close(lim.tau_max, LWR_TAU_NM)
    assert close(lim.speed_limit, [math.radians(v) for v in LWR_SPEED_DEG_S])
    assert lim.tau_rate is None
    assert "lwr4plus.json" in lim.source


def test_arm3_has_none():
    lim = robots.limits(robots.get("arm3"))
    assert lim.tau_max is None and lim.tau_rate is None and lim.speed_limit is None
    assert "unknown" in lim.source


# ------------------------------------------------------------------------ MJCF arms

# A 2-DOF arm; {j1}/{j2} are attributes of the joints, {m1}/{m2} of their motors.
MJCF = """<mujoco model="{name}">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="upper">
      <joint name="a" type="hinge" axis="0 1 0" {j1}/>
      <inertial pos="0.15 0 0" mass="1.0" diaginertia="1e-3 6e-3 6e-3"/>
      <body name="fore" pos="0.3 0 0">
        <joint name="b" type="hinge" axis="0 1 0" {j2}/>
        <inertial pos="0.12 0 0" mass="0.5" diaginertia="2e-4 3e-3 3e-3"/>
        <site name="tool" pos="0.25 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="a" gear="1" {m1}/>
    <motor joint="b" gear="1" {m2}/>
  </actuator>
</mujoco>
"""


def mjcf_robot(tmp_path, name, j1="", j2="", m1="", m2="", **kw) -> robots.Robot:
    path = tmp_path / f"{name}.xml"
    path.write_text(MJCF.format(name=name, j1=j1, j2=j2, m1=m1, m2=m2))
    # The zero pose is stretched along x: the tip moves along z there.
    return robots.from_mjcf(path, "tool", axis="z", **kw)


def test_mjcf_actuatorfrcrange(tmp_path):
    # Asymmetric range: the bound is max(|lo|, |hi|); joint b has none (inf).
    robot = mjcf_robot(tmp_path, "frc", j1='actuatorfrcrange="-30 20"')
    lim = robots.limits(robot)
    assert close(lim.tau_max, [30.0, np.inf])
    assert lim.tau_rate is None and lim.speed_limit is None
    assert "jnt_actfrcrange" in lim.source
    # Switched off in the model: the closed loop's torques are not clipped.
    assert not np.any(robot.load().jnt_actfrclimited)


def test_mjcf_forcerange_and_ctrlrange(tmp_path):
    robot = mjcf_robot(
        tmp_path,
        "act",
        m1='forcerange="-5 7"',
        m2='ctrllimited="true" ctrlrange="-3 2"',
    )
    lim = robots.limits(robot)
    assert close(lim.tau_max, [7.0, 3.0])
    model = robot.load()
    assert not np.any(model.actuator_forcelimited) and not np.any(model.actuator_ctrllimited)
    assert any("switched off" in n for n in robot.notes)


def test_tightest_model_range_and_gear():
    # Raw model (no contract: gear 2): ctrlrange × gear, and the tightest of several.
    xml = MJCF.format(
        name="raw",
        j1='actuatorfrcrange="-50 50"',
        j2='actuatorfrcrange="-50 50"',
        m1='forcerange="-40 40"',
        m2='ctrlrange="-4 4"',
    ).replace('joint="b" gear="1"', 'joint="b" gear="2"')
    tau, fields = model_torque_limits(mujoco.MjModel.from_xml_string(xml))
    assert close(tau, [40.0, 8.0])
    assert "actuator_ctrlrange" in fields


def test_explicit_limits_take_precedence(tmp_path):
    robot = mjcf_robot(
        tmp_path,
        "explicit",
        j1='actuatorfrcrange="-30 30"',
        limits={"tau_max": (9.0, 8.0), "speed_limit": (1.0, 2.0), "source": "a datasheet"},
    )
    lim = robots.limits(robot)
    assert close(lim.tau_max, [9.0, 8.0]) and close(lim.speed_limit, [1.0, 2.0])
    assert "tau_max, speed_limit: a datasheet" in lim.source
    # Without the explicit tau_max, the model's range comes back.
    robot = dataclasses.replace(robot, limits={"speed_limit": (1.0, 2.0), "source": "x"})
    assert close(robots.limits(robot).tau_max, [30.0, np.inf])


@pytest.mark.parametrize(
    "bad",
    [
        {"tau_max": (1.0,), "source": "x"},  # wrong length
        {"tau_max": (1.0, 0.0), "source": "x"},  # not > 0
        {"tau_max": (1.0, 2.0)},  # no source
        {"torque": (1.0, 2.0), "source": "x"},  # unknown key
    ],
)
def test_bad_limits_refused(tmp_path, bad):
    robot = mjcf_robot(tmp_path, "bad")
    with pytest.raises(ValueError, match="limits"):
        dataclasses.replace(robot, limits=bad)
