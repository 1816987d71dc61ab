"""A structure-of-arrays engine for fixed-base trees of hinge joints ("chain").

The same physics as MJX's smooth dynamics for the arms this package simulates — forward
kinematics, the site Jacobian, M(q) (with armature), the RNE bias b(q, v) = C(q, v)v + G(q),
J̇v, joint damping/springs, torque motors and MuJoCo's semi-implicit Euler step (damping
implicit, ``eulerdamp``) — written link by link in scalar arithmetic. The model's
constants are Python floats folded in at trace time (a zero offset or an axis-aligned hinge
emits no operation); every traced quantity is a scalar, so under ``jax.vmap`` it is one
``[batch]`` vector and XLA fuses a control period into a few vectorised loops instead of
MJX's gathers, scatters and small batched matrix products over whole ``Data`` arrays.

Formulation (world frame; link i carries hinge i with world axis a_i through anchor o_i,
com c_i, mass m_i, world inertia I_i about c_i; ``p(i)`` its parent link):

* Jacobian of a point x on link L: column of dof i ∈ anc(L) is a_i × (x − o_i).
* M = Σ_b m_b J_{c_b}ᵀJ_{c_b} + J_{ω_b}ᵀ I_b J_{ω_b} (+ armature), the com Jacobians' sum.
* RNE (q̈ = 0): ω_i = ω_p + a_i w_i, α_i = α_p + ω_p × a_i w_i, com acceleration
  a_i = a_{o_i} + α_i × (c_i − o_i) + ω_i × (ω_i × (c_i − o_i)) with the world's a = −g;
  backwards f_i = m_i a_i + Σ f_child, n_i = I_i α_i + ω_i × I_i ω_i
  + Σ [n_child + (c_child − c_i) × f_child], τ_i = a_i · (n_i + (c_i − o_i) × f_i).
* G_i = −a_i · ((Σ_{b∈sub(i)} m_b (c_b − o_i)) × g), closed form.
* J̇v = Σ_i v_i [(ω_i × a_i) × (x − o_i) + a_i × (ẋ − ȯ_i)] along q̇.

Bodies without a joint are merged into their parent link at build time (mass, com and
inertia combined exactly); a body welded to the world contributes nothing. ``spec(m)``
raises ``ValueError`` naming what a model has that this engine does not cover (a ball,
slide or free joint, tendons, equality constraints, gravity compensation, fluid forces,
non-motor actuators); ``supports(m)`` is the same test as a bool. Oracle-tested against
MJX, MuJoCo C and Pinocchio (``tests/test_chain_engine.py``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ..core import trig
from . import linalg

__all__ = ["ChainData", "Spec", "clear_cache", "pose_at", "site_pose", "spec", "supports"]

# Model constants closer than this to 0 or ±1 (e.g. cos(π/2) = 6e-17 from a URDF's rpy)
# are snapped, so that they fold away; a change of ≤ 1e-14 in a unit rotation or an
# offset, far below the 1e-9 that the engine is held to against MJX.
SNAP = 1e-14


# ------------------------------------------------------------ trace-time scalar algebra
# Operands are Python floats (model constants, folded) or traced scalars.


def _c(x) -> bool:
    return isinstance(x, float)


def add(a, b):
    if _c(a) and a == 0.0:
        return b
    if _c(b) and b == 0.0:
        return a
    return a + b


def sub(a, b):
    if _c(b) and b == 0.0:
        return a
    if _c(a) and a == 0.0:
        return -b
    return a - b


def mul(a, b):
    if _c(a) and _c(b):
        return a * b
    if _c(b):
        a, b = b, a
    if _c(a):
        if a == 0.0:
            return 0.0
        if a == 1.0:
            return b
        if a == -1.0:
            return -b
    return a * b


def total(xs):
    return functools.reduce(add, xs, 0.0)


def vadd(a, b):
    return tuple(add(x, y) for x, y in zip(a, b, strict=True))


def vsub(a, b):
    return tuple(sub(x, y) for x, y in zip(a, b, strict=True))


def scale(s, v):
    return tuple(mul(s, x) for x in v)


def dot(a, b):
    return total(mul(x, y) for x, y in zip(a, b, strict=True))


def cross(a, b):
    return (
        sub(mul(a[1], b[2]), mul(a[2], b[1])),
        sub(mul(a[2], b[0]), mul(a[0], b[2])),
        sub(mul(a[0], b[1]), mul(a[1], b[0])),
    )


def matvec(A, v):
    return tuple(dot(row, v) for row in A)


def matmul(A, B):
    cols = tuple(zip(*B, strict=True))
    return tuple(tuple(dot(row, col) for col in cols) for row in A)


def transpose(A):
    return tuple(zip(*A, strict=True))


_I3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
_O3 = (0.0, 0.0, 0.0)


def hinge_rotation(axis, c, s):
    """R = c·I + s·[a]× + (1 − c)·aaᵀ for a constant unit axis a (3-tuple of floats) and
    traced c = cos θ, s = sin θ; an axis along ±e_k keeps row and column k exact."""
    K = ((0.0, -axis[2], axis[1]), (axis[2], 0.0, -axis[0]), (-axis[1], axis[0], 0.0))
    omc = sub(1.0, c)
    k_aligned = [k for k in range(3) if abs(axis[k]) == 1.0]
    R = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(3):
            if k_aligned and k_aligned[0] in (i, j):
                R[i][j] = 1.0 if i == j else 0.0
                continue
            R[i][j] = add(add(c if i == j else 0.0, mul(s, K[i][j])), mul(omc, axis[i] * axis[j]))
    return tuple(tuple(r) for r in R)


# ------------------------------------------------------------------------- the model


class Link(NamedTuple):
    """One hinge link; constants in the frame of the link (after its joint's rotation),
    like MuJoCo's body frame. ``R0``/``x0``: the pre-joint frame in the parent link's
    frame; ``axis``/``anchor``: the hinge (jnt_axis, jnt_pos); ``mass``, ``com``,
    ``inertia`` (3 × 3 about the com) after merging the welded bodies."""

    parent: int  # index into Spec.links, -1 = the world
    qadr: int
    dof: int
    qpos0: float
    R0: tuple
    x0: tuple
    axis: tuple
    anchor: tuple
    mass: float
    com: tuple
    inertia: tuple


@dataclass(frozen=True)
class Spec:
    """The constants of a tree of hinge links (hashable, static). ``site_link``: the
    link carrying each site (-1: welded to the world), ``site_pos`` in its frame and
    ``site_R`` its orientation there (3 × 3)."""

    nq: int
    nv: int
    links: tuple
    site_link: tuple
    site_pos: tuple
    armature: tuple
    damping: tuple
    stiffness: tuple
    springref: tuple
    actuators: tuple  # (dof, gear·gain, (lo, hi) or None) per actuator
    gravity: tuple
    eulerdamp: bool
    site_R: tuple = ()

    def ancestors(self, i: int) -> tuple:
        """Link indices from the root to link i (inclusive)."""
        out = []
        while i >= 0:
            out.append(i)
            i = self.links[i].parent
        return tuple(reversed(out))

    @functools.cached_property
    def children(self) -> tuple:
        ch = [[] for _ in self.links]
        for i, ln in enumerate(self.links):
            if ln.parent >= 0:
                ch[ln.parent].append(i)
        return tuple(tuple(c) for c in ch)

    @functools.cached_property
    def subtree(self) -> tuple:
        return tuple(
            tuple(b for b in range(len(self.links)) if i in self.ancestors(b))
            for i in range(len(self.links))
        )


def _snap(x) -> tuple:
    x = np.asarray(x, np.float64)
    x = np.where(np.abs(x) < SNAP, 0.0, x)
    x = np.where(np.abs(np.abs(x) - 1.0) < SNAP, np.sign(x), x)
    if x.ndim == 1:
        return tuple(float(v) for v in x)
    return tuple(tuple(float(v) for v in row) for row in x)


def _quat2mat(q) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, np.float64) / np.linalg.norm(q))
    return out.reshape(3, 3)


def _unsupported(m) -> list[str]:
    """What ``m`` has that the chain engine does not implement (empty: supported)."""
    why = []
    jt = np.asarray(m.jnt_type)
    if np.any(jt != mujoco.mjtJoint.mjJNT_HINGE):
        why.append("a joint that is not a hinge (jnt_type)")
    if np.any(np.asarray(m.body_jntnum) > 1):
        why.append("a body with more than one joint")
    if int(m.ntendon):
        why.append("tendons")
    if int(m.neq):
        why.append("equality constraints")
    if np.any(np.asarray(m.body_gravcomp) != 0):
        why.append("gravity compensation (body_gravcomp)")
    if np.any(np.asarray(m.opt.wind) != 0) or float(m.opt.density) or float(m.opt.viscosity):
        why.append("fluid forces (opt.wind/density/viscosity)")
    if int(m.opt.integrator) != mujoco.mjtIntegrator.mjINT_EULER:
        why.append("an integrator other than Euler")
    nu = int(m.nu)
    if nu:
        if np.any(np.asarray(m.actuator_trntype) != mujoco.mjtTrn.mjTRN_JOINT):
            why.append("an actuator that does not drive a joint")
        if np.any(np.asarray(m.actuator_dyntype) != mujoco.mjtDyn.mjDYN_NONE):
            why.append("actuator dynamics")
        if np.any(np.asarray(m.actuator_gaintype) != mujoco.mjtGain.mjGAIN_FIXED):
            why.append("a non-fixed actuator gain")
        bias = np.asarray(m.actuator_biasprm)[:, :3]
        if np.any(np.asarray(m.actuator_biastype) != mujoco.mjtBias.mjBIAS_NONE) and np.any(
            bias != 0
        ):
            why.append("an actuator bias")
        if np.any(np.asarray(m.actuator_forcelimited)):
            why.append("actuator force limits")
    return why


def supports(m) -> bool:
    """Whether the chain engine covers model ``m`` (an ``mjx.Model`` or ``MjModel``)."""
    return not _unsupported(m)


_SPECS: dict = {}  # id(model) -> (model, Spec); the model kept so that its id stays unique


def clear_cache() -> None:
    """Forget the cached ``Spec`` of every model (``engine.clear_cache`` calls this)."""
    _SPECS.clear()


def spec(m) -> Spec:
    """The chain ``Spec`` of model ``m`` (cached per model object).

    Raises ``ValueError`` if ``m`` has something the engine does not implement."""
    hit = _SPECS.get(id(m))
    if hit is not None and hit[0] is m:
        return hit[1]
    why = _unsupported(m)
    if why:
        raise ValueError(
            "engine 'chain' covers fixed-base trees of hinge joints driven by torque motors; "
            f"this model has {', '.join(why)}: use engine='mjx'"
        )
    s = _build(m)
    _SPECS[id(m)] = (m, s)
    return s


def _build(m) -> Spec:
    A = functools.partial(np.asarray, dtype=np.float64)
    parent = np.asarray(m.body_parentid)
    jntnum, jntadr = np.asarray(m.body_jntnum), np.asarray(m.body_jntadr)
    body_pos, body_quat = A(m.body_pos), A(m.body_quat)
    ipos, iquat, mass, inertia = A(m.body_ipos), A(m.body_iquat), A(m.body_mass), A(m.body_inertia)
    # frame[b] = (link, R, x): body b's frame in the frame of the link it moves with.
    frame = {0: (-1, np.eye(3), np.zeros(3))}
    raw = []  # per link: dict of numpy constants
    for b in range(1, int(m.nbody)):
        lk, Rp, xp = frame[parent[b]]
        R = Rp @ _quat2mat(body_quat[b])
        x = xp + Rp @ body_pos[b]
        if jntnum[b] == 1:
            j = int(jntadr[b])
            raw.append(
                dict(
                    parent=lk,
                    qadr=int(np.asarray(m.jnt_qposadr)[j]),
                    dof=int(np.asarray(m.jnt_dofadr)[j]),
                    qpos0=float(A(m.qpos0)[np.asarray(m.jnt_qposadr)[j]]),
                    R0=R,
                    x0=x,
                    axis=A(m.jnt_axis)[j],
                    anchor=A(m.jnt_pos)[j],
                    m=0.0,
                    h=np.zeros(3),
                    I=np.zeros((3, 3)),  # about the link frame's origin
                )
            )
            lk, R, x = len(raw) - 1, np.eye(3), np.zeros(3)
        frame[b] = (lk, R, x)
        if lk < 0 or mass[b] == 0:
            continue
        Ri = R @ _quat2mat(iquat[b])
        c = x + R @ ipos[b]
        r = raw[lk]
        r["m"] += mass[b]
        r["h"] = r["h"] + mass[b] * c
        r["I"] = (
            r["I"]
            + Ri @ np.diag(inertia[b]) @ Ri.T
            + mass[b] * (c @ c * np.eye(3) - np.outer(c, c))
        )
    links = []
    for r in raw:
        mk = r["m"]
        com = r["h"] / mk if mk > 0 else np.zeros(3)
        Ic = r["I"] - mk * (com @ com * np.eye(3) - np.outer(com, com))
        links.append(
            Link(
                parent=r["parent"],
                qadr=r["qadr"],
                dof=r["dof"],
                qpos0=r["qpos0"],
                R0=_snap(r["R0"]),
                x0=_snap(r["x0"]),
                axis=_snap(r["axis"]),
                anchor=_snap(r["anchor"]),
                mass=float(mk),
                com=_snap(com),
                inertia=_snap(0.5 * (Ic + Ic.T)),
            )
        )
    site_link, site_pos, site_R = [], [], []
    for sb, sp, sq in zip(np.asarray(m.site_bodyid), A(m.site_pos), A(m.site_quat), strict=True):
        lk, R, x = frame[int(sb)]
        site_link.append(lk)
        site_pos.append(_snap(x + R @ sp))
        site_R.append(_snap(R @ _quat2mat(sq)))
    flags = int(m.opt.disableflags)
    dis = mujoco.mjtDisableBit
    nv = int(m.nv)
    damping = A(m.dof_damping) * (0.0 if flags & dis.mjDSBL_DAMPER else 1.0)
    stiffness = np.zeros(nv)
    springref = np.zeros(nv)
    for lk in links:
        j = int(np.asarray(m.dof_jntid)[lk.dof])
        if not flags & dis.mjDSBL_SPRING:
            stiffness[lk.dof] = float(A(m.jnt_stiffness)[j])
        springref[lk.dof] = float(A(m.qpos_spring)[lk.qadr])
    acts = []
    gear, gain = A(m.actuator_gear), A(m.actuator_gainprm)
    for k in range(int(m.nu)):
        j = int(np.asarray(m.actuator_trnid)[k, 0])
        lim = None
        if np.asarray(m.actuator_ctrllimited)[k] and not flags & dis.mjDSBL_CLAMPCTRL:
            lim = tuple(float(v) for v in A(m.actuator_ctrlrange)[k])
        acts.append((int(np.asarray(m.jnt_dofadr)[j]), float(gear[k, 0] * gain[k, 0]), lim))
    if flags & dis.mjDSBL_ACTUATION:
        acts = []
    grav = np.zeros(3) if flags & dis.mjDSBL_GRAVITY else A(m.opt.gravity)
    return Spec(
        nq=int(m.nq),
        nv=nv,
        links=tuple(links),
        site_link=tuple(site_link),
        site_pos=tuple(site_pos),
        armature=tuple(float(v) for v in A(m.dof_armature)),
        damping=tuple(float(v) for v in damping),
        stiffness=tuple(float(v) for v in stiffness),
        springref=tuple(float(v) for v in springref),
        actuators=tuple(acts),
        gravity=_snap(grav),
        eulerdamp=not flags & dis.mjDSBL_EULERDAMP and bool(np.any(damping > 0)),
        site_R=tuple(site_R),
    )


# ------------------------------------------------------------------ the computations


class ChainData(NamedTuple):
    """The position stage of one state: q (nq,), qd (nv,) and, per link, the world
    rotation R, origin x, hinge axis a, anchor o, com c and inertia I about c (nested
    tuples of traced scalars), and the plant's RNE bias b(q, q̇) (nv,)."""

    q: jax.Array
    qd: jax.Array
    R: tuple
    x: tuple
    a: tuple
    o: tuple
    c: tuple
    I: tuple
    bias: jax.Array | None = None  # b(q, q̇) (nv,), filled by ``stages``


def joint_sincos(s: Spec, q):
    """(sin θ, cos θ) (nq,) of the joint angles θ = q − qpos0 (``trig``, vectorised)."""
    q0 = [0.0] * s.nq
    for ln in s.links:
        q0[ln.qadr] = ln.qpos0
    th = q - jnp.asarray(q0, q.dtype) if any(q0) else q
    return trig.sincos(th)


def kinematics(s: Spec, q, qd, sin_th, cos_th) -> ChainData:
    """Forward kinematics and world inertias of every link at q (nq,), given
    ``joint_sincos(s, q)``."""
    R, x, a, o, c, Iw = [], [], [], [], [], []
    for ln in s.links:
        Rp, xp = (_I3, _O3) if ln.parent < 0 else (R[ln.parent], x[ln.parent])
        Rpre = matmul(Rp, ln.R0)
        xpre = vadd(xp, matvec(Rp, ln.x0))
        Ri = matmul(Rpre, hinge_rotation(ln.axis, cos_th[ln.qadr], sin_th[ln.qadr]))
        oi = vadd(xpre, matvec(Rpre, ln.anchor))
        xi = vsub(oi, matvec(Ri, ln.anchor))
        R.append(Ri)
        x.append(xi)
        a.append(matvec(Rpre, ln.axis))
        o.append(oi)
        c.append(vadd(xi, matvec(Ri, ln.com)))
        Iw.append(matmul(matmul(Ri, ln.inertia), transpose(Ri)))
    return ChainData(
        q=q, qd=qd, R=tuple(R), x=tuple(x), a=tuple(a), o=tuple(o), c=tuple(c), I=tuple(Iw)
    )


def _stack(v, dtype):
    return jnp.stack([jnp.asarray(e, dtype) for e in v])


def site(s: Spec, d: ChainData, sid: int):
    """Site position p (3,) [m] and translational Jacobian J (3, nv)."""
    dtype = d.qd.dtype
    lk = s.site_link[sid]
    if lk < 0:
        return _stack(s.site_pos[sid], dtype), jnp.zeros((3, s.nv), dtype)
    p = vadd(d.x[lk], matvec(d.R[lk], s.site_pos[sid]))
    cols = [_O3] * s.nv
    for i in s.ancestors(lk):
        cols[s.links[i].dof] = cross(d.a[i], vsub(p, d.o[i]))
    J = [[cols[k][r] for k in range(s.nv)] for r in range(3)]
    return _stack(p, dtype), jnp.stack([_stack(row, dtype) for row in J])


def site_pose(s: Spec, d: ChainData, sid: int):
    """The site's pose and geometric Jacobian: p (3,) [m], R (3, 3) (the site frame, its own
    rotation offset ``site_R`` included), J_p (3, nv) and J_r (3, nv) (column of dof i ∈
    anc: a_i, the world hinge axis; MuJoCo's jacp, jacr)."""
    dtype = d.qd.dtype
    lk = s.site_link[sid]
    p, Jp = site(s, d, sid)
    if lk < 0:
        R = jnp.stack([_stack(row, dtype) for row in s.site_R[sid]])
        return p, R, Jp, jnp.zeros((3, s.nv), dtype)
    R = matmul(d.R[lk], s.site_R[sid])
    cols = [_O3] * s.nv
    for i in s.ancestors(lk):
        cols[s.links[i].dof] = d.a[i]
    Jr = [[cols[k][r] for k in range(s.nv)] for r in range(3)]
    R = jnp.stack([_stack(row, dtype) for row in R])
    return p, R, Jp, jnp.stack([_stack(row, dtype) for row in Jr])


def pose_at(s: Spec, sid: int, q):
    """``site_pose`` at configuration q (nq,) from the kinematics alone: a pure function of
    q for ``jax.jvp``. -> (p (3,), R (3, 3), J_p (3, nv), J_r (3, nv))"""
    d = kinematics(s, q, jnp.zeros(s.nv, q.dtype), *joint_sincos(s, q))
    return site_pose(s, d, sid)


def mass_matrix(s: Spec, d: ChainData):
    """M(q) (nv, nv) [kg·m²], armature on the diagonal."""
    nv = s.nv
    M = [[0.0] * nv for _ in range(nv)]
    for b, ln in enumerate(s.links):
        anc = s.ancestors(b)
        jv = [cross(d.a[i], vsub(d.c[b], d.o[i])) for i in anc]
        Ia = [matvec(d.I[b], d.a[i]) for i in anc]
        for u, i in enumerate(anc):
            for w in range(u, len(anc)):
                k = anc[w]
                val = add(mul(ln.mass, dot(jv[u], jv[w])), dot(d.a[i], Ia[w]))
                di, dk = sorted((s.links[i].dof, s.links[k].dof))
                M[di][dk] = add(M[di][dk], val)
    for i in range(nv):
        M[i][i] = add(M[i][i], s.armature[i])
    dtype = d.qd.dtype
    rows = [[M[min(i, k)][max(i, k)] for k in range(nv)] for i in range(nv)]
    return jnp.stack([_stack(row, dtype) for row in rows])


def rne(s: Spec, d: ChainData, w, gravity: bool):
    """b(q, w) = C(q, w)w (+ G(q) if ``gravity``) by Newton–Euler with q̈ = 0. w (nv,)."""
    ws = [w[i] for i in range(s.nv)]
    g0 = tuple(-v for v in s.gravity) if gravity else _O3
    n_links = len(s.links)
    om, al, ac = [None] * n_links, [None] * n_links, [None] * n_links
    for i, ln in enumerate(s.links):
        wa = scale(ws[ln.dof], d.a[i])
        if ln.parent < 0:
            om_p, al_p, a_o = _O3, _O3, g0
        else:
            p = ln.parent
            om_p, al_p = om[p], al[p]
            r = vsub(d.o[i], d.c[p])
            a_o = vadd(vadd(ac[p], cross(al_p, r)), cross(om_p, cross(om_p, r)))
        om[i] = vadd(om_p, wa)
        al[i] = vadd(al_p, cross(om_p, wa))
        r = vsub(d.c[i], d.o[i])
        ac[i] = vadd(vadd(a_o, cross(al[i], r)), cross(om[i], cross(om[i], r)))
    f, n = [None] * n_links, [None] * n_links
    tau = [0.0] * s.nv
    for i in reversed(range(n_links)):
        ln = s.links[i]
        fi = scale(ln.mass, ac[i])
        ni = vadd(matvec(d.I[i], al[i]), cross(om[i], matvec(d.I[i], om[i])))
        for ch in s.children[i]:
            fi = vadd(fi, f[ch])
            ni = vadd(ni, vadd(n[ch], cross(vsub(d.c[ch], d.c[i]), f[ch])))
        f[i], n[i] = fi, ni
        tau[ln.dof] = dot(d.a[i], vadd(ni, cross(vsub(d.c[i], d.o[i]), fi)))
    return _stack(tau, d.qd.dtype)


def gravity(s: Spec, d: ChainData):
    """G(q) = b(q, 0) (nv,) [N·m] in closed form from the subtrees' first moments."""
    tau = [0.0] * s.nv
    for i, ln in enumerate(s.links):
        h = _O3
        for b in s.subtree[i]:
            h = vadd(h, scale(s.links[b].mass, vsub(d.c[b], d.o[i])))
        tau[ln.dof] = mul(-1.0, dot(d.a[i], cross(h, s.gravity)))
    return _stack(tau, d.qd.dtype)


def _link_rates(s: Spec, d: ChainData):
    """Per link along q̇: ω_i (world angular velocity) and ȯ_i (velocity of its anchor)."""
    qd = [d.qd[i] for i in range(s.nv)]
    n_links = len(s.links)
    om, vo = [None] * n_links, [None] * n_links
    for i, ln in enumerate(s.links):
        if ln.parent < 0:
            om_p, vo[i] = _O3, _O3
        else:
            p = ln.parent
            om_p = om[p]
            vo[i] = vadd(vo[p], cross(om_p, vsub(d.o[i], d.o[p])))
        om[i] = vadd(om_p, scale(qd[ln.dof], d.a[i]))
    return om, vo


def jdot_times(s: Spec, d: ChainData, sid: int, v):
    """J̇(q, q̇)·v (3,) of the site's translational Jacobian along q̇; v (nv,)."""
    lk = s.site_link[sid]
    dtype = d.qd.dtype
    if lk < 0:
        return jnp.zeros(3, dtype)
    vs = [v[i] for i in range(s.nv)]
    om, vo = _link_rates(s, d)
    p = vadd(d.x[lk], matvec(d.R[lk], s.site_pos[sid]))
    pdot = vadd(vo[lk], cross(om[lk], vsub(p, d.o[lk])))
    out = _O3
    for i in s.ancestors(lk):
        col = vadd(cross(cross(om[i], d.a[i]), vsub(p, d.o[i])), cross(d.a[i], vsub(pdot, vo[i])))
        out = vadd(out, scale(vs[s.links[i].dof], col))
    return _stack(out, dtype)


def jac_dot(s: Spec, d: ChainData, sid: int):
    """J̇_p, J̇_r (3, nv) of the site's geometric Jacobian along q̇, per column of dof
    i ∈ anc: ȧ_i = ω_i × a_i, d/dt[a_i × (p − o_i)] = ȧ_i × (p − o_i) + a_i × (ṗ − ȯ_i)."""
    lk = s.site_link[sid]
    dtype = d.qd.dtype
    if lk < 0:
        return jnp.zeros((3, s.nv), dtype), jnp.zeros((3, s.nv), dtype)
    om, vo = _link_rates(s, d)
    p = vadd(d.x[lk], matvec(d.R[lk], s.site_pos[sid]))
    pdot = vadd(vo[lk], cross(om[lk], vsub(p, d.o[lk])))
    cp, cr = [_O3] * s.nv, [_O3] * s.nv
    for i in s.ancestors(lk):
        a_dot = cross(om[i], d.a[i])
        k = s.links[i].dof
        cp[k] = vadd(cross(a_dot, vsub(p, d.o[i])), cross(d.a[i], vsub(pdot, vo[i])))
        cr[k] = a_dot
    return tuple(
        jnp.stack([_stack([cols[k][r] for k in range(s.nv)], dtype) for r in range(3)])
        for cols in (cp, cr)
    )


def actuation(s: Spec, u):
    """qfrc_actuator (nv,) from ctrl u (nu,): gear·gain·u, ctrl clamped where limited."""
    out = [0.0] * s.nv
    for k, (dof, g, lim) in enumerate(s.actuators):
        uk = u[k] if lim is None else jnp.clip(u[k], lim[0], lim[1])
        out[dof] = add(out[dof], mul(g, uk))
    return _stack(out, u.dtype)


def passive(s: Spec, d: ChainData):
    """qfrc_passive (nv,): −damping·q̇ − stiffness·(q − q_spring)."""
    out = [0.0] * s.nv
    for ln in s.links:
        i = ln.dof
        val = mul(-s.damping[i], d.qd[i])
        val = sub(val, mul(s.stiffness[i], sub(d.q[ln.qadr], s.springref[i])))
        out[i] = val
    return _stack(out, d.qd.dtype)


def stages(s: Spec, q, qd, sin_th, cos_th) -> ChainData:
    """The position stage at (q, q̇) and the plant's bias b(q, q̇) = C(q, q̇)q̇ + G(q);
    ``sin_th``, ``cos_th`` from ``joint_sincos(s, q)``."""
    d = kinematics(s, q, qd, sin_th, cos_th)
    return d._replace(bias=rne(s, d, qd, gravity=True))


def coriolis_times(s: Spec, d: ChainData, v):
    """C(q, q̇)v by polarisation, ¼[b₀(q̇ + v) − b₀(q̇ − v)] with b₀ = C(q, w)w (the same
    definition as the MJX engine's, without the gravity that cancels). v (nv,)."""
    return 0.25 * (rne(s, d, d.qd + v, False) - rne(s, d, d.qd - v, False))


def step(s: Spec, d: ChainData, u, qfrc_applied, M, L, h, damping=None):
    """One semi-implicit Euler step of MuJoCo (damping implicit unless ``eulerdamp`` is
    disabled): M q̈ = passive − b + actuation + applied, q̇' = q̇ + h q̈, q' = q + h q̇'.
    M (nv, nv) and its Cholesky factor L; h: the physics step [s]; ``damping`` (nv,)
    [N·m·s/rad]: a further diagonal integrated implicitly, (M + h·diag) q̈ = f, whose
    explicit force is already in ``qfrc_applied`` (the plant's friction slope,
    ``core.plant``). -> (q', q̇')"""
    f = passive(s, d) - d.bias + actuation(s, u) + qfrc_applied
    diag = jnp.asarray(s.damping, d.qd.dtype) if s.eulerdamp else None
    if damping is not None:
        diag = damping if diag is None else diag + damping
    if diag is not None:
        L = linalg.cholesky(M + jnp.diag(h * diag))
    qacc = linalg.cho_solve(L, f)
    qd = d.qd + qacc * h
    return d.q + qd * h, qd
