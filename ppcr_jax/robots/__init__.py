"""MJCF assets of the robots of the paper, and loading with validation.

``arm3``      the paper's 3-DOF spatial arm of section 4.1 (``arm3.xml``).
``lwr4plus``  a KUKA LWR4+ (7-DOF) for section 4.2 (``lwr4plus.xml``), when present.
"""

from __future__ import annotations

import dataclasses
import pathlib

import mujoco
import numpy as np

__all__ = ["ROBOTS", "RobotSpec", "load", "load_xml", "spec", "asset_path"]

_HERE = pathlib.Path(__file__).resolve().parent


@dataclasses.dataclass(frozen=True)
class RobotSpec:
    """Static description of a robot asset.

    Attributes:
      name: registry key.
      xml: file name of the MJCF next to this module.
      site: name of the end-effector site (task point p_e).
      q0_deg: the paper's initial configuration [deg], shape (nq,).
      description: one line for humans.
    """

    name: str
    xml: str
    site: str
    q0_deg: tuple[float, ...]
    description: str

    @property
    def q0(self) -> np.ndarray:
        """Initial configuration [rad], shape (nq,)."""
        return np.deg2rad(np.asarray(self.q0_deg, dtype=float))


ROBOTS: dict[str, RobotSpec] = {
    "arm3": RobotSpec(
        name="arm3",
        xml="arm3.xml",
        site="ee",
        q0_deg=(45.0, 53.0, -35.4),
        description="the paper's 3-DOF spatial arm (section 4.1)",
    ),
    "lwr4plus": RobotSpec(
        name="lwr4plus",
        xml="lwr4plus.xml",
        site="flange",
        q0_deg=(0.0, 30.0, 9.0, -60.0, -14.0, 22.0, -9.0),
        description="KUKA LWR4+ 7-DOF (section 4.2), AUTh inertials, standard DH kinematics",
    ),
}


def spec(name: str) -> RobotSpec:
    """Return the ``RobotSpec`` called ``name``; ``ValueError`` lists the known robots."""
    if name not in ROBOTS:
        raise ValueError(f"robot must be one of {sorted(ROBOTS)}, got {name!r}")
    return ROBOTS[name]


def asset_path(name: str) -> pathlib.Path:
    """Path of the MJCF file of robot ``name``."""
    return _HERE / spec(name).xml


def load_xml(path: str | pathlib.Path, site: str | None = None) -> mujoco.MjModel:
    """Load an MJCF file; ``ValueError`` (not a MuJoCo traceback) if it cannot be read.

    Args:
      path: MJCF file.
      site: if given, the model must contain a site of this name.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise ValueError(f"MJCF file not found: {path}")
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except Exception as exc:  # mujoco raises ValueError with the XML parser's message
        raise ValueError(f"cannot load MJCF {path}: {exc}") from None
    if site is not None and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) < 0:
        raise ValueError(f"MJCF {path} has no site named {site!r}")
    return model


def load(name: str) -> mujoco.MjModel:
    """Load robot ``name`` as a MuJoCo C ``MjModel`` (pass to ``mjx.put_model`` for MJX)."""
    s = spec(name)
    return load_xml(asset_path(name), site=s.site)
