#!/usr/bin/env python
"""Why the 7-DOF chain step is slow on CPU: XLA computes each row of a stacked output on
its own (issue 22's diagnosis, measured).

The chain engine returns per-joint results as ``jnp.stack`` of scalar expressions (RNE's
τ, M's rows, ...). XLA's CPU backend fuses the producers into the concatenate, and its
loop emitter evaluates, for each output row, that row's whole expression DAG — the DAGs
of the seven τ_i share the forward pass and most of the backward pass, but nothing is
shared between rows. This script times, on the LWR4+ (or ``--robot``), batch 4096, one
jitted call of the kinematics + RNE b(q, q̇):

* ``stacked``: the seven τ_i stacked, as the engine does;
* ``row0`` / ``row6``: τ_0 alone (which needs every link's forward and backward terms) and
  τ_6 alone;
* ``tupled``: the seven τ_i as separate outputs (no concatenate; seven fusions);
* ``divided``: every link's forward (ω, α, a) and backward (f, n) terms, and the link
  frames, divided by a runtime 1 (exact), which XLA treats as expensive and so does not
  duplicate — an attempt to make it store each link's terms once;
* ``scanned``: the link recursions as ``lax.scan`` over the links (serial chains): the
  kinematics forward, the RNE forward and backward, each link's terms stored by the loop,
  the model's constants as scanned arrays instead of folded floats (issue 22's proposal);
* ``cumsum``: the RNE without a recursion — world-frame spatial vectors about the
  origin, V_i and the q̈ = 0 accelerations A_i as cumulative sums over the link axis
  (``lax.cumsum``), per-link forces elementwise, subtree forces as a reverse cumulative
  sum, every quantity an [links, batch] array (the kinematics stacked into such arrays);
* ``stacked3`` / ``scanned3`` / ``cumsum3``: one kinematics and three RNE passes (the
  plant's b(q, q̇) and the polarisation pair of C(q, q̇)v), what a control period evaluates.

Prints ns per env (best of 20 calls), compile seconds and XLA's cost analysis per env
(flops, bytes accessed). Usage: ``python benchmarks/concat_recompute.py [--robot lwr4plus]
[--dtype float32]``.
"""

from __future__ import annotations

import argparse
import os
import time

from ppcr_jax.runtime import XLA_CPU_FLAG

os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {XLA_CPU_FLAG}".strip()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default="lwr4plus")
    ap.add_argument("--dtype", default="float32", choices=("float32", "float64"))
    ap.add_argument("--batch", type=int, default=4096)
    args = ap.parse_args(argv)
    import jax

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    from ppcr_jax import engine, robots
    from ppcr_jax.core import trig
    from ppcr_jax.engine import chain
    from ppcr_jax.engine.chain import _O3, _stack, cross, dot, matvec, scale, vadd, vsub

    dtype = jnp.dtype(args.dtype)
    s = chain.spec(engine.make_model(robots.get(args.robot).load(), dtype, dt=1e-3))
    B = args.batch
    rng = np.random.default_rng(0)
    q = jnp.asarray(rng.normal(size=(s.nv, B)), dtype)
    qd = jnp.asarray(rng.normal(size=(s.nv, B)), dtype)

    def tau(q, qd):
        sn, cs = trig.sincos(q)
        return chain.rne(s, chain.kinematics(s, q, qd, sn, cs), qd, gravity=True)

    def keep(v, one):
        if isinstance(v, tuple):
            return tuple(keep(x, one) for x in v)
        return v if isinstance(v, float) else v / one

    def divided(q, qd):
        one = 1.0 + 0.0 * qd[0]
        sn, cs = trig.sincos(q)
        d = chain.kinematics(s, q, qd, sn, cs)
        d = d._replace(**{f: keep(getattr(d, f), one) for f in ("R", "x", "a", "o", "c", "I")})
        n_l = len(s.links)
        om, al, ac = [None] * n_l, [None] * n_l, [None] * n_l
        g0 = tuple(-v for v in s.gravity)
        for i, ln in enumerate(s.links):
            wa = scale(qd[ln.dof], d.a[i])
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
            om[i], al[i], ac[i] = keep((om[i], al[i], ac[i]), one)
        f, n, out = [None] * n_l, [None] * n_l, [0.0] * s.nv
        for i in reversed(range(n_l)):
            ln = s.links[i]
            fi = scale(ln.mass, ac[i])
            ni = vadd(matvec(d.I[i], al[i]), cross(om[i], matvec(d.I[i], om[i])))
            for ch in s.children[i]:
                fi = vadd(fi, f[ch])
                ni = vadd(ni, vadd(n[ch], cross(vsub(d.c[ch], d.c[i]), f[ch])))
            f[i], n[i] = keep((fi, ni), one)
            out[ln.dof] = dot(d.a[i], vadd(n[i], cross(vsub(d.c[i], d.o[i]), f[i])))
        return _stack(out, dtype)

    scan_tau = _scanned(s, dtype, B, jnp, trig)

    def stacked3(q, qd):
        sn, cs = trig.sincos(q)
        d = chain.kinematics(s, q, qd, sn, cs)
        return chain.rne(s, d, qd, gravity=True) + chain.coriolis_times(s, d, 0.3 * qd)

    cases = {
        "stacked": tau,
        "row0": lambda q, qd: tau(q, qd)[0],
        f"row{s.nv - 1}": lambda q, qd: tau(q, qd)[s.nv - 1],
        "tupled": lambda q, qd: tuple(tau(q, qd)[i] for i in range(s.nv)),
        "divided": divided,
    }
    if scan_tau is not None:
        cases["scanned"] = lambda q, qd: scan_tau(q, qd, 1)
    cum_tau = _cumsum(s, dtype, B, jnp, trig, chain)
    cases["cumsum"] = lambda q, qd: cum_tau(q, qd, 1)
    cases["stacked3"] = stacked3
    if scan_tau is not None:
        cases["scanned3"] = lambda q, qd: scan_tau(q, qd, 3)
    cases["cumsum3"] = lambda q, qd: cum_tau(q, qd, 3)
    print(f"{args.robot} {args.dtype} batch {B} (load {os.getloadavg()[0]:.1f}): kinematics + RNE")
    print(f"{'case':9s} {'ns/env':>8s} {'compile s':>9s} {'flops/env':>9s} {'bytes/env':>9s}")
    ref = None
    for name, f in cases.items():
        g = jax.jit(f)
        t0 = time.perf_counter()
        r = jax.block_until_ready(g(q, qd))
        tc = time.perf_counter() - t0
        best = np.inf
        for _ in range(20):
            t0 = time.perf_counter()
            jax.block_until_ready(g(q, qd))
            best = min(best, time.perf_counter() - t0)
        ca = g.lower(q, qd).compile().cost_analysis()
        ca = ca[0] if isinstance(ca, list) else ca
        print(
            f"{name:9s} {1e9 * best / B:8.1f} {tc:9.2f} {ca.get('flops', 0) / B:9.0f} "
            f"{ca.get('bytes accessed', 0) / B:9.0f}"
        )
        if name in ("stacked", "stacked3"):
            ref = r
        if name in ("divided", "scanned", "scanned3", "cumsum", "cumsum3"):
            print(f"  {name} vs stacked: max |diff| {float(jnp.max(jnp.abs(r - ref))):.2e}")
    return 0


def _passes(rne, qd, passes):
    """b(q, q̇) = rne(q̇, gravity), plus C(q, q̇)(0.3 q̇) by polarisation when passes == 3
    (the same combination as ``stacked3``)."""
    out = rne(qd, True)
    if passes == 3:
        v = 0.3 * qd
        out = out + 0.25 * (rne(qd + v, False) - rne(qd - v, False))
    return out


def _cumsum(s, dtype, B, jnp, trig, chain):
    """(q, q̇, passes) -> as ``_scanned``, with the RNE as cumulative sums over the links."""
    import jax

    n = len(s.links)
    mass = jnp.asarray([ln.mass for ln in s.links], dtype)[:, None]
    g = [float(v) for v in s.gravity]

    def cx(a, b):
        return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])

    def add(a, b):
        return tuple(x + y for x, y in zip(a, b, strict=True))

    def dot(a, b):
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    def cums(x, reverse=False):
        return jax.lax.cumsum(x, axis=0, reverse=reverse)

    def arrays(q, qd):
        sn, cs = trig.sincos(q)
        d = chain.kinematics(s, q, qd, sn, cs)

        def st(xs):  # per-link scalars -> (n, B)
            return jnp.stack([jnp.asarray(x, dtype) * jnp.ones((B,), dtype) for x in xs])

        a = tuple(st([d.a[i][k] for i in range(n)]) for k in range(3))
        o = tuple(st([d.o[i][k] for i in range(n)]) for k in range(3))
        c = tuple(st([d.c[i][k] for i in range(n)]) for k in range(3))
        Ic = tuple(tuple(st([d.I[i][r][k] for i in range(n)]) for k in range(3)) for r in range(3))
        return a, o, c, Ic

    def rne(a, o, c, Ic, w, grav):
        Sv = cx(o, a)  # the hinge's motion about the origin: [a; o × a]
        sw, sv = tuple(x * w for x in a), tuple(x * w for x in Sv)
        Vw, Vv = tuple(map(cums, sw)), tuple(map(cums, sv))
        Aw = tuple(map(cums, cx(Vw, sw)))
        Av = tuple(
            cums(x) - (gk if grav else 0.0)
            for x, gk in zip(add(cx(Vw, sv), cx(Vv, sw)), g, strict=True)
        )
        h = tuple(mass * x for x in c)
        cc = dot(c, c)

        def inert(ww, vv):  # [I_O ω + h × v; m v − h × ω], I_O = I_c + m(|c|²1 − ccᵀ)
            cw = dot(c, ww)
            Iw = tuple(
                Ic[r][0] * ww[0] + Ic[r][1] * ww[1] + Ic[r][2] * ww[2]
                + mass * (cc * ww[r] - c[r] * cw)
                for r in range(3)
            )  # fmt: skip
            return add(Iw, cx(h, vv)), tuple(
                mass * x - y for x, y in zip(vv, cx(h, ww), strict=True)
            )

        fn, ff = inert(Aw, Av)
        gn, gf = inert(Vw, Vv)
        Fn = add(fn, add(cx(Vw, gn), cx(Vv, gf)))
        Ff = add(ff, cx(Vw, gf))
        Cn = tuple(cums(x, True) for x in Fn)
        Cf = tuple(cums(x, True) for x in Ff)
        return dot(a, Cn) + dot(Sv, Cf)

    def tau(q, qd, passes):
        a, o, c, Ic = arrays(q, qd)
        return _passes(lambda w, grav: rne(a, o, c, Ic, w, grav), qd, passes)

    return tau


def _scanned(s, dtype, B, jnp, trig):
    """(q, q̇, passes) -> b(q, q̇) [+ C(q, q̇)(0.3 q̇) if passes == 3] with the kinematics
    and the RNE as ``lax.scan`` over the links; None for a tree (not a serial chain)."""
    import jax
    import numpy as np

    if any(ln.parent != i - 1 for i, ln in enumerate(s.links)):
        return None

    def const(f):
        return jnp.asarray(np.array([f(ln) for ln in s.links], np.float64), dtype)

    R0, x0, ax, an, com, Ib, mass = (
        const(lambda ln, k=k: getattr(ln, k))
        for k in ("R0", "x0", "axis", "anchor", "com", "inertia", "mass")
    )
    g0 = [-v for v in s.gravity]

    def mv(A, v):
        return tuple(A[i][0] * v[0] + A[i][1] * v[1] + A[i][2] * v[2] for i in range(3))

    def mm(A, M):
        return tuple(
            tuple(sum(A[i][k] * M[k][j] for k in range(3)) for j in range(3)) for i in range(3)
        )

    def cr(a, b):
        return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])

    def va(a, b):
        return tuple(x + y for x, y in zip(a, b, strict=True))

    def vs(a, b):
        return tuple(x - y for x, y in zip(a, b, strict=True))

    def rows(X):
        return tuple(X[i] for i in range(X.shape[0]))

    def rows2(X):
        return tuple(rows(X[i]) for i in range(X.shape[0]))

    def full(t):
        return jnp.stack([jnp.broadcast_to(e, (B,)) for e in t])

    def kin(carry, xs):
        Rp, xp = carry
        r0, p0, a_, n_, c_, I_, cth, sth = xs
        r0, I_ = rows2(r0), rows2(I_)
        p0, a_, n_, c_ = rows(p0), rows(a_), rows(n_), rows(c_)
        K = ((0.0, -a_[2], a_[1]), (a_[2], 0.0, -a_[0]), (-a_[1], a_[0], 0.0))
        Rh = tuple(
            tuple((cth if i == j else 0.0) + sth * K[i][j] + (1.0 - cth) * a_[i] * a_[j]
                  for j in range(3))
            for i in range(3)
        )  # fmt: skip
        Rpre, xpre = mm(Rp, r0), va(xp, mv(Rp, p0))
        Ri = mm(Rpre, Rh)
        oi = va(xpre, mv(Rpre, n_))
        xi = vs(oi, mv(Ri, n_))
        Iw = mm(mm(Ri, I_), tuple(zip(*Ri, strict=True)))
        out = (
            full(mv(Rpre, a_)),
            full(oi),
            full(va(xi, mv(Ri, c_))),
            jnp.stack([full(r) for r in Iw]),
        )
        return (
            tuple(tuple(jnp.broadcast_to(e, (B,)) for e in r) for r in Ri),
            tuple(jnp.broadcast_to(e, (B,)) for e in xi),
        ), out

    def rne(a, o, c, Iw, w, grav):
        z = jnp.zeros((B,), dtype)
        z3 = (z, z, z)

        def fwd(carry, xs):
            om_p, al_p, ac_p, c_p = carry
            ai, oi, ci, wi = xs
            ai, oi, ci = rows(ai), rows(oi), rows(ci)
            wa = tuple(wi * e for e in ai)
            r = vs(oi, c_p)
            a_o = va(va(ac_p, cr(al_p, r)), cr(om_p, cr(om_p, r)))
            om, al = va(om_p, wa), va(al_p, cr(om_p, wa))
            r2 = vs(ci, oi)
            acc = va(va(a_o, cr(al, r2)), cr(om, cr(om, r2)))
            return (om, al, acc, ci), (jnp.stack(om), jnp.stack(al), jnp.stack(acc))

        ac0 = tuple(jnp.broadcast_to(jnp.asarray(g if grav else 0.0, dtype), (B,)) for g in g0)
        _, (om, al, acc) = jax.lax.scan(fwd, (z3, z3, ac0, rows(o[0])), (a, o, c, w))

        def bwd(carry, xs):
            f_ch, n_ch, c_ch = carry
            mi, Ii, omi, ali, aci, ai, oi, ci = xs
            Ii = rows2(Ii)
            omi, ali, aci, ai, oi, ci = map(rows, (omi, ali, aci, ai, oi, ci))
            fi = va(tuple(mi * e for e in aci), f_ch)
            ni = va(va(mv(Ii, ali), cr(omi, mv(Ii, omi))), va(n_ch, cr(vs(c_ch, ci), f_ch)))
            r = va(ni, cr(vs(ci, oi), fi))
            return (fi, ni, ci), ai[0] * r[0] + ai[1] * r[1] + ai[2] * r[2]

        _, t = jax.lax.scan(bwd, (z3, z3, rows(c[-1])), (mass, Iw, om, al, acc, a, o, c),
                            reverse=True)  # fmt: skip
        return t

    def tau(q, qd, passes):
        sn, cs = trig.sincos(q)
        z = jnp.zeros((B,), dtype)
        o = jnp.ones((B,), dtype)
        I3 = ((o, z, z), (z, o, z), (z, z, o))
        _, (a, oo, c, Iw) = jax.lax.scan(kin, (I3, (z, z, z)), (R0, x0, ax, an, com, Ib, cs, sn))
        return _passes(lambda w, grav: rne(a, oo, c, Iw, w, grav), qd, passes)

    return tau


if __name__ == "__main__":
    raise SystemExit(main())
