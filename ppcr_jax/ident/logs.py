"""Robot logs: what a torque-controlled arm records at its control rate, read and checked.

A log is time t (S,) [s], the measured joint positions q (S, n) [rad], optionally the
measured velocities dq (S, n) [rad/s], and the *commanded* joint torques tau (S, n) [N·m].

Formats (``read``):
  CSV  a header ``t, q1..qn, dq1..dqn, tau1..taun`` (the dq columns optional), one row
       per control period, SI units;
  NPZ  arrays ``t``, ``q``, ``tau`` and optionally ``dq``;
  ROS 2 bag (a rosbag2 folder, ``.db3`` or ``.mcap``; the ``rosbags`` library, extra
       ``[ros]``, no ROS install): ``sensor_msgs/msg/JointState`` messages on ``topic``
       (default: the bag's first JointState topic) — t from ``header.stamp``, q =
       ``position``, dq = ``velocity`` (if filled), τ = ``effort`` (publish the commanded
       torque there); joints are matched to the robot's by ``name``.

``check`` refuses, with one line naming what is wrong: NaN or inf, a time that does not
increase or is not uniform to 1e-6 of the period, a joint count that does not match the
robot, a missing torque column, and a log shorter than ``MIN_PERIODS``.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

__all__ = ["MIN_PERIODS", "Log", "check", "read", "write_csv"]

MIN_PERIODS = 1000  # a fit needs seconds of motion at 1 kHz, not a few periods
UNIFORM_REL = 1e-6  # the period may jitter by this fraction (a clock's rounding)


@dataclasses.dataclass(frozen=True)
class Log:
    """t (S,) [s], q (S, n) [rad], dq (S, n) [rad/s] or None, tau (S, n) [N·m] commanded;
    dt [s] the control period; source (where it came from, for messages)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray | None
    tau: np.ndarray
    dt: float
    source: str = ""

    @property
    def n_joints(self) -> int:
        return int(self.q.shape[1])


def _csv(path: pathlib.Path):
    with open(path) as f:
        header = [h.strip() for h in f.readline().split(",")]
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise ValueError(f"{path}: not a numeric CSV below its header ({exc})") from None
    if data.shape[1] != len(header):
        raise ValueError(f"{path}: {data.shape[1]} columns but {len(header)} header names")
    col = {h: i for i, h in enumerate(header)}
    if "t" not in col:
        raise ValueError(f"{path}: no 't' column (header: t, q1..qn, dq1..dqn, tau1..taun)")

    def block(prefix):
        names, k = [], 1
        while f"{prefix}{k}" in col:
            names.append(f"{prefix}{k}")
            k += 1
        return np.stack([data[:, col[n]] for n in names], axis=1) if names else None

    q, dq, tau = block("q"), block("dq"), block("tau")
    if q is None:
        raise ValueError(f"{path}: no q1..qn columns")
    if tau is None:
        raise ValueError(f"{path}: no tau1..taun columns (the commanded torque)")
    return data[:, col["t"]], q, dq, tau


def _bag(p: pathlib.Path, topic: str | None, joint_names):
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise ValueError(
            f"LOG: {p} is a ROS 2 bag; reading it needs the rosbags library "
            "(pip install 'ppcr-jax[ros]')"
        ) from None
    folder = p.parent if p.is_file() else p
    rows = []
    with AnyReader([folder]) as r:
        js = [c for c in r.connections if c.msgtype == "sensor_msgs/msg/JointState"]
        if topic is not None:
            js = [c for c in js if c.topic == topic]
        if not js:
            what = f"on topic {topic!r}" if topic else "on any topic"
            raise ValueError(f"LOG: {p} has no sensor_msgs/msg/JointState messages {what}")
        conn = js[0]
        for c, _, raw in r.messages(connections=[conn]):
            m = r.deserialize(raw, c.msgtype)
            rows.append((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, list(m.name),
                         np.asarray(m.position, float), np.asarray(m.velocity, float),
                         np.asarray(m.effort, float)))  # fmt: skip
    if not rows:
        raise ValueError(f"LOG: {p}: topic {conn.topic} has no messages")
    names = rows[0][1]
    if joint_names is not None:
        missing = [j for j in joint_names if j not in names]
        if missing:
            raise ValueError(
                f"LOG: {p}: joint names {names} do not match the robot's {list(joint_names)} "
                f"(missing {missing[0]!r})"
            )
        order = [names.index(j) for j in joint_names]
    else:
        order = list(range(len(names)))
    t = np.array([r[0] for r in rows])
    for field, k in (("position", 2), ("effort", 4)):
        if any(r[k].size != len(names) for r in rows):
            raise ValueError(f"LOG: {p}: JointState.{field} must have one value per joint")
    q = np.stack([r[2][order] for r in rows])
    tau = np.stack([r[4][order] for r in rows])
    has_v = all(r[3].size == len(names) for r in rows)
    dq = np.stack([r[3][order] for r in rows]) if has_v else None
    return t, q, dq, tau


def read(path, topic: str | None = None, joint_names=None) -> Log:
    """The ``Log`` in ``path`` (``.csv``, ``.npz`` or a ROS 2 bag), not yet checked
    against a robot; ``topic``, ``joint_names``: a bag's JointState topic and the robot's
    joint order (``joint_names`` of ``check``'s robot)."""
    p = pathlib.Path(path)
    if not p.exists():
        raise ValueError(f"LOG: no such file {str(p)!r}")
    if p.is_dir() or p.suffix.lower() in (".db3", ".mcap"):
        t, q, dq, tau = _bag(p, topic, joint_names)
    elif p.suffix.lower() == ".csv":
        t, q, dq, tau = _csv(p)
    elif p.suffix.lower() == ".npz":
        z = np.load(p)
        for k in ("t", "q", "tau"):
            if k not in z:
                raise ValueError(f"{p}: no array {k!r} (needs t, q, tau and optionally dq)")
        t, q, tau = z["t"], z["q"], z["tau"]
        dq = z["dq"] if "dq" in z else None
    else:
        raise ValueError(f"LOG: {p.name} is neither .csv, .npz nor a ROS 2 bag")
    t = np.asarray(t, float).reshape(-1)
    dt = float(np.median(np.diff(t))) if t.size > 1 else float("nan")
    q, tau = np.asarray(q, float), np.asarray(tau, float)
    dq = None if dq is None else np.asarray(dq, float)
    return Log(t, q, dq, tau, dt, str(p))


def check(log: Log, n_joints: int) -> Log:
    """``log`` if a fit can use it for an arm of ``n_joints`` joints, else ``ValueError``."""
    src = log.source or "the log"
    S = log.t.size
    for name, a in (("q", log.q), ("tau", log.tau), ("dq", log.dq)):
        if a is None:
            continue
        if a.ndim != 2 or a.shape[0] != S:
            raise ValueError(f"{src}: {name} must have one row per time, got shape {a.shape}")
        if a.shape[1] != n_joints:
            raise ValueError(
                f"{src}: {a.shape[1]} {name} columns but the robot has {n_joints} joints"
            )
    for name, a in (("t", log.t), ("q", log.q), ("tau", log.tau), ("dq", log.dq)):
        if a is not None and not np.all(np.isfinite(a)):
            row = int(np.flatnonzero((~np.isfinite(np.atleast_2d(a.T).T)).any(axis=-1))[0])
            raise ValueError(f"{src}: {name} is not finite at row {row} (t = {log.t[row]:g})")
    d = np.diff(log.t)
    if S > 1 and np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0])
        raise ValueError(f"{src}: time does not increase at row {i + 1} (t = {log.t[i + 1]:g})")
    if S > 1 and np.max(np.abs(d - log.dt)) > UNIFORM_REL * log.dt + 1e-12:
        raise ValueError(f"{src}: time is not uniform (period {log.dt:g} s; one step of "
                         f"{d[np.argmax(np.abs(d - log.dt))]:g} s)")  # fmt: skip
    if S < MIN_PERIODS:
        raise ValueError(f"{src}: {S} rows, too short to fit (at least {MIN_PERIODS})")
    return log


def write_csv(path, t, q, tau, dq=None) -> str:
    """Write a log as CSV (``read``'s format)."""
    n = q.shape[1]
    cols = ["t"] + [f"q{k + 1}" for k in range(n)]
    blocks = [np.asarray(t, float)[:, None], q]
    if dq is not None:
        cols += [f"dq{k + 1}" for k in range(n)]
        blocks.append(dq)
    cols += [f"tau{k + 1}" for k in range(n)]
    blocks.append(tau)
    np.savetxt(path, np.hstack(blocks), delimiter=",", header=",".join(cols), comments="",
               fmt="%.12g")  # fmt: skip
    return str(path)
