"""The a-priori rounding margin of the envelope engines, against a 50-digit recomputation.

An independent recursive Newton-Euler in mpmath (``mp.dps = 50``) is written here from
the :class:`~iacli.dynamics.model.Chain` description (validated against
``pinocchio.rnea``). For the detection set-up ``configs/lwa4p_detect_paper.yaml`` and random
samples ``(q, qd, qdd)``, true torques are computed at parameter points of the declared
box (uncertain body ``arm_6_link``: mass, COM, inertia scale; joint terms: rotor inertia,
viscous, Coulomb of eq. 21, disturbance) and at accelerations in the declared
``qdd + acceleration_error`` interval, and must lie inside
``torque_envelope(model, q, qd, qdd, method=m)`` for both methods, compared as mpf,
and inside ``exact_bounds(..., qdd_tol=0)`` (the exact engine without its qdd
relaxation: the tightest bounds, attained at the witnesses up to the rounding margin).

Parameter points per sample: the 2n arg-max/arg-min witnesses of the exact engine
(``exact_witnesses``: the points where the bound is attained, so the tightest test of
the rounding margin), random vertices of the box (mass, COM, inertia scale, qdd) and
random interior points. The joint terms enter each joint separately, so for every body
point the test takes their exact extremes over all joint-term vertices (including every
value of ``sgn`` at zero velocity).

"True" values are computed in mpmath at 50 digits from the double inputs (the parameter
box uses the declared real values, e.g. COM = URDF COM + offset summed exactly); the
mpmath rounding (~1e-50 relative) is 35 orders below the margins checked.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mpmath
import numpy as np
import pytest
from mpmath import mp, mpf

from iacli.config import load_config
from iacli.dynamics.envelope import torque_envelope
from iacli.dynamics.exact import error_budget_k, exact_bounds, exact_witnesses
from iacli.dynamics.interval import down, gamma, up
from iacli.dynamics.model import BodyBox, Chain, RobotModel, build_model
from iacli.dynamics.spatial import six_from_sym

pin = pytest.importorskip("pinocchio")

mp.dps = 50
CONFIG = Path(__file__).parents[1] / "configs" / "lwa4p_detect_paper.yaml"
UNCERTAIN = "arm_6_link"
T_SAMPLES = 30
N_RANDOM_VERTICES = 8
N_RANDOM_INTERIOR = 3
SEED = 7_2024
EXACT_TOL0 = "exact_bounds(qdd_tol=0)"
# exact_bounds(qdd_tol=...) exists in the current engine; older versions are always exact
BOUND_KINDS = ["exact", "ianea"] + (
    [EXACT_TOL0] if "qdd_tol" in inspect.signature(exact_bounds).parameters else [])

Vec = list[Any]  # list of 3 mpf
Mat = list[list[Any]]

# --------------------------------------------------------------------------- mpmath RNEA


def _m(x: Any) -> Any:
    return x if isinstance(x, mpmath.mpf) else mpf(float(x))


def mvec(a: Any) -> Vec:
    return [_m(v) for v in a]


def mmat(a: Any) -> Mat:
    return [[_m(a[i][j]) for j in range(3)] for i in range(3)]


def mv(r: Mat, x: Vec) -> Vec:
    return [r[i][0] * x[0] + r[i][1] * x[1] + r[i][2] * x[2] for i in range(3)]


def mtv(r: Mat, x: Vec) -> Vec:
    return [r[0][i] * x[0] + r[1][i] * x[1] + r[2][i] * x[2] for i in range(3)]


def mm(a: Mat, b: Mat) -> Mat:
    return [[sum((a[i][k] * b[k][j] for k in range(3)), mpf(0)) for j in range(3)]
            for i in range(3)]


def cr(a: Vec, b: Vec) -> Vec:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def add(*xs: Vec) -> Vec:
    return [sum((x[i] for x in xs), mpf(0)) for i in range(3)]


def scl(s: Any, x: Vec) -> Vec:
    return [s * v for v in x]


def dot(a: Vec, b: Vec) -> Any:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def sym(i6: list[Any]) -> Mat:
    xx, xy, yy, xz, yz, zz = i6
    return [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]


@dataclass(frozen=True)
class MpChain:
    """The chain with every number as an mpf (exact copies of the doubles)."""

    parent: list[int]
    rot0: list[Mat]
    pos0: list[Vec]
    axis: list[Vec]
    prismatic: list[bool]
    gravity: Vec

    @staticmethod
    def of(c: Chain) -> MpChain:
        n = c.n
        return MpChain([int(c.parent[i]) for i in range(n)], [mmat(c.rot0[i]) for i in range(n)],
                       [mvec(c.pos0[i]) for i in range(n)], [mvec(c.axis[i]) for i in range(n)],
                       [bool(c.prismatic[i]) for i in range(n)], mvec(c.gravity))


def joint_pose(ch: MpChain, i: int, q: Any) -> tuple[Mat, Vec]:
    """Joint frame ``i`` in its parent frame: R = R0 Rot(u, q) (Rodrigues), p."""
    u, r0 = ch.axis[i], ch.rot0[i]
    if ch.prismatic[i]:
        return r0, add(ch.pos0[i], scl(q, mv(r0, u)))
    k = [[mpf(0), -u[2], u[1]], [u[2], mpf(0), -u[0]], [-u[1], u[0], mpf(0)]]
    k2 = mm(k, k)
    s, c1 = mpmath.sin(q), 1 - mpmath.cos(q)
    rot = [[(1 if a == b else 0) + s * k[a][b] + c1 * k2[a][b] for b in range(3)]
           for a in range(3)]
    return mm(r0, rot), ch.pos0[i]


def mp_rnea(ch: MpChain, pis: list[list[Any]], q: list[Any], qd: list[Any],
            qdd: list[Any]) -> list[Any]:
    """Joint torques (n,) for standard parameters ``pis[i]`` (10,) per joint body, in the
    joint frame, order [m, mcx, mcy, mcz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz] (about the joint
    frame origin). Spatial vectors at the frame origin, in joint-frame coordinates."""
    n = len(ch.parent)
    poses = [joint_pose(ch, i, q[i]) for i in range(n)]
    w: list[Vec] = []
    v: list[Vec] = []
    a_w: list[Vec] = []
    a_v: list[Vec] = []
    zero = [mpf(0)] * 3
    for i in range(n):
        r, p = poses[i]
        u = ch.axis[i]
        par = ch.parent[i]
        if par < 0:  # fixed base accelerating upwards with -g (gravity)
            wp, vp, awp = zero, zero, zero
            avp = scl(-1, ch.gravity)
        else:
            wp, vp, awp, avp = w[par], v[par], a_w[par], a_v[par]
        # velocity transform to frame i: w_i = R^T w_p, v_i = R^T (v_p + w_p x p)
        wi = mtv(r, wp)
        vi = mtv(r, add(vp, cr(wp, p)))
        awi = mtv(r, awp)
        avi = mtv(r, add(avp, cr(awp, p)))
        s_qd, s_qdd = scl(qd[i], u), scl(qdd[i], u)
        if ch.prismatic[i]:
            vi = add(vi, s_qd)
            # a_i = X a_p + S qdd + v_i x (S qd), motion cross product (w, v) x (0, s)
            avi = add(avi, s_qdd, cr(wi, s_qd))
        else:
            wi = add(wi, s_qd)
            awi = add(awi, s_qdd, cr(wi, s_qd))
            avi = add(avi, cr(vi, s_qd))
        w.append(wi)
        v.append(vi)
        a_w.append(awi)
        a_v.append(avi)
    # body forces: f = m (a_v + w x v) + a_w x h + w x (w x h);
    # n = I a_w + w x (I w) + h x (a_v + w x v)
    fn: list[Vec] = []
    ff: list[Vec] = []
    for i in range(n):
        m, h, io = pis[i][0], pis[i][1:4], sym(pis[i][4:10])
        acc = add(a_v[i], cr(w[i], v[i]))
        ff.append(add(scl(m, acc), cr(a_w[i], h), cr(w[i], cr(w[i], h))))
        fn.append(add(mv(io, a_w[i]), cr(w[i], mv(io, w[i])), cr(h, acc)))
    tau = [mpf(0)] * n
    for i in range(n - 1, -1, -1):
        u = ch.axis[i]
        tau[i] = dot(u, ff[i] if ch.prismatic[i] else fn[i])
        par = ch.parent[i]
        if par >= 0:
            r, p = poses[i]
            rf = mv(r, ff[i])
            ff[par] = add(ff[par], rf)
            fn[par] = add(fn[par], mv(r, fn[i]), cr(p, rf))
    return tau


# --------------------------------------------------------------------------- parameters


def mp_bary_to_pi(mass: Any, com: Vec, ic6: list[Any]) -> list[Any]:
    """Standard parameters in the body frame L from mass, COM, inertia about the COM."""
    c = [_m(x) for x in com]
    m = _m(mass)
    cc = dot(c, c)
    st = [[m * ((cc if a == b else 0) - c[a] * c[b]) for b in range(3)] for a in range(3)]
    i6 = [_m(x) for x in ic6]
    return [m, m * c[0], m * c[1], m * c[2], i6[0] + st[0][0], i6[1] + st[0][1],
            i6[2] + st[1][1], i6[3] + st[0][2], i6[4] + st[1][2], i6[5] + st[2][2]]


def mp_transform_pi(rot: Mat, pos: Vec, pi: list[Any]) -> list[Any]:
    """Parameters re-expressed in the joint frame J (L has orientation rot, origin pos)."""
    m, h = pi[0], pi[1:4]
    rh = mv(rot, h)
    io = mm(mm(rot, sym(pi[4:10])), [[rot[b][a] for b in range(3)] for a in range(3)])
    pp, ph = dot(pos, pos), dot(pos, rh)
    ij = [[io[a][b] + (2 * ph if a == b else 0) - rh[a] * pos[b] - pos[a] * rh[b]
           + m * ((pp if a == b else 0) - pos[a] * pos[b]) for b in range(3)]
          for a in range(3)]
    hj = add(rh, scl(m, pos))
    return [m, hj[0], hj[1], hj[2], ij[0][0], ij[0][1], ij[1][1], ij[0][2], ij[1][2], ij[2][2]]


def body_pi_joint(b: BodyBox, mass: Any, com: Vec, ic6: list[Any]) -> list[Any]:
    return mp_transform_pi(mmat(b.rot), mvec(b.pos), mp_bary_to_pi(mass, com, ic6))


@dataclass
class BodyPoint:
    """A point of the uncertain body's box (mpf) and the qdd it is evaluated at."""

    label: str
    mass: Any
    com: Vec
    ic6: list[Any]
    qdd: list[Any]


@dataclass
class Setup:
    model: RobotModel
    ch: MpChain
    rest: list[list[Any]]      # (n, 10) certain bodies, joint frames, mpf
    body: BodyBox
    mass_box: tuple[Any, Any]
    com_box: list[tuple[Any, Any]]
    scale_box: tuple[Any, Any]
    ic_ref: list[Any]
    acc_err: list[tuple[Any, Any]]


def make_setup() -> Setup:
    cfg = load_config(CONFIG)
    model = build_model(cfg)
    n = model.n
    rest = [[mpf(0)] * 10 for _ in range(n)]
    for b in model.bodies:
        if b.uncertain:
            continue
        pij = body_pi_joint(b, b.mass_nom, mvec(b.com_nom), mvec(b.ic_nom))
        rest[b.joint] = [x + y for x, y in zip(rest[b.joint], pij, strict=True)]
    (body,) = [b for b in model.bodies if b.uncertain]
    assert body.name == UNCERTAIN
    lu = next(lk for lk in cfg.links if lk.link == UNCERTAIN)
    urdf = cfg.urdf_info.links[UNCERTAIN]
    assert urdf is not None and lu.inertia_scale is not None
    # the declared box, in exact arithmetic: COM = URDF COM + offset (summed exactly)
    com_box = [(_m(urdf.com[k]) + _m(lu.com_offset[k].lo),
                _m(urdf.com[k]) + _m(lu.com_offset[k].hi)) for k in range(3)]
    ic_ref = mvec(six_from_sym(urdf.inertia))
    err = model.joint_box.accel_error
    return Setup(model, MpChain.of(model.chain), rest, body,
                 (_m(lu.mass.lo), _m(lu.mass.hi)), com_box,
                 (_m(lu.inertia_scale.lo), _m(lu.inertia_scale.hi)), ic_ref,
                 [(_m(err[i, 0]), _m(err[i, 1])) for i in range(n)])


def true_body_torque(s: Setup, q: np.ndarray, qd: np.ndarray, bp: BodyPoint) -> list[Any]:
    pis = [list(r) for r in s.rest]
    pij = body_pi_joint(s.body, bp.mass, bp.com, bp.ic6)
    j = s.body.joint
    pis[j] = [x + y for x, y in zip(pis[j], pij, strict=True)]
    return mp_rnea(s.ch, pis, mvec(q), mvec(qd), bp.qdd)


def joint_term_extremes(s: Setup, qd: np.ndarray, qdd: list[Any]) -> list[tuple[Any, Any]]:
    """Exact (min, max) per joint of rotor*qdd + viscous*qd + F_c1 sgn(qd - F_c3) + F_c2
    + d over the declared joint-term box (eq. 21; sgn(0) may be any value in [-1, 1])."""
    jb = s.model.joint_box
    out = []
    for i in range(s.model.n):
        def lh(a: np.ndarray) -> tuple[Any, Any]:
            return _m(a[i, 0]), _m(a[i, 1])  # noqa: B023

        qdi = _m(qd[i])
        rot = [r * qdd[i] for r in lh(jb.rotor)]
        vis = [f * qdi for f in lh(jb.viscous)]
        blo, bhi = lh(jb.band)
        signs = {int(mpmath.sign(qdi - blo)), int(mpmath.sign(qdi - bhi))}
        if blo <= qdi <= bhi:  # F_c3 = qd is in the band: static friction, any sign
            signs |= {-1, 0, 1}
        cou = [f * sg for f in lh(jb.coulomb) for sg in signs]
        ex, di = lh(jb.coulomb_extra), lh(jb.disturbance)
        out.append((min(rot) + min(vis) + min(cou) + ex[0] + di[0],
                    max(rot) + max(vis) + max(cou) + ex[1] + di[1]))
    return out


# --------------------------------------------------------------------------- samples


def make_samples(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(SEED)
    q = rng.uniform(-np.pi, np.pi, (T_SAMPLES, n))
    qd = rng.uniform(-2.0, 2.0, (T_SAMPLES, n))
    qdd = rng.uniform(-6.0, 6.0, (T_SAMPLES, n))
    qd[0] = 0.0                                  # at rest: static friction any sign
    qd[1] = [0.01, -0.01, 0.01, -0.01, 0.01, -0.01]   # exactly on the band edges
    qd[2] = rng.uniform(-0.009, 0.009, n)        # inside the zero-velocity band
    qdd[3] = 0.0
    q[4] = 0.0
    qd[5] *= 3.0                                 # fast
    qdd[5] *= 4.0
    qd[6, ::2] = 0.0
    return q, qd, qdd


def vertex_qdd(s: Setup, qdd: np.ndarray, signs: list[int]) -> list[Any]:
    return [_m(qdd[i]) + (s.acc_err[i][1] if sg > 0 else s.acc_err[i][0])
            for i, sg in enumerate(signs)]


# --------------------------------------------------------------------------- the check


@dataclass
class Results:
    setup: Setup
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    bounds: dict[str, tuple[np.ndarray, np.ndarray]]      # model order (T, n)
    checked: dict[str, int]
    failures: list[str]
    min_slack: dict[str, float]                          # (bound - true) / margin, min
    witness_err_over_margin: list[float]
    witness_err_rel: list[float]
    witness_scale_rel: list[float]
    unwidened_misses: int
    unwidened_checked: int
    witness_gap_over_margin: float
    nominal_err_rel: dict[str, float]
    pin_err_rel: float
    seconds: float


_CACHE: dict[str, Results] = {}


def compute() -> Results:
    if "r" in _CACHE:
        return _CACHE["r"]
    t0 = time.perf_counter()
    s = make_setup()
    model = s.model
    n = model.n
    jb = model.joint_box
    q, qd, qdd = make_samples(n)  # model order
    perm = model.perm
    inv = np.argsort(perm)
    bounds = {}
    for meth in ("exact", "ianea"):
        env = torque_envelope(model, q[:, perm], qd[:, perm], qdd[:, perm], method=meth)
        bounds[meth] = (env.lower[:, inv], env.upper[:, inv])
    # the engine's (outward) qdd interval, as torque_envelope builds it
    err = jb.accel_error
    qlo = np.where(err[:, 0] == 0.0, qdd, down(qdd + err[:, 0]))
    qhi = np.where(err[:, 1] == 0.0, qdd, up(qdd + err[:, 1]))
    # the tightest bounds the exact engine can give: no qdd relaxation (qdd_tol = 0, the
    # setting exact_witnesses uses); their witnesses attain them up to the margin
    if EXACT_TOL0 in BOUND_KINDS:
        ex0 = exact_bounds(model, q.T, qd.T, qlo.T, qhi.T, qdd_tol=0.0)
        bounds[EXACT_TOL0] = (ex0.lower.T, ex0.upper.T)
    tight = EXACT_TOL0 if EXACT_TOL0 in bounds else "exact"
    rng = np.random.default_rng(SEED + 1)
    g = gamma(error_budget_k(n))
    checked = {k: 0 for k in bounds}
    failures: list[str] = []
    min_slack = {k: np.inf for k in bounds}
    w_ratios: list[float] = []
    w_rels: list[float] = []
    w_scales: list[float] = []
    gap_ratio = 0.0
    unwidened_misses = unwidened_checked = 0
    nom_err = {"exact": 0.0, "ianea": 0.0}
    pin_err = 0.0
    pdata = model.pin_model.createData()

    def check_point(t: int, bp: BodyPoint) -> list[Any]:
        tb = true_body_torque(s, q[t], qd[t], bp)
        jt = joint_term_extremes(s, qd[t], bp.qdd)
        for meth, (lo_b, hi_b) in bounds.items():
            for i in range(n):
                t_lo, t_hi = tb[i] + jt[i][0], tb[i] + jt[i][1]
                lo_f, hi_f = mpf(float(lo_b[t, i])), mpf(float(hi_b[t, i]))
                checked[meth] += 2
                margin = g * max(abs(float(hi_b[t, i])), abs(float(lo_b[t, i])), 1e-300)
                min_slack[meth] = min(min_slack[meth], float((hi_f - t_hi) / margin),
                                      float((t_lo - lo_f) / margin))
                if not (lo_f <= t_lo and t_hi <= hi_f):
                    failures.append(
                        f"{meth}: config {CONFIG.name}, sample {t}, joint {i} "
                        f"({model.chain.names[i]}), point {bp.label}: q={q[t].tolist()!r} "
                        f"qd={qd[t].tolist()!r} qdd(declared)={qdd[t].tolist()!r} "
                        f"qdd(point)={[mpmath.nstr(x, 20) for x in bp.qdd]} "
                        f"mass={mpmath.nstr(bp.mass, 20)} "
                        f"com={[mpmath.nstr(x, 20) for x in bp.com]} "
                        f"ic={[mpmath.nstr(x, 20) for x in bp.ic6]}: bound "
                        f"[{lo_b[t, i]!r}, {hi_b[t, i]!r}] vs true "
                        f"[{mpmath.nstr(t_lo, 25)}, {mpmath.nstr(t_hi, 25)}]")
        return tb

    for t in range(T_SAMPLES):
        points: list[BodyPoint] = []
        # (a) the exact engine's witnesses, at the true qdd vertex they select
        wits = exact_witnesses(model, q[t], qd[t], qlo[t], qhi[t])
        qc = 0.5 * (qlo[t] + qhi[t])
        for wt in wits:
            signs = [1 if wt.qdd[i] > qc[i] else -1 for i in range(n)]
            mass, com, ic = wt.bodies[UNCERTAIN]
            com_c = [min(max(_m(com[k]), s.com_box[k][0]), s.com_box[k][1]) for k in range(3)]
            points.append(BodyPoint(f"witness({'upper' if wt.upper else 'lower'} of joint "
                                    f"{wt.joint})", _m(mass), com_c, mvec(ic),
                                    vertex_qdd(s, qdd[t], signs)))
        # (b) random vertices of the box, (c) random interior points
        for k in range(N_RANDOM_VERTICES + N_RANDOM_INTERIOR):
            vertex = k < N_RANDOM_VERTICES

            def pick(box: tuple[Any, Any]) -> Any:
                if vertex:  # noqa: B023
                    return box[int(rng.integers(0, 2))]
                return box[0] + (box[1] - box[0]) * mpf(float(rng.random()))

            mass = pick(s.mass_box)
            com = [pick(s.com_box[c]) for c in range(3)]
            sc = pick(s.scale_box)
            qv = [pick((_m(qdd[t, i]) + s.acc_err[i][0], _m(qdd[t, i]) + s.acc_err[i][1]))
                  for i in range(n)]
            label = f"random vertex {k}" if vertex else f"random interior point {k}"
            points.append(BodyPoint(label, mass, com, [sc * x for x in s.ic_ref], qv))
        for bp in points:
            check_point(t, bp)

        # rounding error vs margin, at the witnesses of the exact engine (their own qdd)
        lo_b, up_b = bounds[tight]
        for wt in wits:
            mass, com, ic = wt.bodies[UNCERTAIN]
            bp = BodyPoint("witness at its own qdd", _m(mass), mvec(com), mvec(ic), mvec(wt.qdd))
            tb = true_body_torque(s, q[t], qd[t], bp)
            jt = joint_term_extremes(s, qd[t], bp.qdd)
            i = wt.joint
            true_v = tb[i] + (jt[i][1] if wt.upper else jt[i][0])
            bound = float(up_b[t, i] if wt.upper else lo_b[t, i])
            margin = abs(bound - wt.value)               # gamma_K * S (+ 1 ulp)
            e = abs(float(true_v - _m(wt.value)))        # float error of the bound
            tau_ref = max(abs(float(true_v)), 1.0)  # N·m; avoids dividing by tau ~ 0
            w_ratios.append(e / margin)
            w_rels.append(e / tau_ref)
            w_scales.append((margin / g) / tau_ref)
            gap_ratio = max(gap_ratio, abs(float(_m(bound) - true_v)) / margin)
            # negative control: the bound before the outward widening misses the true
            # value at its own witness in many cases (so the margin is needed)
            unwidened_checked += 1
            if (wt.upper and true_v > _m(wt.value)) or (not wt.upper and true_v < _m(wt.value)):
                unwidened_misses += 1

    # nominal values: numpy (exact engine's and IANEA's nominal) and pinocchio vs mpmath
    ex = exact_bounds(model, q.T, qd.T, qlo.T, qhi.T)
    nominal_ianea = torque_envelope(model, q[:, perm], qd[:, perm], qdd[:, perm],
                                    method="ianea").nominal[:, inv]
    nominal_exact = ex.nominal.T
    b = s.body
    nom_pi = [list(r) for r in s.rest]
    pij = body_pi_joint(b, b.mass_nom, mvec(b.com_nom), mvec(b.ic_nom))
    nom_pi[b.joint] = [x + y for x, y in zip(nom_pi[b.joint], pij, strict=True)]
    pin_pi = [mvec(model.pin_model.inertias[i + 1].toDynamicParameters()) for i in range(n)]

    def nom(a: np.ndarray, i: int) -> Any:
        return (_m(a[i, 0]) + _m(a[i, 1])) / 2

    for t in range(T_SAMPLES):
        qc = [(_m(qlo[t, i]) + _m(qhi[t, i])) / 2 for i in range(n)]
        tb = mp_rnea(s.ch, nom_pi, mvec(q[t]), mvec(qd[t]), qc)
        for i in range(n):
            qdi = _m(qd[t, i])
            vt = (nom(jb.rotor, i) * qc[i] + nom(jb.viscous, i) * qdi
                  + nom(jb.coulomb, i) * int(mpmath.sign(qdi - nom(jb.band, i)))
                  + nom(jb.coulomb_extra, i) + nom(jb.disturbance, i))
            true_nom = tb[i] + vt
            den = max(abs(float(true_nom)), 1e-300)
            nom_err["exact"] = max(nom_err["exact"],
                                   abs(float(_m(nominal_exact[t, i]) - true_nom)) / den)
            nom_err["ianea"] = max(nom_err["ianea"],
                                   abs(float(_m(nominal_ianea[t, i]) - true_nom)) / den)
        # pinocchio (float) against mpmath with pinocchio's own parameters
        qcf = 0.5 * (qlo[t] + qhi[t])
        tp = pin.rnea(model.pin_model, pdata, model.to_pin_q(q[t]), qd[t], qcf)
        tm = mp_rnea(s.ch, pin_pi, mvec(q[t]), mvec(qd[t]), mvec(qcf))
        for i in range(n):
            pin_err = max(pin_err, abs(float(_m(tp[i]) - tm[i])) / max(abs(float(tm[i])), 1.0))

    res = Results(s, q, qd, qdd, bounds, checked, failures, min_slack, w_ratios, w_rels,
                  w_scales, unwidened_misses, unwidened_checked, gap_ratio, nom_err, pin_err,
                  time.perf_counter() - t0)
    _CACHE["r"] = res
    return res


# --------------------------------------------------------------------------- tests


def test_mp_rnea_matches_pinocchio() -> None:
    """The mpmath RNEA agrees with pinocchio.rnea (its own parameters) to 1e-12."""
    model = build_model(load_config(CONFIG))
    ch = MpChain.of(model.chain)
    n = model.n
    pis = [mvec(model.pin_model.inertias[i + 1].toDynamicParameters()) for i in range(n)]
    data = model.pin_model.createData()
    assert not np.any(model.pin_model.armature)  # pinocchio adds no rotor terms
    rng = np.random.default_rng(SEED + 2)
    worst = 0.0
    for k in range(6):
        q = rng.uniform(-np.pi, np.pi, n)
        qd = rng.uniform(-2, 2, n) * (k > 0)
        qdd = rng.uniform(-6, 6, n) * (k != 1)
        tp = pin.rnea(model.pin_model, data, model.to_pin_q(q), qd, qdd)
        tm = mp_rnea(ch, pis, mvec(q), mvec(qd), mvec(qdd))
        for i in range(n):
            d = abs(float(_m(tp[i]) - tm[i]))
            worst = max(worst, d / max(1.0, abs(float(tm[i]))))
            assert d <= 1e-12 * max(1.0, abs(float(tm[i]))), (k, i, tp[i], float(tm[i]))
    print(f"mpmath RNEA vs pinocchio.rnea: 6 samples x {n} joints, max rel diff {worst:.3g}")


def test_model_parameters_match() -> None:
    """Our mpmath per-joint parameters (certain bodies + nominal arm_6) match pinocchio's."""
    s = make_setup()
    b = s.body
    pij = body_pi_joint(b, b.mass_nom, mvec(b.com_nom), mvec(b.ic_nom))
    for i in range(s.model.n):
        ours = list(s.rest[i])
        if i == b.joint:
            ours = [x + y for x, y in zip(ours, pij, strict=True)]
        theirs = s.model.pin_model.inertias[i + 1].toDynamicParameters()
        np.testing.assert_allclose([float(x) for x in ours], theirs, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("method", BOUND_KINDS)
def test_envelope_contains_true_torque(method: str) -> None:
    r = compute()
    print(f"\n[{method}] {r.checked[method]} bounds checked "
          f"({T_SAMPLES} samples x {r.checked[method] // (2 * T_SAMPLES * r.setup.model.n)} "
          f"parameter points x {r.setup.model.n} joints x 2), "
          f"{sum(f.startswith(method + ':') for f in r.failures)} misses; "
          f"min over checks of (bound - true) / (gamma_K |bound|) = {r.min_slack[method]:.3g}; "
          f"compute {r.seconds:.1f} s")
    fails = [f for f in r.failures if f.startswith(method + ":")]
    assert r.checked[method] > 0
    assert not fails, "\n".join(fails[:10])


def test_rounding_error_vs_margin() -> None:
    """Report (and sanity-check) the observed float error against the a-priori margin."""
    r = compute()
    g = gamma(error_budget_k(r.setup.model.n))
    print(f"\ngamma(error_budget_k({r.setup.model.n})) = {g:.4g} "
          f"(K = {error_budget_k(r.setup.model.n)})")
    def mx_md(a: list[float]) -> str:
        return f"max {max(a):.3g}, median {float(np.median(a)):.3g}"

    print(f"exact engine (qdd_tol = 0) at its {r.unwidened_checked} witnesses (margin = "
          f"bound - float value before widening = gamma_K S + 1 ulp):")
    print(f"  |float value before widening - true value at the witness| / margin: "
          f"{mx_md(r.witness_err_over_margin)}")
    print(f"  that error / max(|tau|, 1 N·m): {mx_md(r.witness_err_rel)}")
    print(f"  S / max(|tau|, 1 N·m) with S = margin / gamma_K: {mx_md(r.witness_scale_rel)}")
    print(f"  |bound - true value at the witness| <= {r.witness_gap_over_margin:.3g} x margin")
    print(f"negative control: the unwidened bound misses the true value at its own witness "
          f"in {r.unwidened_misses} of {r.unwidened_checked} cases")
    print(f"nominal (numpy) vs mpmath, max rel error: exact engine "
          f"{r.nominal_err_rel['exact']:.3g}, ianea {r.nominal_err_rel['ianea']:.3g}; "
          f"pinocchio.rnea vs mpmath (same params) {r.pin_err_rel:.3g}")
    # the margin must dominate the observed error by a wide factor
    assert max(r.witness_err_over_margin) < 0.1
    # the exact bound is attained (up to the margin) at its witness: it is tight
    assert r.witness_gap_over_margin < 2.0
    # the margin is needed: without it the bound misses the true value
    assert r.unwidened_misses > 0
