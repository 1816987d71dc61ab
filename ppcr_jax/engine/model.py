"""Per-step model quantities of a fixed-base arm from MJX's engine stages.

At the start of a control period the engine's position and velocity stages run once
(kinematics, com, composite inertia, com velocities, RNE bias, ``stages``); the
controller reads the quantities of that state — site position and Jacobian (``site_jac``),
``mjx.full_m``, J̇v (``jdot_times``), C(q, q̇)v by polarisation of the RNE bias
(``coriolis_times``), G(q) in closed form (``gravity``) — and the same pass is then finished
(``finish``: actuation, acceleration, integration). No second forward pass per step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ..core import checks
from . import linalg
from ._mjx import mjx

__all__ = [
    "coriolis_times",
    "finish",
    "gravity",
    "jac_dot",
    "jdot_times",
    "make_model",
    "site_id",
    "pose_at",
    "site_jac",
    "site_pose",
    "stages",
]


def make_model(
    mj_model: mujoco.MjModel, dtype=None, dt: float | None = None, substeps=1, device=None
):
    """``mjx.put_model`` with float leaves cast to ``dtype`` (default: JAX's default float).

    Args:
      mj_model: MuJoCo C model (e.g. ``robots.get("arm3").load()``); not modified.
      dtype: jnp.float32 or jnp.float64 (the latter needs x64 enabled).
      dt: control period [s]; sets ``opt.timestep = dt/substeps`` if given.
      device: where the model's arrays live (default: ``jax.devices()[0]``; in a
        multi-process run pass one of this process's ``jax.local_devices()``).
    """
    if not mj_model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT:
        raise ValueError(
            'mj_model must disable constraints (<option><flag constraint="disable"/>): '
            "the closed loop integrates the unconstrained acceleration qacc_smooth"
        )
    if dt is not None:
        checks.positive("dt", dt)
        mj_model = _copy_model(mj_model)
        mj_model.opt.timestep = float(dt) / int(substeps)
    m = mjx.put_model(mj_model, device=device)
    dtype = jnp.dtype(dtype or jnp.result_type(float))

    def cast(x):
        if isinstance(x, jax.Array | np.ndarray) and jnp.issubdtype(x.dtype, jnp.floating):
            x = x.astype(dtype) if isinstance(x, jax.Array) else np.asarray(x, dtype)
            return jax.device_put(x, device) if device is not None else jnp.asarray(x)
        return x

    return jax.tree_util.tree_map(cast, m)


def _copy_model(mj_model):
    import copy

    return copy.copy(mj_model)


def site_jac(m, d, sid, bid):
    p = d.site_xpos[sid]
    jacp, _ = mjx.jac(m, d, p, bid)
    return p, jacp.T  # (3,), (3, nv)


def site_pose(m, d, sid, bid):
    """The site's pose and geometric Jacobian from the position stage: p (3,) [m] (site_xpos),
    R (3, 3) (site_xmat: the site frame, its own quat offset included), J_p (3, nv) and
    J_r (3, nv) (mj_jacSite's jacp, jacr: world-frame linear and angular velocity per q̇)."""
    p = d.site_xpos[sid]
    jacp, jacr = mjx.jac(m, d, p, bid)
    return p, jnp.reshape(d.site_xmat[sid], (3, 3)), jacp.T, jacr.T


def pose_at(m, d, sid, bid, q):
    """``site_pose`` at an arbitrary configuration q (nq,) (kinematics + com only): a pure
    function of q for ``jax.jvp``. -> (p (3,), R (3, 3), J_p (3, nv), J_r (3, nv))"""
    from mujoco.mjx._src import smooth

    dq = d.replace(qpos=q)
    dq = smooth.kinematics(m, dq)
    dq = smooth.com_pos(m, dq)
    return site_pose(m, dq, sid, bid)


def bias(m, d, qvel):
    """RNE bias b(q, v) = C(q, v)v + G(q) at the current q and an arbitrary velocity v."""
    from mujoco.mjx._src import smooth

    dv = d.replace(qvel=qvel)
    dv = smooth.com_vel(m, dv)
    return smooth.rne(m, dv).qfrc_bias


def gravity(m, d):
    """G(q) = b(q, 0) in closed form from the position stage (no RNE pass): the gravity
    wrench of the subtree of each dof's body, taken about the point its cdof refers to
    (the subtree com of the body's root), paired with cdof = [ω; v]:
    G_i = −cdof_i · [(c_i − o_i) × M_i g; M_i g] with M_i, c_i the subtree mass and com.
    Equals ``bias(m, d, 0)`` to round-off (oracle-tested against mj_rne). -> (nv,)"""
    b = np.asarray(m.dof_bodyid)
    root = np.asarray(m.body_rootid)[b]
    f = m.body_subtreemass[b][:, None] * m.opt.gravity  # (nv, 3) [N]
    tau = jnp.cross(d.subtree_com[b] - d.subtree_com[root], f)  # (nv, 3) [N·m]
    return -(jnp.sum(d.cdof[:, :3] * tau, axis=1) + jnp.sum(d.cdof[:, 3:] * f, axis=1))


def coriolis_times(m, d, v):
    """C(q, q̇)v by polarisation of the RNE bias, ¼[b(q, q̇ + v) − b(q, q̇ − v)] (gravity
    cancels; the Christoffel C, for which Ṁ − 2C is skew). Both biases in one vmapped
    RNE pass. v (nv,) -> (nv,)"""
    b = jax.vmap(lambda w: bias(m, d, w))(jnp.stack([d.qvel + v, d.qvel - v]))
    return 0.25 * (b[0] - b[1])


def jac_times(m, d, sid, bid, q, v):
    """J(q)·v for an arbitrary configuration q (kinematics + com only)."""
    from mujoco.mjx._src import smooth

    dq = d.replace(qpos=q)
    dq = smooth.kinematics(m, dq)
    dq = smooth.com_pos(m, dq)
    return site_jac(m, dq, sid, bid)[1] @ v


def jdot_times(m, d, sid, bid, v, how: str):
    """J̇(q, q̇)·v at the current state (nv,) -> (3,); ``how`` one of ``JDOTS``."""
    if how == "mjx":
        from mujoco.mjx._src import support

        return support.jac_dot(m, d, d.site_xpos[sid], bid)[0].T @ v
    return jax.jvp(lambda q: jac_times(m, d, sid, bid, q, v), (d.qpos,), (d.qvel,))[1]


def jac_dot(m, d, sid, bid, how: str):
    """J̇_p, J̇_r (3, nv) of the site's geometric Jacobian along q̇ at the current state:
    ``mjx``'s jac_dot (from cdof_dot) or, ``how="jvp"``, ``jax.jvp`` of q ↦ (J_p, J_r)."""
    if how == "mjx":
        from mujoco.mjx._src import support

        jacp, jacr = support.jac_dot(m, d, d.site_xpos[sid], bid)
        return jacp.T, jacr.T
    return jax.jvp(lambda q: pose_at(m, d, sid, bid, q)[2:], (d.qpos,), (d.qvel,))[1]


def stages(m, d, patch=None):
    """The stages of MJX's ``fwd_position`` that a contact-free, camera-free arm needs
    (kinematics, com, [tendons], composite inertia, transmission — not ``factor_m``: M is
    factorised by ``linalg.cholesky``; not collision/constraint: the closed loop integrates
    ``qacc_smooth``, and the assets disable contacts and constraints), then
    ``fwd_velocity``. Skipping the no-op stages measured 1.4× the env-steps/s (arm3).
    ``patch``: an optional ``Data -> Data`` applied after ``com_pos`` (the perturbed
    plant's inertias, ``engine.plant``)."""
    from mujoco.mjx._src import smooth

    d = smooth.kinematics(m, d)
    d = smooth.com_pos(m, d)
    if patch is not None:
        d = patch(d)
    if m.ntendon:
        d = smooth.tendon(m, d)
    d = smooth.crb(m, d)
    if m.ntendon:
        d = smooth.tendon_armature(m, d)
    d = smooth.transmission(m, d)
    return mjx.fwd_velocity(m, d)


def finish(m, d, u, qfrc_applied, L, M=None, damping=None):
    """Actuate, apply ``qfrc_applied`` (nv,) (e.g. JᵀF of a force F at the site), solve
    M q̈ = f with M = LLᵀ, and integrate one semi-implicit Euler step (MJX's
    ``fwd_actuation``, ``euler``). ``damping`` (nv,) [N·m·s/rad], with the dense M: a
    further diagonal integrated implicitly, (M + h·diag) q̈ = f, as ``chain.step``."""
    d = d.replace(ctrl=u, qfrc_applied=qfrc_applied)
    d = mjx.fwd_actuation(m, d)
    f = d.qfrc_passive - d.qfrc_bias + d.qfrc_actuator + d.qfrc_applied  # no xfrc
    d = d.replace(qfrc_smooth=f, qacc_smooth=linalg.cho_solve(L, f))
    d = d.replace(qacc=d.qacc_smooth)
    if damping is not None:
        off = mujoco.mjtDisableBit.mjDSBL_EULERDAMP
        if not m.opt.disableflags & off:  # the model's own damping, implicit in euler
            damping = damping + m.dof_damping
        Lh = linalg.cholesky(M + jnp.diag(m.opt.timestep * damping))
        d = d.replace(qacc=linalg.cho_solve(Lh, f))
        m = m.replace(opt=m.opt.replace(disableflags=m.opt.disableflags | off))
    return mjx.euler(m, d)


def site_id(m, name: str) -> int:
    from mujoco.mjx._src import support

    sid = support.name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
    if sid < 0:
        raise ValueError(f"site {name!r} not found in the model")
    return sid
