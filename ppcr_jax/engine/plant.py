"""The perturbed plant's inertias on either engine: a payload at the end-effector site,
per-link mass/inertia scales and added armature (``core.plant.Plant``), as traced data.

``perturb(eng, payload, scale, armature)`` returns an engine of the same interface as
``eng`` (``backends``) whose M(q), b(q, q̇), G(q) and C(q, q̇)v include them; the
kinematics are the model's (a payload does not move the site). Two implementations, so
that each checks the other and both are checked against MuJoCo C (whose oracle instead
rewrites the site body's inertial and calls ``mj_setConst``):

* ``chain``: a copy of the ``chain.Spec`` whose links' mass, com and inertia are traced
  scalars — scaled, and the payload merged into the site's link by the parallel-axis
  theorem — so the engine's link-by-link arithmetic runs unchanged on them.
* ``mjx``: the composite-inertia rows ``cinert`` (MuJoCo's 10-vector per body: the
  inertia about the subtree-com offset, m·offset, m — linear in the body's inertial
  parameters) are scaled per body and the payload's row is added to the site body's,
  right after ``com_pos``; everything after (crb, RNE, the polarised C) reads them. G is
  taken from RNE at q̇ = 0 (the closed form reads the model's subtree masses).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from . import backends, chain, model
from .chain import add, dot, matmul, matvec, mul, sub, transpose, vadd, vsub

__all__ = ["body_links", "check_payload_site", "perturb"]


def _shift(m, d):
    """m(|d|²E − ddᵀ) (3 × 3 tuple): the parallel-axis term of a mass m at offset d."""
    dd = dot(d, d)
    return tuple(
        tuple(mul(m, sub(dd if i == j else 0.0, mul(d[i], d[j]))) for j in range(3))
        for i in range(3)
    )


def _madd(A, B):
    return tuple(
        tuple(add(a, b) for a, b in zip(ra, rb, strict=True)) for ra, rb in zip(A, B, strict=True)
    )


def _payload_in_site(R, p0, cp, Ip):
    """Payload com and inertia in the frame of the link that carries the site: the site
    at p0 (3,) with orientation R (3 × 3) in that frame; cp (3,), Ip (3,) in the site
    frame. -> (c (3-tuple), I (3 × 3 tuple))"""
    cps = tuple(cp[k] for k in range(3))
    c = vadd(p0, matvec(R, cps))
    diag = tuple(tuple(Ip[i] if i == j else 0.0 for j in range(3)) for i in range(3))
    return c, matmul(matmul(R, diag), transpose(R))


def _chain_spec(s: chain.Spec, sid: int, payload, link_scale, armature) -> chain.Spec:
    links = list(s.links)
    if link_scale is not None:
        for b, ln in enumerate(links):
            sc = link_scale[ln.dof]
            links[b] = ln._replace(
                mass=mul(ln.mass, sc),
                inertia=tuple(tuple(mul(v, sc) for v in row) for row in ln.inertia),
            )
    if payload is not None:
        mp, cp, Ip = payload
        L = s.site_link[sid]
        ln = links[L]
        c_p, I_p = _payload_in_site(s.site_R[sid], s.site_pos[sid], cp, Ip)
        mass = add(ln.mass, mp)
        safe = jnp.where(mass > 0, mass, 1.0)
        com = tuple((add(mul(ln.mass, ln.com[k]), mul(mp, c_p[k]))) / safe for k in range(3))
        inertia = _madd(
            _madd(ln.inertia, _shift(ln.mass, vsub(ln.com, com))),
            _madd(I_p, _shift(mp, vsub(c_p, com))),
        )
        links[L] = ln._replace(mass=mass, com=com, inertia=inertia)
    arm = s.armature
    if armature is not None:
        arm = tuple(add(a, armature[i]) for i, a in enumerate(arm))
    return dataclasses.replace(s, links=tuple(links), armature=arm)


def body_links(m) -> np.ndarray:
    """For each body, the dof of the joint it moves with (its own or its nearest
    ancestor's; -1 for bodies welded to the world). (nbody,) int"""
    parent = np.asarray(m.body_parentid)
    jntnum, jntadr = np.asarray(m.body_jntnum), np.asarray(m.body_jntadr)
    dofadr = np.asarray(m.jnt_dofadr)
    out = np.full(int(m.nbody), -1)
    for b in range(1, int(m.nbody)):
        out[b] = dofadr[jntadr[b]] if jntnum[b] else out[parent[b]]
    return out


class _MJXPlant(backends.MJX):
    """MJX with patched ``cinert`` rows (see the module docstring)."""

    def __init__(self, base: backends.MJX, payload, link_scale, armature):
        self.__dict__.update(base.__dict__)
        self.payload, self.armature = payload, armature
        self.body_scale = None
        if link_scale is not None:
            links = body_links(self.m)
            ext = jnp.concatenate([jnp.ones((1,), link_scale.dtype), link_scale])
            self.body_scale = ext[links + 1]
        self.root = int(np.asarray(self.m.body_rootid)[self.bid])

    def _patch(self, d):
        cin = d._impl.cinert
        if self.body_scale is not None:
            cin = cin * self.body_scale[:, None]
        if self.payload is not None:
            mp, cp, Ip = self.payload
            R = d.site_xmat[self.sid]
            c = d.site_xpos[self.sid] + R @ cp
            I = (R * Ip) @ R.T
            off = c - d.subtree_com[self.root]
            I = I + mp * (jnp.dot(off, off) * jnp.eye(3, dtype=I.dtype) - jnp.outer(off, off))
            row = jnp.concatenate(
                [I[(0, 1, 2, 0, 0, 1), (0, 1, 2, 1, 2, 2)], mp * off, jnp.reshape(mp, (1,))]
            )
            cin = cin.at[self.bid].add(row)
        return d.tree_replace({"_impl.cinert": cin})

    def stages(self, q, qd):
        return model.stages(self.m, self.d0.replace(qpos=q, qvel=qd), patch=self._patch)

    def mass(self, d):
        M = super().mass(d)
        return M if self.armature is None else M + jnp.diag(self.armature)

    def gravity(self, d):
        return model.bias(self.m, d, jnp.zeros_like(d.qvel))


def _site_welded(eng) -> bool:
    if eng.name == "chain":
        return eng.s.site_link[eng.sid] < 0
    return body_links(eng.m)[eng.bid] < 0


def check_payload_site(eng) -> None:
    """``ValueError`` if the engine's site cannot carry a payload (welded to the world)."""
    if _site_welded(eng):
        raise ValueError(
            "plant.payload_mass must be 0 here: the end-effector site is welded to the world "
            "(no end-effector frame on a moving link to carry a payload)"
        )


def perturb(eng, payload=None, link_scale=None, armature=None):
    """``eng`` (a ``backends`` engine) with a payload (mass () [kg], com (3,) [m] and
    principal inertia (3,) [kg·m²] in the site frame), per-link scales (nv,) of mass and
    rotational inertia, and armature (nv,) [kg·m²] added to M's diagonal. Any of them may
    be None (not applied); a payload on a site welded to the world is ignored (the host
    check ``check_payload_site`` refuses a non-zero one). Call it inside the traced
    function (its arguments are traced)."""
    if payload is not None and _site_welded(eng):
        payload = None
    if eng.name == "chain":
        s = _chain_spec(eng.s, eng.sid, payload, link_scale, armature)
        return backends.Chain(eng.m, None, s=s, sid=eng.sid)
    return _MJXPlant(eng, payload, link_scale, armature)
