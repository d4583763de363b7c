"""The paper's interval Newton-Euler algorithm (IANEA), vectorised over samples.

Interval arithmetic is carried through the recursive Newton-Euler equations (Craig's
form, joint frames), as in the paper and its reference [14]: every link (and every body
merged into it by fixed joints, and every payload) enters with interval mass, interval
COM and interval inertia about the COM. The result encloses the true torque set but
over-estimates it, most at the base joint (wrapping of rotated boxes, and ``f_{i+1}``
feeding both force and moment); iacli keeps it for reproduction and comparison
(``bench/bench_bounds.py`` prints the width ratio against the exact method).

Soundness: the dynamic quantities use the outward-rounded primitives of
:mod:`iacli.dynamics.interval`; kinematics (rotations, velocities, point accelerations)
are computed in floating point, and the final bounds are widened by the same a-priori
forward error bound as the exact method (``gamma_K * S``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iacli.dynamics import regressor as rg
from iacli.dynamics import terms
from iacli.dynamics.exact import error_budget_k, pi_absmax
from iacli.dynamics.interval import IArray, gamma, isum, stack, widen
from iacli.dynamics.model import BodyBox, JointBox, RobotModel

FloatArray = NDArray[np.float64]
Val = IArray | FloatArray


@dataclass(frozen=True)
class _SubBody:
    """A body in its joint frame: interval mass (kg), COM (3, 1) m, inertia about the COM
    as a 3x3 nested list of (1,) interval arrays (kg·m^2)."""

    mass: IArray
    com: IArray
    inertia: list[list[IArray]]


def _sub_body(b: BodyBox) -> _SubBody:
    mass = IArray(np.array([b.mass.lo]), np.array([b.mass.hi]))
    com_l = IArray(b.com[:, 0:1], b.com[:, 1:2])
    if b.ic_box is None:
        assert b.inertia_scale is not None
        s = b.inertia_scale
        e_lo = np.minimum(s.lo * b.ic_ref, s.hi * b.ic_ref)
        e_hi = np.maximum(s.lo * b.ic_ref, s.hi * b.ic_ref)
    else:
        e_lo, e_hi = b.ic_box[:, 0], b.ic_box[:, 1]
    ent = [IArray(np.array([e_lo[k]]), np.array([e_hi[k]])) for k in range(6)]
    idx = {(0, 0): 0, (0, 1): 1, (1, 1): 2, (0, 2): 3, (1, 2): 4, (2, 2): 5}

    def e(i: int, j: int) -> int:
        return idx[(min(i, j), max(i, j))]

    if np.allclose(b.rot, np.eye(3), atol=0.0) and not np.any(b.pos):
        com = com_l
        inertia = [[ent[e(i, j)] for j in range(3)] for i in range(3)]
    else:
        r = b.rot
        rows = [isum([com_l[k] * r[i, k] for k in range(3)]) + b.pos[i] for i in range(3)]
        com = stack([x[0] for x in rows], axis=0)[:, None]
        inertia = []
        for i in range(3):
            row = []
            for j in range(3):
                coef = np.zeros(6)
                for k in range(3):
                    for lidx in range(3):
                        coef[e(k, lidx)] += r[i, k] * r[j, lidx]
                row.append(isum([ent[q] * coef[q] for q in range(6)]))
            inertia.append(row)
    return _SubBody(mass, com, inertia)


def _mul(a: Val, b: Val) -> Val:
    if isinstance(a, IArray):
        return a * b
    if isinstance(b, IArray):
        return b * a
    return np.asarray(a * b)


def _add(a: Val, b: Val) -> Val:
    if isinstance(a, IArray):
        return a + b
    if isinstance(b, IArray):
        return b + a
    return np.asarray(a + b)


def _sub(a: Val, b: Val) -> Val:
    if isinstance(a, IArray):
        return a - b
    if isinstance(b, IArray):
        return (-b) + a
    return np.asarray(a - b)


def _comp(a: Val, k: int) -> Val:
    return a[k]


def _vec(parts: list[Val]) -> Val:
    if any(isinstance(p, IArray) for p in parts):
        ips = [p if isinstance(p, IArray) else IArray.point(p) for p in parts]
        return stack(ips, axis=0)
    return np.stack([np.asarray(p) for p in parts], axis=0)


def _cross(a: Val, b: Val) -> Val:
    ax, ay, az = _comp(a, 0), _comp(a, 1), _comp(a, 2)
    bx, by, bz = _comp(b, 0), _comp(b, 1), _comp(b, 2)
    return _vec([_sub(_mul(ay, bz), _mul(az, by)), _sub(_mul(az, bx), _mul(ax, bz)),
                 _sub(_mul(ax, by), _mul(ay, bx))])


def _matvec(m: list[list[Val]] | FloatArray, x: Val, transpose: bool = False) -> Val:
    rows = []
    for i in range(3):
        acc: Val | None = None
        for k in range(3):
            mik = m[k][i] if transpose else m[i][k]
            term = _mul(mik, _comp(x, k))
            acc = term if acc is None else _add(acc, term)
        assert acc is not None
        rows.append(acc)
    return _vec(rows)


def ianea_bounds(
    model: RobotModel, q: FloatArray, qd: FloatArray, qdd_lo: FloatArray, qdd_hi: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """IANEA envelope: (lower, upper, nominal), each (n, T), model order."""
    chain = model.chain
    n = model.n
    t = q.shape[1]
    jb = model.joint_box
    point_qdd = bool(np.all(qdd_lo == qdd_hi))
    qdd: Val = qdd_lo if point_qdd else IArray(qdd_lo, qdd_hi)
    rots, poss = rg.joint_poses(chain, q)
    subs: list[list[_SubBody]] = [[] for _ in range(n)]
    for b in model.bodies:
        subs[b.joint].append(_sub_body(b))

    w: list[FloatArray] = []
    dw: list[Val] = []
    dv: list[Val] = []
    g0 = np.broadcast_to(-chain.gravity[:, None], (3, t))
    for i in range(n):
        p = chain.parent[i]
        r, x = rots[i], poss[i]
        u = chain.axis[i][:, None]
        qdd_i = qdd[i]
        if p < 0:
            wi = np.zeros((3, t))
            dwi: Val = np.zeros((3, t))
            dvi: Val = rg.rot_t(r, g0)
        else:
            wp = w[p]
            wi = rg.rot_t(r, wp)
            dwp = dw[p]
            lin = _add(_add(dv[p], _cross(dwp, x)), rg.cross(wp, rg.cross(wp, x)))
            dwi = _matvec(r, dwp, transpose=True)
            dvi = _matvec(r, lin, transpose=True)
        uqd = u * qd[i]
        uqdd = _mul(qdd_i[None] if isinstance(qdd_i, IArray) else qdd_i[None], u)
        if chain.prismatic[i]:
            dvi = _add(_add(dvi, rg.cross(2.0 * wi, uqd)), uqdd)
        else:
            dwi = _add(_add(dwi, rg.cross(wi, uqd)), uqdd)
            wi = wi + uqd
        w.append(wi)
        dw.append(dwi)
        dv.append(dvi)

    f_acc: list[Val | None] = [None] * n
    n_acc: list[Val | None] = [None] * n
    tau_lo = np.zeros((n, t))
    tau_hi = np.zeros((n, t))
    for i in range(n - 1, -1, -1):
        fi: Val | None = f_acc[i]
        ni: Val | None = n_acc[i]
        for sb in subs[i]:
            dvc = _add(_add(dv[i], _cross(dw[i], sb.com)), _cross(w[i], _cross(w[i], sb.com)))
            fb = _mul(sb.mass, dvc)
            iw = _matvec(sb.inertia, w[i])  # type: ignore[arg-type]
            nb = _add(_add(_matvec(sb.inertia, dw[i]), _cross(w[i], iw)),  # type: ignore[arg-type]
                      _cross(sb.com, fb))
            fi = fb if fi is None else _add(fi, fb)
            ni = nb if ni is None else _add(ni, nb)
        if fi is None or ni is None:
            continue
        u = chain.axis[i]
        part = fi if chain.prismatic[i] else ni
        tau = _add(_add(_mul(_comp(part, 0), u[0]), _mul(_comp(part, 1), u[1])),
                   _mul(_comp(part, 2), u[2]))
        ti = tau if isinstance(tau, IArray) else IArray.point(tau)
        tau_lo[i], tau_hi[i] = ti.lo, ti.hi
        p = chain.parent[i]
        if p >= 0:
            r, x = rots[i], poss[i]
            rf = _matvec(r, fi)
            rn = _add(_matvec(r, ni), _cross(x, rf))
            f_acc[p] = rf if f_acc[p] is None else _add(f_acc[p], rf)  # type: ignore[arg-type]
            n_acc[p] = rn if n_acc[p] is None else _add(n_acc[p], rn)  # type: ignore[arg-type]

    # joint terms: rotor inertia (interval x interval), friction, disturbance
    rotor = IArray(jb.rotor[:, 0:1], jb.rotor[:, 1:2]) * (
        qdd if isinstance(qdd, IArray) else IArray.point(qdd))
    total = IArray(tau_lo, tau_hi) + rotor + terms.velocity_terms(jb, qd)

    # a-priori bound on the rounding error of the float kinematics
    kin = rg.forward(chain, q, qd, 0.5 * (qdd_lo + qdd_hi), poses=(rots, poss))
    pi_abs = np.zeros((n, 10))
    for b in model.bodies:
        pi_abs[b.joint] += np.abs(b.tmat) @ pi_absmax(b)
    qdd_rad = 0.5 * (qdd_hi - qdd_lo)
    own_abs: list[FloatArray | None] = [
        rg.body_force_abs(pi_abs[i], kin.w[i], kin.v[i],
                          np.abs(kin.dw[i]) + _ancestor_qdd_abs(model, i, qdd_rad),
                          np.abs(kin.dv[i]) + _ancestor_qdd_abs(model, i, qdd_rad))
        for i in range(n)]
    scale = rg.backward_abs(chain, kin, own_abs)
    qdd_absmax = np.maximum(np.abs(qdd_lo), np.abs(qdd_hi))
    scale += np.max(np.abs(jb.rotor), axis=1)[:, None] * qdd_absmax
    scale += terms.velocity_terms_abs(jb, qd)
    lower, upper = widen(total.lo, total.hi, gamma(error_budget_k(n)) * scale)

    nominal = rg.backward(chain, kin, [
        rg.body_force(pi, kin.w[i], kin.v[i], kin.dw[i], kin.dv[i])[:, None]
        for i, pi in enumerate(model.nominal_pi())])[:, 0]
    nominal += JointBox.nominal(jb.rotor)[:, None] * kin_qdd(qdd_lo, qdd_hi)
    nominal += terms.velocity_terms_nominal(jb, qd)
    return lower, upper, np.clip(nominal, lower, upper)


def kin_qdd(lo: FloatArray, hi: FloatArray) -> FloatArray:
    return np.asarray(0.5 * (lo + hi))


def _ancestor_qdd_abs(model: RobotModel, i: int, qdd_rad: FloatArray) -> FloatArray:
    """Crude bound (3, T) on how much the acceleration of frame ``i`` can change over the
    qdd box (sum of ancestor radii times the largest lever arm): only scales the error
    bound."""
    chain = model.chain
    total = np.zeros(qdd_rad.shape[1])
    reach = 1.0 + float(np.sum(np.linalg.norm(chain.pos0, axis=1)))
    j = i
    while j >= 0:
        total = total + qdd_rad[j]
        j = chain.parent[j]
    return np.broadcast_to(total * reach, (3, qdd_rad.shape[1]))
