"""What a sweep computes: ``SweepSpec`` and the tables of what can be swept.

Swept parameters (``AXIS_NAMES``)::

    force       F_E, pulse amplitude [N]            (scenarios with a force pulse only)
    axis        pulse direction "x" | "y" | "z"      (ditto; categorical)
    k, ks       k [m/s], k_s [1/s] of law (27)
    rho0        ρ0 [m];  rho_inf  ρ∞ [m];  l  decay rate of ρ [1/s]
    kv          a scale on the robot's K_v pattern: K_v = kv·pattern [N·m·s/rad]
                (arm3's pattern is I, so kv = 15 is the paper's 15·I; the LWR4+'s is
                diag(25, 50, 25, 25, 2.5, 0.25, 0.025), so kv = 1 is the paper's)
    controller  "proposed" | "impedance" | "switched" (categorical)
    plant       the index of a plant sampled from the spec's ``plant`` (0, 1, …: sample k
                of ``PlantSpec.sample(n, seed=plant_seed)``, reproducible; ``sweep.plants``
                gives their leaves back)
    t_p, t_s    Remark 5's post-impact strategy (``strategy`` stop | retract): T_p, the
    d_r, t_r    reaction-mode time before the stop [s]; T_s, its ramp [s]; d_r, the
    t_n         retraction [m]; T_r, its duration [s]; T_n, the nominal-mode time before
                resuming [s] (``core.strategy``)

Not swept, per spec: the task (``task`` "position" | "pose", issue 28), the rotation axes'
gains of the pose task (``rot_gains``) and the null-space posture term (``posture``, k_n).

Any registered robot × any registered scenario that supports it (``ppcr_jax.scenarios``:
pulse, push, wall, partial_gravity, moving_contact). The scenario and robot bring their
own defaults — the pulse timing, the horizon, the feed-forward variant, how the mode is
read — and the spec records them resolved, so a store says exactly what ran.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping

import numpy as np

FEEDFORWARDS = ("full", "gravity")  # = core.types.FEEDFORWARDS (no JAX import here)
CONTROLLERS = ("proposed", "impedance", "switched")  # = core.types.CONTROLLERS
PRECISIONS = ("float64", "float32")
ENGINES = ("auto", "chain", "mjx")  # = core.types.ENGINES
TASKS = ("position", "pose")  # = names.TASKS
ROT_GAIN_FIELDS = ("k", "k_s", "rho0", "rho_inf", "l")  # = law.Gains._fields
AXES3 = ("x", "y", "z")
GAIN_AXES = ("k", "ks", "rho0", "rho_inf", "l", "kv")
STRATEGY_AXES = ("t_p", "t_s", "d_r", "t_r", "t_n")
STRATEGIES = ("none", "stop", "retract")  # = core.strategy.STRATEGIES
AXIS_NAMES = ("force", "axis", *GAIN_AXES, "controller", "plant", *STRATEGY_AXES)
CATEGORICAL = ("axis", "controller")
AXIS_UNITS = {
    "force": "N",
    "axis": "",
    "k": "m/s",
    "ks": "1/s",
    "rho0": "m",
    "rho_inf": "m",
    "l": "1/s",
    "kv": "N m s/rad",
    "controller": "",
    "plant": "",
    "t_p": "s",
    "t_s": "s",
    "d_r": "m",
    "t_r": "s",
    "t_n": "s",
}
AXIS_LABELS = {
    "force": "impact force F_E",
    "axis": "pulse axis",
    "k": "k",
    "ks": "k_s",
    "rho0": "rho_0",
    "rho_inf": "rho_inf",
    "l": "l",
    "kv": "K_v scale (K_v = kv * pattern)",
    "controller": "controller",
    "plant": "sampled plant (index)",
    "t_p": "T_p (reaction time before the stop)",
    "t_s": "T_s (the stop's ramp)",
    "d_r": "d_r (retraction)",
    "t_r": "T_r (the retraction's duration)",
    "t_n": "T_n (nominal time before resuming)",
}
# name: (dtype, fill value, units, description)
VARIABLES = {
    "max_abs_e": ("float64", np.nan, "m", "max |e| on the disturbance axis from its onset"),
    "max_abs_xi": ("float64", np.nan, "1", "max |xi| on the disturbance axis from its onset"),
    "stiffness": ("float64", np.nan, "N/m", "apparent stiffness F_E / max |e|"),
    "mode": ("int8", -1, "1", "0 nominal (max |xi| < 1), 1 reaction; -1 not computed"),
    "peak_force": ("float64", np.nan, "N", "peak external end-effector force"),
    "return_time": (
        "float64",
        np.nan,
        "s",
        "last time any |xi_i| >= 1 minus the end of the disturbance (>= 0; "
        "inf if still in reaction at the end)",
    ),
    "diverged": ("bool", False, "", "state diverged or a value is non-finite"),
    "singular": ("bool", False, "", "Jacobian near-singular (sigma_min/sigma_max small)"),
}


def _canonical_axis(name: str, values) -> np.ndarray:
    """Validate one axis and return its values (float64, or str for categorical)."""
    if isinstance(values, str):
        values = [v for v in values.split(",") if v.strip()] if name in CATEGORICAL else [values]
    arr = np.asarray(values)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"{name} values must be 1-D, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} is empty: give at least one value")
    if name in CATEGORICAL:
        allowed = AXES3 if name == "axis" else CONTROLLERS
        vals = [str(v).strip() for v in arr.tolist()]
        bad = [v for v in vals if v not in allowed]
        if bad:
            raise ValueError(f"{name} must be among {', '.join(allowed)}, got {bad[0]!r}")
        out = np.array(vals, dtype=f"<U{max(len(v) for v in vals)}")
    else:
        try:
            out = np.asarray(arr, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name} values must be numbers, got {arr.tolist()!r}") from None
        if not np.all(np.isfinite(out)):
            raise ValueError(f"{name} values must be finite, got {out.tolist()}")
        low_ok = {
            "force": (out >= 0, ">= 0 N"),
            "ks": (out >= 0, ">= 0"),
            "d_r": (out >= 0, ">= 0 m"),
            "plant": ((out >= 0) & (out == np.round(out)), "a whole number >= 0 (a sample index)"),
        }
        ok, what = low_ok.get(name, (out > 0, "> 0"))
        if not np.all(ok):
            raise ValueError(f"{name} must be {what}, got {name} = {out[~ok][0]:g}")
    if len(set(out.tolist())) != out.size:
        raise ValueError(f"{name} has duplicate values: {out.tolist()}")
    return out


def scenarios_params(spec, rb, sc):
    """The scenario's base ``Params`` of a spec (host float64; for validation)."""
    from .. import scenarios

    timing = {"t_on": spec.pulse_t_on, "t_off": spec.pulse_t_off} if sc.force else {}
    return scenarios.params(sc, rb, None, **timing)


@dataclasses.dataclass(frozen=True, eq=False)
class SweepSpec:
    """What a sweep computes (validated on construction; ``ValueError`` names the field).

    Attributes:
      robot: a registered robot's name (``ppcr_jax.robots.names()``).
      controller: "proposed" | "impedance" | "switched" (ignored if ``controller`` is an
        axis).
      scenario: a registered scenario's name (``ppcr_jax.scenarios.names()``) that
        supports the robot.
      duration: simulated time [s] (None: the scenario's horizon for the robot); dt:
        control period [s]; n_steps = round(duration/dt).
      precision: "float64" | "float32".
      axes: ordered mapping name → 1-D values over any subset of ``AXIS_NAMES``; the
        grid is their Cartesian product, dimensions in this order. Strings are allowed
        for the categorical axes ("x,y"). Non-swept parameters keep the paper's values.
      pulse_t_on, pulse_t_off: pulse timing [s] of scenarios with a force (None: the
        robot's stiffness test, arm3 0.95/1.05 s, lwr4plus 0.5/0.8 s).
      feedforward: "full" (law (28)) | "gravity" (u = −K_v s_q + G, the paper's LWR4+
        experiment); None: the scenario's default for the robot.
      plant: a plant that differs from the controller's model, as ``PlantSpec.to_dict()``
        (``core.plantspec``; None: plant = model). Without a ``plant`` axis every rollout
        runs its centre plant (``PlantSpec.nominal``); with one, axis value k runs sample k
        of ``PlantSpec.sample(seed=plant_seed)`` with the robot's own torque/speed limits
        for what the spec leaves at "robot".
      plant_seed: the samples' seed (an int >= 0).
      strategy: Remark 5's post-impact strategy, "none" (the paper's law) | "stop" |
        "retract" (``core.strategy``); strategy_params: its leaves that are not swept
        ({"t_p": 0.1, ...}; missing ones take ``core.strategy.DEFAULTS``).
      engine: ``Config.engine``, "auto" | "chain" | "mjx".
      task: ``Config.task``, "position" (the paper's law) | "pose" (6-D; the proposed
        law, arms with >= 6 joints; R_d = the hand's orientation at the scenario's q0).
      rot_gains: the pose task's rotation gains {k [rad/s], k_s [1/s], rho0, rho_inf
        [rad], l [1/s]} (None: ``robots.pose_defaults.rot_gains(robot, dt)``; missing
        keys too); None for "position".
      posture: k_n [1/s] >= 0 of the null-space posture term toward the scenario's q0
        (either task; None: no term).
    """

    robot: str = "arm3"
    controller: str = "proposed"
    scenario: str = "pulse"
    duration: float | None = None
    dt: float = 1e-3
    precision: str = "float64"
    axes: Mapping[str, object] = dataclasses.field(default_factory=dict)
    pulse_t_on: float | None = None
    pulse_t_off: float | None = None
    feedforward: str | None = None
    plant: Mapping | None = None
    plant_seed: int = 0
    strategy: str = "none"
    strategy_params: Mapping | None = None
    engine: str = "auto"
    task: str = "position"
    rot_gains: Mapping | None = None
    posture: float | None = None

    def __post_init__(self):
        from .. import robots, scenarios

        rb = robots.get(self.robot)
        sc = scenarios.get(self.scenario)
        sc.check(rb)
        # Resolve the scenario's and robot's defaults (the spec records what runs).
        st = rb.stiffness
        for name, default in (
            ("duration", sc.duration(rb)),
            ("feedforward", sc.feedforward(rb)),
            ("pulse_t_on", st.t_on),
            ("pulse_t_off", st.t_off),
        ):
            if getattr(self, name) is None:
                object.__setattr__(self, name, default)
        for name, allowed in (
            ("controller", CONTROLLERS),
            ("precision", PRECISIONS),
            ("feedforward", FEEDFORWARDS),
            ("engine", ENGINES),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}"
                )
        for name in ("duration", "dt", "pulse_t_on", "pulse_t_off"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number [s], got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.dt <= 0:
            raise ValueError(f"dt must be > 0 s, got dt = {self.dt:g}")
        if self.duration <= 0:
            raise ValueError(f"duration must be > 0 s, got duration = {self.duration:g}")
        if round(self.duration / self.dt) < 1:
            raise ValueError(
                f"duration ({self.duration:g} s) must be at least one control "
                f"period dt ({self.dt:g} s)"
            )
        if self.pulse_t_on < 0 or self.pulse_t_off <= self.pulse_t_on:
            raise ValueError(
                f"pulse_t_off must be > pulse_t_on >= 0 s, got "
                f"{self.pulse_t_on:g}, {self.pulse_t_off:g}"
            )
        if not isinstance(self.axes, Mapping):
            raise ValueError("axes must be a mapping name -> values")
        axes = {}
        for name, values in self.axes.items():
            if name not in AXIS_NAMES:
                raise ValueError(
                    f"unknown sweep parameter {name!r}; allowed: {', '.join(AXIS_NAMES)}"
                )
            axes[name] = _canonical_axis(name, values)
        if not sc.force:
            for name in ("force", "axis"):
                if name in axes:
                    raise ValueError(
                        f"{name} can only be swept in scenarios with a force pulse "
                        f"(scenario = {self.scenario!r} has none)"
                    )
        object.__setattr__(self, "axes", axes)
        self._check_plant()
        self._check_gains()
        self._check_strategy(sc, rb)
        self._check_task(rb)

    def _check_task(self, rb):
        """``task``, ``rot_gains`` (resolved to the robot's defaults) and ``posture``."""
        from ..core import theorem1
        from ..robots import pose_defaults

        if self.task not in TASKS:
            raise ValueError(f"task must be one of {', '.join(TASKS)}, got {self.task!r}")
        if self.posture is not None:
            k_n = self.posture
            if not isinstance(k_n, int | float) or not math.isfinite(k_n) or k_n < 0:
                raise ValueError(f"posture must be a finite k_n >= 0 [1/s], got {k_n!r}")
            object.__setattr__(self, "posture", float(k_n))
        if self.task == "position":
            if self.rot_gains is not None:
                raise ValueError("rot_gains go with task = 'pose'")
            return
        if len(rb.kv_pattern) < 6:
            raise ValueError(
                f"task = 'pose' needs an arm with at least 6 joints, {rb.name} has "
                f"{len(rb.kv_pattern)}"
            )
        if self.controllers != ("proposed",):
            raise ValueError("task = 'pose' runs the proposed law only (controller)")
        given = dict(self.rot_gains or {})
        bad = sorted(set(given) - set(ROT_GAIN_FIELDS))
        if bad:
            raise ValueError(f"rot_gains: unknown {bad[0]!r}; keys {', '.join(ROT_GAIN_FIELDS)}")
        g = {**pose_defaults.rot_gains(rb, self.dt), **{k: float(v) for k, v in given.items()}}
        for k, v in g.items():
            if not math.isfinite(v) or (v < 0 if k == "k_s" else v <= 0):
                raise ValueError(f"rot_gains: {k} must be {'>= 0' if k == 'k_s' else '> 0'}")
        if not g["rho0"] > g["rho_inf"]:
            raise ValueError("rot_gains: rho0 must be > rho_inf [rad]")
        try:
            theorem1.check_discretisation(g["k"], g["rho_inf"], self.dt)
        except ValueError as exc:
            raise ValueError(f"rot_gains: {exc}") from None
        object.__setattr__(self, "rot_gains", {k: g[k] for k in ROT_GAIN_FIELDS})

    def task_params(self, base, dtype=None):
        """``base`` (the scenario's ``Params``) with ``Params.rot`` (task "pose": the
        rotation gains, R_d = R_e(base.q0)) and ``Params.posture`` (k_n toward base.q0)."""
        import jax.numpy as jnp

        from ..core import law
        from ..core.types import Posture, Rotation
        from ..robots import pose_defaults

        dtype = jnp.asarray(base.gains.k).dtype if dtype is None else dtype
        q0 = np.asarray(base.q0, dtype=float)
        if self.posture is not None:
            post = Posture(k_n=jnp.asarray(self.posture, dtype), q_n=jnp.asarray(q0, dtype))
            base = base._replace(posture=post)
        if self.task == "pose":
            gains = law.Gains(**{f: jnp.asarray(self.rot_gains[f], dtype) for f in ROT_GAIN_FIELDS})
            rd = jnp.asarray(pose_defaults.site_rotation(self.robot, q0), dtype)
            base = base._replace(rot=Rotation(gains=gains, rd=rd))
        return base

    def _check_strategy(self, sc, rb):
        from ..core import strategy as strategy_core

        if self.strategy not in STRATEGIES:
            raise ValueError(
                f"strategy must be one of {', '.join(STRATEGIES)}, got {self.strategy!r}"
            )
        swept = [a for a in STRATEGY_AXES if a in self.axes]
        sp = dict(self.strategy_params or {})
        if self.strategy == "none":
            if swept or sp:
                what = swept[0] if swept else next(iter(sp))
                raise ValueError(f"{what} needs strategy = stop | retract (strategy is 'none')")
            object.__setattr__(self, "strategy_params", None)
            return
        try:
            leaves = strategy_core.default(None, **sp)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"strategy_params: {exc}") from None
        resolved = {f: float(getattr(leaves, f)) for f in leaves._fields}
        object.__setattr__(self, "strategy_params", resolved)
        base = scenarios_params(self, rb, sc)
        for name in swept:  # every swept value, one at a time, against the scenario
            for v in self.axes[name]:
                strategy_core.validate(
                    leaves._replace(**{name: v}), base.task, self.strategy, self.duration
                )
        strategy_core.validate(leaves, base.task, self.strategy, self.duration)

    def _check_plant(self):
        from ..core import plantspec

        if isinstance(self.plant, plantspec.PlantSpec):
            object.__setattr__(self, "plant", self.plant.to_dict())
        if self.plant is not None:
            if not isinstance(self.plant, Mapping):
                raise ValueError("plant must be a plant spec (PlantSpec or its to_dict())")
            try:
                plantspec.PlantSpec.from_dict(dict(self.plant))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"plant: {exc}") from None
        elif "plant" in self.axes:
            raise ValueError("the plant axis needs a plant spec (plant = ..., or --plant)")
        if not isinstance(self.plant_seed, int) or isinstance(self.plant_seed, bool):
            raise ValueError(f"plant_seed must be an int >= 0, got {self.plant_seed!r}")
        if self.plant_seed < 0:
            raise ValueError(f"plant_seed must be an int >= 0, got {self.plant_seed}")

    def _check_gains(self):
        from .. import robots, scenarios
        from ..core import theorem1

        rb = robots.get(self.robot)
        g = rb.params().gains
        lo = {
            n: float(np.min(self.axes[n])) if n in self.axes else float(getattr(g, f))
            for n, f in (("rho0", "rho0"), ("rho_inf", "rho_inf"), ("k", "k"))
        }
        hi = {
            n: float(np.max(self.axes[n])) if n in self.axes else float(getattr(g, f))
            for n, f in (("rho_inf", "rho_inf"), ("k", "k"))
        }
        if lo["rho0"] <= hi["rho_inf"]:
            raise ValueError(
                f"rho0 must be > rho_inf at every grid point, got rho0 = "
                f"{lo['rho0']:g} with rho_inf = {hi['rho_inf']:g}"
            )
        if "proposed" in self.controllers:
            theorem1.check_discretisation(hi["k"], lo["rho_inf"], self.dt)
        kv_max = float(np.max(self.axes["kv"])) if "kv" in self.axes else rb.kv
        q0 = np.asarray(scenarios.params(self.scenario, rb).q0)  # where this scenario starts
        theorem1.check_inner_loop(rb.kv_vector(kv_max), rb.inertia(q0), self.dt)

    @property
    def loop_limits(self) -> dict:
        """The grid's most demanding gains (largest k and kv, smallest ρ∞) against the
        sampled-loop limits for the plant's largest delay (``theorem1.sampled_loop_limits``;
        M(q0) of the robot's model). The delay-free limits are enforced at construction;
        with a delayed plant the grid may still hold points beyond these (that is what a
        sweep over a plant measures), and the CLI says so."""
        from .. import robots, scenarios
        from ..core import theorem1

        rb = robots.get(self.robot)
        g = rb.params().gains
        k = float(np.max(self.axes["k"])) if "k" in self.axes else float(g.k)
        rho = float(np.min(self.axes["rho_inf"])) if "rho_inf" in self.axes else float(g.rho_inf)
        kv_max = float(np.max(self.axes["kv"])) if "kv" in self.axes else rb.kv
        q0 = np.asarray(scenarios.params(self.scenario, rb).q0)
        return theorem1.sampled_loop_limits(
            k, rho, rb.kv_vector(kv_max), rb.inertia(q0), self.dt, self.max_delay
        )

    # -- derived
    @property
    def controllers(self) -> tuple[str, ...]:
        """The controller of each group (one group unless ``controller`` is swept)."""
        if "controller" in self.axes:
            return tuple(self.axes["controller"].tolist())
        return (self.controller,)

    @property
    def plant_spec(self):
        """The ``PlantSpec`` (None: plant = model)."""
        from ..core import plantspec

        return None if self.plant is None else plantspec.PlantSpec.from_dict(dict(self.plant))

    @property
    def max_delay(self) -> int:
        """The plant's largest control delay [periods] (the ``Config.max_delay`` it runs)."""
        ps = self.plant_spec
        return 0 if ps is None else int(ps.max_delay)

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))

    @property
    def dims(self) -> tuple[str, ...]:
        return tuple(self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(int(v.size) for v in self.axes.values())

    @property
    def inner_dims(self) -> tuple[str, ...]:
        """Dimensions inside a group (all but ``controller``), in ``axes`` order."""
        return tuple(d for d in self.axes if d != "controller")

    @property
    def inner_shape(self) -> tuple[int, ...]:
        return tuple(int(self.axes[d].size) for d in self.inner_dims)

    @property
    def n_rollouts(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64))

    def to_dict(self) -> dict:
        """JSON-able dict; ``axes`` as an ordered list of [name, values]; ``task``,
        ``rot_gains``, ``posture`` only for a pose task or a posture term."""
        return {
            "robot": self.robot,
            "controller": self.controller,
            "scenario": self.scenario,
            "duration": self.duration,
            "dt": self.dt,
            "precision": self.precision,
            "pulse_t_on": self.pulse_t_on,
            "pulse_t_off": self.pulse_t_off,
            "feedforward": self.feedforward,
            "axes": [[n, v.tolist()] for n, v in self.axes.items()],
            "plant": None if self.plant is None else dict(self.plant),
            "plant_seed": self.plant_seed,
            "engine": self.engine,
            "strategy": self.strategy,
            "strategy_params": None if self.strategy_params is None else dict(self.strategy_params),
            **self._task_dict(),
        }

    def _task_dict(self) -> dict:
        """The task's keys of ``to_dict``, only where they differ from the paper's position
        task without posture (so a position-task spec records what it did before them)."""
        if self.task == "position" and self.posture is None:
            return {}
        rot = None if self.rot_gains is None else dict(self.rot_gains)
        return {"task": self.task, "rot_gains": rot, "posture": self.posture}

    @classmethod
    def from_dict(cls, d: dict, validate: bool = True) -> SweepSpec:
        """The spec of ``to_dict``. ``validate=False`` only restores the recorded values
        (reading a store needs no robot: one loaded from a file in the process that ran the
        sweep is not registered in a later one)."""
        d = dict(d)
        d["axes"] = {n: v for n, v in d["axes"]}
        if validate:
            return cls(**d)
        spec = object.__new__(cls)
        for f in dataclasses.fields(cls):
            value = d.get(f.name, f.default)
            if f.name == "axes":
                value = {n: _canonical_axis(n, v) for n, v in value.items()}
            object.__setattr__(spec, f.name, value)
        return spec

    def __eq__(self, other):
        if not isinstance(other, SweepSpec):
            return NotImplemented
        return json.dumps(self.to_dict()) == json.dumps(other.to_dict())

    __hash__ = None
