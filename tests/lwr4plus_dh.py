"""The KUKA LWR4+'s standard (distal) DH chain in numpy: an independent closed-form
forward kinematics for the MJCF asset (``ppcr_jax/data/SOURCES.md`` section 1: d, α as
typed below, a_i = 0, q_DH = q_MJCF, the same flange frame)."""

from __future__ import annotations

import numpy as np

DH_D = np.array([0.3105, 0.0, 0.4, 0.0, 0.39, 0.0, 0.078])
DH_ALPHA = np.pi / 2 * np.array([1.0, -1.0, -1.0, 1.0, 1.0, -1.0, 0.0])


def dh_fk(q: np.ndarray) -> np.ndarray:
    """Flange pose (4x4) of the standard DH chain, T_i = Rz(q_i) Tz(d_i) Rx(alpha_i)."""
    T = np.eye(4)
    for th, d, al in zip(q, DH_D, DH_ALPHA, strict=True):
        c, s = np.cos(th), np.sin(th)
        ca, sa = np.cos(al), np.sin(al)
        T = T @ np.array(
            [
                [c, -s * ca, s * sa, 0.0],
                [s, c * ca, -c * sa, 0.0],
                [0.0, sa, ca, d],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
    return T
