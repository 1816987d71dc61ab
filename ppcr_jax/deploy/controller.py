"""The tuned controller outside JAX: law (27)-(28) and the impedance baselines of one robot
at the control rate, in numpy on MuJoCo C.

``Controller.step(t, q, dq) -> tau`` is what a 1 kHz loop next to the robot calls: the
paper's prescribed-performance law with the gains of a ``ppcr tune --save`` file (or any
``Params``). It is ``control.NumpyController`` — the one numpy controller, which the MuJoCo
C oracle of the tests drives too (the equations, the output stage, the hold command and
Remark 5's strategy are documented there) — given a robot: its ``Robot.load()`` model
(the model every rollout of the simulator uses, URDF or MJCF, so no second model
conversion can disagree), its site, its torque and torque-rate limits (``robots.limits``,
``limits=True``: as the arm's firmware would; a limit the file does not know is not
applied) and its defaults: the impedance baselines' gains (``impedance_defaults``) and
Remark 5's leaves (``core.strategy.DEFAULTS``). The JAX rollout is its test:
``tests/test_deploy.py``, ≤ 1e-9 m in closed loop with a MuJoCo C plant.

The switched baseline's delay is ``switch_delay_s`` [s] (the ``impedance`` key stays
"delay", ``core.types.Impedance``'s field).

Units: s, m, rad, N·m. Shapes: nv joints, task space 3.
"""

from __future__ import annotations

import numpy as np

from ..control.controller import IMPEDANCE_FIELDS, LAWS, NumpyController, params_arguments

__all__ = ["IMPEDANCE_FIELDS", "LAWS", "Controller", "impedance_defaults"]


def impedance_defaults(robot) -> dict:
    """The impedance baselines' gains ``Robot.params()`` gives a robot, as plain floats
    (``Robot.impedance_defaults``, the one place they are set; tests/test_deploy.py checks
    them against ``Robot.params().impedance``)."""
    from .. import robots

    return robots.get(robot).impedance_defaults()


def _impedance(rb, law: str, impedance: dict | None) -> dict:
    """The robot's impedance defaults, each replaced by ``impedance``'s non-None entries."""
    imp = impedance_defaults(rb) | {k: v for k, v in (impedance or {}).items() if v is not None}
    unknown = set(imp) - set(IMPEDANCE_FIELDS)
    if unknown:
        raise ValueError(f"impedance: unknown {', '.join(sorted(unknown))}")
    if law != "proposed" and not (imp["kp_high"] > 0 and imp["kp_low"] > 0 and imp["zeta"] >= 0):
        raise ValueError(f"impedance: kp_high, kp_low must be > 0 N/m and zeta >= 0, got {imp}")
    return imp


def _leaves(strategy: str, leaves: dict | None, task) -> dict:
    """``core.strategy.DEFAULTS``, each replaced by ``leaves``' non-None entries."""
    from ..core.strategy import DEFAULTS

    p0, pf, _ = task
    moves = np.any(np.asarray(pf, float) - np.asarray(p0, float))
    if strategy in ("stop", "retract") and not moves:
        raise ValueError(f"strategy {strategy!r} needs a path to leave: the task holds a point")
    return {**DEFAULTS, **{k: v for k, v in (leaves or {}).items() if v is not None}}


class Controller(NumpyController):
    """The proposed law (27)-(28), or an impedance baseline, of one robot with fixed gains.

    Args:
      robot: name or ``robots.Robot`` (its ``load()`` model is the controller's model).
      gains: {"k" [m/s], "ks" [1/s], "rho0" [m], "rho_inf" [m], "l" [1/s]}.
      kv: K_v's diagonal (nv,) [N·m·s/rad].
      task: (p0 (3,), pf (3,), duration [s]): the paper's quintic p_d(t); p0 = pf holds.
      dt: the control period [s] (the rate limit's period).
      feedforward: "full" (28) or "gravity" (u = −K_v s_q + g_scale·G).
      damping: λ of the damped pseudo-inverse [m]; g_scale: the gravity model's scale.
      limits: apply the robot file's torque and torque-rate limits (``robots.limits``;
        a limit the file does not know is not applied).
      strategy, leaves: Remark 5's post-impact strategy and its leaves (``core.strategy``;
        missing leaves are its ``DEFAULTS``).
      law: "proposed" | "impedance" | "switched" (``LAWS``).
      impedance: the baselines' {kp_high, kp_low [N/m], delay [s], zeta, contact_threshold
        [N]} (``IMPEDANCE_FIELDS``); missing ones are the robot's ``impedance_defaults``.
        The delay is the attribute ``switch_delay_s``.
      task_kind, rot_gains, rd, k_n, q_n: the pose task and the posture term
        (``control.NumpyController``; defaults: the paper's position task, no posture).
    """

    def __init__(
        self,
        robot,
        gains: dict,
        kv,
        task,
        dt: float,
        feedforward: str = "full",
        damping: float = 0.0,
        g_scale: float = 1.0,
        limits: bool = True,
        strategy: str = "none",
        leaves: dict | None = None,
        law: str = "proposed",
        impedance: dict | None = None,
        task_kind: str = "position",
        rot_gains: dict | None = None,
        rd=None,
        k_n: float | None = None,
        q_n=None,
    ):
        from .. import robots

        rb = robots.get(robot)
        if law not in LAWS:
            raise ValueError(f"law must be one of {', '.join(LAWS)}, got {law!r}")
        self.robot = rb
        lim = robots.limits(rb) if limits else None
        super().__init__(
            rb.load(),
            rb.site,
            gains,
            kv,
            task,
            dt,
            feedforward,
            damping,
            g_scale,
            tau_max=lim.tau_max if limits else None,
            tau_rate=lim.tau_rate if limits else None,
            strategy=strategy,
            leaves=_leaves(strategy, leaves, task),
            law=law,
            impedance=_impedance(rb, law, impedance),
            task_kind=task_kind,
            rot_gains=rot_gains,
            rd=rd,
            k_n=k_n,
            q_n=q_n,
        )

    @classmethod
    def from_params(
        cls,
        robot,
        params,
        dt: float,
        feedforward: str = "full",
        limits=True,
        strategy="none",
        law="proposed",
    ):
        """From ``core.types.Params`` (unbatched; its gains, K_v, task, λ, g_scale,
        ``params.impedance``, with ``strategy`` ``params.strategy``'s leaves, and the pose
        task (``params.rot``: task "pose") and posture term (``params.posture``))."""
        return cls(
            robot,
            dt=dt,
            feedforward=feedforward,
            limits=limits,
            strategy=strategy,
            law=law,
            **params_arguments(params),
        )

    @classmethod
    def from_gains(
        cls,
        path,
        robot=None,
        task=None,
        feedforward=None,
        limits=True,
        law="proposed",
        impedance=None,
        task_kind=None,
    ):
        """From a ``ppcr tune --save`` gains file: its robot (``robot`` must match it if
        given), dt, gains and K_v; ``task`` (p0, pf, T) defaults to holding the robot's
        p_e(q0); ``feedforward`` to the robot's stiffness-test variant. ``law`` "impedance"
        or "switched": a gains file carries no impedance gains, so they are the robot's
        defaults (``impedance_defaults``: what ``Robot.params()`` gives the JAX side),
        each replaced by ``impedance``'s entries. ``task_kind``: None reads the file's task
        (format 2: "pose" with its rotation gains and R_d) and posture k_n (toward the
        robot's q0); "position" runs the position task whatever the file holds."""
        from .. import robots
        from ..core import gainsfile

        d = gainsfile.load(path)
        pose_kw = _file_task(d, task_kind)
        if robot is not None and robots.get(robot).name != d["robot"]:
            raise ValueError(
                f"--gains: {path} holds gains of robot {d['robot']!r}, not "
                f"{robots.get(robot).name!r}"
            )
        st = d.get("strategy") or {"name": "none"}
        rb = robots.get(d["robot"])
        g = d["gains"]
        kv = d.get("kv_vector") or rb.kv_vector(float(g["kv"]))
        if task is None:
            p = rb.hold_point()
            task = (p, p, 1.0)
        return cls(
            rb,
            g,
            kv,
            task,
            float(d["dt"]),
            feedforward or rb.stiffness.feedforward,
            float(rb.damping),
            1.0,
            limits,
            st["name"],
            {k: v for k, v in st.items() if k != "name"},
            law,
            impedance,
            **pose_kw,
        )


def _file_task(d: dict, task_kind=None) -> dict:
    """A loaded gains file's task as the controller's keyword arguments (task_kind,
    rot_gains {k, ks, rho0, rho_inf, l}, rd (3, 3), k_n, q_n = the robot's q0);
    ``task_kind`` "position" overrides the file's task, None keeps it."""
    from .. import robots
    from ..core import gainsfile

    if task_kind not in (None, "position", "pose"):
        raise ValueError(f"task_kind must be position or pose, got {task_kind!r}")
    kind = gainsfile.task_of(d) if task_kind is None else task_kind
    if kind == "pose" and gainsfile.task_of(d) != "pose":
        raise ValueError("task_kind 'pose' needs a gains file of the pose task (rot_gains, rd)")
    out = {"task_kind": kind}
    if kind == "pose":
        g = d["rot_gains"]
        out["rot_gains"] = {
            "k": g["k"],
            "ks": g["k_s"],
            "rho0": g["rho0"],
            "rho_inf": g["rho_inf"],
            "l": g["l"],
        }
        out["rd"] = np.asarray(d["rd"], dtype=float)
    k_n = d.get("posture_k_n")
    if k_n is not None and task_kind is None:
        out["k_n"] = float(k_n)
        out["q_n"] = np.asarray(robots.get(d["robot"]).q0, dtype=float)
    return out
