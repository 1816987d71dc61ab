"""The paper's 3-DOF spatial arm (section 4.1): base yaw joint, then two pitch joints.

m1 = m2 = m3 = 1 kg, l2 = l3 = 0.5 m (frames and inertias: ``assets/arm3.xml``).
q(0) = [45, 53, −35.4] deg; the quintic from 0.549·[1, 1, 1] to 0.249·[1, 1, 1] m in 3 s;
ρ0 = 0.02 m, ρ∞ = 1e-3 m, l = 20 1/s, k_s = 5 1/s, k = 0.3 m/s, K_v = 15·I (pattern I,
scale 15); the impact of Fig. 6: x-pulses F_E/2·(tanh(100(t − 0.95)) − tanh(100(t − 1.05)));
impedance baselines 28,000 → 600 N/m.
"""

from __future__ import annotations

import pathlib

import numpy as np

from .base import Robot, StiffnessTest

ROBOT = Robot(
    name="arm3",
    description="the paper's 3-DOF spatial arm (section 4.1)",
    mjcf=pathlib.Path(__file__).resolve().parent / "assets" / "arm3.xml",
    site="ee",
    q0=tuple(np.deg2rad([45.0, 53.0, -35.4]).tolist()),
    gains={"k": 0.3, "k_s": 5.0, "rho0": 0.02, "rho_inf": 1e-3, "l": 20.0},
    kv_pattern=(1.0, 1.0, 1.0),
    kv=15.0,
    task=((0.549, 0.549, 0.549), (0.249, 0.249, 0.249), 3.0),
    stiffness=StiffnessTest(
        forces="5:61:1",
        axis="x",
        duration=3.0,
        t_on=0.95,
        t_off=1.05,
        steepness=100.0,
        feedforward="full",
        mode_axes="axis",
    ),
    impedance_kp=(28000.0, 600.0),
    source="the paper, section 4.1 (masses, lengths, inertias, gains, trajectory, impact)",
)
