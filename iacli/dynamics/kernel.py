"""Compiled (numba) per-sample kernel of the exact envelope.

:func:`iacli.dynamics.exact.exact_bounds` states the method; its numpy implementation
works on whole arrays of samples, so every elementary step is a pass over memory and
most of the time goes to temporaries. This module runs the same algorithm one sample at
a time in compiled loops with every intermediate in registers or a small workspace: the
same kinematics and regressor channels (:mod:`iacli.dynamics.regressor`), the same
mass-matrix channels, sign enclosures of ``M_ij``, attained vertices, vertex search with
its tie-breaking, magnitude bound ``S`` and outward rounding (``fastmath`` off: no
reassociation). Three shortcuts, each exact:

* the monotonicity screen of the COM box works per coordinate: a coordinate whose
  partial derivative keeps its sign over the box is fixed at that bound and the KKT
  enumeration runs on the remaining face (numpy: all coordinates or none);
* a KKT pattern with a free coordinate whose ``Q_kk >= 0`` is skipped before solving
  (it cannot pass Sylvester's test);
* ``M`` is symmetric: the channels and enclosures of ``M_ij`` and ``M_ji`` are computed
  once.

So the bounds agree with the numpy implementation to rounding, except that an
ill-conditioned KKT system met only in a skipped pattern no longer triggers the
(looser, sound) centred-form fallback (tests/test_kernel.py; tests/test_com_box.py checks
the quadratic maxima against 60 digits).

:func:`pack` flattens a :class:`~iacli.dynamics.model.RobotModel` into the arrays the
kernel reads (cached per model); :func:`run` fills the result arrays. numba compiles the
kernel on first use (about 45 s on this project's CI machine) and caches it on disk
(``cache=True``: next to the module, or in ``NUMBA_CACHE_DIR``); later processes load it
in well under a second.

Array conventions: (n, T) per joint and sample in model order (rad, rad/s, rad/s^2;
N·m); spatial vectors (angular | linear) in joint frames.
"""

from __future__ import annotations

import hashlib
import logging
import threading
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar, cast

import numba
import numpy as np
from numpy.typing import NDArray

from iacli.dynamics.model import BodyBox, RobotModel
from iacli.dynamics.spatial import skew

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
_F = TypeVar("_F", bound=Callable[..., Any])

_PHI = 2.0**-53 + 2.0**-105
_ETA = 2.0**-1074
ILL_CONDITIONED = 1e-9


def _jit(fn: _F) -> _F:
    return cast(_F, numba.njit(cache=True, nogil=True)(fn))


def _inline(fn: _F) -> _F:
    return cast(_F, numba.njit(cache=True, nogil=True, inline="always")(fn))


# --------------------------------------------------------------------------- scalar helpers


@_inline
def _down(x: float) -> float:
    r = x - (abs(x) * _PHI + _ETA)
    return r if r == r else -np.inf


@_inline
def _up(x: float) -> float:
    r = x + (abs(x) * _PHI + _ETA)
    return r if r == r else np.inf


# Body table: one row of floats per uncertain body (see :func:`pack`).
BT_MASS = 0          # m_lo, m_hi
BT_COM = 2           # lo, hi of COM x, y, z (interleaved)
BT_MODE = 8          # 0: inertia scale x reference, 1: inertia entry box
BT_ICREF = 9         # reference inertia about the COM (6)
BT_SCALE = 15        # scale lo, hi
BT_ICBOX = 17        # lo, hi of the 6 entries (interleaved)
BT_HULL_C = 29       # centre of the per-entry hull of pi (10)
BT_HULL_R = 39       # its radius (10)
BT_WIDTH = 49


@_inline
def _qform(ym: float, h0: float, h1: float, h2: float, q00: float, q01: float, q02: float,
           q11: float, q12: float, q22: float, x0: float, x1: float, x2: float) -> float:
    """``ym + h . x + x^T Q x`` (Q symmetric, upper triangle given)."""
    val = ym + h0 * x0 + h1 * x1 + h2 * x2
    val = val + x0 * (q00 * x0 + q01 * x1 + q02 * x2)
    val = val + x1 * (q01 * x0 + q11 * x1 + q12 * x2)
    val = val + x2 * (q02 * x0 + q12 * x1 + q22 * x2)
    return val


@_inline
def _centred(y: FloatArray, sgn: float, bt: FloatArray, bi: int) -> tuple[float, float]:
    """``g(c0)`` and the radius ``R`` of the centred form of ``sgn * g`` over body
    ``bi``'s COM box (:func:`iacli.dynamics.exact._centred_form`): ``sgn g`` stays within
    ``g(c0) +- R``."""
    ym, h0, h1, h2 = sgn * y[0], sgn * y[1], sgn * y[2], sgn * y[3]
    xx, xy, yy, xz, yz, zz = (sgn * y[4], sgn * y[5], sgn * y[6], sgn * y[7], sgn * y[8],
                              sgn * y[9])
    q00, q11, q22 = yy + zz, xx + zz, xx + yy
    q01, q02, q12 = -0.5 * xy, -0.5 * xz, -0.5 * yz
    l0, u0 = bt[bi, BT_COM], bt[bi, BT_COM + 1]
    l1, u1 = bt[bi, BT_COM + 2], bt[bi, BT_COM + 3]
    l2, u2 = bt[bi, BT_COM + 4], bt[bi, BT_COM + 5]
    c0, c1, c2 = 0.5 * (l0 + u0), 0.5 * (l1 + u1), 0.5 * (l2 + u2)
    r0, r1, r2 = 0.5 * (u0 - l0), 0.5 * (u1 - l1), 0.5 * (u2 - l2)
    g0 = _qform(ym, h0, h1, h2, q00, q01, q02, q11, q12, q22, c0, c1, c2)
    b0 = h0 + 2.0 * (q00 * c0 + q01 * c1 + q02 * c2)
    b1 = h1 + 2.0 * (q01 * c0 + q11 * c1 + q12 * c2)
    b2 = h2 + 2.0 * (q02 * c0 + q12 * c1 + q22 * c2)
    big_r = abs(b0) * r0
    big_r += abs(q00) * (r0 * r0) + abs(q01) * (r0 * r1) + abs(q02) * (r0 * r2)
    big_r += abs(b1) * r1
    big_r += abs(q01) * (r1 * r0) + abs(q11) * (r1 * r1) + abs(q12) * (r1 * r2)
    big_r += abs(b2) * r2
    big_r += abs(q02) * (r2 * r0) + abs(q12) * (r2 * r1) + abs(q22) * (r2 * r2)
    return g0, big_r


@_inline
def _better(val: float, best: float) -> float:
    return val if (val > best or val != val) else best


@_inline
def _pick(i: int, v0: Any, v1: Any, v2: Any) -> Any:
    """Component ``i`` of (v0, v1, v2)."""
    return v0 if i == 0 else (v1 if i == 1 else v2)


@_inline
def _qij(i: int, j: int, q00: float, q01: float, q02: float, q11: float, q12: float,
         q22: float) -> float:
    """Entry (i, j) of the symmetric Q given by its upper triangle."""
    lo, hi = min(i, j), max(i, j)
    if lo == 0:
        return float(_pick(hi, q00, q01, q02))
    return q11 if hi == 1 else (q12 if lo == 1 else q22)


@_inline
def _edge_max(best: float, k: int, ym: float, h0: float, h1: float, h2: float, q00: float,
              q01: float, q02: float, q11: float, q12: float, q22: float, l0: float,
              u0: float, l1: float, u1: float, l2: float, u2: float, f0: bool, f1: bool,
              f2: bool) -> float:
    """KKT patterns with coordinate ``k`` stationary and the other two (``a < b``) at
    each of their bounds (free coordinates ``f``: two bounds, else one)."""
    qkk = _qij(k, k, q00, q01, q02, q11, q12, q22)
    if not (_pick(k, f0, f1, f2) and qkk < 0):
        return best
    a = 1 if k == 0 else 0
    b = 1 if k == 2 else 2
    hk = _pick(k, h0, h1, h2)
    lk, uk = _pick(k, l0, l1, l2), _pick(k, u0, u1, u2)
    la, ua = _pick(a, l0, l1, l2), _pick(a, u0, u1, u2)
    lb, ub = _pick(b, l0, l1, l2), _pick(b, u0, u1, u2)
    qka = _qij(k, a, q00, q01, q02, q11, q12, q22)
    qkb = _qij(k, b, q00, q01, q02, q11, q12, q22)
    for ia in range(2 if _pick(a, f0, f1, f2) else 1):
        xa = la if ia == 0 else ua
        for ib in range(2 if _pick(b, f0, f1, f2) else 1):
            xb = lb if ib == 0 else ub
            xk = min(max((-0.5 * (hk + 2.0 * (qka * xa + qkb * xb))) / qkk, lk), uk)
            if k == 0:
                x0, x1, x2 = xk, xa, xb
            elif k == 1:
                x0, x1, x2 = xa, xk, xb
            else:
                x0, x1, x2 = xa, xb, xk
            best = _better(_qform(ym, h0, h1, h2, q00, q01, q02, q11, q12, q22,
                                  x0, x1, x2), best)
    return best


@_inline
def _face_max(best: float, ill: bool, b: int, ym: float, h0: float, h1: float, h2: float,
              q00: float, q01: float, q02: float, q11: float, q12: float, q22: float,
              l0: float, u0: float, l1: float, u1: float, l2: float, u2: float, f0: bool,
              f1: bool, f2: bool) -> tuple[float, bool]:
    """KKT patterns with the two coordinates other than ``b`` (``k < l``) stationary and
    ``b`` at each of its bounds; ``ill`` is set where the 2x2 system is ill-conditioned."""
    k = 1 if b == 0 else 0
    l_ = 1 if b == 2 else 2
    a00 = _qij(k, k, q00, q01, q02, q11, q12, q22)
    a01 = _qij(k, l_, q00, q01, q02, q11, q12, q22)
    a11 = _qij(l_, l_, q00, q01, q02, q11, q12, q22)
    if not (_pick(k, f0, f1, f2) and _pick(l_, f0, f1, f2) and a00 < 0 and a11 < 0):
        return best, ill
    det = a00 * a11 - a01 * a01
    if abs(det) <= ILL_CONDITIONED * (abs(a00 * a11) + a01 * a01):
        ill = True
    if not det > 0:
        return best, ill
    hk, hl = _pick(k, h0, h1, h2), _pick(l_, h0, h1, h2)
    qkb = _qij(k, b, q00, q01, q02, q11, q12, q22)
    qlb = _qij(l_, b, q00, q01, q02, q11, q12, q22)
    lb, ub = _pick(b, l0, l1, l2), _pick(b, u0, u1, u2)
    for ib in range(2 if _pick(b, f0, f1, f2) else 1):
        xb = lb if ib == 0 else ub
        e0 = -0.5 * (hk + 2.0 * (qkb * xb))
        e1 = -0.5 * (hl + 2.0 * (qlb * xb))
        xk = min(max((e0 * a11 - a01 * e1) / det, _pick(k, l0, l1, l2)), _pick(k, u0, u1, u2))
        xl = min(max((a00 * e1 - a01 * e0) / det, _pick(l_, l0, l1, l2)),
                 _pick(l_, u0, u1, u2))
        if b == 2:
            x0, x1, x2 = xk, xl, xb
        elif b == 1:
            x0, x1, x2 = xk, xb, xl
        else:
            x0, x1, x2 = xb, xk, xl
        best = _better(_qform(ym, h0, h1, h2, q00, q01, q02, q11, q12, q22, x0, x1, x2), best)
    return best, ill


@_jit
def _com_max(y: FloatArray, sgn: float, bt: FloatArray, bi: int) -> float:
    """``max_c sgn g(c)`` over body ``bi``'s COM box, ``g = y0 + yh . c + c^T Q c``.

    1. The screen of :func:`iacli.dynamics.exact._com_max`, per coordinate: where the
       partial derivative ``dg/dc_k`` keeps its sign over the whole box (``|b_k| > 2
       sum_l |Q_kl| r_l``, ``b`` the gradient at the centre), every maximiser has ``c_k``
       at the bound of that sign, so the coordinate is fixed there.
    2. On the remaining face, the exact KKT enumeration of
       :func:`iacli.dynamics.exact.plan_max`: vertices, then each set ``F`` of free
       coordinates with ``Q_FF`` negative definite (Sylvester's test; a pattern with a
       ``Q_kk >= 0``, ``k`` in ``F``, is skipped before solving), its stationary point
       ``2 Q_FF c_F = -lin_F`` clipped into the box and ``g`` evaluated there.
    3. Where a KKT system is ill-conditioned, the sound centred form over the whole box
       (never below the maximum).

    Scalars throughout (no scratch arrays: nothing for the compiler to alias).
    """
    ym, h0, h1, h2 = sgn * y[0], sgn * y[1], sgn * y[2], sgn * y[3]
    xx, xy, yy, xz, yz, zz = (sgn * y[4], sgn * y[5], sgn * y[6], sgn * y[7], sgn * y[8],
                              sgn * y[9])
    q00, q11, q22 = yy + zz, xx + zz, xx + yy
    q01, q02, q12 = -0.5 * xy, -0.5 * xz, -0.5 * yz
    l0, u0 = bt[bi, BT_COM], bt[bi, BT_COM + 1]
    l1, u1 = bt[bi, BT_COM + 2], bt[bi, BT_COM + 3]
    l2, u2 = bt[bi, BT_COM + 4], bt[bi, BT_COM + 5]
    c0, c1, c2 = 0.5 * (l0 + u0), 0.5 * (l1 + u1), 0.5 * (l2 + u2)
    r0, r1, r2 = 0.5 * (u0 - l0), 0.5 * (u1 - l1), 0.5 * (u2 - l2)
    # 1. screen (the gradient of sgn g is sgn times that of g: same test)
    b0 = h0 + 2.0 * (q00 * c0 + q01 * c1 + q02 * c2)
    b1 = h1 + 2.0 * (q01 * c0 + q11 * c1 + q12 * c2)
    b2 = h2 + 2.0 * (q02 * c0 + q12 * c1 + q22 * c2)
    d0 = 2.0 * (abs(q00) * r0 + abs(q01) * r1 + abs(q02) * r2)
    d1 = 2.0 * (abs(q01) * r0 + abs(q11) * r1 + abs(q12) * r2)
    d2 = 2.0 * (abs(q02) * r0 + abs(q12) * r1 + abs(q22) * r2)
    f0 = r0 > 0 and not (abs(b0) > d0 * (1.0 + 1e-9) + 1e-300)
    f1 = r1 > 0 and not (abs(b1) > d1 * (1.0 + 1e-9) + 1e-300)
    f2 = r2 > 0 and not (abs(b2) > d2 * (1.0 + 1e-9) + 1e-300)
    if not f0:
        l0 = u0 = (u0 if b0 >= 0 else l0) if r0 > 0 else l0
    if not f1:
        l1 = u1 = (u1 if b1 >= 0 else l1) if r1 > 0 else l1
    if not f2:
        l2 = u2 = (u2 if b2 >= 0 else l2) if r2 > 0 else l2
    if not (f0 or f1 or f2):
        return _qform(ym, h0, h1, h2, q00, q01, q02, q11, q12, q22, l0, l1, l2)
    # 2. KKT on the face [l, u]
    best = -np.inf
    ill = False
    n0 = 2 if f0 else 1
    n1 = 2 if f1 else 1
    n2 = 2 if f2 else 1
    for i0 in range(n0):
        x0 = l0 if i0 == 0 else u0
        for i1 in range(n1):
            x1 = l1 if i1 == 0 else u1
            for i2 in range(n2):
                x2 = l2 if i2 == 0 else u2
                best = _better(_qform(ym, h0, h1, h2, q00, q01, q02, q11, q12, q22,
                                      x0, x1, x2), best)
    # one free coordinate k, the others at their bounds; then two free, the third (b) at
    # its bounds
    for k in range(3):
        best = _edge_max(best, k, ym, h0, h1, h2, q00, q01, q02, q11, q12, q22,
                         l0, u0, l1, u1, l2, u2, f0, f1, f2)
    for b in (2, 1, 0):
        best, ill = _face_max(best, ill, b, ym, h0, h1, h2, q00, q01, q02, q11, q12, q22,
                              l0, u0, l1, u1, l2, u2, f0, f1, f2)
    # all three free
    if f0 and f1 and f2 and q00 < 0 and q11 < 0 and q22 < 0:
        m00, m01, m02, m11, m12, m22 = q00, q01, q02, q11, q12, q22
        e0, e1, e2 = -0.5 * h0, -0.5 * h1, -0.5 * h2
        c00 = m11 * m22 - m12 * m12
        c01 = m12 * m02 - m01 * m22
        c02 = m01 * m12 - m11 * m02
        det = m00 * c00 + m01 * c01 + m02 * c02
        det2 = m00 * m11 - m01 * m01
        mag = (abs(m00 * c00) + abs(m01 * c01) + abs(m02 * c02)
               + abs(m00) * (abs(m11 * m22) + abs(m12 * m12))
               + abs(m01) * (abs(m12 * m02) + abs(m01 * m22))
               + abs(m02) * (abs(m01 * m12) + abs(m11 * m02)))
        if abs(det) <= ILL_CONDITIONED * mag:
            ill = True
        if det2 > 0 and det < 0:
            x0 = (c00 * e0 + (m02 * m12 - m01 * m22) * e1 + (m01 * m12 - m02 * m11) * e2) / det
            x1 = (c01 * e0 + (m00 * m22 - m02 * m02) * e1 + (m02 * m01 - m00 * m12) * e2) / det
            x2 = (c02 * e0 + (m01 * m02 - m00 * m12) * e1 + (m00 * m11 - m01 * m01) * e2) / det
            best = _better(_qform(ym, h0, h1, h2, q00, q01, q02, q11, q12, q22,
                                  min(max(x0, l0), u0), min(max(x1, l1), u1),
                                  min(max(x2, l2), u2)), best)
    if ill:
        g0, big_r = _centred(y, sgn, bt, bi)
        bound = g0 + big_r
        alt = bound + 2e-12 * abs(bound)
        if alt > best:
            best = alt
    return best


@_inline
def _inertia_part(y: FloatArray, bt: FloatArray, bi: int) -> tuple[float, float]:
    """Range (lo, hi) of the linear inertia term ``y_I . I_c`` over the body's box."""
    if bt[bi, BT_MODE] == 0.0:
        h = 0.0
        for k in range(6):
            h += bt[bi, BT_ICREF + k] * y[4 + k]
        a, b = bt[bi, BT_SCALE] * h, bt[bi, BT_SCALE + 1] * h
        return min(a, b), max(a, b)
    cen = 0.0
    spread = 0.0
    for k in range(6):
        cen += 0.5 * (bt[bi, BT_ICBOX + 2 * k] + bt[bi, BT_ICBOX + 2 * k + 1]) * y[4 + k]
    for k in range(6):
        spread += 0.5 * (bt[bi, BT_ICBOX + 2 * k + 1] - bt[bi, BT_ICBOX + 2 * k]) \
            * abs(y[4 + k])
    return cen - spread, cen + spread


@_jit
def _body_ext(bi: int, y: FloatArray, upper: bool, bt: FloatArray) -> float:
    """Exact max (``upper``) or min of ``y . pi`` (``y`` (10,)) over body ``bi``'s box."""
    m_lo, m_hi = bt[bi, BT_MASS], bt[bi, BT_MASS + 1]
    ilo, ihi = _inertia_part(y, bt, bi)
    if upper:
        g = _com_max(y, 1.0, bt, bi)
        return float(max(m_hi * g, m_lo * g) + ihi)
    g = -_com_max(y, -1.0, bt, bi)
    return float(min(m_hi * g, m_lo * g) + ilo)


@_jit
def _enclosure(bi: int, y: FloatArray, bt: FloatArray) -> tuple[float, float]:
    """:func:`iacli.dynamics.exact._body_enclosure` for one row ``y`` (10,)."""
    cen = 0.0
    rad = 0.0
    for k in range(10):
        cen += bt[bi, BT_HULL_C + k] * y[k]
    for k in range(10):
        rad += bt[bi, BT_HULL_R + k] * abs(y[k])
    lo_h, hi_h = cen - rad, cen + rad
    g0, big_r = _centred(y, 1.0, bt, bi)
    m_lo, m_hi = bt[bi, BT_MASS], bt[bi, BT_MASS + 1]
    glo, ghi = g0 - big_r, g0 + big_r
    lo_m = min(m_lo * glo, m_hi * glo)
    hi_m = max(m_lo * ghi, m_hi * ghi)
    lo_i, hi_i = _inertia_part(y, bt, bi)
    return max(lo_h, lo_m + lo_i), min(hi_h, hi_m + hi_i)


@_inline
def _cross(a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0], out[1], out[2] = x, y, z


@_inline
def _cross_abs(a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    x = a[1] * b[2] + a[2] * b[1]
    y = a[2] * b[0] + a[0] * b[2]
    z = a[0] * b[1] + a[1] * b[0]
    out[0], out[1], out[2] = x, y, z


@_inline
def _rot_t(r: FloatArray, x: FloatArray, out: FloatArray) -> None:
    """``out = R^T x`` (in the order of :func:`iacli.dynamics.regressor.rot_t`)."""
    a = r[0, 0] * x[0] + r[1, 0] * x[1] + r[2, 0] * x[2]
    b = r[0, 1] * x[0] + r[1, 1] * x[1] + r[2, 1] * x[2]
    c = r[0, 2] * x[0] + r[1, 2] * x[1] + r[2, 2] * x[2]
    out[0], out[1], out[2] = a, b, c


@_inline
def _rot(r: FloatArray, x: FloatArray, out: FloatArray) -> None:
    a = r[0, 0] * x[0] + r[0, 1] * x[1] + r[0, 2] * x[2]
    b = r[1, 0] * x[0] + r[1, 1] * x[1] + r[1, 2] * x[2]
    c = r[2, 0] * x[0] + r[2, 1] * x[1] + r[2, 2] * x[2]
    out[0], out[1], out[2] = a, b, c


@_inline
def _sym(p: FloatArray, out: FloatArray) -> None:
    """3x3 symmetric matrix from ``p[4:10]`` = (xx, xy, yy, xz, yz, zz)."""
    out[0, 0], out[0, 1], out[0, 2] = p[4], p[5], p[7]
    out[1, 0], out[1, 1], out[1, 2] = p[5], p[6], p[8]
    out[2, 0], out[2, 1], out[2, 2] = p[7], p[8], p[9]


@_inline
def _body_force(p: FloatArray, w: FloatArray, v: FloatArray, dw: FloatArray, dv: FloatArray,
                out: FloatArray, absolute: bool, io: FloatArray, sv: FloatArray) -> None:
    """:func:`iacli.dynamics.regressor.body_force` (or ``body_force_abs``) into ``out`` (6,);
    ``io`` (3, 3) and ``sv`` (8, 3) scratch."""
    _sym(p, io)
    h = p[1:4]
    t1, t2, t3, e = sv[0], sv[1], sv[2], sv[3]
    if absolute:
        aw, av, adw, adv = sv[4], sv[5], sv[6], sv[7]
        for k in range(3):
            aw[k], av[k], adw[k], adv[k] = abs(w[k]), abs(v[k]), abs(dw[k]), abs(dv[k])
        _rot(io, aw, t1)
        _cross_abs(aw, t1, t2)
        _rot(io, adw, t3)
        _cross_abs(av, aw, e)
        for k in range(3):
            e[k] = e[k] + adv[k]
        _cross_abs(e, h, t1)
        for k in range(3):
            out[k] = t3[k] + t2[k] + t1[k]
        _cross_abs(aw, av, e)
        _cross_abs(adw, h, t1)
        _cross_abs(aw, h, t2)
        _cross_abs(aw, t2, t3)
        for k in range(3):
            out[3 + k] = p[0] * (adv[k] + e[k]) + t1[k] + t3[k]
        return
    _rot(io, w, t1)
    _cross(w, t1, t2)
    _rot(io, dw, t3)
    _cross(v, w, e)
    for k in range(3):
        e[k] = e[k] - dv[k]
    _cross(e, h, t1)
    for k in range(3):
        out[k] = t3[k] + t2[k] + t1[k]
    _cross(w, v, e)
    _cross(dw, h, t1)
    _cross(w, h, t2)
    _cross(w, t2, t3)
    for k in range(3):
        out[3 + k] = p[0] * (dv[k] + e[k]) + t1[k] + t3[k]


@_inline
def _body_matrix(w: FloatArray, v: FloatArray, dw: FloatArray, dv: FloatArray,
                 a: FloatArray, e: FloatArray) -> None:
    """:func:`iacli.dynamics.regressor.body_matrix` into ``a`` (6, 10); ``e`` (3,) scratch."""
    a[:, :] = 0.0
    _cross(v, w, e)
    for k in range(3):
        e[k] = e[k] - dv[k]
    a[0, 2], a[0, 3] = -e[2], e[1]
    a[1, 1], a[1, 3] = e[2], -e[0]
    a[2, 1], a[2, 2] = -e[1], e[0]
    wx, wy, wz = w[0], w[1], w[2]
    ax, ay, az = dw[0], dw[1], dw[2]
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
    _cross(w, v, e)
    for k in range(3):
        a[3 + k, 0] = dv[k] + e[k]
    ww = wx * wx + wy * wy + wz * wz
    a[3, 1], a[3, 2], a[3, 3] = wx * wx - ww, -az + wx * wy, ay + wx * wz
    a[4, 1], a[4, 2], a[4, 3] = az + wy * wx, wy * wy - ww, -ax + wy * wz
    a[5, 1], a[5, 2], a[5, 3] = -ay + wz * wx, ax + wz * wy, wz * wz - ww


@_inline
def _ip10(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float, c0: float,
          c1: float, c2: float, d0: float, d1: float, d2: float, sg: float
          ) -> tuple[float, float, float, float, float, float, float, float, float, float]:
    """Coefficients (10,) of ``s_i^T I(pi) s_j`` in the standard parameters for the axes
    ``s_i = (a, b)``, ``s_j = (c, d)`` (angular, linear), as
    :func:`iacli.dynamics.regressor.inertia_products`; ``sg = +1`` with absolute values
    gives the magnitude bound of its terms."""
    return (b0 * d0 + b1 * d1 + b2 * d2,
            d1 * a2 + sg * d2 * a1 + b1 * c2 + sg * b2 * c1,
            d2 * a0 + sg * d0 * a2 + b2 * c0 + sg * b0 * c2,
            d0 * a1 + sg * d1 * a0 + b0 * c1 + sg * b1 * c0,
            a0 * c0, a0 * c1 + a1 * c0, a1 * c1, a0 * c2 + a2 * c0, a1 * c2 + a2 * c1,
            a2 * c2)


@_inline
def joint_poses(s: int, q: FloatArray, prism: IntArray, rot0: FloatArray, rk1: FloatArray,
                rk2: FloatArray, pos0: FloatArray, axis: FloatArray, rr: FloatArray,
                pp: FloatArray) -> None:
    """Sample ``s``: the pose of every joint frame in its parent, rotation ``rr`` (n, 3, 3)
    and origin ``pp`` (n, 3) (m), from ``q`` (n, T) (rad or m), as
    :func:`iacli.dynamics.regressor.joint_poses`."""
    for i in range(prism.shape[0]):
        if prism[i]:
            for a in range(3):
                for b in range(3):
                    rr[i, a, b] = rot0[i, a, b]
            for a in range(3):
                ru = rot0[i, a, 0] * axis[i, 0] + rot0[i, a, 1] * axis[i, 1] \
                    + rot0[i, a, 2] * axis[i, 2]
                pp[i, a] = pos0[i, a] + ru * q[i, s]
        else:
            sn = np.sin(q[i, s])
            c1 = 1.0 - np.cos(q[i, s])
            for a in range(3):
                for b in range(3):
                    rr[i, a, b] = rot0[i, a, b] + rk1[i, a, b] * sn + rk2[i, a, b] * c1
                pp[i, a] = pos0[i, a]


@_jit
def _exact_kernel(
    parent: IntArray, rot0: FloatArray, rk1: FloatArray, rk2: FloatArray, pos0: FloatArray,
    axis: FloatArray, prism: IntArray, gravity: FloatArray, rest_pi: FloatArray,
    certain: IntArray, anc: IntArray, depth: IntArray,
    b_joint: IntArray, b_tmat: FloatArray, b_rot: FloatArray, b_pos: FloatArray,
    b_absmax: FloatArray, b_pinom: FloatArray, bt: FloatArray,
    rotor: FloatArray, viscous: FloatArray, coulomb: FloatArray, cextra: FloatArray,
    band: FloatArray, dist: FloatArray,
    q: FloatArray, qd: FloatArray, qc: FloatArray, qr: FloatArray, qdd_abs: FloatArray,
    qdd_joints: IntArray, tol: float, gam: float, max_enum: int,
    lower: FloatArray, upper: FloatArray, nominal: FloatArray, v_up: IntArray,
    v_lo: IntArray, exact: NDArray[np.bool_],
) -> None:
    n = parent.shape[0]
    t = q.shape[1]
    nb = b_joint.shape[0]
    kq = qdd_joints.shape[0]
    qcol = np.full(n, -1, dtype=np.int64)
    for c in range(kq):
        qcol[qdd_joints[c]] = c
    abs_pi = np.abs(rest_pi)
    # workspace
    rr = np.empty((n, 3, 3))
    pp = np.empty((n, 3))
    w = np.empty((n, 3))
    v = np.empty((n, 3))
    dw = np.empty((n, 3))
    dv = np.empty((n, 3))
    aw = np.zeros((n, n, 3))         # axis of ancestor anc[k, d] in frame k (angular)
    av = np.zeros((n, n, 3))         # (linear part at the origin of frame k)
    frc = np.empty((n, 6))
    frc_a = np.empty((n, 6))
    rest = np.empty(n)
    arest = np.empty(n)
    ys = np.zeros((nb, n, 10))
    drest = np.zeros((kq, n))
    dabs = np.zeros((kq, n))
    dys = np.zeros((kq, nb, n, 10))
    elo = np.empty((kq, n))
    ehi = np.empty((kq, n))
    emag = np.empty((kq, n))
    amat = np.empty((6, 10))
    atm = np.empty((6, 10))
    tr = np.empty((3, 3))
    tr2 = np.empty((3, 3))
    tp = np.empty(3)
    t1 = np.empty(3)
    t2 = np.empty(3)
    t3 = np.empty(3)
    f6 = np.empty(6)
    sv = np.empty((8, 3))
    io = np.empty((3, 3))
    ioa = np.empty((3, 3))
    mom = np.empty((n, 3))
    fr3 = np.empty((n, 3))
    mom_a = np.empty((n, 3))
    fr3_a = np.empty((n, 3))
    wl = np.empty((n, 3))
    vl = np.empty((n, 3))
    yrow = np.empty(10)
    yv = np.empty((nb, 10))
    base_ys = np.empty((2, nb, 10))   # channels of the two attained vertices
    fixed = np.empty(max(kq, 1))
    contrib = np.empty(max(kq, 1))
    order = np.empty(max(kq, 1), dtype=np.int64)
    keep = np.empty(max(kq, 1), dtype=np.bool_)
    enum = np.empty(max(kq, 1), dtype=np.bool_)
    rank = np.empty(max(kq, 1), dtype=np.int64)
    att = np.empty(2)
    base_rest = np.empty(2)
    base_diag = np.empty(2)
    for s in range(t):
        # ---- joint poses and forward pass (centre acceleration)
        joint_poses(s, q, prism, rot0, rk1, rk2, pos0, axis, rr, pp)
        for i in range(n):
            p = parent[i]
            r = rr[i]
            if p < 0:
                for a in range(3):
                    w[i, a] = 0.0
                    v[i, a] = 0.0
                    dw[i, a] = 0.0
                    tp[a] = -gravity[a]
                _rot_t(r, tp, dv[i])
            else:
                _rot_t(r, w[p], w[i])
                _cross(w[p], pp[i], t1)
                for a in range(3):
                    t1[a] = v[p, a] + t1[a]
                _rot_t(r, t1, v[i])
                _rot_t(r, dw[p], dw[i])
                _cross(dw[p], pp[i], t1)
                for a in range(3):
                    t1[a] = dv[p, a] + t1[a]
                _rot_t(r, t1, dv[i])
            for a in range(3):
                t2[a] = axis[i, a] * qd[i, s]
            if prism[i]:
                for a in range(3):
                    v[i, a] = v[i, a] + t2[a]
                _cross(w[i], t2, t1)
                for a in range(3):
                    dv[i, a] = dv[i, a] + axis[i, a] * qc[i, s] + t1[a]
            else:
                for a in range(3):
                    w[i, a] = w[i, a] + t2[a]
                _cross(w[i], t2, t1)
                for a in range(3):
                    dw[i, a] = dw[i, a] + axis[i, a] * qc[i, s] + t1[a]
                _cross(v[i], t2, t1)
                for a in range(3):
                    dv[i, a] = dv[i, a] + t1[a]
        # ---- ancestor axes in every joint frame (axes_in_frame)
        for k in range(n):
            for d in range(depth[k]):
                i = anc[k, d]
                u = axis[i]
                if d == 0:
                    for a in range(3):
                        aw[k, d, a] = 0.0 if prism[i] else u[a]
                        av[k, d, a] = u[a] if prism[i] else 0.0
                    for a in range(3):
                        for b in range(3):
                            tr[a, b] = rr[i, a, b]
                        tp[a] = pp[i, a]
                else:
                    _rot_t(tr, u, t1)
                    if prism[i]:
                        for a in range(3):
                            aw[k, d, a] = 0.0
                            av[k, d, a] = t1[a]
                    else:
                        _cross(u, tp, t2)
                        _rot_t(tr, t2, t3)
                        for a in range(3):
                            aw[k, d, a] = t1[a]
                            av[k, d, a] = t3[a]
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
        # ---- centre channels: certain bodies (backward pass) and regressor rows
        for i in range(n):
            _body_force(rest_pi[i], w[i], v[i], dw[i], dv[i], frc[i], False, io, sv)
            _body_force(abs_pi[i], w[i], v[i], dw[i], dv[i], frc_a[i], True, io, sv)
        for i in range(n - 1, -1, -1):
            off = 3 if prism[i] else 0
            rest[i] = axis[i, 0] * frc[i, off] + axis[i, 1] * frc[i, off + 1] \
                + axis[i, 2] * frc[i, off + 2]
            arest[i] = abs(axis[i, 0]) * frc_a[i, off] + abs(axis[i, 1]) * frc_a[i, off + 1] \
                + abs(axis[i, 2]) * frc_a[i, off + 2]
            p = parent[i]
            if p < 0:
                continue
            r = rr[i]
            x = pp[i]
            _rot(r, frc[i, 0:3], t1)
            _rot(r, frc[i, 3:6], t2)
            _cross(x, t2, t3)
            for a in range(3):
                f6[a] = t1[a] + t3[a]
                f6[3 + a] = t2[a]
            for a in range(6):
                frc[p, a] = frc[p, a] + f6[a]
            # magnitudes with |R|, |x|
            for a in range(3):
                t1[a] = (abs(r[a, 0]) * frc_a[i, 0] + abs(r[a, 1]) * frc_a[i, 1]
                         + abs(r[a, 2]) * frc_a[i, 2])
                t2[a] = (abs(r[a, 0]) * frc_a[i, 3] + abs(r[a, 1]) * frc_a[i, 4]
                         + abs(r[a, 2]) * frc_a[i, 5])
            ax0, ax1, ax2 = abs(x[0]), abs(x[1]), abs(x[2])
            f6[0] = t1[0] + ax1 * t2[2] + ax2 * t2[1]
            f6[1] = t1[1] + ax2 * t2[0] + ax0 * t2[2]
            f6[2] = t1[2] + ax0 * t2[1] + ax1 * t2[0]
            f6[3], f6[4], f6[5] = t2[0], t2[1], t2[2]
            for a in range(6):
                frc_a[p, a] = frc_a[p, a] + f6[a]
        for bi in range(nb):
            j = b_joint[bi]
            _body_matrix(w[j], v[j], dw[j], dv[j], amat, t1)
            tm = b_tmat[bi]
            for a in range(6):
                for c in range(10):
                    sacc = 0.0
                    for k in range(10):
                        sacc += amat[a, k] * tm[k, c]
                    atm[a, c] = sacc
            for i in range(n):
                for c in range(10):
                    ys[bi, i, c] = 0.0
            for d in range(depth[j]):
                i = anc[j, d]
                for c in range(10):
                    ys[bi, i, c] = (aw[j, d, 0] * atm[0, c] + aw[j, d, 1] * atm[1, c]
                                    + aw[j, d, 2] * atm[2, c] + av[j, d, 0] * atm[3, c]
                                    + av[j, d, 1] * atm[4, c] + av[j, d, 2] * atm[5, c])
        # ---- mass-matrix channels dtau/dqdd_j (_mass_channels)
        for c in range(kq):
            for i in range(n):
                drest[c, i] = 0.0
                dabs[c, i] = 0.0
                for bi in range(nb):
                    for e in range(10):
                        dys[c, bi, i, e] = 0.0
        if kq > 0:
            for k in range(n):
                has_unc = False
                for bi in range(nb):
                    if b_joint[bi] == k:
                        has_unc = True
                if certain[k] == 0 and not has_unc:
                    continue
                dk = depth[k]
                any_sel = False
                for d in range(dk):
                    if qcol[anc[k, d]] >= 0:
                        any_sel = True
                if not any_sel:
                    continue
                if certain[k]:
                    pk = rest_pi[k]
                    ak = abs_pi[k]
                    _sym(pk, io)
                    _sym(ak, ioa)
                    for d in range(dk):
                        _rot(io, aw[k, d], t1)
                        _cross(pk[1:4], av[k, d], t2)
                        for a in range(3):
                            mom[d, a] = t1[a] + t2[a]
                        _cross(pk[1:4], aw[k, d], t2)
                        for a in range(3):
                            fr3[d, a] = pk[0] * av[k, d, a] - t2[a]
                        for a in range(3):
                            sv[4, a] = abs(aw[k, d, a])
                            sv[5, a] = abs(av[k, d, a])
                        _rot(ioa, sv[4], t1)
                        _cross_abs(ak[1:4], sv[5], t2)
                        for a in range(3):
                            mom_a[d, a] = t1[a] + t2[a]
                        _cross_abs(ak[1:4], sv[4], t2)
                        for a in range(3):
                            fr3_a[d, a] = ak[0] * abs(av[k, d, a]) + t2[a]
                    # s_d^T I s_dj is symmetric in (d, dj): each unordered pair once
                    for dj in range(dk):
                        cj = qcol[anc[k, dj]]
                        for d in range(dj + 1):
                            cd = qcol[anc[k, d]]
                            if cj < 0 and (cd < 0 or d == dj):
                                continue
                            val = (aw[k, d, 0] * mom[dj, 0] + aw[k, d, 1] * mom[dj, 1]
                                   + aw[k, d, 2] * mom[dj, 2]) \
                                + (av[k, d, 0] * fr3[dj, 0] + av[k, d, 1] * fr3[dj, 1]
                                   + av[k, d, 2] * fr3[dj, 2])
                            mag = (abs(aw[k, d, 0]) * mom_a[dj, 0]
                                   + abs(aw[k, d, 1]) * mom_a[dj, 1]
                                   + abs(aw[k, d, 2]) * mom_a[dj, 2]) \
                                + (abs(av[k, d, 0]) * fr3_a[dj, 0]
                                   + abs(av[k, d, 1]) * fr3_a[dj, 1]
                                   + abs(av[k, d, 2]) * fr3_a[dj, 2])
                            if cj >= 0:
                                drest[cj, anc[k, d]] += val
                                dabs[cj, anc[k, d]] += mag
                            if d != dj and cd >= 0:
                                drest[cd, anc[k, dj]] += val
                                dabs[cd, anc[k, dj]] += mag
                for bi in range(nb):
                    if b_joint[bi] != k:
                        continue
                    rb = b_rot[bi]
                    for d in range(dk):
                        _cross(aw[k, d], b_pos[bi], t1)
                        for a in range(3):
                            t2[a] = av[k, d, a] + t1[a]
                        _rot_t(rb, aw[k, d], wl[d])
                        _rot_t(rb, t2, vl[d])
                    for dj in range(dk):
                        cj = qcol[anc[k, dj]]
                        for d in range(dj + 1):
                            cd = qcol[anc[k, d]]
                            if cj < 0 and (cd < 0 or d == dj):
                                continue
                            i = anc[k, d]
                            i2 = anc[k, dj]
                            a0, a1, a2 = wl[d, 0], wl[d, 1], wl[d, 2]
                            b0, b1, b2 = vl[d, 0], vl[d, 1], vl[d, 2]
                            c0, c1, c2 = wl[dj, 0], wl[dj, 1], wl[dj, 2]
                            e0, e1, e2 = vl[dj, 0], vl[dj, 1], vl[dj, 2]
                            p10 = _ip10(a0, a1, a2, b0, b1, b2, c0, c1, c2, e0, e1, e2, -1.0)
                            m10 = _ip10(abs(a0), abs(a1), abs(a2), abs(b0), abs(b1), abs(b2),
                                        abs(c0), abs(c1), abs(c2), abs(e0), abs(e1), abs(e2),
                                        1.0)
                            mg = 0.0
                            for e in range(10):
                                mg += m10[e] * b_absmax[bi, e]
                            if cj >= 0:
                                for e in range(10):
                                    dys[cj, bi, i, e] = p10[e]
                                dabs[cj, i] += mg
                            if d != dj and cd >= 0:
                                for e in range(10):
                                    dys[cd, bi, i2, e] = p10[e]
                                dabs[cd, i2] += mg
        # ---- enclosures of M_ij over the box (before rotor and safety); M is symmetric
        # and its channels are computed once per pair, so (i, j) and (j, i) are equal
        for c in range(kq):
            for i in range(n):
                ci = qcol[i]
                if 0 <= ci < c:
                    j = qdd_joints[c]
                    elo[c, i], ehi[c, i], emag[c, i] = elo[ci, j], ehi[ci, j], emag[ci, j]
                    continue
                a_lo = drest[c, i]
                b_hi = drest[c, i]
                mag = abs(drest[c, i])
                for bi in range(nb):
                    for e in range(10):
                        yrow[e] = dys[c, bi, i, e]
                    lo_b, hi_b = _enclosure(bi, yrow, bt)
                    a_lo += lo_b
                    b_hi += hi_b
                    mag += max(abs(lo_b), abs(hi_b))
                elo[c, i], ehi[c, i], emag[c, i] = a_lo, b_hi, mag
        # ---- per joint row: scale, velocity terms, extremes
        for i in range(n):
            sc = arest[i]
            for c in range(kq):
                sc += qr[qdd_joints[c], s] * dabs[c, i]
            for bi in range(nb):
                acc = 0.0
                for e in range(10):
                    acc += abs(ys[bi, i, e]) * b_absmax[bi, e]
                sc += acc
            sc += max(abs(rotor[i, 0]), abs(rotor[i, 1])) * qdd_abs[i, s]
            qdi = qd[i, s]
            sc += (max(abs(viscous[i, 0]), abs(viscous[i, 1])) * abs(qdi)
                   + max(abs(coulomb[i, 0]), abs(coulomb[i, 1]))
                   + max(abs(cextra[i, 0]), abs(cextra[i, 1]))
                   + max(abs(dist[i, 0]), abs(dist[i, 1])))
            # velocity terms (velocity_terms_float)
            vl_, vh_ = viscous[i, 0] * qdi, viscous[i, 1] * qdi
            sg_lo = 1.0 if (qdi - band[i, 1]) > 0.0 else -1.0
            sg_hi = -1.0 if (qdi - band[i, 0]) < 0.0 else 1.0
            c_lo = coulomb[i, 0] if sg_lo > 0 else -coulomb[i, 1]
            c_hi = -coulomb[i, 0] if sg_hi < 0 else coulomb[i, 1]
            vel_lo = min(vl_, vh_) + c_lo + cextra[i, 0] + dist[i, 0]
            vel_hi = max(vl_, vh_) + c_hi + cextra[i, 1] + dist[i, 1]
            code_up = 0
            code_lo = 0
            is_exact = True
            if kq == 0:
                ra, rb_ = rotor[i, 0] * qc[i, s], rotor[i, 1] * qc[i, s]
                best_up = rest[i] + max(ra, rb_)
                best_lo = rest[i] + min(ra, rb_)
                for bi in range(nb):
                    for e in range(10):
                        yrow[e] = ys[bi, i, e]
                    best_up = best_up + _body_ext(bi, yrow, True, bt)
                    best_lo = best_lo + _body_ext(bi, yrow, False, bt)
            else:
                # enclosures of M_ij: signs and gap bounds
                spread = 0.0
                for c in range(kq):
                    j = qdd_joints[c]
                    a_lo, b_hi, mag = elo[c, i], ehi[c, i], emag[c, i]
                    if i == j:              # the rotor enters M_jj only
                        a_lo += rotor[j, 0]
                        b_hi += rotor[j, 1]
                        mag += abs(rotor[j, 1])
                    safety = 1e-9 * mag
                    a_lo, b_hi = a_lo - safety, b_hi + safety
                    cen = 0.5 * (a_lo + b_hi)
                    fixed[c] = 1.0 if cen >= 0 else -1.0
                    contrib[c] = (2.0 * qr[j, s] * min(-a_lo, b_hi)
                                  if (a_lo < 0) and (b_hi > 0) else 0.0)
                for c in range(kq):
                    spread += contrib[c]
                # the vertices of dominant signs (upper) and their opposite (lower)
                for side in range(2):
                    sgn = 1.0 if side == 0 else -1.0
                    rv = rest[i]
                    dg = qc[i, s]
                    for bi in range(nb):
                        for e in range(10):
                            base_ys[side, bi, e] = ys[bi, i, e]
                    for c in range(kq):
                        j = qdd_joints[c]
                        st = sgn * fixed[c] * qr[j, s]
                        rv += st * drest[c, i]
                        for bi in range(nb):
                            for e in range(10):
                                base_ys[side, bi, e] += st * dys[c, bi, i, e]
                        if j == i:
                            dg += st
                    ra, rb_ = rotor[i, 0] * dg, rotor[i, 1] * dg
                    val = rv + (max(ra, rb_) if side == 0 else min(ra, rb_))
                    for bi in range(nb):
                        for e in range(10):
                            yrow[e] = base_ys[side, bi, e]
                        val = val + _body_ext(bi, yrow, side == 0, bt)
                    att[side] = val
                    base_rest[side] = rv
                    base_diag[side] = dg
                best_up = att[0] + spread
                best_lo = att[1] - spread
                for c in range(kq):
                    if fixed[c] > 0:
                        code_up |= 1 << c
                    if fixed[c] < 0:
                        code_lo |= 1 << c
                is_exact = spread == 0
                width_lb = att[0] - att[1] + (vel_hi - vel_lo)
                if spread > tol * width_lb:
                    # keep the smallest gaps while their sum stays within tol * width
                    for c in range(kq):
                        order[c] = c
                    for c in range(1, kq):          # stable insertion sort by contrib
                        key = order[c]
                        m = c - 1
                        while m >= 0 and contrib[order[m]] > contrib[key]:
                            order[m + 1] = order[m]
                            m -= 1
                        order[m + 1] = key
                    csum = 0.0
                    for c in range(kq):
                        csum += contrib[order[c]]
                        keep[order[c]] = csum <= tol * width_lb
                    # at most max_enum enumerated (the largest gaps); the rest keep their
                    # sound gap bound
                    count = 0
                    for c in range(kq - 1, -1, -1):
                        o = order[c]
                        if contrib[o] > 0 and not keep[o]:
                            count += 1
                            if count > max_enum:
                                keep[o] = True
                    kept = 0.0
                    n_enum = 0
                    for c in range(kq):
                        enum[c] = (contrib[c] > 0) and not keep[c]
                        if keep[c]:
                            kept += contrib[c]
                        rank[c] = n_enum
                        if enum[c]:
                            n_enum += 1
                    for side in range(2):
                        orient = 1.0 if side == 0 else -1.0
                        known = att[side]
                        kcode = code_up if side == 0 else code_lo
                        best_v = known
                        best_c = kcode
                        for combo in range(1, 1 << n_enum):
                            rv = base_rest[side]
                            dg = base_diag[side]
                            code = kcode
                            for bi in range(nb):
                                for e in range(10):
                                    yv[bi, e] = base_ys[side, bi, e]
                            for c in range(kq):
                                if not enum[c] or ((combo >> rank[c]) & 1) == 0:
                                    continue
                                j = qdd_joints[c]
                                st = -2.0 * orient * fixed[c] * qr[j, s]
                                rv += st * drest[c, i]
                                for bi in range(nb):
                                    for e in range(10):
                                        yv[bi, e] += st * dys[c, bi, i, e]
                                if j == i:
                                    dg += st
                                code ^= 1 << c
                            ra, rb_ = rotor[i, 0] * dg, rotor[i, 1] * dg
                            val = rv + (max(ra, rb_) if side == 0 else min(ra, rb_))
                            for bi in range(nb):
                                for e in range(10):
                                    yrow[e] = yv[bi, e]
                                val = val + _body_ext(bi, yrow, side == 0, bt)
                            if (val > best_v) if side == 0 else (val < best_v):
                                best_v = val
                                best_c = code
                        if side == 0:
                            best_up = best_v + kept
                            code_up = best_c
                        else:
                            best_lo = best_v - kept
                            code_lo = best_c
                    is_exact = kept == 0
            margin = gam * sc
            lo_v = _down((best_lo + vel_lo) - margin)
            hi_v = _up((best_up + vel_hi) + margin)
            lower[i, s] = lo_v
            upper[i, s] = hi_v
            v_up[i, s] = code_up
            v_lo[i, s] = code_lo
            exact[i, s] = is_exact
            # nominal torque (a point of the box), kept inside the rounded bounds
            nom = rest[i]
            for bi in range(nb):
                acc = 0.0
                for e in range(10):
                    acc += ys[bi, i, e] * b_pinom[bi, e]
                nom += acc
            bmid = 0.5 * (band[i, 0] + band[i, 1])
            dsg = qdi - bmid
            sgn_v = 1.0 if dsg > 0 else (-1.0 if dsg < 0 else 0.0)
            nom += 0.5 * (rotor[i, 0] + rotor[i, 1]) * qc[i, s] + (
                0.5 * (viscous[i, 0] + viscous[i, 1]) * qdi
                + 0.5 * (coulomb[i, 0] + coulomb[i, 1]) * sgn_v
                + 0.5 * (cextra[i, 0] + cextra[i, 1]) + 0.5 * (dist[i, 0] + dist[i, 1]))
            nominal[i, s] = min(max(nom, lo_v), hi_v)


# --------------------------------------------------------------------------- packing


@dataclass(frozen=True)
class Packed:
    """The model as flat arrays for :func:`_exact_kernel` (see :func:`pack`)."""

    arrays: tuple[Any, ...]


def body_table(bodies: tuple[BodyBox, ...] | list[BodyBox]) -> FloatArray:
    """(nb, :data:`BT_WIDTH`) table of the bodies' boxes read by the kernel's body
    functions (mass, COM box, inertia box or scale, parameter hull)."""
    from iacli.dynamics.exact import pi_hull

    bt = np.zeros((len(bodies), BT_WIDTH))
    for bi, b in enumerate(bodies):
        row = bt[bi]
        row[BT_MASS: BT_MASS + 2] = b.mass.lo, b.mass.hi
        row[BT_COM: BT_COM + 6] = b.com.ravel()
        if b.ic_box is None:
            assert b.inertia_scale is not None
            row[BT_MODE] = 0.0
            row[BT_ICREF: BT_ICREF + 6] = b.ic_ref
            row[BT_SCALE: BT_SCALE + 2] = b.inertia_scale.lo, b.inertia_scale.hi
        else:
            row[BT_MODE] = 1.0
            row[BT_ICBOX: BT_ICBOX + 12] = b.ic_box.ravel()
        hc, hr = pi_hull(b)
        row[BT_HULL_C: BT_HULL_C + 10] = hc
        row[BT_HULL_R: BT_HULL_R + 10] = hr
    return bt


_LOADED = False
COMPILE_NOTICE_S = 3.0
"""Seconds after which the first kernel call of a process logs that it is compiling."""

_PACKED: dict[int, tuple[weakref.ref[RobotModel], bytes, Packed]] = {}


def _fingerprint(model: RobotModel) -> bytes:
    """Digest of every array :func:`pack` reads (a model's arrays can be changed in
    place: the cache must not then serve the old copy)."""
    h = hashlib.blake2b(digest_size=16)
    c = model.chain
    for a in (c.parent, c.rot0, c.pos0, c.axis, c.prismatic, c.gravity):
        h.update(np.ascontiguousarray(a).tobytes())
    for b in model.bodies:
        h.update(repr((b.name, b.joint, b.mass, b.inertia_scale, b.mass_nom, b.uncertain))
                 .encode())
        for a in (b.rot, b.pos, b.tmat, b.com, b.ic_ref, b.com_nom, b.ic_nom):
            h.update(np.ascontiguousarray(a).tobytes())
        if b.ic_box is not None:
            h.update(np.ascontiguousarray(b.ic_box).tobytes())
    jb = model.joint_box
    for a in (jb.rotor, jb.viscous, jb.coulomb, jb.coulomb_extra, jb.band, jb.disturbance):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.digest()


def pack(model: RobotModel) -> Packed:
    """Flatten ``model`` for the kernel (cached per model object and contents)."""
    key = id(model)
    digest = _fingerprint(model)
    got = _PACKED.get(key)
    if got is not None and got[0]() is model and got[1] == digest:
        return got[2]
    from iacli.dynamics.exact import pi_absmax

    chain = model.chain
    n = model.n
    rk1 = np.zeros((n, 3, 3))
    rk2 = np.zeros((n, 3, 3))
    for i in range(n):
        sk = skew(chain.axis[i])
        rk1[i] = chain.rot0[i] @ sk
        rk2[i] = chain.rot0[i] @ sk @ sk
    anc = np.full((n, n), -1, dtype=np.int64)
    depth = np.zeros(n, dtype=np.int64)
    for k in range(n):
        i, d = k, 0
        while i >= 0:
            anc[k, d] = i
            d += 1
            i = int(chain.parent[i])
        depth[k] = d
    rest_pi = model.rest_pi()
    certain = np.any(rest_pi != 0, axis=1).astype(np.int64)
    bodies = model.uncertain_bodies
    nb = len(bodies)
    b_joint = np.array([b.joint for b in bodies], dtype=np.int64)
    b_tmat = np.array([b.tmat for b in bodies]).reshape(nb, 10, 10)
    b_rot = np.array([b.rot for b in bodies]).reshape(nb, 3, 3)
    b_pos = np.array([b.pos for b in bodies]).reshape(nb, 3)
    b_absmax = np.array([pi_absmax(b) for b in bodies]).reshape(nb, 10)
    b_pinom = np.array([b.pi_link(b.mass_nom, b.com_nom, b.ic_nom)
                        for b in bodies]).reshape(nb, 10)
    bt = body_table(bodies)
    jb = model.joint_box
    arrays = (
        np.ascontiguousarray(chain.parent, dtype=np.int64), np.ascontiguousarray(chain.rot0),
        rk1, rk2, np.ascontiguousarray(chain.pos0), np.ascontiguousarray(chain.axis),
        chain.prismatic.astype(np.int64), np.ascontiguousarray(chain.gravity, dtype=float),
        rest_pi, certain, anc, depth,
        b_joint, b_tmat, b_rot, b_pos, b_absmax, b_pinom, bt,
        *(np.ascontiguousarray(a, dtype=float) for a in (
            jb.rotor, jb.viscous, jb.coulomb, jb.coulomb_extra, jb.band, jb.disturbance)),
    )
    packed = Packed(arrays)
    if len(_PACKED) >= 64:
        for dead in [k for k, (ref, _d, _p) in _PACKED.items() if ref() is None]:
            del _PACKED[dead]
        while len(_PACKED) >= 64:
            del _PACKED[next(iter(_PACKED))]
    _PACKED[key] = (weakref.ref(model), digest, packed)
    return packed


def run(model: RobotModel, q: FloatArray, qd: FloatArray, qc: FloatArray, qr: FloatArray,
        qdd_absmax: FloatArray, qdd_joints: list[int], tol: float, gam: float,
        max_enum: int) -> tuple[FloatArray, FloatArray, FloatArray, IntArray, IntArray,
                                NDArray[np.bool_]]:
    """Run the kernel on (n, T) arrays (model order); returns lower, upper, nominal, the
    vertex codes of the upper and lower bounds and the exact-row mask, each (n, T).
    ``max_enum``: most acceleration signs enumerated per row
    (:data:`iacli.dynamics.exact.MAX_ENUM`)."""
    n, t = q.shape
    lower = np.empty((n, t))
    upper = np.empty((n, t))
    nominal = np.empty((n, t))
    v_up = np.zeros((n, t), dtype=np.int64)
    v_lo = np.zeros((n, t), dtype=np.int64)
    exact = np.ones((n, t), dtype=np.bool_)

    def c(a: FloatArray) -> FloatArray:
        return np.ascontiguousarray(a, dtype=np.float64)

    args = (*pack(model).arrays, c(q), c(qd), c(qc), c(qr), c(qdd_absmax),
            np.asarray(qdd_joints, dtype=np.int64), float(tol), float(gam), int(max_enum),
            lower, upper, nominal, v_up, v_lo, exact)
    global _LOADED
    if _LOADED:
        cast(Any, _exact_kernel)(*args)
    else:
        # the first call of a process loads the kernel from numba's disk cache (well under
        # a second) or, the very first time, compiles it: say so if it takes a while
        timer = threading.Timer(COMPILE_NOTICE_S, log.warning,
                                ("compiling the exact-envelope kernel (numba, once: about a "
                                 "minute; cached on disk for later runs) ...",))
        timer.daemon = True
        timer.start()
        try:
            cast(Any, _exact_kernel)(*args)
        finally:
            timer.cancel()
        _LOADED = True
    return lower, upper, nominal, v_up, v_lo, exact
