"""Regressor rows of the acceleration-free (generalised momentum) form of the dynamics.

For one parameter vector (masses, COMs, inertias, rotor inertia, viscous friction) the
rigid-body torque is ``tau = d/dt p + beta`` with the generalised momentum
``p = M(q) qd`` and ``beta = g(q) - C(q, qd)^T qd`` (``dM/dt = C + C^T``). Both are linear
in the parameters; this module computes their regressor rows per sample, so the detector
can filter them (``h * tau = h(0) p(t) - ... + h * beta``, docs/method.md) without any
acceleration.

Spatial-algebra derivation (joint frames, Featherstone's notation). Body ``i`` has spatial
velocity ``v_i`` and momentum ``h_i = I_i v_i``; ``H_j`` is the total momentum of the
subtree of joint ``j`` and ``s_j`` its motion axis. Then ``p_j = s_j^T H_j`` and, since the
axis moves with the body (``d/dt s_j = v_j x s_j``) and ``d/dt H_j`` is the net force on the
subtree, ``tau_j = d/dt p_j - (v_j x s_j)^T H_j + g_j``: the Coriolis part of ``beta`` is
the projection of the same momentum columns on the moving axis ``v_j x s_j``. Rows are
evaluated per body, with each ancestor's ``s`` and ``v x s`` moved down into the body's
joint frame (as :func:`iacli.dynamics.regressor.ancestor_rows` does for ``s``).

Arrays: (n, T) in model order (N·m·s for momentum rows, N·m for ``beta`` rows), per
uncertain body (n, 10, T) link-frame standard-parameter rows (kg, kg·m, kg·m^2 columns,
:data:`~iacli.config.INERTIA_KEYS` order). Plain floating point; the magnitude bounds
``*_abs`` (same shapes as the rows they bound, summed over parameters with their largest
magnitude in the box) give the scale of the rounding error (the caller widens).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iacli.dynamics import regressor as rg
from iacli.dynamics.model import BodyBox, RobotModel

FloatArray = NDArray[np.float64]


@dataclass
class MomentumRows:
    """Rows of ``p`` and ``beta`` at the samples of one block (module docstring).

    ``p_rest``, ``b_rest`` (n, T): the certain bodies' momentum (N·m·s) and ``beta`` (N·m,
    gravity included); ``p_ys``, ``b_ys``: per body of ``model.uncertain_bodies`` (n, 10, T)
    rows in the body's link-frame parameters. Rotor inertia adds ``I_r qd`` to ``p`` and
    viscous friction ``F_v qd`` to ``beta`` (rows: ``qd`` itself, per joint).
    ``p_abs``, ``b_abs`` (n, T): bounds on the magnitude of every term summed into ``p`` and
    ``beta`` for any parameter of the box (rounding scale).
    """

    p_rest: FloatArray
    b_rest: FloatArray
    p_ys: list[FloatArray]
    b_ys: list[FloatArray]
    p_abs: FloatArray
    b_abs: FloatArray


def _axis_pair(chain_axis: FloatArray, prismatic: bool, w: FloatArray, v: FloatArray
               ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Joint axis ``s`` and its rate ``v x s`` (angular, linear; (3, T) each) in the joint's
    own frame, for body velocity ``(w, v)`` (3, T)."""
    t = w.shape[1]
    u = np.broadcast_to(chain_axis[:, None], (3, t))
    zero = np.zeros((3, t))
    if prismatic:
        return zero, np.asarray(u), zero, rg.cross(w, u)
    return np.asarray(u), zero, rg.cross(w, u), rg.cross(v, u)


def _walk(model: RobotModel, kin: rg.Kinematics, k: int
          ) -> list[tuple[int, FloatArray, FloatArray, FloatArray, FloatArray]]:
    """For joint ``k`` and each ancestor ``i`` (``k`` first): ``s_i`` and ``v_i x s_i``
    (angular, linear parts, (3, T) each) expressed at the origin of frame ``k``."""
    chain = model.chain
    t = kin.w[k].shape[1]
    out = []
    rot: FloatArray | None = None    # orientation of frame k in frame i, (3, 3, T)
    pos = np.zeros((3, t))           # origin of frame k in frame i, (3, T)
    i = k
    while i >= 0:
        sa, sl, da, dl = _axis_pair(chain.axis[i], bool(chain.prismatic[i]), kin.w[i],
                                    kin.v[i])
        if rot is not None:
            # motion vector (a, l) at the origin of frame i -> at frame k's origin, in k
            sl = rg.rot_t(rot, sl + rg.cross(sa, pos))
            sa = rg.rot_t(rot, sa)
            dl = rg.rot_t(rot, dl + rg.cross(da, pos))
            da = rg.rot_t(rot, da)
        out.append((i, sa, sl, da, dl))
        ri, xi = kin.rot[i], kin.pos[i]
        if rot is None:
            rot = np.array(np.broadcast_to(ri, (3, 3, t)))
            pos = np.array(np.broadcast_to(xi, (3, t)))
        else:
            pos = xi + rg.rot_apply(ri, pos[:, None])[:, 0]
            rot = np.stack([rg.rot_apply(ri, rot[:, c][:, None])[:, 0] for c in range(3)], 1)
        i = int(chain.parent[i])
    return out


def _dot6(a: FloatArray, lin: FloatArray, cols: FloatArray) -> FloatArray:
    """``(a, lin) . cols`` for a motion vector (3, T) x 2 and force columns (6, p, T)."""
    return np.asarray(a[0] * cols[0] + a[1] * cols[1] + a[2] * cols[2]
                      + lin[0] * cols[3] + lin[1] * cols[4] + lin[2] * cols[5])


def momentum_rows(model: RobotModel, q: FloatArray, qd: FloatArray) -> MomentumRows:
    """Rows of ``p = M(q) qd`` and ``beta = g(q) - C(q, qd)^T qd``; ``q``, ``qd`` (n, T)
    in model order (rad, rad/s). Rotor inertia and friction are not included."""
    chain = model.chain
    n, t = q.shape
    poses = rg.joint_poses(chain, q)
    zeros = np.zeros((n, t))
    kin = rg.forward(chain, q, qd, zeros, gravity=False, poses=poses)
    grav = rg.forward(chain, q, None, zeros, gravity=True, poses=poses)
    rest_pi = model.rest_pi()
    bodies = model.uncertain_bodies
    p_rest = np.zeros((n, t))
    b_rest = np.zeros((n, t))
    p_abs = np.zeros((n, t))
    b_abs = np.zeros((n, t))
    p_ys = [np.zeros((n, 10, t)) for _ in bodies]
    b_ys = [np.zeros((n, 10, t)) for _ in bodies]
    z3 = np.zeros((3, t))
    by_joint: dict[int, list[int]] = {}
    for bi, b in enumerate(bodies):
        by_joint.setdefault(b.joint, []).append(bi)
    for k in range(n):
        certain = bool(np.any(rest_pi[k] != 0))
        unc = by_joint.get(k, [])
        if not certain and not unc:
            continue
        wk, vk = kin.w[k], kin.v[k]
        # momentum and gravity-force columns of a body of joint k, joint-frame parameters
        a_p = rg.body_matrix(z3, z3, wk, vk)
        a_g = rg.body_matrix(z3, z3, z3, grav.dv[k])
        walk = _walk(model, kin, k)
        if certain:
            pk = rest_pi[k]
            ap, ag = np.einsum("rjt,j->rt", a_p, pk)[:, None], \
                np.einsum("rjt,j->rt", a_g, pk)[:, None]
            pk_abs = np.abs(pk)
            ap_abs = np.einsum("rjt,j->rt", np.abs(a_p), pk_abs)[:, None]
            ag_abs = np.einsum("rjt,j->rt", np.abs(a_g), pk_abs)[:, None]
            for i, sa, sl, da, dl in walk:
                p_rest[i] += _dot6(sa, sl, ap)[0]
                b_rest[i] += _dot6(sa, sl, ag)[0] - _dot6(da, dl, ap)[0]
                p_abs[i] += _dot6(np.abs(sa), np.abs(sl), ap_abs)[0]
                b_abs[i] += (_dot6(np.abs(sa), np.abs(sl), ag_abs)[0]
                             + _dot6(np.abs(da), np.abs(dl), ap_abs)[0])
        for bi in unc:
            body = bodies[bi]
            ap = np.einsum("rkt,kj->rjt", a_p, body.tmat, optimize=True)
            ag = np.einsum("rkt,kj->rjt", a_g, body.tmat, optimize=True)
            amax = _absmax(body)
            ap_abs = np.einsum("rjt,j->rt", np.abs(ap), amax)[:, None]
            ag_abs = np.einsum("rjt,j->rt", np.abs(ag), amax)[:, None]
            for i, sa, sl, da, dl in walk:
                p_ys[bi][i] = _dot6(sa, sl, ap)
                b_ys[bi][i] = _dot6(sa, sl, ag) - _dot6(da, dl, ap)
                p_abs[i] += _dot6(np.abs(sa), np.abs(sl), ap_abs)[0]
                b_abs[i] += (_dot6(np.abs(sa), np.abs(sl), ag_abs)[0]
                             + _dot6(np.abs(da), np.abs(dl), ap_abs)[0])
    return MomentumRows(p_rest, b_rest, p_ys, b_ys, p_abs, b_abs)


def _absmax(body: BodyBox) -> FloatArray:
    from iacli.dynamics.exact import pi_absmax

    return pi_absmax(body)


# --------------------------------------------------------------------------- errors


def _abs_velocities(model: RobotModel, kin: rg.Kinematics, speed: FloatArray
                    ) -> tuple[list[FloatArray], list[FloatArray]]:
    """Componentwise bounds (3, T) on the angular and linear velocity of every joint frame
    for any joint velocity ``e`` with ``|e| <= speed`` (n, T): the forward pass in absolute
    values (``|R|``, ``|p|``, ``|u|``)."""
    chain = model.chain
    ws: list[FloatArray] = []
    vs: list[FloatArray] = []
    for i in range(chain.n):
        p = int(chain.parent[i])
        r = np.abs(kin.rot[i])
        x = np.abs(kin.pos[i])
        u = np.abs(chain.axis[i])[:, None]
        if p < 0:
            w = np.zeros_like(speed[:1].repeat(3, 0))
            v = np.zeros_like(w)
        else:
            w = rg.rot_t(r, ws[p])
            v = rg.rot_t(r, vs[p] + _cross_abs(ws[p], x))
        if chain.prismatic[i]:
            v = v + u * speed[i]
        else:
            w = w + u * speed[i]
        ws.append(np.asarray(w))
        vs.append(np.asarray(v))
    return ws, vs


def _cross_abs(a: FloatArray, b: FloatArray) -> FloatArray:
    return rg._cross_abs(a, b)


def _subtree_momentum_abs(model: RobotModel, kin: rg.Kinematics, ws: list[FloatArray],
                          vs: list[FloatArray], pi_abs: FloatArray) -> list[FloatArray]:
    """Bounds (6, T) per joint on ``|H_j|``, the subtree momentum in frame ``j``, for body
    velocities bounded by ``ws``, ``vs`` and parameters bounded by ``pi_abs`` (n, 10)."""
    chain = model.chain
    n = chain.n
    t = ws[0].shape[1]
    z3 = np.zeros((3, t))
    acc = [rg.body_force_abs(pi_abs[i], z3, z3, ws[i], vs[i]) for i in range(n)]
    for i in range(n - 1, -1, -1):
        p = int(chain.parent[i])
        if p < 0:
            continue
        f = acc[i]
        r = np.abs(kin.rot[i])
        x = np.abs(kin.pos[i])
        rn = rg.rot_apply(r, f[0:3, None])[:, 0]
        rf = rg.rot_apply(r, f[3:6, None])[:, 0]
        moved = np.empty((6, t))
        moved[0:3] = rn + _cross_abs(x, rf)
        moved[3:6] = rf
        acc[p] = acc[p] + moved
    return acc


def joint_pi_absmax(model: RobotModel) -> FloatArray:
    """(n, 10) bound on ``|pi|`` per joint body (joint frame) over the box, all bodies."""
    out = np.abs(model.rest_pi())
    for b in model.uncertain_bodies:
        out[b.joint] += np.abs(b.tmat) @ _absmax(b)
    return out


def beta_velocity_error(model: RobotModel, q: FloatArray, qd: FloatArray, eps: FloatArray
                        ) -> FloatArray:
    """Bound (n, T) on ``|beta(q, qd) - beta(q, qd - e)|`` (rigid body, N·m) over the box
    and every velocity error ``|e| <= eps`` (n,) rad/s; ``q``, ``qd`` (n, T) model order.

    ``beta_j = g_j - (v_j x s_j)^T H_j`` is bilinear in the velocity through ``v_j`` and
    ``H_j``: ``B(qd, qd) - B(qd - e, qd - e) = B(qd, e) + B(e, qd) - B(e, e)``, each term
    bounded componentwise from the absolute-value forward and backward passes.
    """
    chain = model.chain
    n, t = q.shape
    kin = rg.forward(chain, q, qd, np.zeros((n, t)), gravity=False)
    e = np.broadcast_to(np.asarray(eps, float)[:, None], (n, t))
    pia = joint_pi_absmax(model)
    we, ve = _abs_velocities(model, kin, e)
    wq, vq = _abs_velocities(model, kin, np.abs(qd))
    he = _subtree_momentum_abs(model, kin, we, ve, pia)
    hq = _subtree_momentum_abs(model, kin, wq, vq, pia)
    out = np.zeros((n, t))
    for j in range(n):
        u = np.abs(chain.axis[j])[:, None]
        if chain.prismatic[j]:
            sq = (np.zeros((3, t)), _cross_abs(np.abs(kin.w[j]), u))
            se = (np.zeros((3, t)), _cross_abs(we[j], u))
        else:
            sq = (_cross_abs(np.abs(kin.w[j]), u), _cross_abs(np.abs(kin.v[j]), u))
            se = (_cross_abs(we[j], u), _cross_abs(ve[j], u))

        def dot(s: tuple[FloatArray, FloatArray], h: FloatArray) -> FloatArray:
            return np.asarray((s[0] * h[0:3]).sum(axis=0) + (s[1] * h[3:6]).sum(axis=0))

        out[j] = dot(sq, he[j]) + dot(se, hq[j]) + dot(se, he[j])
    return out


def mass_matrix_abs(model: RobotModel, q: FloatArray) -> FloatArray:
    """Bound (n, n, T) on ``|M_rc(q)|`` over the box (rotor inertia included); ``q`` (n, T)
    model order. From the magnitude bounds of the mass-matrix channels."""
    from iacli.dynamics.exact import _mass_channels

    n, t = q.shape
    poses = rg.joint_poses(model.chain, q)
    chans = _mass_channels(model, poses, list(range(n)), model.rest_pi(),
                           model.uncertain_bodies)
    out = np.zeros((n, n, t))
    for c, ch in enumerate(chans):
        out[:, c] = ch.abs_rest
    rotor = np.max(np.abs(model.joint_box.rotor), axis=1)
    out[np.arange(n), np.arange(n)] += rotor[:, None]
    return out
