"""Compiled (numba) per-sample rows of the momentum form and the bounds on filtered rows.

:mod:`iacli.dynamics.momentum` states the maths and is the readable numpy reference; this
module runs the same recursion one sample at a time in compiled loops (the numpy version
spends most of its time on (3, T) temporaries):

* :func:`rows` -- the regressor rows of ``p = M(q) qd`` and ``beta = g - C^T qd`` and their
  magnitude bounds, as :func:`iacli.dynamics.momentum.momentum_rows` (agreement to
  rounding, tests/test_momentum_kernel.py): a certain body's rows from its body force
  ``I v`` (and ``I g``), an uncertain body's from the ancestors' axes, velocity and gravity
  moved into its link frame (``s^T A(v_k) T = (X s)^T A(X v_k)``: no 10x10 parameter map
  per sample), the magnitude bounds from the absolute twins of those computations (a moved
  sum can cancel; the bound must cover its terms); and the two velocity-error bounds of the
  detector:

  - ``meps`` (n, T): a bound on ``|M(q) e|`` over the box and ``|e| <= eps``,
    ``sum_c |M_rc| eps_c <= sum_bodies |s_r|^T |I_b| z_b`` with ``z_b = sum_c |s_c| eps_c``,
    every axis moved exactly into the body's frame (its link frame for an uncertain body,
    with the link-frame parameter bounds): the same quantity as the magnitude bound of the
    mass-matrix channels (:func:`iacli.dynamics.momentum.mass_matrix_abs`) times ``eps``,
    computed in O(depth) per body instead of O(depth^2);
  - ``beps`` (n, T): a bound on ``|beta(q, qd) - beta(q, qd - e)|`` (rigid body). With
    ``V_j(e) = sum_{c <= j} s_c e_c`` the velocity error of frame ``j`` seen in the body's
    frame and ``d_j = v_j x s_j``, the body's term ``d_j . (I v)`` changes by
    ``(V_j x s_j) . I v + d_j . I V - (V_j x s_j) . I V`` (bilinear; ``V`` the body's own
    velocity error), each bounded componentwise, with ``V_j x s_j = (sum_{c < j} s_c e_c) x
    s_j`` (``s_j x s_j = 0``) and ``|sum_c s_c e_c| <= sum_c |s_c| eps_c``. The axes are
    moved exactly (no product of ``|R|`` along the chain): never looser than
    :func:`iacli.dynamics.momentum.beta_velocity_error`, usually tighter.

* :func:`rigid_extremes` -- the exact bound over the box of the filtered uncertain-body
  rows (:func:`iacli.dynamics.exact.body_extremes` per row, the kernel's compiled
  ``_body_ext``), with the nominal value and the magnitude bound, skipping the rows that
  are zero by structure (a body only moves its ancestors' joints).

Arrays: (n, T) in model order, N·m·s (momentum rows) or N·m; per uncertain body rows
``(nb, n * 10, T)`` (row ``i * 10 + p``: joint ``i``, link-frame parameter ``p``).
"""

from __future__ import annotations

import itertools
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from iacli.dynamics import kernel as kn
from iacli.dynamics.kernel import _body_ext, _body_force, _body_matrix, _cross, _jit
from iacli.dynamics.model import RobotModel

_rot, _rot_t = kn._rot, kn._rot_t

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@kn._inline
def _crossm_abs(a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    """Componentwise bound on the spatial motion cross product ``|a x b|`` (6,) from
    non-negative ``a``, ``b`` (6,): ``(a_w x b_w, a_w x b_v + a_v x b_w)``."""
    out[0] = a[1] * b[2] + a[2] * b[1]
    out[1] = a[2] * b[0] + a[0] * b[2]
    out[2] = a[0] * b[1] + a[1] * b[0]
    out[3] = a[1] * b[5] + a[2] * b[4] + a[4] * b[2] + a[5] * b[1]
    out[4] = a[2] * b[3] + a[0] * b[5] + a[5] * b[0] + a[3] * b[2]
    out[5] = a[0] * b[4] + a[1] * b[3] + a[3] * b[1] + a[4] * b[0]


@kn._inline
def _force_abs(pa: FloatArray, m6: FloatArray, out: FloatArray, io: FloatArray,
               sv: FloatArray, z3: FloatArray) -> None:
    """Bound (6,) on ``|I m|`` (spatial inertia with ``|pi| <= pa`` (10,) times a motion
    ``|m| <= m6`` (6,)): the kernel's absolute body force with zero velocity."""
    _body_force(pa, z3, z3, m6[0:3], m6[3:6], out, True, io, sv)


@kn._inline
def _dot6(a: FloatArray, b: FloatArray) -> float:
    return float(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4]
                 + a[5] * b[5])


@kn._inline
def _to_frame(rot: FloatArray, pos: FloatArray, a: FloatArray, out: FloatArray,
              t1: FloatArray, t2: FloatArray, t3: FloatArray) -> None:
    """Motion vector ``a`` (6,) at the origin of frame ``k`` -> at the origin of frame
    ``L`` (``rot`` the orientation of L in k, ``pos`` its origin in k), in L coordinates:
    ``(R^T a_w, R^T (a_v + a_w x pos))``."""
    _cross(a[0:3], pos, t1)
    for c in range(3):
        t2[c] = a[3 + c] + t1[c]
    _rot_t(rot, a[0:3], t3)
    _rot_t(rot, t2, t1)
    for c in range(3):
        out[c] = t3[c]
        out[3 + c] = t1[c]


@kn._inline
def _to_frame_abs(rot_abs: FloatArray, pos_abs: FloatArray, a: FloatArray, out: FloatArray,
                  t1: FloatArray, t2: FloatArray, t3: FloatArray) -> None:
    """The absolute twin of :func:`_to_frame` (``rot_abs = |R|``, ``pos_abs = |pos|``):
    ``(|R|^T |a_w|, |R|^T (|a_v| + |a_w| x |pos|))``, a componentwise bound on the moved
    vector *and* on the terms summed into it (the moved sum can cancel, e.g. for a frame
    whose origin lies on the axis moved: a rounding bound needs the terms)."""
    for c in range(3):
        t3[c] = abs(a[c])
        t2[c] = abs(a[3 + c])
    kn._cross_abs(t3, pos_abs, t1)
    for c in range(3):
        t2[c] = t2[c] + t1[c]
    _rot_t(rot_abs, t3, t1)
    for c in range(3):
        out[c] = t1[c]
    _rot_t(rot_abs, t2, t1)
    for c in range(3):
        out[3 + c] = t1[c]


@kn._inline
def _move_up(m6: FloatArray, d: int, tr: FloatArray, tp: FloatArray, t1: FloatArray,
             t2: FloatArray, t3: FloatArray) -> None:
    """Row ``d`` of ``m6`` (a motion vector at the origin of frame ``i``, in i) -> at the
    origin of frame ``k`` in k (``tr`` orientation of k in i, ``tp`` its origin in i)."""
    _cross(m6[d, 0:3], tp, t1)
    for a in range(3):
        t1[a] = m6[d, 3 + a] + t1[a]
    _rot_t(tr, t1, t2)
    _rot_t(tr, m6[d, 0:3], t3)
    for a in range(3):
        m6[d, a] = t3[a]
        m6[d, 3 + a] = t2[a]


@kn._inline
def _errors(ns: int, sx: FloatArray, dx: FloatArray, idx: IntArray, eps: FloatArray,
            vk: FloatArray, pa: FloatArray, meps: FloatArray, beps: FloatArray, s: int,
            zc: FloatArray, sa6: FloatArray, cr: FloatArray, fz: FloatArray, fv: FloatArray,
            av: FloatArray, io: FloatArray, sv: FloatArray, z3: FloatArray) -> None:
    """Velocity-error bounds of one body (module docstring) into ``meps``, ``beps`` at
    sample ``s``. ``sx``, ``dx`` (depth, 6): axes ``s_i`` and ``v_i x s_i`` of the body's
    ancestors (nearest first) in the body's frame, ``idx`` their joints; ``vk`` (6,) the
    body's velocity in that frame; ``pa`` (10,) its parameter bounds in that frame."""
    # Z of the body (all ancestors): the velocity error of the body itself
    for c in range(6):
        zc[c] = 0.0
    for d in range(ns):
        for c in range(6):
            zc[c] += abs(sx[d, c]) * eps[idx[d]]
    _force_abs(pa, zc, fz, io, sv, z3)              # |I V_b|
    for c in range(6):
        av[c] = abs(vk[c])
    _force_abs(pa, av, fv, io, sv, z3)              # |I v_b|
    # V_j x s_j = (sum over the strict ancestors c of j of s_c e_c) x s_j (s_j x s_j = 0):
    # Z of the strict ancestors, accumulated from the root down
    for c in range(6):
        zc[c] = 0.0
    for d in range(ns - 1, -1, -1):
        j = idx[d]
        for c in range(6):
            sa6[c] = abs(sx[d, c])
        _crossm_abs(zc, sa6, cr)                    # |V_j x s_j|
        for c in range(6):
            zc[c] += sa6[c] * eps[j]
        for c in range(6):
            sa6[c] = abs(dx[d, c])
        beps[j, s] += _dot6(cr, fv) + _dot6(sa6, fz) + _dot6(cr, fz)
        for c in range(6):
            sa6[c] = abs(sx[d, c])
        meps[j, s] += _dot6(sa6, fz)


@kn._inline
def _kinematics(s: int, q: FloatArray, qd: FloatArray, parent: IntArray, rot0: FloatArray,
                rk1: FloatArray, rk2: FloatArray, pos0: FloatArray, axis: FloatArray,
                prism: IntArray, gravity: FloatArray, rr: FloatArray, pp: FloatArray,
                w: FloatArray, v: FloatArray, g: FloatArray, tp: FloatArray, t1: FloatArray,
                t2: FloatArray) -> None:
    """Sample ``s``: joint poses ``rr``, ``pp`` (n, 3, 3), (n, 3); velocities ``w``, ``v``
    (n, 3) without gravity; the gravity acceleration ``g`` (n, 3); joint frames."""
    n = parent.shape[0]
    kn.joint_poses(s, q, prism, rot0, rk1, rk2, pos0, axis, rr, pp)
    for i in range(n):
        p = parent[i]
        r = rr[i]
        if p < 0:
            for a in range(3):
                w[i, a] = 0.0
                v[i, a] = 0.0
                tp[a] = -gravity[a]
            _rot_t(r, tp, g[i])
        else:
            _rot_t(r, w[p], w[i])
            _cross(w[p], pp[i], t1)
            for a in range(3):
                t1[a] = v[p, a] + t1[a]
            _rot_t(r, t1, v[i])
            _rot_t(r, g[p], g[i])
        for a in range(3):
            t2[a] = axis[i, a] * qd[i, s]
        if prism[i]:
            for a in range(3):
                v[i, a] = v[i, a] + t2[a]
        else:
            for a in range(3):
                w[i, a] = w[i, a] + t2[a]


@kn._inline
def _ancestor_axes(k: int, anc: IntArray, depth: IntArray, axis: FloatArray,
                   prism: IntArray, rr: FloatArray, pp: FloatArray, w: FloatArray,
                   v: FloatArray, sx: FloatArray, dx: FloatArray, idx: IntArray,
                   tr: FloatArray, tr2: FloatArray, tp: FloatArray, t1: FloatArray,
                   t2: FloatArray, t3: FloatArray) -> int:
    """The axes ``s_i`` and ``v_i x s_i`` of joint ``k`` and its ancestors (``k`` first)
    at the origin of frame ``k``, in k, into ``sx``, ``dx`` (depth, 6), their joints into
    ``idx``; returns the depth."""
    nd = depth[k]
    for d in range(nd):
        i = anc[k, d]
        idx[d] = i
        u = axis[i]
        if prism[i]:
            for a in range(3):
                sx[d, a] = 0.0
                sx[d, 3 + a] = u[a]
                dx[d, a] = 0.0
            _cross(w[i], u, t1)
            for a in range(3):
                dx[d, 3 + a] = t1[a]
        else:
            for a in range(3):
                sx[d, a] = u[a]
                sx[d, 3 + a] = 0.0
            _cross(w[i], u, t1)
            _cross(v[i], u, t2)
            for a in range(3):
                dx[d, a] = t1[a]
                dx[d, 3 + a] = t2[a]
        if d == 0:
            for a in range(3):
                for b in range(3):
                    tr[a, b] = rr[i, a, b]
                tp[a] = pp[i, a]
        else:
            # motion vectors (ang, lin) at the origin of frame i -> frame k
            _move_up(sx, d, tr, tp, t1, t2, t3)
            _move_up(dx, d, tr, tp, t1, t2, t3)
            _rot(rr[i], tp, t1)
            for a in range(3):
                tp[a] = pp[i, a] + t1[a]
            for a in range(3):
                for b in range(3):
                    tr2[a, b] = (rr[i, a, 0] * tr[0, b] + rr[i, a, 1] * tr[1, b]
                                 + rr[i, a, 2] * tr[2, b])
            for a in range(3):
                for b in range(3):
                    tr[a, b] = tr2[a, b]
    return int(nd)


@kn._inline
def _certain_rows(k: int, s: int, nd: int, idx: IntArray, sx: FloatArray, dx: FloatArray,
                  vk: FloatArray, gk: FloatArray, rest_pi: FloatArray, abs_pi: FloatArray,
                  f_p: FloatArray, f_g: FloatArray, f_pa: FloatArray, f_ga: FloatArray,
                  sa6: FloatArray, av6: FloatArray, io: FloatArray, sv: FloatArray,
                  z3: FloatArray, p_rest: FloatArray, b_rest: FloatArray, p_abs: FloatArray,
                  b_abs: FloatArray) -> None:
    """The certain bodies of joint ``k`` (velocity ``vk``, gravity acceleration ``gk`` in
    the joint frame): their momentum ``I v`` and gravity force ``I g`` (the kernel's body
    force, and its absolute twin for the magnitude bounds), projected on the ancestors'
    axes into the ``p`` and ``beta`` values at sample ``s``."""
    _body_force(rest_pi[k], z3, z3, vk[0:3], vk[3:6], f_p, False, io, sv)
    _body_force(rest_pi[k], z3, z3, z3, gk, f_g, False, io, sv)
    _body_force(abs_pi[k], z3, z3, vk[0:3], vk[3:6], f_pa, True, io, sv)
    _body_force(abs_pi[k], z3, z3, z3, gk, f_ga, True, io, sv)
    for d in range(nd):
        i = idx[d]
        p_rest[i, s] += _dot6(sx[d], f_p)
        b_rest[i, s] += _dot6(sx[d], f_g) - _dot6(dx[d], f_p)
        for c in range(6):
            sa6[c] = abs(sx[d, c])
            av6[c] = abs(dx[d, c])
        p_abs[i, s] += _dot6(sa6, f_pa)
        b_abs[i, s] += _dot6(sa6, f_ga) + _dot6(av6, f_pa)


@kn._inline
def _body_rows(bi: int, s: int, nd: int, idx: IntArray, sl: FloatArray, dl: FloatArray,
               sla: FloatArray, dla: FloatArray, a_p: FloatArray, a_g: FloatArray,
               f_pa: FloatArray, f_ga: FloatArray, p_ys: FloatArray, b_ys: FloatArray,
               p_abs: FloatArray, b_abs: FloatArray) -> None:
    """Uncertain body ``bi``: its link-frame regressor rows and magnitude bounds at sample
    ``s``, from everything moved into its link frame L: the ancestors' axes ``sl`` and
    ``dl`` (depth, 6), the momentum and gravity-force matrices ``a_p``, ``a_g`` (6, 10) of
    the body's velocity and gravity acceleration in L (``I_k(T pi) v_k = X* I_L(pi) X
    v_k``, so ``s^T A(v_k) T = (X s)^T A(X v_k)``: no parameter map per sample). The
    magnitude bounds use the absolute twins of the moves (``sla``, ``dla``) and ``f_pa``,
    ``f_ga`` (6,), the absolute body forces of the moved velocity and gravity twins."""
    for d in range(nd):
        i = idx[d]
        for j in range(10):
            x1 = 0.0
            x2 = 0.0
            x3 = 0.0
            for c in range(6):
                x1 += sl[d, c] * a_p[c, j]
                x2 += sl[d, c] * a_g[c, j]
                x3 += dl[d, c] * a_p[c, j]
            p_ys[bi, i * 10 + j, s] = x1
            b_ys[bi, i * 10 + j, s] = x2 - x3
        p_abs[i, s] += _dot6(sla[d], f_pa)
        b_abs[i, s] += _dot6(sla[d], f_ga) + _dot6(dla[d], f_pa)


@kn._inline
def _link_frame_moves(nd: int, sx: FloatArray, dx: FloatArray, rot: FloatArray,
                      pos: FloatArray, rot_abs: FloatArray, pos_abs: FloatArray,
                      sl4: FloatArray, w6: FloatArray, w3: FloatArray) -> None:
    """The ancestors' axes ``sx``, ``dx`` (depth, 6), the velocity ``w6[0]`` and the
    gravity acceleration ``w6[12]`` moved into an uncertain body's link frame (``rot``,
    ``pos``: L in frame k) into ``sl4[0]``, ``sl4[1]``, ``w6[1]``, ``w6[13]``, and their
    absolute twins into ``sl4[2]``, ``sl4[3]``, ``w6[14]``, ``w6[15]``."""
    t1, t2, t3 = w3[1], w3[2], w3[3]
    for d in range(nd):
        _to_frame(rot, pos, sx[d], sl4[0, d], t1, t2, t3)
        _to_frame(rot, pos, dx[d], sl4[1, d], t1, t2, t3)
        _to_frame_abs(rot_abs, pos_abs, sx[d], sl4[2, d], t1, t2, t3)
        _to_frame_abs(rot_abs, pos_abs, dx[d], sl4[3, d], t1, t2, t3)
    _to_frame(rot, pos, w6[0], w6[1], t1, t2, t3)
    _to_frame(rot, pos, w6[12], w6[13], t1, t2, t3)
    _to_frame_abs(rot_abs, pos_abs, w6[0], w6[14], t1, t2, t3)
    _to_frame_abs(rot_abs, pos_abs, w6[12], w6[15], t1, t2, t3)


@_jit
def _rows_kernel(
    parent: IntArray, rot0: FloatArray, rk1: FloatArray, rk2: FloatArray, pos0: FloatArray,
    axis: FloatArray, prism: IntArray, gravity: FloatArray, rest_pi: FloatArray,
    certain: IntArray, anc: IntArray, depth: IntArray,
    b_joint: IntArray, b_tmat: FloatArray, b_rot: FloatArray, b_pos: FloatArray,
    b_absmax: FloatArray,
    q: FloatArray, qd: FloatArray, eps: FloatArray,
    p_rest: FloatArray, b_rest: FloatArray, p_abs: FloatArray, b_abs: FloatArray,
    p_ys: FloatArray, b_ys: FloatArray, meps: FloatArray, beps: FloatArray,
    s_lo: int, s_hi: int,
) -> None:
    n, nb = parent.shape[0], b_joint.shape[0]
    abs_pi = np.abs(rest_pi)
    rr = np.empty((n, 3, 3))
    w4 = np.empty((4, n, 3))         # joint origins, velocities (w, v), gravity
    pp, w, v, g = w4[0], w4[1], w4[2], w4[3]
    sx = np.empty((n, 6))        # ancestor axes in frame k (angular | linear)
    dx = np.empty((n, 6))        # v_i x s_i in frame k
    sl4 = np.empty((4, n, 6))    # the same in an uncertain body's link frame, and their
    sl, dl, sla, dla = sl4[0], sl4[1], sl4[2], sl4[3]       # magnitude twins
    idx = np.empty(n, dtype=np.int64)
    m3 = np.empty((3, 3, 3))
    tr, tr2, io = m3[0], m3[1], m3[2]
    sv = np.empty((8, 3))
    z3 = np.zeros(3)
    w3 = np.empty((5, 3))            # 3-vector scratch
    tp, t1, t2, t3, e3 = w3[0], w3[1], w3[2], w3[3], w3[4]
    w6 = np.empty((16, 6))           # 6-vector scratch
    vk, vl, f_p, f_g, f_pa, f_ga = w6[0], w6[1], w6[2], w6[3], w6[4], w6[5]
    zc, sa6, cr, fz, fv, av6 = w6[6], w6[7], w6[8], w6[9], w6[10], w6[11]
    gk6, gl, vla, gla = w6[12], w6[13], w6[14], w6[15]  # gravity acc. (0, g); twins
    a2 = np.empty((2, 6, 10))        # momentum / gravity matrices (link frame)
    a_p, a_g = a2[0], a2[1]
    b_rot_abs, b_pos_abs = np.abs(b_rot), np.abs(b_pos)
    any_eps = bool(np.any(eps > 0))
    has_unc = np.zeros(n, dtype=np.bool_)
    has_unc[b_joint] = True
    for s in range(s_lo, s_hi):
        _kinematics(s, q, qd, parent, rot0, rk1, rk2, pos0, axis, prism, gravity, rr, pp, w,
                    v, g, tp, t1, t2)
        for i in range(n):
            p_rest[i, s] = 0.0
            b_rest[i, s] = 0.0
            p_abs[i, s] = 0.0
            b_abs[i, s] = 0.0
            meps[i, s] = 0.0
            beps[i, s] = 0.0
        for k in range(n):
            if certain[k] == 0 and not has_unc[k]:
                continue
            nd = _ancestor_axes(k, anc, depth, axis, prism, rr, pp, w, v, sx, dx, idx, tr,
                                tr2, tp, t1, t2, t3)
            for a in range(3):
                vk[a] = w[k, a]
                vk[3 + a] = v[k, a]
                gk6[a] = 0.0
                gk6[3 + a] = g[k, a]
            if certain[k] != 0:
                _certain_rows(k, s, nd, idx, sx, dx, vk, g[k], rest_pi, abs_pi, f_p, f_g,
                              f_pa, f_ga, sa6, av6, io, sv, z3, p_rest, b_rest, p_abs, b_abs)
                if any_eps:
                    _errors(nd, sx, dx, idx, eps, vk, abs_pi[k], meps, beps, s, zc, sa6,
                            cr, fz, fv, av6, io, sv, z3)
            for bi in range(nb):
                if b_joint[bi] != k:
                    continue
                # everything in the body's link frame L (b_rot, b_pos: L in frame k)
                _link_frame_moves(nd, sx, dx, b_rot[bi], b_pos[bi], b_rot_abs[bi],
                                  b_pos_abs[bi], sl4, w6, w3)
                _body_matrix(z3, z3, vl[0:3], vl[3:6], a_p, e3)
                _body_matrix(z3, z3, z3, gl[3:6], a_g, e3)
                _body_force(b_absmax[bi], z3, z3, vla[0:3], vla[3:6], f_pa, True, io, sv)
                _body_force(b_absmax[bi], z3, z3, z3, gla[3:6], f_ga, True, io, sv)
                _body_rows(bi, s, nd, idx, sl, dl, sla, dla, a_p, a_g, f_pa, f_ga, p_ys,
                           b_ys, p_abs, b_abs)
                if any_eps:
                    _errors(nd, sl, dl, idx, eps, vl, b_absmax[bi], meps, beps, s, zc, sa6, cr, fz,
                            fv, av6, io, sv, z3)


@_jit
def _extremes_kernel(y: FloatArray, offs: IntArray, b_joint: IntArray, is_anc: IntArray,
                     bt: FloatArray, pinom: FloatArray, absmax: FloatArray,
                     up: FloatArray, lo: FloatArray, nom: FloatArray, mag: FloatArray,
                     s_lo: int, s_hi: int) -> None:
    """Add each uncertain body's exact max / min, nominal and magnitude bound of the rows
    ``y[offs[bi] + i * 10 + p, s]`` ((C, T) filtered block, channel-major) to ``up``,
    ``lo``, ``nom``, ``mag`` (n, T) for samples ``s_lo <= s < s_hi``; rows of joints that
    are not ancestors of the body (``is_anc[k, i]``) are zero by structure and skipped.
    Time is the inner loop (ten contiguous streams per row group)."""
    nb = offs.shape[0]
    n = up.shape[0]
    row = np.empty(10)
    for bi in range(nb):
        k = b_joint[bi]
        for i in range(n):
            if is_anc[k, i] == 0:
                continue
            o = offs[bi] + i * 10
            for s in range(s_lo, s_hi):
                x_nom = 0.0
                x_mag = 0.0
                for c in range(10):
                    row[c] = y[o + c, s]
                    x_nom += row[c] * pinom[bi, c]
                    x_mag += abs(row[c]) * absmax[bi, c]
                up[i, s] += _body_ext(bi, row, True, bt)
                lo[i, s] += _body_ext(bi, row, False, bt)
                nom[i, s] += x_nom
                mag[i, s] += x_mag


_LOADED: set[str] = set()


def _call(fn: Any, t: int, threads: int, *args: Any) -> None:
    """Run a kernel over samples ``0 <= s < t``, split into ``threads`` ranges run in
    threads (the kernels release the GIL); the first call of a process logs if it is
    compiling (numba, once)."""
    name = fn.__name__
    cuts = np.linspace(0, t, max(1, min(threads, t // MIN_PER_THREAD)) + 1).astype(int)
    if name in _LOADED:
        if len(cuts) == 2:
            fn(*args, 0, t)
            return
        with ThreadPoolExecutor(len(cuts) - 1) as ex:
            for f in [ex.submit(fn, *(*args, int(a), int(b)))
                      for a, b in itertools.pairwise(cuts)]:
                f.result()
        return
    timer = threading.Timer(kn.COMPILE_NOTICE_S, kn.log.warning,
                            ("compiling the momentum-form kernels (numba, once: about a "
                             "minute; cached on disk for later runs) ...",))
    timer.daemon = True
    timer.start()
    try:
        fn(*args, 0, t)
    finally:
        timer.cancel()
    _LOADED.add(name)


MIN_PER_THREAD = 2048
"""Fewest samples per thread when a block is split (``threads`` > 1)."""


def rows(model: RobotModel, q: FloatArray, qd: FloatArray, eps: FloatArray,
         threads: int = 1) -> dict[str, FloatArray]:
    """Rows and bounds of a block (module docstring); ``q``, ``qd`` (n, T) model order
    (rad, rad/s), ``eps`` (n,) rad/s (model order); ``threads``: split the samples over
    that many threads. Returns ``p_rest``, ``b_rest``, ``p_abs``, ``b_abs``, ``meps``,
    ``beps`` (n, T) and ``p_ys``, ``b_ys`` (nb, n * 10, T). Rotor inertia and friction are
    not included."""
    a = kn.pack(model).arrays
    n, t = q.shape
    nb = len(model.uncertain_bodies)
    out = {k: np.empty((n, t)) for k in ("p_rest", "b_rest", "p_abs", "b_abs", "meps",
                                          "beps")}
    p_ys = np.zeros((nb, n * 10, t))
    b_ys = np.zeros((nb, n * 10, t))
    _call(cast(Any, _rows_kernel), t, threads, *a[:17],
          np.ascontiguousarray(q, dtype=np.float64),
          np.ascontiguousarray(qd, dtype=np.float64),
          np.ascontiguousarray(eps, dtype=np.float64),
          out["p_rest"], out["b_rest"], out["p_abs"], out["b_abs"], p_ys, b_ys,
          out["meps"], out["beps"])
    out["p_ys"] = p_ys
    out["b_ys"] = b_ys
    return out


def ancestors(model: RobotModel) -> IntArray:
    """(n, n) with ``[k, i] = 1`` where joint ``i`` is ``k`` or one of its ancestors."""
    chain = model.chain
    n = model.n
    out = np.zeros((n, n), dtype=np.int64)
    for k in range(n):
        i = k
        while i >= 0:
            out[k, i] = 1
            i = int(chain.parent[i])
    return out


def rigid_extremes(model: RobotModel, y: FloatArray, offs: list[int], pinom: FloatArray,
                   absmax: FloatArray, up: FloatArray, lo: FloatArray, nom: FloatArray,
                   mag: FloatArray, threads: int = 1) -> None:
    """Add the uncertain bodies' exact extremes of the filtered rows (module docstring)
    to ``up``, ``lo``, ``nom``, ``mag`` (n, T), in place. ``y`` (C, T) filtered block
    (channel-major), ``offs`` the first row of each body's (n * 10) rows, ``pinom``, ``absmax``
    (nb, 10) link-frame nominal parameters and magnitude bounds."""
    a = kn.pack(model).arrays
    b_joint, bt = a[12], a[18]
    _call(cast(Any, _extremes_kernel), y.shape[1], threads,
          np.ascontiguousarray(y, dtype=np.float64),
          np.asarray(offs, dtype=np.int64), b_joint, ancestors(model), bt,
          np.ascontiguousarray(pinom), np.ascontiguousarray(absmax), up, lo, nom, mag)
