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
All vertices are evaluated: the result is exact, not an over-approximation.

Floating point: the bounds are computed in round-to-nearest and then widened by
``gamma_K * S`` (Higham's a-priori forward error bound, :func:`error_budget_k`), where
``S`` bounds the magnitude of every term summed into the torque, plus one ulp
(docs/method.md states the bound and how it is checked).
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

FloatArray = NDArray[np.float64]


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
            for f, x in zip(fset, sol):
                c[f] = np.clip(x, lo[f], hi[f])
            val = np.where(valid, _gval(ym, yh, q, c), -np.inf)
        else:
            val = _gval(ym, yh, q, c)
        better = val > best
        best = np.where(better, val, best)
        arg = np.where(better, c, arg)
    return best, arg


def _solve_nd(
    a: list[list[FloatArray]], b: list[FloatArray]
) -> tuple[list[FloatArray], NDArray[np.bool_]]:
    """Solve ``a x = b`` (f x f blocks of (N,) rows, f in 1..3) where ``a`` is negative
    definite (Sylvester's criterion on ``-a``); returns x (zeros elsewhere) and the mask."""
    f = len(b)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if f == 1:
            d = a[0][0]
            ok = d < 0
            xs = [b[0] / np.where(ok, d, -1.0)]
        elif f == 2:
            a00, a01, a11 = a[0][0], a[0][1], a[1][1]
            det = a00 * a11 - a01 * a01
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


# --------------------------------------------------------------------------- bodies


@dataclass
class BodyExtremes:
    """Extremes (N,) of one body's contribution ``y . pi`` over its box, and (when asked)
    the arguments attaining them: (mass (N,), COM (3, N), I_c entries (6, N))."""

    upper: FloatArray
    lower: FloatArray
    args_upper: tuple[FloatArray, FloatArray, FloatArray] | None = None
    args_lower: tuple[FloatArray, FloatArray, FloatArray] | None = None


def body_extremes(body: BodyBox, y: FloatArray, want_args: bool = False) -> BodyExtremes:
    """Exact max and min of ``y . pi_L(m, c, I_c)`` over the body's box; ``y`` (10, N)."""
    ym, yh, yi = y[0], y[1:4], y[4:10]
    q = _quad_q(yi)
    lo, hi = body.com[:, 0], body.com[:, 1]
    gmax, cmax = box_max_quadratic(ym, yh, q, lo, hi)
    gmin_neg, cmin = box_max_quadratic(-ym, -yh, -q, lo, hi)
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


def exact_bounds(
    model: RobotModel, q: FloatArray, qd: FloatArray, qdd_lo: FloatArray, qdd_hi: FloatArray
) -> ExactResult:
    """Exact envelope; arrays (n, T) in model order (q rad/m, qd rad/s, qdd rad/s^2)."""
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
    derivs: list[_Channels] = []
    for j in qdd_joints:
        e = np.zeros((n, t))
        e[j] = 1.0
        kj = rg.forward(chain, q, None, e, gravity=False, poses=poses)
        derivs.append(_channels(model, kj, rest_pi, bodies))
    absmax = [pi_absmax(b) for b in bodies]

    # magnitude of everything summed (rounding-error scale), a bound for every vertex
    scale = center.abs_rest.copy()
    ys_abs = [np.abs(y) for y in center.ys]
    for k, dj in zip(qdd_joints, derivs):
        rk = qr[k]
        scale += rk * dj.abs_rest
        for bi in range(nb):
            ys_abs[bi] = ys_abs[bi] + rk * np.abs(dj.ys[bi])
    for bi in range(nb):
        scale += np.einsum("ipt,p->it", ys_abs[bi], absmax[bi])
    qdd_absmax = np.maximum(np.abs(qdd_lo), np.abs(qdd_hi))
    scale += np.max(np.abs(jb.rotor), axis=1)[:, None] * qdd_absmax
    scale += terms.velocity_terms_abs(jb, qd)

    best_up = np.full((n, t), -np.inf)
    best_lo = np.full((n, t), np.inf)
    v_up = np.zeros((n, t), dtype=np.int64)
    v_lo = np.zeros((n, t), dtype=np.int64)
    rest = center.rest.copy()
    ys = [y.copy() for y in center.ys]
    kq = len(qdd_joints)
    signs = -np.ones(kq)
    # start at the all-lower vertex, then walk a Gray code (one flip per step)
    for k, dj in enumerate(derivs):
        r = qr[qdd_joints[k]]
        rest -= r * dj.rest
        for bi in range(nb):
            ys[bi] -= r * dj.ys[bi]
    code = 0
    for step in range(2**kq):
        if step > 0:
            flip = (step & -step).bit_length() - 1
            signs[flip] = -signs[flip]
            code ^= 1 << flip
            r = 2.0 * signs[flip] * qr[qdd_joints[flip]]
            rest += r * derivs[flip].rest
            for bi in range(nb):
                ys[bi] += r * derivs[flip].ys[bi]
        qv = qc.copy()
        for k in range(kq):
            j = qdd_joints[k]
            qv[j] += signs[k] * qr[j]
        rot_lo = np.minimum(jb.rotor[:, 0:1] * qv, jb.rotor[:, 1:2] * qv)
        rot_hi = np.maximum(jb.rotor[:, 0:1] * qv, jb.rotor[:, 1:2] * qv)
        up = rest + rot_hi
        lo = rest + rot_lo
        for bi, b in enumerate(bodies):
            ex = body_extremes(b, _flat(ys[bi]))
            up = up + ex.upper.reshape(n, t)
            lo = lo + ex.lower.reshape(n, t)
        if kq == 0:
            best_up, best_lo = up, lo
            break
        better = up > best_up
        best_up = np.where(better, up, best_up)
        v_up = np.where(better, code, v_up)
        better = lo < best_lo
        best_lo = np.where(better, lo, best_lo)
        v_lo = np.where(better, code, v_lo)

    vel_lo, vel_hi = terms.velocity_terms_float(jb, qd)
    margin = gamma(error_budget_k(n)) * scale
    lower, upper = widen(best_lo + vel_lo, best_up + vel_hi, margin)

    nominal = center.rest.copy()
    for bi, b in enumerate(bodies):
        pi_nom = b.pi_link(b.mass_nom, b.com_nom, b.ic_nom)
        nominal += np.einsum("ipt,p->it", center.ys[bi], pi_nom)
    nominal += JointBox.nominal(jb.rotor)[:, None] * qc + terms.velocity_terms_nominal(jb, qd)
    # the nominal is a point of the box: keep it inside the (rounded) bounds
    nominal = np.clip(nominal, lower, upper)
    return ExactResult(lower, upper, nominal, v_up, v_lo, qdd_joints)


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
    model: RobotModel, q: FloatArray, qd: FloatArray, qdd_lo: FloatArray, qdd_hi: FloatArray
) -> list[Witness]:
    """For one sample (arrays (n,), model order): the arg-max / arg-min parameters of every
    joint's upper and lower exact bound (2 n witnesses, upper bounds first)."""
    n = model.n
    jb = model.joint_box
    col = (lambda a: np.asarray(a, dtype=float)[:, None])
    res = exact_bounds(model, col(q), col(qd), col(qdd_lo), col(qdd_hi))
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
