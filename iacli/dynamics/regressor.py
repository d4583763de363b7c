"""Vectorised recursive Newton-Euler and joint-torque regressor (numpy, over samples).

pinocchio computes one sample per call (1-7 us from Python); iacli needs the regressor
columns of the uncertain bodies for 1e5-1e6 samples, so this module runs the recursion
on whole arrays of samples (shape ``(T, ...)``), in body (joint) frames with spatial
algebra (Featherstone). Results agree with ``pinocchio.rnea`` and
``pinocchio.computeJointTorqueRegressor`` to ~1e-15 relative (tests/test_regressor.py).

For a body with standard parameters ``pi`` (10,) in its joint frame, the spatial force
it needs is ``A(v, a) @ pi``; :func:`body_matrix` builds ``A`` (T, 6, 10) with rows
(moment, force). The backward pass propagates *channels*: columns of forces that are
summed and projected on each joint axis. Channel 0 carries the force of the certain
bodies; the columns of each uncertain body give its regressor block.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iacli.dynamics.model import Chain
from iacli.dynamics.spatial import skew

FloatArray = NDArray[np.float64]


@dataclass
class Kinematics:
    """Per-joint arrays, each a list of length n of arrays shaped ``(T, ...)``.

    ``rot``/``pos``: pose of the joint frame in its parent frame; ``w``, ``v``: spatial
    velocity (rad/s, m/s at the frame origin); ``dw``, ``dv``: spatial acceleration
    (gravity included as a base acceleration ``-g``). Joint-frame coordinates.
    """

    rot: list[FloatArray]
    pos: list[FloatArray]
    w: list[FloatArray]
    v: list[FloatArray]
    dw: list[FloatArray]
    dv: list[FloatArray]


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross product over the last axis for (T, 3) arrays (faster than np.cross)."""
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    bx, by, bz = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=1)


def _rtv(r: FloatArray, x: FloatArray) -> FloatArray:
    """``R^T x`` for R (T, 3, 3) and x (T, 3)."""
    return np.einsum("tji,tj->ti", r, x)


def joint_poses(chain: Chain, q: FloatArray) -> tuple[list[FloatArray], list[FloatArray]]:
    """Rotation (T, 3, 3) and translation (T, 3) of each joint frame in its parent frame."""
    t = q.shape[0]
    rots, poss = [], []
    for i in range(chain.n):
        u = chain.axis[i]
        r0 = chain.rot0[i]
        if chain.prismatic[i]:
            rots.append(np.broadcast_to(r0, (t, 3, 3)))
            poss.append(chain.pos0[i] + q[:, i : i + 1] * (r0 @ u))
        else:
            k = skew(u)
            rk, rk2 = r0 @ k, r0 @ k @ k
            s = np.sin(q[:, i])[:, None, None]
            c1 = (1.0 - np.cos(q[:, i]))[:, None, None]
            rots.append(r0 + s * rk + c1 * rk2)
            poss.append(np.broadcast_to(chain.pos0[i], (t, 3)))
    return rots, poss


def forward(
    chain: Chain, q: FloatArray, qd: FloatArray | None, qdd: FloatArray, *, gravity: bool = True,
    poses: tuple[list[FloatArray], list[FloatArray]] | None = None,
) -> Kinematics:
    """Forward pass. ``q``, ``qdd`` (T, n) in model order; ``qd`` (T, n) or ``None`` (= 0)."""
    t = q.shape[0]
    rots, poss = poses if poses is not None else joint_poses(chain, q)
    ws: list[FloatArray] = []
    vs: list[FloatArray] = []
    dws: list[FloatArray] = []
    dvs: list[FloatArray] = []
    zero = np.zeros((t, 3))
    g0 = np.broadcast_to(-chain.gravity if gravity else np.zeros(3), (t, 3))
    for i in range(chain.n):
        p = chain.parent[i]
        r, x = rots[i], poss[i]
        u = chain.axis[i]
        if p < 0:
            wp, vp, dwp, dvp = zero, zero, zero, g0
            w = np.zeros((t, 3))
            v = np.zeros((t, 3))
            dw = np.zeros((t, 3))
            dv = _rtv(r, dvp)
        else:
            wp, vp, dwp, dvp = ws[p], vs[p], dws[p], dvs[p]
            w = _rtv(r, wp)
            v = _rtv(r, vp + _cross(wp, x))
            dw = _rtv(r, dwp)
            dv = _rtv(r, dvp + _cross(dwp, x))
        uqdd = qdd[:, i : i + 1] * u
        if qd is not None:
            uqd = qd[:, i : i + 1] * u
            if chain.prismatic[i]:
                v = v + uqd
                dv = dv + uqdd + _cross(w, uqd)
            else:
                w = w + uqd
                dw = dw + uqdd + _cross(w, uqd)
                dv = dv + _cross(v, uqd)
        elif chain.prismatic[i]:
            dv = dv + uqdd
        else:
            dw = dw + uqdd
        ws.append(w)
        vs.append(v)
        dws.append(dw)
        dvs.append(dv)
    return Kinematics(rots, poss, ws, vs, dws, dvs)


def _skew_t(x: FloatArray) -> FloatArray:
    """(T, 3, 3) cross-product matrices of (T, 3) vectors."""
    z = np.zeros(x.shape[0])
    return np.stack([
        np.stack([z, -x[:, 2], x[:, 1]], 1),
        np.stack([x[:, 2], z, -x[:, 0]], 1),
        np.stack([-x[:, 1], x[:, 0], z], 1),
    ], 1)


def _l_mat(x: FloatArray) -> FloatArray:
    """(T, 3, 6) matrix ``L(x)`` with ``I x = L(x) @ (xx, xy, yy, xz, yz, zz)``."""
    z = np.zeros(x.shape[0])
    a, b, c = x[:, 0], x[:, 1], x[:, 2]
    return np.stack([
        np.stack([a, b, z, c, z, z], 1),
        np.stack([z, a, b, z, c, z], 1),
        np.stack([z, z, z, a, b, c], 1),
    ], 1)


def body_matrix(w: FloatArray, v: FloatArray, dw: FloatArray, dv: FloatArray) -> FloatArray:
    """``A`` (T, 6, 10): spatial force (moment; force) at the frame origin = ``A @ pi``.

    Derived from ``f = I a + v x* I v`` with the spatial inertia written in ``pi``:
    moment ``= I_o dw + w x I_o w + (v x w - dv) x h``, force
    ``= m (dv + w x v) + (dw x + (w x)^2) h`` with ``h = m c``.
    """
    t = w.shape[0]
    a = np.zeros((t, 6, 10))
    sw = _skew_t(w)
    a[:, 0:3, 1:4] = _skew_t(_cross(v, w) - dv)
    a[:, 0:3, 4:10] = _l_mat(dw) + np.einsum("tij,tjk->tik", sw, _l_mat(w))
    a[:, 3:6, 0] = dv + _cross(w, v)
    a[:, 3:6, 1:4] = _skew_t(dw) + np.einsum("tij,tjk->tik", sw, sw)
    return a


def backward(
    chain: Chain, kin: Kinematics, own: list[FloatArray | None]
) -> FloatArray:
    """Sum forces over subtrees and project on the joint axes.

    ``own[i]`` (T, 6, m) are the channels of the bodies of joint ``i`` (or ``None``);
    returns joint-space channels (T, n, m): ``out[:, i, k] = S_i^T F_i[:, :, k]``.
    """
    n = chain.n
    shape = next(o.shape for o in own if o is not None)
    t, _, m = shape
    acc: list[FloatArray | None] = list(own)
    out = np.zeros((t, n, m))
    for i in range(n - 1, -1, -1):
        f = acc[i]
        if f is None:
            continue
        u = chain.axis[i]
        if chain.prismatic[i]:
            out[:, i, :] = np.einsum("k,tkm->tm", u, f[:, 3:6, :])
        else:
            out[:, i, :] = np.einsum("k,tkm->tm", u, f[:, 0:3, :])
        p = chain.parent[i]
        if p < 0:
            continue
        r, x = kin.rot[i], kin.pos[i]
        rn = np.einsum("tij,tjm->tim", r, f[:, 0:3, :])
        rf = np.einsum("tij,tjm->tim", r, f[:, 3:6, :])
        px, py, pz = x[:, 0:1], x[:, 1:2], x[:, 2:3]
        cr = np.stack([py * rf[:, 2] - pz * rf[:, 1], pz * rf[:, 0] - px * rf[:, 2],
                       px * rf[:, 1] - py * rf[:, 0]], axis=1)
        moved = np.concatenate([rn + cr, rf], axis=1)
        prev = acc[p]
        acc[p] = moved if prev is None else prev + moved
    return out


def backward_abs(chain: Chain, kin: Kinematics, own: list[FloatArray | None]) -> FloatArray:
    """Like :func:`backward` for one non-negative channel, with absolute values.

    ``own[i]`` (T, 6) bounds ``|force|`` componentwise; every transform uses ``|R|``,
    ``|p|`` and the projection ``|u|``. The result (T, n) bounds the magnitude of every
    term summed into each joint torque: the scale of its rounding error.
    """
    n = chain.n
    t = next(o.shape[0] for o in own if o is not None)
    acc: list[FloatArray | None] = list(own)
    out = np.zeros((t, n))
    for i in range(n - 1, -1, -1):
        f = acc[i]
        if f is None:
            continue
        u = np.abs(chain.axis[i])
        out[:, i] = (f[:, 3:6] if chain.prismatic[i] else f[:, 0:3]) @ u
        p = chain.parent[i]
        if p < 0:
            continue
        r = np.abs(kin.rot[i])
        x = np.abs(kin.pos[i])
        rn = np.einsum("tij,tj->ti", r, f[:, 0:3])
        rf = np.einsum("tij,tj->ti", r, f[:, 3:6])
        cr = np.stack([x[:, 1] * rf[:, 2] + x[:, 2] * rf[:, 1],
                       x[:, 2] * rf[:, 0] + x[:, 0] * rf[:, 2],
                       x[:, 0] * rf[:, 1] + x[:, 1] * rf[:, 0]], axis=1)
        moved = np.concatenate([rn + cr, rf], axis=1)
        prev = acc[p]
        acc[p] = moved if prev is None else prev + moved
    return out
