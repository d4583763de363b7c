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
from iacli.dynamics.spatial import sym_from6

FloatArray = NDArray[np.float64]
Val = IArray | FloatArray


@dataclass(frozen=True)
class _SubBody:
    """A body in its joint frame: mass (kg), COM (3, 1) m, inertia about the COM as a 3x3
    nested list of (1,) arrays (kg·m^2); intervals for uncertain bodies, points (plain
    arrays, so the recursion does point arithmetic for them) for certain ones."""

    mass: Val
    com: tuple[Val, Val, Val]
    inertia: list[list[Val]]


def _point_body(b: BodyBox) -> _SubBody:
    c = b.rot @ b.com_nom + b.pos
    ic = b.rot @ sym_from6(b.ic_nom) @ b.rot.T
    return _SubBody(np.array([b.mass_nom]), (c[0:1], c[1:2], c[2:3]),
                    [[np.array([ic[i, j]]) for j in range(3)] for i in range(3)])


def _sub_body(b: BodyBox) -> _SubBody:
    if not b.uncertain:
        return _point_body(b)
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

    inertia: list[list[Val]]
    if np.allclose(b.rot, np.eye(3), atol=0.0) and not np.any(b.pos):
        com = com_l
        inertia = [[ent[e(i, j)] for j in range(3)] for i in range(3)]
    else:
        r = b.rot
        rows = [isum([com_l[k] * r[i, k] for k in range(3)]) + b.pos[i] for i in range(3)]
        com = stack([x[0] for x in rows], axis=0)[:, None]
        inertia = []
        for i in range(3):
            row: list[Val] = []
            for j in range(3):
                coef = np.zeros(6)
                for k in range(3):
                    for lidx in range(3):
                        coef[e(k, lidx)] += r[i, k] * r[j, lidx]
                row.append(isum([ent[q] * coef[q] for q in range(6)]))
            inertia.append(row)
    return _SubBody(mass, (com[0], com[1], com[2]), inertia)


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


Vec = tuple[Val, Val, Val]


def _v(a: FloatArray) -> Vec:
    """Components of a (3, T) point array."""
    return (a[0], a[1], a[2])


def _vadd(a: Vec, b: Vec) -> Vec:
    return (_add(a[0], b[0]), _add(a[1], b[1]), _add(a[2], b[2]))


def _cross(a: Vec, b: Vec) -> Vec:
    ax, ay, az = a
    bx, by, bz = b
    return (_sub(_mul(ay, bz), _mul(az, by)), _sub(_mul(az, bx), _mul(ax, bz)),
            _sub(_mul(ax, by), _mul(ay, bx)))


def _matvec(m: list[list[Val]] | FloatArray, x: Vec, transpose: bool = False) -> Vec:
    rows = []
    for i in range(3):
        acc: Val | None = None
        for k in range(3):
            mik = m[k][i] if transpose else m[i][k]
            term = _mul(mik, x[k])
            acc = term if acc is None else _add(acc, term)
        assert acc is not None
        rows.append(acc)
    return (rows[0], rows[1], rows[2])


def _scale(x: Vec, a: Val) -> Vec:
    return (_mul(x[0], a), _mul(x[1], a), _mul(x[2], a))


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

    w: list[Vec] = []
    dw: list[Vec] = []
    dv: list[Vec] = []
    g0 = np.broadcast_to(-chain.gravity[:, None], (3, t))
    for i in range(n):
        p = chain.parent[i]
        r, x = rots[i], poss[i]
        u = chain.axis[i]
        qdd_i = qdd[i]
        if p < 0:
            wi = np.zeros((3, t))
            dwi: Vec = _v(np.zeros((3, t)))
            dvi: Vec = _v(rg.rot_t(r, g0))
        else:
            wp = w[p]
            wpa = np.stack([np.asarray(c) for c in wp])
            wi = rg.rot_t(r, wpa)
            dwp = dw[p]
            xv = _v(x)
            lin = _vadd(_vadd(dv[p], _cross(dwp, xv)), _v(rg.cross(wpa, rg.cross(wpa, x))))
            dwi = _matvec(r, dwp, transpose=True)
            dvi = _matvec(r, lin, transpose=True)
        uqd = u[:, None] * qd[i]
        uqdd: Vec = (_mul(qdd_i, u[0]), _mul(qdd_i, u[1]), _mul(qdd_i, u[2]))
        if chain.prismatic[i]:
            dvi = _vadd(_vadd(dvi, _v(rg.cross(2.0 * wi, uqd))), uqdd)
        else:
            dwi = _vadd(_vadd(dwi, _v(rg.cross(wi, uqd))), uqdd)
            wi = wi + uqd
        w.append(_v(wi))
        dw.append(dwi)
        dv.append(dvi)

    f_acc: list[Vec | None] = [None] * n
    n_acc: list[Vec | None] = [None] * n
    tau_lo = np.zeros((n, t))
    tau_hi = np.zeros((n, t))
    for i in range(n - 1, -1, -1):
        fi: Vec | None = f_acc[i]
        ni: Vec | None = n_acc[i]
        for sb in subs[i]:
            com: Vec = (sb.com[0], sb.com[1], sb.com[2])
            dvc = _vadd(_vadd(dv[i], _cross(dw[i], com)), _cross(w[i], _cross(w[i], com)))
            fb = _scale(dvc, sb.mass)
            iw = _matvec(sb.inertia, w[i])
            nb = _vadd(_vadd(_matvec(sb.inertia, dw[i]), _cross(w[i], iw)), _cross(com, fb))
            fi = fb if fi is None else _vadd(fi, fb)
            ni = nb if ni is None else _vadd(ni, nb)
        if fi is None or ni is None:
            continue
        u = chain.axis[i]
        part = fi if chain.prismatic[i] else ni
        tau: Val | None = None
        for k in range(3):
            if u[k] != 0.0:
                term = _mul(part[k], u[k])
                tau = term if tau is None else _add(tau, term)
        assert tau is not None
        ti = tau if isinstance(tau, IArray) else IArray.point(tau)
        tau_lo[i], tau_hi[i] = ti.lo, ti.hi
        p = chain.parent[i]
        if p >= 0:
            r, x = rots[i], poss[i]
            rf = _matvec(r, fi)
            rn = _vadd(_matvec(r, ni), _cross(_v(x), rf))
            fp, np_ = f_acc[p], n_acc[p]
            f_acc[p] = rf if fp is None else _vadd(fp, rf)
            n_acc[p] = rn if np_ is None else _vadd(np_, rn)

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
