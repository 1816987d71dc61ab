"""From the robot to the simulator: identify the plant from a log.

``logs``    read (CSV, NPZ) and check a log: t, q, dq (optional), the commanded τ
``fit``     ``identify``: payload (10 inertial parameters), joint friction and the control
            delay by inverse-dynamics least squares, with standard errors; the plant file
``excite``  an exciting joint trajectory (finite Fourier series) to record a log along
``record``  logs to practise on: a MuJoCo C plant that is not the model, recorded
"""

from .fit import FITS, Identification, identify
from .logs import Log, check, read, write_csv

__all__ = ["FITS", "Identification", "Log", "check", "identify", "read", "write_csv"]
