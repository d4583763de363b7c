"""The exact envelope: the tightest torque bounds for the declared parameter box.

For fixed (q, qd, qdd) the torque is linear in each body's standard parameters,
``tau_i = rest_i + sum_b y_ib . pi_b``, where ``y_ib`` (10,) is the joint-torque
regressor row of body ``b`` in its own frame (see :mod:`iacli.dynamics.regressor`).
The box is barycentric (mass ``m``, COM ``c``, inertia about the COM ``I_c``), so
``y . pi = m g(c) + y_I . I_c`` with the quadratic ``g(c) = y_m + y_h . c + c^T Q c``
(Q from the inertia columns through Steiner's term). Bodies are independent, so the
extremes add:

* ``max_{m, c} m g(c) = max(m_hi G, m_lo G)`` with ``G = max_c g(c)`` (``m >= 0``);
* ``max_c g(c)`` over the 3-D box is attained at a KKT point: each coordinate at a bound
  or stationary; the stationary coordinates ``F`` solve ``Q_FF c_F = -(...)/2`` and must
  have ``Q_FF`` negative definite (a singular semi-definite ``Q_FF`` has an equal maximum
  on a face with fewer free coordinates). Enumerating the ``3^k`` patterns (``k`` <= 3
  uncertain COM coordinates) is therefore exact;
* the inertia term is linear: the scale or each entry at the bound of the sign of its
  coefficient.

Interval acceleration (eq. 20): the regressor is affine in qdd, the upper bound is a
maximum of affine functions of qdd, hence convex, so its maximum over the qdd box is at
one of the ``2^k`` vertices (``k`` joints with an uncertain qdd); likewise the lower bound.
Where ``d tau_i / d qdd_j`` keeps one sign over the whole parameter box (its exact range is
computed like a torque), that coordinate of the optimal vertex is known; only the
coordinates with an ambiguous sign are enumerated, per sample and joint. Enumeration is
skipped where a sound relaxation (the ambiguous ``|M_ij|`` bounded separately) is proven
within ``qdd_tol`` (default 1 %) of the envelope width from an attained value; with
``qdd_tol=0`` every bound is exact. :func:`_interval_qdd` has the details.

Floating point: the bounds are computed in round-to-nearest and then widened by
``gamma_K * S`` (Higham's a-priori forward error bound, :func:`error_budget_k`), where
``S`` bounds the magnitude of every term summed into the torque, plus one ulp
(docs/method.md states the bound and how it is checked). Box endpoints derived at load
time (URDF COM + offset, scale x URDF mass) are rounded outward.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iacli.dynamics import regressor as rg
from iacli.dynamics import terms
from iacli.dynamics.interval import gamma, widen
from iacli.dynamics.model import BodyBox, JointBox, RobotModel
from iacli.dynamics.spatial import sym_from6
from iacli.errors import ModelError

FloatArray = NDArray[np.float64]


QDD_TOL = 0.01
"""Default relative gap (of the envelope width) allowed for interval-qdd bounds."""

MAX_ENUM = 16
"""Most acceleration coordinates whose signs are enumerated per (joint, sample) row
(2^16 vertices); beyond, the smallest gaps keep their sound bound (row not exact)."""

MAX_QDD_JOINTS = 62
"""Most joints with an uncertain acceleration (vertex codes are int64 bit sets)."""


def error_budget_k(n: int) -> int:
    """Operation count ``K`` used in ``gamma_K`` for an ``n``-joint chain (generous)."""
    return 128 * (n + 2)


# --------------------------------------------------------------------------- quadratic


def _quad_q(yi: FloatArray) -> FloatArray:
    """(3, 3, N) matrix Q with ``yi . steiner(c) = c^T Q c``; ``yi`` (6, N) inertia columns."""
    xx, xy, yy, xz, yz, zz = yi
    q = np.empty((3, 3, yi.shape[1]))
    q[0, 0], q[1, 1], q[2, 2] = yy + zz, xx + zz, xx + yy
    q[0, 1] = q[1, 0] = -0.5 * xy
    q[0, 2] = q[2, 0] = -0.5 * xz
    q[1, 2] = q[2, 1] = -0.5 * yz
    return q


def _gval(ym: FloatArray, yh: FloatArray, q: FloatArray, c: FloatArray) -> FloatArray:
    """``ym + yh . c + c^T q c`` for c (3, N)."""
    val = ym + yh[0] * c[0] + yh[1] * c[1] + yh[2] * c[2]
    for i in range(3):
        val = val + c[i] * (q[i, 0] * c[0] + q[i, 1] * c[1] + q[i, 2] * c[2])
    return np.asarray(val)


def box_max_quadratic(
    ym: FloatArray, yh: FloatArray, q: FloatArray, lo: FloatArray, hi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Maximum of ``g(c) = ym + yh . c + c^T q c`` over the box ``lo <= c <= hi``.

    ``ym`` (N,), ``yh`` (3, N), ``q`` (3, 3, N) symmetric; ``lo``, ``hi`` (3,). Returns
    the maximum (N,) and a maximiser (3, N) inside the box, by exact enumeration of the
    KKT patterns (module docstring).
    """
    n = ym.shape[0]
    free = [k for k in range(3) if hi[k] > lo[k]]
    best = np.full(n, -np.inf)
    arg = np.repeat(lo[:, None], n, axis=1)
    choices = [("lo", "hi", "free") if k in free else ("lo",) for k in range(3)]
    for pattern in itertools.product(*choices):
        fset = [k for k in range(3) if pattern[k] == "free"]
        c = np.empty((3, n))
        for k in range(3):
            if pattern[k] != "free":
                c[k] = lo[k] if pattern[k] == "lo" else hi[k]
        if fset:
            bset = [k for k in range(3) if k not in fset]
            # stationarity in F: 2 Q_FF c_F = -(yh_F + 2 Q_FB c_B)
            rhs = [-0.5 * yh[f] - sum((q[f, b] * c[b] for b in bset), np.zeros(n))
                   for f in fset]
            sol, valid = _solve_nd([[q[a, b] for b in fset] for a in fset], rhs)
            for f, x in zip(fset, sol, strict=False):
                c[f] = np.clip(x, lo[f], hi[f])
            val = np.where(valid, _gval(ym, yh, q, c), -np.inf)
        else:
            val = _gval(ym, yh, q, c)
        better = val > best
        best = np.where(better, val, best)
        arg = np.where(better, c, arg)
    return best, arg


ILL_CONDITIONED = 1e-9
"""A KKT system whose determinant is below this fraction of the magnitude of its terms is
ill-conditioned: its computed solution (and Sylvester's test) cannot be trusted."""


def _solve_nd(
    a: list[list[FloatArray]], b: list[FloatArray], ill: NDArray[np.bool_] | None = None
) -> tuple[list[FloatArray], NDArray[np.bool_]]:
    """Solve ``a x = b`` (f x f blocks of (N,) rows, f in 1..3) where ``a`` is negative
    definite (Sylvester's criterion on ``-a``); returns x (zeros elsewhere) and the mask.
    ``ill`` (N,), if given, is or-ed with the rows whose determinant is within
    :data:`ILL_CONDITIONED` of cancelling (f >= 2)."""
    f = len(b)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if f == 1:
            d = a[0][0]
            ok = d < 0
            xs = [b[0] / np.where(ok, d, -1.0)]
        elif f == 2:
            a00, a01, a11 = a[0][0], a[0][1], a[1][1]
            det = a00 * a11 - a01 * a01
            if ill is not None:
                ill |= np.abs(det) <= ILL_CONDITIONED * (np.abs(a00 * a11) + a01 * a01)
            ok = (a00 < 0) & (det > 0)
            det = np.where(ok, det, 1.0)
            xs = [(b[0] * a11 - a01 * b[1]) / det, (a00 * b[1] - a01 * b[0]) / det]
        else:
            m = a
            c00 = m[1][1] * m[2][2] - m[1][2] * m[2][1]
            c01 = m[1][2] * m[2][0] - m[1][0] * m[2][2]
            c02 = m[1][0] * m[2][1] - m[1][1] * m[2][0]
            det = m[0][0] * c00 + m[0][1] * c01 + m[0][2] * c02
            det2 = m[0][0] * m[1][1] - m[0][1] * m[1][0]
            if ill is not None:
                ill |= np.abs(det) <= ILL_CONDITIONED * (
                    np.abs(m[0][0] * c00) + np.abs(m[0][1] * c01) + np.abs(m[0][2] * c02)
                    + np.abs(m[0][0]) * (np.abs(m[1][1] * m[2][2]) + np.abs(m[1][2] * m[2][1]))
                    + np.abs(m[0][1]) * (np.abs(m[1][2] * m[2][0]) + np.abs(m[1][0] * m[2][2]))
                    + np.abs(m[0][2]) * (np.abs(m[1][0] * m[2][1]) + np.abs(m[1][1] * m[2][0])))
            ok = (m[0][0] < 0) & (det2 > 0) & (det < 0)
            adj = [
                [c00, m[0][2] * m[2][1] - m[0][1] * m[2][2], m[0][1] * m[1][2] - m[0][2] * m[1][1]],
                [c01, m[0][0] * m[2][2] - m[0][2] * m[2][0], m[0][2] * m[1][0] - m[0][0] * m[1][2]],
                [c02, m[0][1] * m[2][0] - m[0][0] * m[2][1], m[0][0] * m[1][1] - m[0][1] * m[1][0]],
            ]
            det = np.where(ok, det, 1.0)
            xs = [(adj[i][0] * b[0] + adj[i][1] * b[1] + adj[i][2] * b[2]) / det
                  for i in range(3)]
    return [np.where(ok, x, 0.0) for x in xs], np.asarray(ok)


@dataclass(frozen=True)
class QuadPlan:
    """Precomputed KKT patterns of ``max_c g(c)`` over one COM box.

    For a pattern (each coordinate at ``lo``, at ``hi`` or free), the restriction of ``g``
    to the free coordinates ``F`` is ``c_F^T Q_FF c_F + b_F . c_F + C`` whose coefficients
    are *linear* in the regressor row ``y``. ``weights`` (P, 10) stacks the distinct ones
    (patterns share their ``Q`` entries and many ``b``), so one matrix product gives all
    coefficients for N rows at once. ``patterns`` lists (free coordinates, weight rows of
    ``C``, ``b_F`` and the upper triangle of ``Q_FF``).
    """

    lo: FloatArray
    hi: FloatArray
    weights: FloatArray
    patterns: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...]


def _pattern_coeffs(y: FloatArray, fset: list[int], cfix: dict[int, float]) -> list[float]:
    q = _quad_q(y[4:10, None])[:, :, 0]
    bset = sorted(cfix)
    cb = np.array([cfix[b] for b in bset])
    const = y[0] + sum(y[1 + b] * cfix[b] for b in bset) + float(cb @ q[np.ix_(bset, bset)] @ cb
                                                               if bset else 0.0)
    lin = [y[1 + f] + 2.0 * sum(q[f, b] * cfix[b] for b in bset) for f in fset]
    quad = [q[a, b] for ia, a in enumerate(fset) for b in fset[ia:]]
    return [float(const), *map(float, lin), *map(float, quad)]


def quad_plan(lo: FloatArray, hi: FloatArray) -> QuadPlan:
    """Build the :class:`QuadPlan` of the box ``[lo, hi]`` (3,)."""
    free = [k for k in range(3) if hi[k] > lo[k]]
    choices = [("lo", "hi", "free") if k in free else ("lo",) for k in range(3)]
    rows: dict[tuple[float, ...], int] = {}
    pats = []
    for pattern in itertools.product(*choices):
        fset = [k for k in range(3) if pattern[k] == "free"]
        cfix = {k: float(lo[k] if pattern[k] == "lo" else hi[k])
                for k in range(3) if pattern[k] != "free"}
        cols = np.array([_pattern_coeffs(e, fset, cfix) for e in np.eye(10)]).T
        idx = tuple(rows.setdefault(tuple(row.tolist()), len(rows)) for row in cols)
        pats.append((tuple(fset), idx))
    weights = np.array(list(rows)) if rows else np.zeros((0, 10))
    return QuadPlan(np.asarray(lo, float), np.asarray(hi, float), weights, tuple(pats))


def plan_max(plan: QuadPlan, coef: FloatArray,
             ill: NDArray[np.bool_] | None = None) -> FloatArray:
    """``max_c g(c)`` (N,) from the stacked coefficients ``coef = plan.weights @ y`` (P, N).

    Vertices are evaluated directly; a pattern with free coordinates contributes the value
    of ``g`` at its stationary point clipped into the box (every candidate is attained; the
    maximiser is the stationary point of one pattern). ``ill`` (N,) bool, if given, is set
    where a KKT system was ill-conditioned (the result may then miss the maximum slightly;
    callers replace it by a sound bound there).
    """
    best = np.full(coef.shape[1], -np.inf)
    lo, hi = plan.lo, plan.hi
    for fset, idx in plan.patterns:
        f = len(fset)
        const = coef[idx[0]]
        if f == 0:
            best = np.maximum(best, const)
            continue
        b = [coef[idx[1 + k]] for k in range(f)]
        qrow = iter(coef[idx[1 + f + k]] for k in range(f * (f + 1) // 2))
        a: list[list[FloatArray]] = [[np.empty(0)] * f for _ in range(f)]
        for i in range(f):
            for j in range(i, f):
                a[i][j] = a[j][i] = next(qrow)
        # stationary point: 2 Q_FF c = -b. Its value is *evaluated* at the point (clipped
        # into the box, so it is always a value g attains): the closed form C + b.x / 2 is
        # first-order sensitive to the error of x, which is large for an ill-conditioned
        # Q_FF, while g(x) is only second-order sensitive there.
        sol, ok = _solve_nd(a, [-0.5 * bi for bi in b], ill)
        xs = [np.clip(x, lo[fk], hi[fk]) for fk, x in zip(fset, sol, strict=False)]
        # g = C + sum_k x_k (b_k + a_kk x_k + 2 sum_{m>k} a_km x_m)
        val = const.copy()
        for k in range(f):
            inner = a[k][k] * xs[k]
            inner += b[k]
            for m in range(k + 1, f):
                inner += 2.0 * a[k][m] * xs[m]
            inner *= xs[k]
            val += inner
        np.maximum(best, np.where(ok, val, -np.inf), out=best)
    return best


# --------------------------------------------------------------------------- bodies


@dataclass
class BodyExtremes:
    """Extremes (N,) of one body's contribution ``y . pi`` over its box, and (when asked)
    the arguments attaining them: (mass (N,), COM (3, N), I_c entries (6, N))."""

    upper: FloatArray
    lower: FloatArray
    args_upper: tuple[FloatArray, FloatArray, FloatArray] | None = None
    args_lower: tuple[FloatArray, FloatArray, FloatArray] | None = None


def body_extremes(body: BodyBox, y: FloatArray, want_args: bool = False,
                  side: str = "both") -> BodyExtremes:
    """Exact max and min of ``y . pi_L(m, c, I_c)`` over the body's box; ``y`` (10, N).

    ``side`` ``"upper"`` or ``"lower"`` computes only that extreme (the other is NaN).
    """
    yi = y[4:10]
    lo, hi = body.com[:, 0], body.com[:, 1]
    nan = np.full(y.shape[1], np.nan)
    cmax = cmin = None
    if want_args:
        ym, yh = y[0], y[1:4]
        q = _quad_q(yi)
        gmax, cmax = box_max_quadratic(ym, yh, q, lo, hi)
        gmin_neg, cmin = box_max_quadratic(-ym, -yh, -q, lo, hi)
    else:
        up_g, lo_g = _com_max(body, y, side != "lower", side != "upper")
        gmax = up_g if up_g is not None else nan
        gmin_neg = lo_g if lo_g is not None else nan
    gmin = -gmin_neg
    m_lo, m_hi = body.mass.lo, body.mass.hi
    up_mc = np.maximum(m_hi * gmax, m_lo * gmax)
    lo_mc = np.minimum(m_hi * gmin, m_lo * gmin)
    if body.ic_box is None:
        assert body.inertia_scale is not None
        h = body.ic_ref @ yi
        s_lo, s_hi = body.inertia_scale.lo, body.inertia_scale.hi
        up_i = np.maximum(s_lo * h, s_hi * h)
        lo_i = np.minimum(s_lo * h, s_hi * h)
    else:
        mid = 0.5 * (body.ic_box[:, 0] + body.ic_box[:, 1])
        rad = 0.5 * (body.ic_box[:, 1] - body.ic_box[:, 0])
        cen = mid @ yi
        spread = rad @ np.abs(yi)
        up_i, lo_i = cen + spread, cen - spread
    out = BodyExtremes(up_mc + up_i, lo_mc + lo_i)
    if want_args:
        assert cmax is not None and cmin is not None
        mu = np.where(gmax >= 0, m_hi, m_lo)
        ml = np.where(gmin <= 0, m_hi, m_lo)
        if body.ic_box is None:
            assert body.inertia_scale is not None
            h = body.ic_ref @ yi
            sc = body.inertia_scale
            iu = body.ic_ref[:, None] * np.where(h >= 0, sc.hi, sc.lo)
            il = body.ic_ref[:, None] * np.where(h <= 0, sc.hi, sc.lo)
        else:
            iu = np.where(yi >= 0, body.ic_box[:, 1:2], body.ic_box[:, 0:1])
            il = np.where(yi <= 0, body.ic_box[:, 1:2], body.ic_box[:, 0:1])
        out.args_upper = (mu, cmax, iu)
        out.args_lower = (ml, cmin, il)
    return out


def _com_max(body: BodyBox, y: FloatArray, upper: bool, lower: bool
             ) -> tuple[FloatArray | None, FloatArray | None]:
    """``max_c g(c)`` and ``max_c -g(c)`` (N,) over the body's COM box (each when asked),
    ``g = y0 + yh . c + c^T Q c``.

    Screen first: where every partial derivative keeps its sign over the box
    (``|b_k| > 2 sum_l |Q_kl| r_l`` with ``b = yh + 2 Q c0`` at the centre ``c0``; the same
    test for ``-g``), ``g`` is monotone in each coordinate and its maximum is at the vertex
    ``c0 + sign(b) r`` (the minimum at the opposite one); the other rows (a stationary point
    may lie inside a face or the box) get the exact KKT enumeration of :func:`plan_max`.
    """
    plan = _plan_of(body)
    n = y.shape[1]
    if len(plan.patterns) < 9:
        # at most one free COM coordinate: the KKT enumeration is as cheap as the screen
        full = plan.weights @ np.ascontiguousarray(y)
        return (_kkt_max(plan, body, y, full, 1.0) if upper else None,
                _kkt_max(plan, body, y, -full, -1.0) if lower else None)
    lo, hi = body.com[:, 0], body.com[:, 1]
    c0 = 0.5 * (lo + hi)
    r = 0.5 * (hi - lo)
    q = _quad_q(y[4:10])
    qa = np.abs(q)
    step = np.empty((3, n))
    mono = np.ones(n, dtype=bool)
    for k in range(3):
        bk = _centre_gradient(y, q, c0, k)
        bound = 2.0 * (qa[k, 0] * r[0] + qa[k, 1] * r[1] + qa[k, 2] * r[2])
        if r[k] > 0:
            mono &= np.abs(bk) > bound * (1.0 + 1e-9) + 1e-300
        step[k] = np.where(bk >= 0, r[k], -r[k])
    idx = np.flatnonzero(mono)
    rest = np.flatnonzero(~mono)
    ym, yh, qm = y[0][idx], y[1:4][:, idx], q[:, :, idx]
    coef: FloatArray | None = None
    if rest.size:
        coef = plan.weights @ np.ascontiguousarray(y[:, rest])
    out: list[FloatArray | None] = []
    for want, sgn in ((upper, 1.0), (lower, -1.0)):
        if not want:
            out.append(None)
            continue
        g = np.empty(n)
        vert = c0[:, None] + sgn * step[:, idx]
        g[idx] = sgn * _gval(ym, yh, qm, vert)
        if coef is not None:
            g[rest] = _kkt_max(plan, body, y[:, rest], sgn * coef, sgn)
        out.append(g)
    return out[0], out[1]


def _centre_gradient(y: FloatArray, q: FloatArray, c0: FloatArray, k: int) -> FloatArray:
    """``b_k = dg/dc_k`` at the box centre ``c0`` (N,): ``yh_k + 2 (Q c0)_k``."""
    return np.asarray(y[1 + k] + 2.0 * (q[k, 0] * c0[0] + q[k, 1] * c0[1] + q[k, 2] * c0[2]))


def _centred_form(body: BodyBox, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``g(c0)`` and ``R = sum |b_k| r_k + sum |Q_kl| r_k r_l`` (N,): ``g`` stays within
    ``g(c0) +- R`` over the COM box (centre ``c0``, half-widths ``r``)."""
    lo, hi = body.com[:, 0], body.com[:, 1]
    c0 = 0.5 * (lo + hi)
    r = 0.5 * (hi - lo)
    q = _quad_q(y[4:10])
    g0 = _gval(y[0], y[1:4], q, np.broadcast_to(c0[:, None], (3, y.shape[1])))
    big_r = np.zeros(y.shape[1])
    for k in range(3):
        big_r += np.abs(_centre_gradient(y, q, c0, k)) * r[k]
        for m in range(3):
            big_r += np.abs(q[k, m]) * (r[k] * r[m])
    return g0, big_r


def _kkt_max(plan: QuadPlan, body: BodyBox, y: FloatArray, coef: FloatArray,
             sgn: float) -> FloatArray:
    """:func:`plan_max` of ``sgn * g``; where a KKT system is ill-conditioned, the sound
    centred-form bound ``sgn g(c0) + sum |b_k| r_k + sum |Q_kl| r_k r_l`` instead (not
    exact there, never below the maximum)."""
    ill = np.zeros(coef.shape[1], dtype=bool)
    out = plan_max(plan, coef, ill)
    if ill.any():
        g0, big_r = _centred_form(body, sgn * y[:, ill])
        bound = g0 + big_r
        # relative safety for the rounding of this short sum
        out[ill] = np.maximum(out[ill], bound + 2e-12 * np.abs(bound))
    return out


def _body_enclosure(body: BodyBox, y: FloatArray, hull: tuple[FloatArray, FloatArray]
                    ) -> tuple[FloatArray, FloatArray]:
    """A sound enclosure (lo, hi) (N,) of ``y . pi`` over the body's box, cheaper than
    :func:`body_extremes`: the intersection of the parameter-hull form ``y . pc +- |y| . pr``
    and the centred form ``m (g(c0) +- R) + [I_c part]`` with ``g(c) = y0 + yh . c + c^T Q c``
    and ``R = sum |b_k| r_k + sum |Q_kl| r_k r_l``, ``b = yh + 2 Q c0`` (the centred form
    keeps the coupling of mass and COM that the per-entry hull loses). Callers widen it
    for rounding."""
    pc, pr = hull
    cen = pc @ y
    rad = pr @ np.abs(y)
    lo_h, hi_h = cen - rad, cen + rad
    g0, big_r = _centred_form(body, y)
    m_lo, m_hi = body.mass.lo, body.mass.hi
    glo, ghi = g0 - big_r, g0 + big_r
    lo_m = np.minimum(m_lo * glo, m_hi * glo)
    hi_m = np.maximum(m_lo * ghi, m_hi * ghi)
    yi = y[4:10]
    if body.ic_box is None:
        assert body.inertia_scale is not None
        h = body.ic_ref @ yi
        s_lo, s_hi = body.inertia_scale.lo, body.inertia_scale.hi
        lo_i, hi_i = np.minimum(s_lo * h, s_hi * h), np.maximum(s_lo * h, s_hi * h)
    else:
        mid = 0.5 * (body.ic_box[:, 0] + body.ic_box[:, 1])
        rd = 0.5 * (body.ic_box[:, 1] - body.ic_box[:, 0])
        ci, si = mid @ yi, rd @ np.abs(yi)
        lo_i, hi_i = ci - si, ci + si
    return np.maximum(lo_h, lo_m + lo_i), np.minimum(hi_h, hi_m + hi_i)


_HULLS: dict[tuple[float, ...], tuple[FloatArray, FloatArray]] = {}


def pi_hull(body: BodyBox) -> tuple[FloatArray, FloatArray]:
    """Centre and radius (10,) of the per-entry hull of ``pi_L`` over the body's box.

    Each entry's range is computed exactly by :func:`body_extremes` with a unit row, then
    widened by a relative 1e-12 (the hull is used for sign decisions, which must be sound).
    """
    key = (*body.com.ravel().tolist(), body.mass.lo, body.mass.hi,
           *(body.ic_box.ravel().tolist() if body.ic_box is not None else
             [*body.ic_ref.tolist(), *(() if body.inertia_scale is None else
                                      (body.inertia_scale.lo, body.inertia_scale.hi))]))
    got = _HULLS.get(key)
    if got is None:
        ex = body_extremes(body, np.eye(10))
        pad = 1e-12 * np.maximum(np.abs(ex.upper), np.abs(ex.lower)) + 1e-300
        lo, hi = ex.lower - pad, ex.upper + pad
        got = _HULLS[key] = (0.5 * (lo + hi), 0.5 * (hi - lo) + pad)
    return got


_PLANS: dict[tuple[float, ...], QuadPlan] = {}


def _plan_of(body: BodyBox) -> QuadPlan:
    key = tuple(body.com.ravel().tolist())
    plan = _PLANS.get(key)
    if plan is None:
        plan = _PLANS[key] = quad_plan(body.com[:, 0], body.com[:, 1])
    return plan


def pi_absmax(body: BodyBox) -> FloatArray:
    """(10,) bound on ``|pi_L|`` entries over the body's box (scale of rounding errors)."""
    m = body.mass.hi
    c = np.max(np.abs(body.com), axis=1)
    if body.ic_box is None:
        assert body.inertia_scale is not None
        ic = np.abs(body.ic_ref) * max(abs(body.inertia_scale.lo), abs(body.inertia_scale.hi))
    else:
        ic = np.max(np.abs(body.ic_box), axis=1)
    cx, cy, cz = c
    steiner = np.array([cy * cy + cz * cz, cx * cy, cx * cx + cz * cz, cx * cz, cy * cz,
                        cx * cx + cy * cy])
    return np.concatenate([[m], m * c, ic + m * steiner])


# --------------------------------------------------------------------------- envelope


@dataclass
class _Channels:
    rest: FloatArray          # (n, T) torque of the certain bodies
    ys: list[FloatArray]      # per uncertain body: (n, 10, T) link-frame regressor
    abs_rest: FloatArray      # (n, T) magnitude bound of the certain-body terms
    ys_abs: list[FloatArray] | None = None   # magnitude bounds of the terms of ys


def _mass_channels(model: RobotModel, poses: tuple[list[FloatArray], list[FloatArray]],
                   qdd_joints: list[int], rest_pi: FloatArray,
                   bodies: tuple[BodyBox, ...]) -> list[_Channels]:
    """Per qdd joint ``j``, the channels of ``dtau / dqdd_j = M(q) e_j`` (no velocity, no
    gravity): ``M_ij = sum_k s_i^T I_k s_j`` over the bodies ``k`` below both joints, with
    the joint axes ``s`` moved into each body's frame (:func:`rg.axes_in_frame`). Same
    result as a forward/backward pass with a unit acceleration, at a fraction of the cost.
    The magnitude bounds of the uncertain bodies' terms are folded into ``abs_rest``
    (``ys_abs`` is empty).
    """
    if not qdd_joints:
        return []
    chain = model.chain
    n = model.n
    rots, poss = poses
    t = rots[0].shape[-1]
    col = {j: c for c, j in enumerate(qdd_joints)}
    kq = len(qdd_joints)
    rest = np.zeros((kq, n, t))
    rest_abs = np.zeros((kq, n, t))
    ys = [np.zeros((kq, n, 10, t)) for _ in bodies]
    abs_pi = np.abs(rest_pi)
    for k in range(n):
        unc = [bi for bi, b in enumerate(bodies) if b.joint == k]
        certain = bool(np.any(rest_pi[k] != 0))
        if not certain and not unc:
            continue
        idx, w, v = rg.axes_in_frame(chain, rots, poss, k)
        sel = [(a, col[i]) for a, i in enumerate(idx) if i in col]
        if not sel:
            continue
        if certain:
            pk, ak = rest_pi[k], abs_pi[k]
            io, h = sym_from6(pk[4:10]), pk[1:4, None, None]
            # spatial force I_k s for every axis: moment I_o w + h x v, force m v - h x w
            mom = np.einsum("rc,act->art", io, w) + rg.cross(h, v.transpose(1, 0, 2)
                                                             ).transpose(1, 0, 2)
            frc = pk[0] * v - rg.cross(h, w.transpose(1, 0, 2)).transpose(1, 0, 2)
            val = np.einsum("irt,jrt->ijt", w, mom) + np.einsum("irt,jrt->ijt", v, frc)
            wa, va = np.abs(w), np.abs(v)
            ioa, ha = sym_from6(ak[4:10]), ak[1:4, None, None]
            mom_a = np.einsum("rc,act->art", ioa, wa) + rg._cross_abs(
                ha, va.transpose(1, 0, 2)).transpose(1, 0, 2)
            frc_a = ak[0] * va + rg._cross_abs(ha, wa.transpose(1, 0, 2)).transpose(1, 0, 2)
            mag = np.einsum("irt,jrt->ijt", wa, mom_a) + np.einsum("irt,jrt->ijt", va, frc_a)
            for aj, cj in sel:
                rest[cj, idx] += val[:, aj]
                rest_abs[cj, idx] += mag[:, aj]
        for bi in unc:
            body = bodies[bi]
            # the axes in the body's own frame L (rot/pos: L in the joint frame), so the
            # products are directly the coefficients of its link-frame parameters
            rt = body.rot.T
            wl = np.einsum("ck,akt->act", rt, w)
            vo = v + rg.cross(w.transpose(1, 0, 2), body.pos[:, None, None]).transpose(1, 0, 2)
            vl = np.einsum("ck,akt->act", rt, vo)
            yl = rg.inertia_products(wl, vl)
            mag = np.einsum("ijqt,q->ijt", rg.inertia_products(wl, vl, absolute=True),
                            pi_absmax(body))
            for aj, cj in sel:
                ys[bi][cj, idx] = yl[:, aj]
                rest_abs[cj, idx] += mag[:, aj]
    return [_Channels(rest[c], [y[c] for y in ys], rest_abs[c], []) for c in range(kq)]


def _channels(model: RobotModel, kin: rg.Kinematics, rest_pi: FloatArray,
              bodies: tuple[BodyBox, ...]) -> _Channels:
    n = model.n
    own: list[FloatArray | None] = []
    own_abs: list[FloatArray | None] = []
    abs_pi = np.abs(rest_pi)
    ys = []
    for i in range(n):
        w, v, dw, dv = kin.w[i], kin.v[i], kin.dw[i], kin.dv[i]
        own.append(rg.body_force(rest_pi[i], w, v, dw, dv)[:, None])
        own_abs.append(rg.body_force_abs(abs_pi[i], w, v, dw, dv))
    for b in bodies:
        i = b.joint
        a = rg.body_matrix(kin.w[i], kin.v[i], kin.dw[i], kin.dv[i])
        a = np.einsum("rkt,kj->rjt", a, b.tmat, optimize=True)
        ys.append(rg.ancestor_rows(model.chain, kin, i, a))
    rest = rg.backward(model.chain, kin, own)[:, 0]
    abs_rest = rg.backward_abs(model.chain, kin, own_abs)
    return _Channels(rest, ys, abs_rest)


def rigid_body_regressor(model: RobotModel, q: FloatArray, qd: FloatArray, qdd: FloatArray
                         ) -> tuple[FloatArray, list[FloatArray]]:
    """The rigid-body torque as a linear function of the uncertain bodies' parameters.

    ``q``, ``qd``, ``qdd`` (n, T), model order (rad, rad/s, rad/s^2). Returns ``rest``
    (n, T), the torque of every certain body (gravity included, N·m), and per body of
    :attr:`RobotModel.uncertain_bodies` its regressor ``Y_b`` (n, 10, T): the rigid-body
    torque is ``rest + sum_b Y_b @ pi_b`` with ``pi_b`` the standard parameters
    ``[m, m c, I_o]`` of body ``b`` in its own frame ``L`` (kg, kg·m, kg·m^2; inertia about
    the frame origin, :data:`~iacli.config.INERTIA_KEYS` order). Rotor, friction and
    disturbance are not included. Plain floating point (no outward rounding).
    """
    kin = rg.forward(model.chain, q, qd, qdd)
    ch = _channels(model, kin, model.rest_pi(), model.uncertain_bodies)
    return ch.rest, ch.ys


def _flat(y: FloatArray) -> FloatArray:
    """(n, 10, T) -> (10, n*T)."""
    n, p, t = y.shape
    return np.ascontiguousarray(y.transpose(1, 0, 2)).reshape(p, n * t)


@dataclass
class ExactResult:
    """Bounds (n, T) in model order; ``vertex_upper``/``vertex_lower`` (n, T) index of
    the qdd vertex attaining each bound (bit ``k`` set: joint ``qdd_joints[k]`` at its
    upper acceleration)."""

    lower: FloatArray
    upper: FloatArray
    nominal: FloatArray
    vertex_upper: NDArray[np.int64]
    vertex_lower: NDArray[np.int64]
    qdd_joints: list[int]
    exact_rows: NDArray[np.bool_]
    """(n, T) True where both bounds are exact (False: proven within ``qdd_tol`` of the
    width from the exact bound; the vertex codes then give the attained value)."""


BACKENDS = ("auto", "compiled", "numpy")

AUTO_MIN_SAMPLES = 50_000
"""``backend="auto"`` runs the compiled kernel from this many samples (per call) on; below,
the numpy code. Loading the kernel costs ~0.9 s once per process (numba's import and the
cached code); it saves ~25 us/sample with an interval acceleration and ~2 us with a point
one (bench/bench_bounds.py), so a one-off call breaks even from ~36,000 samples. Callers
that stream many blocks (the detector) choose for themselves."""


def exact_bounds(
    model: RobotModel, q: FloatArray, qd: FloatArray, qdd_lo: FloatArray, qdd_hi: FloatArray,
    qdd_tol: float = QDD_TOL, backend: str = "auto",
) -> ExactResult:
    """Exact envelope; arrays (n, T) in model order (q rad/m, qd rad/s, qdd rad/s^2).

    With an interval qdd, a bound is exact, or (where the vertex search would be costly)
    an upper bound proven to exceed the exact one by at most ``qdd_tol`` times the
    envelope width; ``qdd_tol=0`` always enumerates (see :func:`_interval_qdd`).

    ``backend``: ``"compiled"`` runs the algorithm per sample in compiled loops
    (:mod:`iacli.dynamics.kernel`, numba); ``"numpy"`` on whole arrays of samples (the
    readable reference); ``"auto"`` the first from :data:`AUTO_MIN_SAMPLES` samples on.
    Both agree to rounding, except that the compiled one can be tighter (exact) on rows
    where the numpy one falls back to a sound centred form (tests/test_kernel.py).
    """
    qr = 0.5 * (qdd_hi - qdd_lo)
    joints = [j for j in range(model.n) if np.any(qr[j] > 0)]
    if len(joints) > MAX_QDD_JOINTS:
        raise ModelError(f"{len(joints)} joints with an uncertain acceleration: the exact "
                         f"method handles at most {MAX_QDD_JOINTS} (use --method ianea)")
    if backend == "auto":
        backend = "compiled" if q.shape[1] >= AUTO_MIN_SAMPLES else "numpy"
    if backend == "compiled":
        from iacli.dynamics import kernel

        lo, hi, nom, v_up, v_lo, exact = kernel.run(
            model, q, qd, 0.5 * (qdd_lo + qdd_hi), qr,
            np.maximum(np.abs(qdd_lo), np.abs(qdd_hi)), joints, qdd_tol,
            gamma(error_budget_k(model.n)), MAX_ENUM)
        return ExactResult(lo, hi, nom, v_up, v_lo, joints, exact)
    if backend != "numpy":
        raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
    chain = model.chain
    n = model.n
    t = q.shape[1]
    jb = model.joint_box
    bodies = model.uncertain_bodies
    nb = len(bodies)
    rest_pi = model.rest_pi()
    qc = 0.5 * (qdd_lo + qdd_hi)
    qr = 0.5 * (qdd_hi - qdd_lo)
    poses = rg.joint_poses(chain, q)
    kin = rg.forward(chain, q, qd, qc, poses=poses)
    center = _channels(model, kin, rest_pi, bodies)
    qdd_joints = [j for j in range(n) if np.any(qr[j] > 0)]
    derivs = _mass_channels(model, poses, qdd_joints, rest_pi, bodies)
    absmax = [pi_absmax(b) for b in bodies]

    # magnitude of everything summed (rounding-error scale), a bound for every vertex
    scale = center.abs_rest.copy()
    ys_abs = [np.abs(y) for y in center.ys]
    for k, dj in zip(qdd_joints, derivs, strict=False):
        rk = qr[k]
        scale += rk * dj.abs_rest
        if dj.ys_abs is None:      # else: already folded into abs_rest
            for bi in range(nb):
                ys_abs[bi] = ys_abs[bi] + rk * np.abs(dj.ys[bi])
    for bi in range(nb):
        scale += np.einsum("ipt,p->it", ys_abs[bi], absmax[bi])
    qdd_absmax = np.maximum(np.abs(qdd_lo), np.abs(qdd_hi))
    scale += np.max(np.abs(jb.rotor), axis=1)[:, None] * qdd_absmax
    scale += terms.velocity_terms_abs(jb, qd)

    vel_lo, vel_hi = terms.velocity_terms_float(jb, qd)
    if kq := len(qdd_joints):
        best_lo, best_up, v_lo, v_up, exact_rows = _interval_qdd(
            model, center, derivs, qdd_joints, qc, qr, qdd_tol, vel_hi - vel_lo)
    else:
        rot_lo = np.minimum(jb.rotor[:, 0:1] * qc, jb.rotor[:, 1:2] * qc)
        rot_hi = np.maximum(jb.rotor[:, 0:1] * qc, jb.rotor[:, 1:2] * qc)
        best_up, best_lo = center.rest + rot_hi, center.rest + rot_lo
        for bi, b in enumerate(bodies):
            ex = body_extremes(b, _flat(center.ys[bi]))
            best_up = best_up + ex.upper.reshape(n, t)
            best_lo = best_lo + ex.lower.reshape(n, t)
        v_up = v_lo = np.zeros((n, t), dtype=np.int64)
        exact_rows = np.ones((n, t), dtype=bool)
    del kq

    margin = gamma(error_budget_k(n)) * scale
    lower, upper = widen(best_lo + vel_lo, best_up + vel_hi, margin)

    nominal = center.rest.copy()
    for bi, b in enumerate(bodies):
        pi_nom = b.pi_link(b.mass_nom, b.com_nom, b.ic_nom)
        nominal += np.einsum("ipt,p->it", center.ys[bi], pi_nom)
    nominal += JointBox.nominal(jb.rotor)[:, None] * qc + terms.velocity_terms_nominal(jb, qd)
    # the nominal is a point of the box: keep it inside the (rounded) bounds
    nominal = np.clip(nominal, lower, upper)
    return ExactResult(lower, upper, nominal, v_up, v_lo, qdd_joints, exact_rows)


def _interval_qdd(
    model: RobotModel, center: _Channels, derivs: list[_Channels], qdd_joints: list[int],
    qc: FloatArray, qr: FloatArray, tol: float, extra_width: FloatArray,
) -> tuple[FloatArray, FloatArray, NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
    """Extremes of the rigid-body + rotor torque over the parameter box and the qdd box.

    ``tau_i(theta, qdd) = tau_i(theta, qc) + sum_j (qdd_j - qc_j) M_ij(theta)``. For every
    (joint, sample) row:

    1. a sound enclosure of ``M_ij`` over the box (the per-entry hull of the parameters,
       :func:`pi_hull`) fixes the sign of ``M_ij``, hence the optimal ``qdd_j``, for every
       parameter value where it excludes 0; with every sign fixed the extreme is exact;
    2. otherwise the sound relaxation ``U = max_theta tau_i(theta, v_fixed) +
       sum_ambiguous r_j max_theta |M_ij(theta)|`` is compared with the value ``A`` attained
       at one full vertex (ambiguous signs from the hull centre): ``A <= exact <= U``;
    3. rows with ``U - A <= tol * width`` keep ``U`` (``width``: the whole envelope's,
       ``extra_width`` (n, T) being that of the velocity terms); the others get the exact
       extreme over all ``2^a`` vertices of their ``a`` ambiguous coordinates (convexity).

    Returns lower, upper (n, T), the attaining vertex codes (valid on exact rows) and the
    mask of rows whose bounds are exact.
    """
    bodies = model.uncertain_bodies
    jb = model.joint_box
    n, t = center.rest.shape
    hulls = [pi_hull(b) for b in bodies]

    # enclosures of M_ij: where the sign is fixed the optimal qdd_j is known
    # M_ij in [a, b]: the vertex takes the dominant sign; where a < 0 < b the other sign
    # can gain at most 2 r_j min(-a, b) (the gap bound ``contrib``), else nothing
    contrib: list[FloatArray] = []
    fixed: list[FloatArray] = []
    for j, dj in zip(qdd_joints, derivs, strict=False):
        a_lo = dj.rest.copy()
        b_hi = dj.rest.copy()
        mag = np.abs(dj.rest)
        for bi, body in enumerate(bodies):
            lo_b, hi_b = _body_enclosure(body, _flat(dj.ys[bi]), hulls[bi])
            a_lo += lo_b.reshape(n, t)
            b_hi += hi_b.reshape(n, t)
            mag += np.maximum(np.abs(lo_b), np.abs(hi_b)).reshape(n, t)
        a_lo[j] += jb.rotor[j, 0]
        b_hi[j] += jb.rotor[j, 1]
        mag[j] += abs(jb.rotor[j, 1])       # the rotor enters M_jj only
        safety = 1e-9 * mag
        a_lo, b_hi = a_lo - safety, b_hi + safety
        cen = 0.5 * (a_lo + b_hi)
        fixed.append(np.where(cen >= 0, 1.0, -1.0))
        contrib.append(np.where((a_lo < 0) & (b_hi > 0),
                                2.0 * qr[j] * np.minimum(-a_lo, b_hi), 0.0))
    spread = np.sum(contrib, axis=0) if contrib else np.zeros((n, t))

    def at_vertex(signs: list[FloatArray]) -> tuple[FloatArray, list[FloatArray], FloatArray]:
        """Per-row vertex (signs (n, T) per qdd joint, 0 = centre): channels there."""
        rest = center.rest.copy()
        ys = [y.copy() for y in center.ys]
        diag = qc.copy()
        for k, (j, dj) in enumerate(zip(qdd_joints, derivs, strict=False)):
            step = signs[k] * qr[j]
            rest += step * dj.rest
            for bi in range(len(bodies)):
                ys[bi] += step[:, None, :] * dj.ys[bi]
            diag[j] += step[j]
        return rest, ys, diag

    def extreme(rest: FloatArray, ys: list[FloatArray], diag: FloatArray,
                upper: bool) -> FloatArray:
        a, b = jb.rotor[:, 0:1] * diag, jb.rotor[:, 1:2] * diag
        val = rest + (np.maximum(a, b) if upper else np.minimum(a, b))
        for bi, body in enumerate(bodies):
            ex = body_extremes(body, _flat(ys[bi]), side="upper" if upper else "lower")
            val = val + (ex.upper if upper else ex.lower).reshape(n, t)
        return val

    # the vertex of dominant signs gives an attained value A: A <= exact <= A + spread
    vert_up = at_vertex(fixed)
    vert_lo = at_vertex([-f for f in fixed])
    att_up = extreme(*vert_up, upper=True)
    att_lo = extreme(*vert_lo, upper=False)
    best_up, best_lo = att_up + spread, att_lo - spread
    v_up = np.zeros((n, t), dtype=np.int64)
    v_lo = np.zeros((n, t), dtype=np.int64)
    for k, f in enumerate(fixed):
        v_up |= (f > 0).astype(np.int64) << k
        v_lo |= (f < 0).astype(np.int64) << k
    exact_rows = spread == 0
    # a lower bound on the exact envelope width (attained values)
    width_lb = att_up - att_lo + extra_width
    rows = np.flatnonzero((spread > tol * width_lb).ravel())
    if rows.size:
        # per row, keep the smallest gaps (dominant sign) while their sum stays within
        # tol * width; try the other sign of the remaining ambiguous coordinates
        c = np.stack([cj.ravel()[rows] for cj in contrib])          # (k, R)
        order = np.argsort(c, axis=0)
        csum = np.cumsum(np.take_along_axis(c, order, axis=0), axis=0)
        keep_sorted = csum <= tol * width_lb.ravel()[rows]
        # enumerate at most MAX_ENUM coordinates per row (the largest gaps); the others
        # keep their sound gap bound (the row is then not exact)
        amb = (np.take_along_axis(c, order, axis=0) > 0) & ~keep_sorted
        from_top = np.cumsum(amb[::-1], axis=0)[::-1]
        keep_sorted |= amb & (from_top > MAX_ENUM)
        keep = np.zeros_like(keep_sorted)
        np.put_along_axis(keep, order, keep_sorted, axis=0)
        enum = (c > 0) & ~keep
        kept_sum = np.where(keep, c, 0.0).sum(axis=0)
        for is_up, best, codes, att, vert in ((True, best_up, v_up, att_up, vert_up),
                                              (False, best_lo, v_lo, att_lo, vert_lo)):
            orient = 1.0 if is_up else -1.0
            steps = [-2.0 * orient * f.ravel()[rows] * qr[j].ravel()[rows % t]
                     for f, j in zip(fixed, qdd_joints, strict=True)]
            val, code = _flip_search(model, vert, derivs, qdd_joints, rows, enum, steps,
                                     att.ravel()[rows], codes.ravel()[rows], is_up)
            best.ravel()[rows] = val + orient * kept_sum
            codes.ravel()[rows] = code
        exact_rows.ravel()[rows] = kept_sum == 0
    return best_lo, best_up, v_lo, v_up, exact_rows


def _flip_search(
    model: RobotModel, vert: tuple[FloatArray, list[FloatArray], FloatArray],
    derivs: list[_Channels], qdd_joints: list[int], rows: NDArray[np.int64],
    enum: NDArray[np.bool_], steps: list[FloatArray], known: FloatArray,
    known_code: NDArray[np.int64], upper: bool,
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Exact extreme over the ``2^a`` sign choices of the coordinates ``enum`` (k, R) of
    the flattened (joint, sample) ``rows``, starting from a vertex already evaluated
    (``vert``: its channels, ``known`` its value, ``known_code`` its vertex code): flipping
    coordinate ``k`` moves qdd_k by ``steps[k]`` (R,). Returns the extreme and its code
    (bit k: qdd joint k at its upper end)."""
    bodies = model.uncertain_bodies
    jb = model.joint_box
    rest_v, ys_v, diag_v = vert
    t = rest_v.shape[1]
    joint_of = rows // t
    sample_of = rows % t
    n_enum = enum.sum(axis=0)
    rank = np.cumsum(enum, axis=0) - 1
    use = [k for k in range(enum.shape[0]) if enum[k].any()]
    base_rest = rest_v.ravel()[rows]
    base_ys = [np.ascontiguousarray(y[joint_of, :, sample_of].T) for y in ys_v]  # (10, R)
    base_diag = diag_v[joint_of, sample_of]
    d_rest = {k: derivs[k].rest.ravel()[rows] for k in use}
    d_ys = {k: [np.ascontiguousarray(y[joint_of, :, sample_of].T) for y in derivs[k].ys]
            for k in use}
    own = {k: joint_of == qdd_joints[k] for k in use}
    rot_lo, rot_hi = jb.rotor[joint_of, 0], jb.rotor[joint_of, 1]
    best, best_code = known.copy(), known_code.copy()
    side = "upper" if upper else "lower"
    for combo in range(1, 2 ** int(n_enum.max(initial=0))):
        sel = np.flatnonzero((combo >> n_enum) == 0)
        if sel.size == 0:
            continue
        rest = base_rest[sel].copy()
        ys = [y[:, sel].copy() for y in base_ys]
        diag = base_diag[sel].copy()
        code = known_code[sel].copy()
        for k in use:
            flip = enum[k, sel] & (((combo >> np.maximum(rank[k, sel], 0)) & 1) == 1)
            if not flip.any():
                continue
            st = np.where(flip, steps[k][sel], 0.0)
            rest += st * d_rest[k][sel]
            for bi in range(len(bodies)):
                ys[bi] += st * d_ys[k][bi][:, sel]
            diag += np.where(own[k][sel], st, 0.0)
            code ^= flip.astype(np.int64) << k
        a, b = rot_lo[sel] * diag, rot_hi[sel] * diag
        val = rest + (np.maximum(a, b) if upper else np.minimum(a, b))
        for bi, body in enumerate(bodies):
            ex = body_extremes(body, ys[bi], side=side)
            val = val + (ex.upper if upper else ex.lower)
        better = val > best[sel] if upper else val < best[sel]
        best[sel] = np.where(better, val, best[sel])
        best_code[sel] = np.where(better, code, best_code[sel])
    return best, best_code


@dataclass(frozen=True)
class Witness:
    """Parameters inside the box that attain one bound of one joint at one sample.

    ``qdd`` (n,) model order; ``bodies`` name -> (mass kg, COM (3,) m, I_c (6,) kg·m^2)
    for the uncertain bodies; ``rotor``, ``viscous``, ``friction`` (the Coulomb torque of
    eq. 21, N·m) and ``disturbance`` are this joint's values; ``value`` the bound before
    outward rounding.
    """

    joint: int
    upper: bool
    value: float
    qdd: FloatArray
    bodies: dict[str, tuple[float, FloatArray, FloatArray]]
    rotor: float
    viscous: float
    friction: float
    disturbance: float


def exact_witnesses(
    model: RobotModel, q: FloatArray, qd: FloatArray, qdd_lo: FloatArray, qdd_hi: FloatArray,
    backend: str = "auto",
) -> list[Witness]:
    """For one sample (arrays (n,), model order): the arg-max / arg-min parameters of every
    joint's upper and lower exact bound (2 n witnesses, upper bounds first). ``backend``
    computes the bounds whose attaining vertices are used (see :func:`exact_bounds`)."""
    n = model.n
    jb = model.joint_box
    def col(a: FloatArray) -> FloatArray:
        return np.asarray(a, dtype=float)[:, None]

    res = exact_bounds(model, col(q), col(qd), col(qdd_lo), col(qdd_hi), qdd_tol=0.0,
                       backend=backend)
    out = []
    qc = 0.5 * (qdd_lo + qdd_hi)
    qr = 0.5 * (qdd_hi - qdd_lo)
    coul = terms.coulomb_interval(jb, col(qd))
    for upper in (True, False):
        for i in range(n):
            code = int((res.vertex_upper if upper else res.vertex_lower)[i, 0])
            qv = qc.copy()
            for k, j in enumerate(res.qdd_joints):
                qv[j] += qr[j] if (code >> k) & 1 else -qr[j]
            kin = rg.forward(model.chain, col(q), col(qd), col(qv))
            ch = _channels(model, kin, model.rest_pi(), model.uncertain_bodies)
            bodies: dict[str, tuple[float, FloatArray, FloatArray]] = {}
            value = float(ch.rest[i, 0])
            for bi, b in enumerate(model.uncertain_bodies):
                ex = body_extremes(b, ch.ys[bi][i], want_args=True)
                args = ex.args_upper if upper else ex.args_lower
                assert args is not None
                bodies[b.name] = (float(args[0][0]), args[1][:, 0], args[2][:, 0])
                value += float((ex.upper if upper else ex.lower)[0])
            pick = 1 if upper else 0
            rot_v = jb.rotor[i, pick] if qv[i] >= 0 else jb.rotor[i, 1 - pick]
            visc = jb.viscous[i, pick] if qd[i] >= 0 else jb.viscous[i, 1 - pick]
            fric = float(coul.hi[i, 0] if upper else coul.lo[i, 0])
            dist = jb.disturbance[i, pick]
            value += rot_v * qv[i] + visc * qd[i] + fric + dist
            out.append(Witness(i, upper, value, qv, bodies, float(rot_v), float(visc), fric,
                               float(dist)))
    return out
