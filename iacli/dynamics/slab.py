"""Interval evaluation of the joint-torque regressor over boxes of states (time slabs).

The exact engine bounds torques at sampled states. Between two samples the state moves;
for a polynomial trajectory the states of a time slab ``[t_k, t_k+1]`` lie in a small box
``[q] x [qd] x [qdd]``. This module evaluates the regressor ``Y`` (all bodies, joint frames)
over such boxes with outward-rounded interval arithmetic (:mod:`iacli.dynamics.interval`),
so that for every parameter vector ``pi`` in the box and every state of the slab

    |tau(pi, x) - tau(pi, x_k)| <= |Y([x]) - Y(x_k)| |pi|_max   (componentwise).

Kinematic intervals are tiny (one slab), so the usual wrapping of interval Newton-Euler
stays small here; the parameter box itself never enters an interval recursion.

Arrays: an interval vector is an :class:`IArray` of shape (3, T); a rotation (3, 3, T);
force channels (6, m, T). ``T`` is the number of slabs.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from iacli.dynamics.interval import IArray, down, stack, up
from iacli.dynamics.model import Chain
from iacli.dynamics.spatial import skew

FloatArray = NDArray[np.float64]
TWO_PI = 2.0 * math.pi
# slack when deciding whether an extremum of sin/cos lies in a box (pi is not exact)
_EDGE = 1e-12


def _contains_phase(lo: FloatArray, hi: FloatArray, phase: float) -> NDArray[np.bool_]:
    """Whether ``phase + 2 k pi`` lies in ``[lo, hi]`` for some integer k (conservative)."""
    k = np.ceil((lo - _EDGE - phase) / TWO_PI)
    return np.asarray(phase + k * TWO_PI <= hi + _EDGE)


def isin(x: IArray) -> IArray:
    """Enclosure of ``sin`` over each interval of ``x`` (elementwise)."""
    a, b = np.sin(x.lo), np.sin(x.hi)
    lo = down(down(np.minimum(a, b)))
    hi = up(up(np.maximum(a, b)))
    wide = (x.hi - x.lo) >= TWO_PI
    hi = np.where(wide | _contains_phase(x.lo, x.hi, 0.5 * math.pi), 1.0, hi)
    lo = np.where(wide | _contains_phase(x.lo, x.hi, -0.5 * math.pi), -1.0, lo)
    return IArray(np.maximum(lo, -1.0), np.minimum(hi, 1.0))


def icos(x: IArray) -> IArray:
    """Enclosure of ``cos`` over each interval of ``x`` (elementwise)."""
    a, b = np.cos(x.lo), np.cos(x.hi)
    lo = down(down(np.minimum(a, b)))
    hi = up(up(np.maximum(a, b)))
    wide = (x.hi - x.lo) >= TWO_PI
    hi = np.where(wide | _contains_phase(x.lo, x.hi, 0.0), 1.0, hi)
    lo = np.where(wide | _contains_phase(x.lo, x.hi, math.pi), -1.0, lo)
    return IArray(np.maximum(lo, -1.0), np.minimum(hi, 1.0))


def _cross(a: IArray, b: IArray) -> IArray:
    return stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                  a[0] * b[1] - a[1] * b[0]], axis=0)


def _rot_t(r: IArray, x: IArray) -> IArray:
    """``R^T x``: r (3, 3, T), x (3, T)."""
    return r[0] * x[0] + r[1] * x[1] + r[2] * x[2]


def _rot(r: IArray, x: IArray) -> IArray:
    """``R x``: r (3, 3, T), x (3, m, T)."""
    return stack([r[i, 0][None] * x[0] + r[i, 1][None] * x[1] + r[i, 2][None] * x[2]
                  for i in range(3)], axis=0)


def joint_poses(chain: Chain, q: IArray) -> tuple[list[IArray], list[IArray]]:
    """Interval rotation (3, 3, T) and translation (3, T) of each joint frame in its parent."""
    rots, poss = [], []
    t = q.shape[-1]
    for i in range(chain.n):
        u = chain.axis[i]
        r0 = chain.rot0[i]
        if chain.prismatic[i]:
            rots.append(IArray.point(np.broadcast_to(r0[:, :, None], (3, 3, t)).copy()))
            poss.append(q[i][None] * (r0 @ u)[:, None] + chain.pos0[i][:, None])
        else:
            k = skew(u)
            rk, rk2 = r0 @ k, r0 @ k @ k
            s = isin(q[i])
            c1 = 1.0 - icos(q[i])
            rots.append(s[None, None] * rk[:, :, None] + c1[None, None] * rk2[:, :, None]
                        + r0[:, :, None])
            poss.append(IArray.point(np.broadcast_to(chain.pos0[i][:, None], (3, t)).copy()))
    return rots, poss


def forward(chain: Chain, q: IArray, qd: IArray, qdd: IArray, gravity: bool
            ) -> tuple[list[IArray], list[IArray], list[IArray], list[IArray],
                       list[IArray], list[IArray]]:
    """Interval version of :func:`iacli.dynamics.regressor.forward` (same conventions)."""
    t = q.shape[-1]
    rots, poss = joint_poses(chain, q)
    zero = IArray.point(np.zeros((3, t)))
    g0 = IArray.point(np.broadcast_to((-chain.gravity if gravity else np.zeros(3))[:, None],
                                      (3, t)).copy())
    ws: list[IArray] = []
    vs: list[IArray] = []
    dws: list[IArray] = []
    dvs: list[IArray] = []
    for i in range(chain.n):
        p = chain.parent[i]
        r, x = rots[i], poss[i]
        u = chain.axis[i][:, None]
        if p < 0:
            w, v, dw = zero, zero, zero
            dv = _rot_t(r, g0)
        else:
            w = _rot_t(r, ws[p])
            v = _rot_t(r, vs[p] + _cross(ws[p], x))
            dw = _rot_t(r, dws[p])
            dv = _rot_t(r, dvs[p] + _cross(dws[p], x))
        uqd = qd[i][None] * u
        uqdd = qdd[i][None] * u
        if chain.prismatic[i]:
            v = v + uqd
            dv = dv + uqdd + _cross(w, uqd)
        else:
            w = w + uqd
            dw = dw + uqdd + _cross(w, uqd)
            dv = dv + _cross(v, uqd)
        ws.append(w)
        vs.append(v)
        dws.append(dw)
        dvs.append(dv)
    return rots, poss, ws, vs, dws, dvs


def body_matrix(w: IArray, v: IArray, dw: IArray, dv: IArray) -> IArray:
    """Interval ``A`` (6, 10, T) of :func:`iacli.dynamics.regressor.body_matrix`."""
    t = w.shape[-1]
    z = IArray.point(np.zeros(t))
    e = _cross(v, w) - dv
    wx, wy, wz = w[0], w[1], w[2]
    ax, ay, az = dw[0], dw[1], dw[2]
    l0 = (wx, wy, z, wz, z, z)
    l1 = (z, wx, wy, z, wz, z)
    l2 = (z, z, z, wx, wy, wz)
    d0 = (ax, ay, z, az, z, z)
    d1 = (z, ax, ay, z, az, z)
    d2 = (z, z, z, ax, ay, az)
    rows: list[list[IArray]] = [
        [z, z, -e[2], e[1]], [z, e[2], z, -e[0]], [z, -e[1], e[0], z]]
    for k in range(6):
        rows[0].append(d0[k] + wy * l2[k] - wz * l1[k])
        rows[1].append(d1[k] + wz * l0[k] - wx * l2[k])
        rows[2].append(d2[k] + wx * l1[k] - wy * l0[k])
    fm = dv + _cross(w, v)
    ww = wx * wx + wy * wy + wz * wz
    rows.append([fm[0], wx * wx - ww, -az + wx * wy, ay + wx * wz] + [z] * 6)
    rows.append([fm[1], az + wy * wx, wy * wy - ww, -ax + wy * wz] + [z] * 6)
    rows.append([fm[2], -ay + wz * wx, ax + wz * wy, wz * wz - ww] + [z] * 6)
    return stack([stack(r, axis=0) for r in rows], axis=0)


def regressor(chain: Chain, q: IArray, qd: IArray, qdd: IArray, gravity: bool = True
              ) -> IArray:
    """Interval joint-torque regressor (n, 10 n, T): column block ``j`` belongs to the body
    of joint ``j`` (standard parameters in its joint frame)."""
    n = chain.n
    t = q.shape[-1]
    rots, poss, ws, vs, dws, dvs = forward(chain, q, qd, qdd, gravity)
    acc: list[IArray | None] = []
    for i in range(n):
        a = body_matrix(ws[i], vs[i], dws[i], dvs[i])
        lo = np.zeros((6, 10 * n, t))
        hi = np.zeros((6, 10 * n, t))
        lo[:, 10 * i : 10 * i + 10] = a.lo
        hi[:, 10 * i : 10 * i + 10] = a.hi
        acc.append(IArray(lo, hi))
    out_lo = np.zeros((n, 10 * n, t))
    out_hi = np.zeros((n, 10 * n, t))
    for i in range(n - 1, -1, -1):
        f = acc[i]
        assert f is not None
        u = chain.axis[i]
        part = f[3:6] if chain.prismatic[i] else f[0:3]
        tau = None
        for k in range(3):
            if u[k] != 0.0:
                term = part[k] * u[k]
                tau = term if tau is None else tau + term
        assert tau is not None
        out_lo[i], out_hi[i] = tau.lo, tau.hi
        p = chain.parent[i]
        if p < 0:
            continue
        r, x = rots[i], poss[i]
        rn = _rot(r, f[0:3])
        rf = _rot(r, f[3:6])
        xm = IArray(x.lo[:, None, :], x.hi[:, None, :])
        mom = rn + _cross(xm, rf)
        moved = IArray(np.concatenate([mom.lo, rf.lo]), np.concatenate([mom.hi, rf.hi]))
        prev = acc[p]
        acc[p] = moved if prev is None else prev + moved
    return IArray(out_lo, out_hi)
