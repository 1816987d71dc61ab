"""The numbers the paper states, which this package compares its runs with, and the
reference limits the report compares the LWR4+ runs with. Nothing else in the package
types them: the report, the figures and the tests read them here.

Each constant names its source (section, figure). "≈" marks a value read off a figure or
stated as approximate by the paper. Units in the names (N, m, s, N/m).

The *inputs* the paper states (gains, configurations, paths, the ISO body model of the
back) are scenario definitions and live with the robots and scenarios
(``robots/arm3.py``, ``robots/lwr4plus.py``, ``scenarios/*.py``); this module holds what
the paper *measured or claimed*.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "FIG6_K_NOMINAL_N_PER_M",
    "FIG6_K_REACTION_N_PER_M",
    "FIG6_THRESHOLD_N",
    "FUNNEL_XI",
    "ISO_BACK_QUASI_STATIC_N",
    "ISO_BACK_TRANSIENT_N",
    "LWR_K_NOMINAL_N_PER_M",
    "LWR_K_REACTION_N_PER_M",
    "LWR_PEAK_SPEED_M_PER_S",
    "LWR_QD_LIMIT_RAD_S",
    "LWR_TAU_LIMIT_NM",
    "RHO_INF_IDEAL_M",
    "SWITCH_DELAY_IDEAL_S",
    "SWITCH_DELAY_PRACTICAL_S",
    "TRACKING_IMPEDANCE_KP_N_PER_M",
    "TRACKING_MAX_ERROR_M",
    "TRACKING_RATIO_MIN",
    "WALL_IMPEDANCE_KP_N_PER_M",
]

# ---------------------------------------------------------------- section 4.1 (3-DOF arm)

# Fig. 6: the nominal-mode force threshold, "approximately 12 N".
FIG6_THRESHOLD_N = 12.0
# Fig. 6: the apparent stiffness plateaus, ≈ 28,000 N/m nominal, ≈ 600 N/m in reaction
# mode (read off the log-scale plot at F_E ≥ 30 N).
FIG6_K_NOMINAL_N_PER_M = 28_000.0
FIG6_K_REACTION_N_PER_M = 600.0
# Section 4.1, tracking: the error stays "< 1e-3 m as prescribed" (the funnel's ρ∞) ...
TRACKING_MAX_ERROR_M = 1e-3
# ... and the impedance of K_p = 660 N/m is "at least one order of magnitude" worse.
TRACKING_IMPEDANCE_KP_N_PER_M = 660.0
TRACKING_RATIO_MIN = 10.0
# Fig. 7 (0.6·G): the arm "stays in nominal operation", i.e. inside the funnel |ξ| < 1
# (the law's definition of nominal mode).
FUNNEL_XI = 1.0
# Fig. 8: the constant impedance of the wall comparison [N/m] and the switched
# impedance's practical (0.2 s) and ideal (0.001 s) switching delays [s].
WALL_IMPEDANCE_KP_N_PER_M = 28_000.0
SWITCH_DELAY_PRACTICAL_S = 0.2
SWITCH_DELAY_IDEAL_S = 0.001
# Fig. 9: the smallest ρ∞, which "behaves like the ideal switch" [m].
RHO_INF_IDEAL_M = 1e-9

# ---------------------------------------------------------------- section 4.2 (KUKA LWR4+)

# Section 4.2, push test (Fig. 10): the measured apparent stiffness, nominal and reaction
# mode [N/m].
LWR_K_NOMINAL_N_PER_M = 10_073.0
LWR_K_REACTION_N_PER_M = 204.37
# Section 4.2, moving contact (Figs. 11-14): the peak speed of the path, "0.66 m/s".
LWR_PEAK_SPEED_M_PER_S = 0.66

# ------------------------------------------------- reference limits (not the paper's)

# ISO/TS 15066 Table A.2, back and shoulders: maximum quasi-static force F_qs [N], and
# the transient limit 2 × F_qs (footnote c) (``ppcr_jax/data/iso_ts_15066.json``).
ISO_BACK_QUASI_STATIC_N = 210.0
ISO_BACK_TRANSIENT_N = 2.0 * ISO_BACK_QUASI_STATIC_N
# The real LWR4+'s rated joint speeds [rad/s] and torques [N·m] (KUKA's ratings,
# ``ppcr_jax/data/lwr4plus.json``, "recommended_choice"; sources in
# ``ppcr_jax/data/SOURCES.md``). The simulated arm has no limits: the report only
# compares with them.
LWR_QD_LIMIT_RAD_S = np.deg2rad([110.0, 110.0, 128.0, 128.0, 204.0, 184.0, 184.0])
LWR_TAU_LIMIT_NM = np.array([176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0])
