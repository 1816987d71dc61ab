"""KUKA LWR4+ (7-DOF), the paper's section 4.2 robot: AUTh inertials, standard DH kinematics
(``assets/lwr4plus.xml``; sources in ``ppcr_jax/data/SOURCES.md``).

The paper's gains: ρ0 = 0.01 m, ρ∞ = 0.005 m, l = 20 1/s, k_s = 3 1/s, k = 0.4 m/s,
K_v = diag(25, 50, 25, 25, 2.5, 0.25, 0.025) (the pattern, scale 1). The default task is the
stationary push test: hold p_d = [−0.431, 0.6, 0.5] m from ``Q_PUSH`` (e(0) = 0), pushed
along +y from 0.5 s for 0.3 s with 30 1/s edges; mode from any axis (a y-push leaves the
funnel through x first); the experimental gravity-only feed-forward u = −K_v s_q + G.
"""

from __future__ import annotations

import importlib.resources
import json
import pathlib

import numpy as np

from .base import Robot, StiffnessTest

# The paper's stated push configuration [deg]; it does not reach P_PUSH with the standard
# DH kinematics (``tests/test_lwr4plus_model.py``).
Q_PUSH_PAPER_DEG = (-7.03, 44.45, 7.789, -113.26, -8.54, 21.27, -8.99)
P_PUSH = (-0.431, 0.6, 0.5)  # the push test's p_d [m]
# ik_position(model, "flange", P_PUSH, q_init=q_paper, q_rest=q_paper).q [rad], i.e.
# [-47.267, 45.287, -13.056, -55.449, -9.474, 9.504, -8.99] deg: the IK configuration at
# P_PUSH closest to the paper's q. Stored so that nothing re-solves it; the tests check it
# still puts the flange at P_PUSH to 1e-9 m.
Q_PUSH = (
    -0.8249655007733552,
    0.7904062172518136,
    -0.2278720545633772,
    -0.9677630366353934,
    -0.16534460314373392,
    0.16587831378621493,
    -0.15690509975429023,
)


def _limits() -> dict:
    """Torque [N·m] and speed [rad/s] limits: the KUKA-manual figures (via Piaggio) that
    ``ppcr_jax/data/lwr4plus.json`` recommends (``meta.recommended_choice``; SOURCES.md §1
    "Limits"), 176/176/100/100/100/38/38 N·m and 110/110/128/128/204/184/184 deg/s. No
    torque-rate figure is known."""
    data = json.loads(
        (importlib.resources.files("ppcr_jax") / "data" / "lwr4plus.json").read_text()
    )["joint_limits"]
    tau = data["torque_Nm"]["kuka_manual_per_Piaggio"]
    vel = np.deg2rad(data["velocity_deg_s"]["kuka_manual_per_Piaggio"])
    return {
        "tau_max": tuple(float(x) for x in tau),
        "tau_rate": None,
        "speed_limit": tuple(float(x) for x in vel),
        "source": "tau_max, speed_limit: ppcr_jax/data/lwr4plus.json joint_limits "
        "(KUKA manual via Piaggio @00915b5; SOURCES.md §1 Limits)",
    }


ROBOT = Robot(
    name="lwr4plus",
    description="KUKA LWR4+ 7-DOF (section 4.2), AUTh inertials, standard DH kinematics",
    mjcf=pathlib.Path(__file__).resolve().parent / "assets" / "lwr4plus.xml",
    site="flange",
    q0=Q_PUSH,
    gains={"k": 0.4, "k_s": 3.0, "rho0": 0.01, "rho_inf": 0.005, "l": 20.0},
    kv_pattern=(25.0, 50.0, 25.0, 25.0, 2.5, 0.25, 0.025),
    kv=1.0,
    task=(P_PUSH, P_PUSH, 1.0),
    stiffness=StiffnessTest(
        forces="5:61:5",
        axis="y",
        duration=1.5,
        t_on=0.5,
        t_off=0.8,
        steepness=30.0,
        feedforward="gravity",
        mode_axes="any",
    ),
    impedance_kp=(10073.0, 204.0),
    source="the paper, section 4.2 (gains, push test); AUTh-ARL inertials; standard DH",
    limits=_limits(),
)
