"""Vectorised recursive Newton-Euler and joint-torque regressor (numpy, over samples).

pinocchio computes one sample per call (1-7 us from Python); iacli needs the regressor
columns of the uncertain bodies for 1e5-1e6 samples, so this module runs the recursion
on whole arrays of samples, in body (joint) frames with spatial algebra (Featherstone).
Results agree with ``pinocchio.rnea`` and ``pinocchio.computeJointTorqueRegressor`` to
~1e-15 relative (tests/test_regressor.py).

Layout (component-major, so every elementary operation runs on contiguous rows of T
samples): a vector is ``(3, T)``, a rotation ``(3, 3, T)``, a set of ``m`` spatial-force
*channels* ``(6, m, T)`` (rows: moment, force). For a body with standard parameters ``pi``
(10,) in its joint frame, the spatial force it needs is ``A(v, a) @ pi``;
:func:`body_matrix` builds ``A`` as ``(6, 10, T)``. The backward pass propagates channels:
columns of forces that are summed over subtrees and projected on each joint axis. The
exact engine uses channel 0 for the certain bodies and 10 columns per uncertain body
(its regressor block).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iacli.dynamics.model import Chain
from iacli.dynamics.spatial import skew, sym_from6

FloatArray = NDArray[np.float64]


@dataclass
class Kinematics:
    """Per-joint lists (length n) of arrays; joint-frame coordinates.

    ``rot`` (3, 3, T) / ``pos`` (3, T): pose of the joint frame in its parent frame
    (rotation, m); ``w``, ``v`` (3, T): spatial velocity (rad/s; m/s at the frame origin);
    ``dw``, ``dv`` (3, T): spatial acceleration (gravity included as base acceleration -g).
    """

    rot: list[FloatArray]
    pos: list[FloatArray]
    w: list[FloatArray]
    v: list[FloatArray]
    dw: list[FloatArray]
    dv: list[FloatArray]


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a x b`` for (3, ...) arrays (component-major)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


def rot_t(r: FloatArray, x: FloatArray) -> FloatArray:
    """``R^T x`` for R (3, 3, T) and x (3, T)."""
    return np.asarray(r[0] * x[0] + r[1] * x[1] + r[2] * x[2])


def rot_apply(r: FloatArray, x: FloatArray) -> FloatArray:
    """``R x`` for R (3, 3, T) and x (3, m, T)."""
    out = np.empty(x.shape)
    for i in range(3):
        out[i] = r[i, 0, None] * x[0] + r[i, 1, None] * x[1] + r[i, 2, None] * x[2]
    return out


def joint_poses(chain: Chain, q: FloatArray) -> tuple[list[FloatArray], list[FloatArray]]:
    """Rotation (3, 3, T) and translation (3, T) of each joint frame in its parent frame.

    ``q`` is (n, T) in model order (rad or m).
    """
    t = q.shape[1]
    rots, poss = [], []
    for i in range(chain.n):
        u = chain.axis[i]
        r0 = chain.rot0[i]
        if chain.prismatic[i]:
            rots.append(np.broadcast_to(r0[:, :, None], (3, 3, t)))
            poss.append(chain.pos0[i][:, None] + (r0 @ u)[:, None] * q[i])
        else:
            k = skew(u)
            rk, rk2 = r0 @ k, r0 @ k @ k
            s = np.sin(q[i])
            c1 = 1.0 - np.cos(q[i])
            rots.append(r0[:, :, None] + rk[:, :, None] * s + rk2[:, :, None] * c1)
            poss.append(np.broadcast_to(chain.pos0[i][:, None], (3, t)))
    return rots, poss


def forward(
    chain: Chain, q: FloatArray, qd: FloatArray | None, qdd: FloatArray, *, gravity: bool = True,
    poses: tuple[list[FloatArray], list[FloatArray]] | None = None,
) -> Kinematics:
    """Forward pass. ``q``, ``qdd`` (n, T) in model order; ``qd`` (n, T) or ``None`` (= 0)."""
    t = q.shape[1]
    rots, poss = poses if poses is not None else joint_poses(chain, q)
    ws: list[FloatArray] = []
    vs: list[FloatArray] = []
    dws: list[FloatArray] = []
    dvs: list[FloatArray] = []
    g0 = np.broadcast_to((-chain.gravity if gravity else np.zeros(3))[:, None], (3, t))
    for i in range(chain.n):
        p = chain.parent[i]
        r, x = rots[i], poss[i]
        u = chain.axis[i][:, None]
        if p < 0:
            w = np.zeros((3, t))
            v = np.zeros((3, t))
            dw = np.zeros((3, t))
            dv = rot_t(r, g0)
        else:
            w = rot_t(r, ws[p])
            v = rot_t(r, vs[p] + cross(ws[p], x))
            dw = rot_t(r, dws[p])
            dv = rot_t(r, dvs[p] + cross(dws[p], x))
        uqdd = u * qdd[i]
        if qd is not None:
            uqd = u * qd[i]
            if chain.prismatic[i]:
                v = v + uqd
                dv = dv + uqdd + cross(w, uqd)
            else:
                w = w + uqd
                dw = dw + uqdd + cross(w, uqd)
                dv = dv + cross(v, uqd)
        elif chain.prismatic[i]:
            dv = dv + uqdd
        else:
            dw = dw + uqdd
        ws.append(w)
        vs.append(v)
        dws.append(dw)
        dvs.append(dv)
    return Kinematics(rots, poss, ws, vs, dws, dvs)


def body_force(pi: FloatArray, w: FloatArray, v: FloatArray, dw: FloatArray,
               dv: FloatArray) -> FloatArray:
    """Spatial force (6, T) = ``A(v, a) @ pi`` for one parameter vector ``pi`` (10,).

    moment ``= I_o dw + w x (I_o w) + (v x w - dv) x h``,
    force ``= m (dv + w x v) + dw x h + w x (w x h)``, ``h = m c`` (module docstring).
    """
    m, h, io = pi[0], pi[1:4, None], sym_from6(pi[4:10])
    out = np.empty((6, w.shape[1]))
    out[0:3] = io @ dw + cross(w, io @ w) + cross(cross(v, w) - dv, h)
    out[3:6] = m * (dv + cross(w, v)) + cross(dw, h) + cross(w, cross(w, h))
    return out


def body_matrix(w: FloatArray, v: FloatArray, dw: FloatArray, dv: FloatArray) -> FloatArray:
    """``A`` (6, 10, T) with ``A @ pi`` the spatial force (see :func:`body_force`)."""
    t = w.shape[1]
    a = np.zeros((6, 10, t))
    e = v_w = cross(v, w) - dv
    # moment, h columns: S(e) h
    a[0, 2], a[0, 3] = -e[2], e[1]
    a[1, 1], a[1, 3] = e[2], -e[0]
    a[2, 1], a[2, 2] = -e[1], e[0]
    del v_w
    # moment, inertia columns: L(dw) + S(w) L(w), L(x) I6 = I x
    wx, wy, wz = w[0], w[1], w[2]
    ax, ay, az = dw[0], dw[1], dw[2]
    # L(x) rows: [x, y, 0, z, 0, 0], [0, x, y, 0, z, 0], [0, 0, 0, x, y, z]
    # S(w) L(w): row0 = wy*L2 - wz*L1, row1 = wz*L0 - wx*L2, row2 = wx*L1 - wy*L0
    l0 = (wx, wy, 0.0, wz, 0.0, 0.0)
    l1 = (0.0, wx, wy, 0.0, wz, 0.0)
    l2 = (0.0, 0.0, 0.0, wx, wy, wz)
    d0 = (ax, ay, 0.0, az, 0.0, 0.0)
    d1 = (0.0, ax, ay, 0.0, az, 0.0)
    d2 = (0.0, 0.0, 0.0, ax, ay, az)
    for k in range(6):
        a[0, 4 + k] = d0[k] + wy * l2[k] - wz * l1[k]
        a[1, 4 + k] = d1[k] + wz * l0[k] - wx * l2[k]
        a[2, 4 + k] = d2[k] + wx * l1[k] - wy * l0[k]
    # force, m column
    a[3:6, 0] = dv + cross(w, v)
    # force, h columns: S(dw) + S(w)^2, S(w)^2 = w w^T - |w|^2 I
    ww = wx * wx + wy * wy + wz * wz
    a[3, 1], a[3, 2], a[3, 3] = wx * wx - ww, -az + wx * wy, ay + wx * wz
    a[4, 1], a[4, 2], a[4, 3] = az + wy * wx, wy * wy - ww, -ax + wy * wz
    a[5, 1], a[5, 2], a[5, 3] = -ay + wz * wx, ax + wz * wy, wz * wz - ww
    return a


def _move_up(r: FloatArray, x: FloatArray, f: FloatArray) -> FloatArray:
    """Spatial forces (6, m, T) of a child frame expressed in its parent frame."""
    rn = rot_apply(r, f[0:3])
    rf = rot_apply(r, f[3:6])
    out = np.empty(f.shape)
    out[0:3] = rn + cross(x[:, None, :], rf)
    out[3:6] = rf
    return out


def backward(chain: Chain, kin: Kinematics, own: list[FloatArray | None]) -> FloatArray:
    """Sum forces over subtrees and project on the joint axes.

    ``own[i]`` (6, m, T): channels of the bodies of joint ``i`` (or ``None``); returns
    joint-space channels (n, m, T): ``out[i] = S_i^T F_i``.
    """
    n = chain.n
    _, m, t = next(o.shape for o in own if o is not None)
    acc: list[FloatArray | None] = list(own)
    out = np.zeros((n, m, t))
    for i in range(n - 1, -1, -1):
        f = acc[i]
        if f is None:
            continue
        u = chain.axis[i]
        part = f[3:6] if chain.prismatic[i] else f[0:3]
        out[i] = u[0] * part[0] + u[1] * part[1] + u[2] * part[2]
        p = chain.parent[i]
        if p < 0:
            continue
        moved = _move_up(kin.rot[i], kin.pos[i], f)
        prev = acc[p]
        acc[p] = moved if prev is None else prev + moved
    return out


def backward_abs(chain: Chain, kin: Kinematics, own: list[FloatArray | None]) -> FloatArray:
    """Like :func:`backward` for one non-negative channel, in absolute values.

    ``own[i]`` (6, T) bounds ``|force|`` componentwise; every transform uses ``|R|``,
    ``|p|`` and ``|u|``. The result (n, T) bounds the magnitude of the terms summed into
    each joint torque: the scale of its rounding error.
    """
    n = chain.n
    t = next(o.shape[-1] for o in own if o is not None)
    acc: list[FloatArray | None] = list(own)
    out = np.zeros((n, t))
    for i in range(n - 1, -1, -1):
        f = acc[i]
        if f is None:
            continue
        u = np.abs(chain.axis[i])
        part = f[3:6] if chain.prismatic[i] else f[0:3]
        out[i] = u[0] * part[0] + u[1] * part[1] + u[2] * part[2]
        p = chain.parent[i]
        if p < 0:
            continue
        r = np.abs(kin.rot[i])
        x = np.abs(kin.pos[i])
        rn = rot_apply(r, f[0:3, None])[:, 0]
        rf = rot_apply(r, f[3:6, None])[:, 0]
        moved = np.empty((6, t))
        moved[0] = rn[0] + x[1] * rf[2] + x[2] * rf[1]
        moved[1] = rn[1] + x[2] * rf[0] + x[0] * rf[2]
        moved[2] = rn[2] + x[0] * rf[1] + x[1] * rf[0]
        moved[3:6] = rf
        prev = acc[p]
        acc[p] = moved if prev is None else prev + moved
    return out


def _cross_abs(a: FloatArray, b: FloatArray) -> FloatArray:
    """Componentwise bound on ``|a x b|`` from ``|a|``, ``|b|`` (non-negative inputs)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[0] = a[1] * b[2] + a[2] * b[1]
    out[1] = a[2] * b[0] + a[0] * b[2]
    out[2] = a[0] * b[1] + a[1] * b[0]
    return out


def body_force_abs(pi_abs: FloatArray, w: FloatArray, v: FloatArray, dw: FloatArray,
                   dv: FloatArray) -> FloatArray:
    """Componentwise bound (6, T) on the magnitudes of the terms of :func:`body_force`."""
    m, h, io = pi_abs[0], pi_abs[1:4, None], sym_from6(pi_abs[4:10])
    aw, av, adw, adv = np.abs(w), np.abs(v), np.abs(dw), np.abs(dv)
    out = np.empty((6, w.shape[1]))
    out[0:3] = io @ adw + _cross_abs(aw, io @ aw) + _cross_abs(_cross_abs(av, aw) + adv, h)
    out[3:6] = m * (adv + _cross_abs(aw, av)) + _cross_abs(adw, h) \
        + _cross_abs(aw, _cross_abs(aw, h))
    return out


def ancestor_rows(chain: Chain, kin: Kinematics, j: int, a: FloatArray) -> FloatArray:
    """Joint-space rows of the force columns ``a`` (6, p, T) of a body fixed to joint ``j``.

    Returns (n, p, T): row ``i`` is ``S_i^T X*_{i<-j} a`` for every ancestor ``i`` of ``j``
    (``j`` included), zero elsewhere. Instead of moving the ``p`` force columns up the
    tree, each ancestor's joint axis is moved down into frame ``j`` (one 6-vector per
    ancestor): ``S_i^T X*_{i<-j} f = (X_{j<-i} S_i)^T f``.
    """
    n = chain.n
    p_cols, t = a.shape[1], a.shape[2]
    out = np.zeros((n, p_cols, t))
    rot: FloatArray | None = None  # orientation of frame j in frame i, (3, 3, T)
    pos = np.zeros((3, t))        # origin of frame j in frame i, (3, T)
    i = j
    while i >= 0:
        u = chain.axis[i]
        if rot is None:
            w = np.broadcast_to(u[:, None], (3, t))
            lin = np.zeros((3, t)) if not chain.prismatic[i] else w
        else:
            rtu = np.tensordot(u, rot, axes=(0, 0))
            if chain.prismatic[i]:
                w, lin = np.zeros((3, t)), rtu
            else:
                w = rtu
                lin = rot_t(rot, cross(np.broadcast_to(u[:, None], (3, t)), pos))
        if chain.prismatic[i]:
            out[i] = lin[0] * a[3] + lin[1] * a[4] + lin[2] * a[5]
        else:
            row = w[0] * a[0] + w[1] * a[1] + w[2] * a[2]
            if rot is not None:
                row += lin[0] * a[3] + lin[1] * a[4] + lin[2] * a[5]
            out[i] = row
        ri, xi = kin.rot[i], kin.pos[i]
        if rot is None:
            rot = np.array(ri)
            pos = np.array(xi)
        else:
            pos = xi + rot_apply(ri, pos[:, None])[:, 0]
            rot = np.stack([rot_apply(ri, rot[:, c][:, None])[:, 0] for c in range(3)], 1)
        i = chain.parent[i]
    return out


def axes_in_frame(chain: Chain, rots: list[FloatArray], poss: list[FloatArray], k: int
                  ) -> tuple[list[int], FloatArray, FloatArray]:
    """Motion axes of joint ``k`` and its ancestors expressed in frame ``k``.

    Returns the ancestor indices (``k`` first) and their spatial axes: angular (a, 3, T)
    and linear (a, 3, T) parts at the origin of frame ``k`` (``rots``/``poss``: joint
    poses from :func:`joint_poses`).
    """
    t = rots[k].shape[-1]
    idx: list[int] = []
    ws: list[FloatArray] = []
    vs: list[FloatArray] = []
    rot: FloatArray | None = None   # orientation of frame k in frame i
    pos = np.zeros((3, t))          # origin of frame k in frame i
    i = k
    while i >= 0:
        u = chain.axis[i]
        ub = np.broadcast_to(u[:, None], (3, t))
        if rot is None:
            w, lin = (np.zeros((3, t)), ub) if chain.prismatic[i] else (ub, np.zeros((3, t)))
        else:
            rtu = np.tensordot(u, rot, axes=(0, 0))
            if chain.prismatic[i]:
                w, lin = np.zeros((3, t)), rtu
            else:
                w, lin = rtu, rot_t(rot, cross(ub, pos))
        idx.append(i)
        ws.append(np.asarray(w))
        vs.append(np.asarray(lin))
        ri, xi = rots[i], poss[i]
        if rot is None:
            rot = np.array(np.broadcast_to(ri, (3, 3, t)))
            pos = np.array(np.broadcast_to(xi, (3, t)))
        else:
            pos = xi + rot_apply(ri, pos[:, None])[:, 0]
            rot = np.stack([rot_apply(ri, rot[:, c][:, None])[:, 0] for c in range(3)], 1)
        i = chain.parent[i]
    return idx, np.stack(ws), np.stack(vs)


def inertia_products(w: FloatArray, v: FloatArray, absolute: bool = False) -> FloatArray:
    """Coefficients (a, a, 10, T) of ``s_i^T I(pi) s_j`` in the standard parameters
    ``pi = [m, h, I_o]`` (joint frame) for spatial axes ``s_i = (w_i, v_i)`` (a, 3, T):
    ``m v_i.v_j + h.(v_j x w_i + v_i x w_j) + sum I_ab w_ia w_jb``.

    ``absolute``: from ``|w|``, ``|v|`` with every sign ``+``: a bound on the magnitude of
    the terms summed in each coefficient (rounding-error scale).
    """
    if absolute:
        w, v = np.abs(w), np.abs(v)
    sg = 1.0 if absolute else -1.0
    a, _, t = w.shape
    out = np.empty((a, a, 10, t))
    out[:, :, 0] = np.einsum("ikt,jkt->ijt", v, v)
    wi, wj = w[:, None], w[None, :]
    vi, vj = v[:, None], v[None, :]
    for c, (p, q) in enumerate(((1, 2), (2, 0), (0, 1))):
        out[:, :, 1 + c] = (vj[:, :, p] * wi[:, :, q] + sg * vj[:, :, q] * wi[:, :, p]
                            + vi[:, :, p] * wj[:, :, q] + sg * vi[:, :, q] * wj[:, :, p])
    for c, (p, q) in enumerate(((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))):
        prod = wi[:, :, p] * wj[:, :, q]
        out[:, :, 4 + c] = prod if p == q else prod + wi[:, :, q] * wj[:, :, p]
    return out
