"""Robust uniform time scaling: the largest c with q_new(t) = q(c t) inside the limits.

Scaling by ``c`` maps a sample ``(q, qd, qdd)`` to ``(q, c qd, c^2 qdd)`` (eq. 3), so
every torque is ``c^2 tau_alpha + c tau_beta + tau_p`` (eq. 8-12): ``tau_alpha`` the
inertial, Coriolis and rotor part, ``tau_beta = F_v qd`` and ``tau_p`` gravity, Coulomb
friction and disturbance. Two methods:

* ``split`` (the paper): interval enclosures of the three parts, each computed exactly by
  the envelope engine, combined as if independent; the per-(joint, sample) quadratics are
  solved with the correct root rule (:mod:`iacli.scaling.roots`), not eq. (16)/(18).
* ``exact`` (default): the largest c for which the *exact* envelope of the scaled motion
  stays within the limits for every factor in ``(0, c]``. Starting from the split factor
  (safe on its whole prefix), the prefix is extended interval by interval: for
  ``c in [c_a, c_b]`` and any parameter vector,
  ``tau(c) <= U(c_a) + (c_b^2 - c_a^2) max(0, max tau_alpha) + (c_b - c_a) max(0, max tau_beta)``
  (Coulomb friction and disturbance bounded over the whole interval), so a step is
  accepted only when the whole interval is proven safe. ``exact >= split`` always.

Guarantee: for every parameter in the box and every factor in ``(0, c]``, at the
samples (``Rows.samples``) or, for polynomial trajectories, over the whole time interval
(``slab_rows``: each time slab's states are boxed and the change of the torque from the
slab's first sample is bounded by interval evaluation of the regressor, see
:mod:`iacli.dynamics.slab`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from iacli.dynamics.exact import exact_bounds, pi_absmax
from iacli.dynamics.interval import IArray, down, sign_interval, up
from iacli.dynamics.model import RobotModel
from iacli.errors import EXIT_FOUND, IacliError, TrajectoryError, UsageError
from iacli.scaling.roots import first_root
from iacli.trajectory import Trajectory

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
GUARANTEE_SAMPLES = "samples"
GUARANTEE_SLABS = "time-slabs"
C_MAX = 1e6
"""Factors above this mean that no limit binds (a motion that does not move)."""


class InfeasibleError(IacliError):
    """The motion violates a limit even infinitely slowly (gravity, static friction and
    disturbance alone). ``joint``, ``time`` (s), ``excess`` (limit units) say where.

    A finding rather than bad input: the command line exits 1 with it."""

    exit_code = EXIT_FOUND

    def __init__(self, message: str, joint: str, time: float, excess: float) -> None:
        super().__init__(message)
        self.joint = joint
        self.time = time
        self.excess = excess


@dataclass(frozen=True)
class JointLimits:
    """Torque-side limits (n, 2) lo/hi in model order (N·m), inward-rounded from the
    configured torque and/or current limits, and which kind binds each side."""

    torque: FloatArray
    source: tuple[str, ...]

    @staticmethod
    def from_model(model: RobotModel) -> JointLimits:
        cfg = model.config
        cfg.require_limits("scale")
        n = model.n
        lim = np.tile([-np.inf, np.inf], (n, 1))
        src = ["torque"] * n
        if cfg.limits.torque is not None:
            for k, iv in enumerate(cfg.limits.torque):
                lim[model.perm[k]] = (iv.lo, iv.hi)
        if cfg.limits.current is not None:
            kt = model.joint_box.torque_per_amp
            assert kt is not None
            for k, iv in enumerate(cfg.limits.current):
                i = model.perm[k]
                # tau / k <= I_hi for every k in [k_lo, k_hi]  <=>  tau <= I_hi k_lo (I_hi >= 0)
                hi = iv.hi * (kt[i, 0] if iv.hi >= 0 else kt[i, 1])
                lo = iv.lo * (kt[i, 0] if iv.lo <= 0 else kt[i, 1])
                hi, lo = float(down(np.array(hi))), float(up(np.array(lo)))
                if hi < lim[i, 1]:
                    lim[i, 1] = hi
                    src[i] = "current"
                if lo > lim[i, 0]:
                    lim[i, 0] = lo
                    src[i] = "current"
        return JointLimits(lim, tuple(src))


@dataclass(frozen=True)
class Split:
    """Interval parts of eq. (11), each (n, T) lo/hi in model order (N·m)."""

    alpha_lo: FloatArray
    alpha_hi: FloatArray
    beta_lo: FloatArray
    beta_hi: FloatArray
    p_lo: FloatArray
    p_hi: FloatArray
    deltas: tuple[FloatArray, FloatArray, FloatArray]
    """The rows' variation bounds used for the widening (see :meth:`Rows.deltas`)."""


@dataclass(frozen=True)
class Rows:
    """What must hold for the guarantee: one row per sample (samples-only guarantee) or
    per time slab (whole-interval guarantee), each tied to a reference sample ``ref``.

    ``qd_lo``/``qd_hi`` (n, R) bound the velocity over the row; ``dy_ng``/``dy_g``
    (n, 10 n, R) enclose ``Y(x) - Y(x_ref)`` over the row for the inertial (gravity off)
    and gravity regressors; ``dqd``/``dqdd`` (n, R) bound ``|qd - qd_ref|``,
    ``|qdd - qdd_ref|``. All zero for sample rows.
    """

    kind: str
    ref: NDArray[np.int64]
    qd_lo: FloatArray
    qd_hi: FloatArray
    dy_ng: IArray | None = None
    dy_g: IArray | None = None
    dqd: FloatArray | None = None
    dqdd: FloatArray | None = None

    @staticmethod
    def samples(qd: FloatArray) -> Rows:
        return Rows(GUARANTEE_SAMPLES, np.arange(qd.shape[1]), qd, qd)

    def deltas(self, model: RobotModel) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Bounds (n, R) of the change of the c^2-part, the c-part and the c-free part of
        the torque between the reference sample and any state of the row, for every
        parameter vector of ``model``'s box: ``|sum_col [dY_col] pi_col|`` in interval
        arithmetic for the certain bodies (their signs kept: gravity terms cancel) plus
        ``|dY| |pi|_max`` for the uncertain ones."""
        n = model.n
        r = len(self.ref)
        if self.dy_ng is None or self.dy_g is None or self.dqd is None or self.dqdd is None:
            z = np.zeros((n, r))
            return z, z, z
        # certain bodies: a point pi, signs kept; uncertain bodies: |dY| |pi|_max
        rest = IArray.point(model.rest_pi().ravel()[:, None])
        unc_abs = np.zeros((n, 10))
        for b in model.bodies:
            if b.uncertain:
                unc_abs[b.joint] += np.abs(b.tmat) @ pi_absmax(b)
        unc_flat = unc_abs.ravel()
        jb = model.joint_box
        rotor = np.max(np.abs(jb.rotor), axis=1)[:, None]
        visc = np.max(np.abs(jb.viscous), axis=1)[:, None]

        def mag(dy: IArray) -> FloatArray:
            prod = dy * rest[None]
            tot = prod[:, 0]
            for c in range(1, prod.shape[1]):
                tot = tot + prod[:, c]
            dist = np.maximum(np.abs(dy.lo), np.abs(dy.hi))
            unc = np.einsum("icr,c->ir", dist, unc_flat)
            return np.asarray(up(np.maximum(np.abs(tot.lo), np.abs(tot.hi)) + unc))

        d_a = up(mag(self.dy_ng) + rotor * self.dqdd)
        d_b = up(visc * self.dqd)
        d_g = up(mag(self.dy_g))
        return d_a, d_b, d_g


def slab_rows(model: RobotModel, traj: Trajectory, boxes: tuple[object, object, object]
              ) -> Rows:
    """Rows for the whole-interval guarantee from state boxes (n, T - 1) per time slab
    (see :func:`iacli.trajectory.waypoint_slabs`), configured joint order."""
    from iacli.dynamics import slab

    inv = np.argsort(model.perm)
    qb, qdb, qddb = (IArray(np.asarray(b.lo)[inv], np.asarray(b.hi)[inv])  # type: ignore[attr-defined]
                     for b in boxes)
    q, qd, qdd = _model_arrays(model, traj)
    ref = np.arange(q.shape[1] - 1)
    ch = model.chain
    y_ng = slab.regressor(ch, qb, qdb, qddb, gravity=False)
    y_ng0 = slab.regressor(ch, IArray.point(q[:, ref]), IArray.point(qd[:, ref]),
                           IArray.point(qdd[:, ref]), gravity=False)
    zero = IArray.point(np.zeros_like(qb.lo))
    y_g = slab.regressor(ch, qb, zero, zero, gravity=True)
    y_g0 = slab.regressor(ch, IArray.point(q[:, ref]), zero, zero, gravity=True)

    dqd = np.maximum(qdb.hi - qd[:, ref], qd[:, ref] - qdb.lo)
    dqdd = np.maximum(qddb.hi - qdd[:, ref], qdd[:, ref] - qddb.lo)
    return Rows(GUARANTEE_SLABS, ref, qdb.lo, qdb.hi, y_ng - y_ng0, y_g - y_g0,
                up(dqd), up(dqdd))


def _model_arrays(model: RobotModel, traj: Trajectory) -> tuple[FloatArray, ...]:
    inv = np.argsort(model.perm)
    return tuple(np.ascontiguousarray(a[:, inv].T) for a in (traj.q, traj.qd, traj.qdd))


def _friction_terms(model: RobotModel, s: IArray) -> IArray:
    jb = model.joint_box
    return (IArray(jb.coulomb[:, 0:1], jb.coulomb[:, 1:2]) * s
            + IArray(jb.coulomb_extra[:, 0:1], jb.coulomb_extra[:, 1:2])
            + IArray(jb.disturbance[:, 0:1], jb.disturbance[:, 1:2]))


def _coulomb_over(model: RobotModel, rows: Rows, c_lo: float, c_hi: float) -> IArray:
    """Coulomb term (eq. 21) + disturbance for every velocity ``c qd``, ``c`` in
    ``[c_lo, c_hi]`` and ``qd`` in each row's velocity box, (n, R)."""
    jb = model.joint_box
    v = IArray(rows.qd_lo, rows.qd_hi) * IArray(np.array(c_lo), np.array(c_hi))
    band = IArray(jb.band[:, 0:1], jb.band[:, 1:2])
    return _friction_terms(model, sign_interval(v - band))


def _coulomb_any_speed(model: RobotModel, rows: Rows) -> IArray:
    """Coulomb + disturbance for every factor c > 0 (velocity c qd, sign kept), (n, R)."""
    jb = model.joint_box
    b_lo, b_hi = jb.band[:, 0:1], jb.band[:, 1:2]
    # c qd - b over c > 0: above -b_hi when qd > 0, below -b_lo when qd < 0; a velocity box
    # that touches 0 can have either sign
    pos, neg = rows.qd_lo > 0, rows.qd_hi < 0
    s_lo = np.where(pos & (b_hi <= 0), 1.0, -1.0)
    s_hi = np.where(neg & (b_lo >= 0), -1.0, 1.0)
    # exactly at rest the velocity is 0 for every c: sgn(0 - [band]) is known
    rest = (rows.qd_lo == 0) & (rows.qd_hi == 0)
    at_rest = sign_interval(IArray(-b_hi + 0.0 * rows.qd_lo, -b_lo + 0.0 * rows.qd_lo))
    s_lo = np.where(rest, at_rest.lo, s_lo)
    s_hi = np.where(rest, at_rest.hi, s_hi)
    return _friction_terms(model, IArray(s_lo, s_hi))


def split_parts(model: RobotModel, q: FloatArray, qd: FloatArray, qdd: FloatArray,
                rows: Rows | None = None) -> Split:
    """Enclosures of ``tau_alpha``, ``tau_beta`` and ``tau_p`` per row (model order,
    (n, R)): exact at the samples, widened by the row's state variation."""
    rows = rows if rows is not None else Rows.samples(qd)
    m_alpha = model.with_terms(gravity=False, viscous=False, coulomb=False, disturbance=False)
    a = exact_bounds(m_alpha, q, qd, qdd, qdd)
    m_grav = model.with_terms(rotor=False, viscous=False, coulomb=False, disturbance=False)
    zero = np.zeros_like(q)
    g = exact_bounds(m_grav, q, zero, zero, zero)
    jb = model.joint_box
    beta = IArray(jb.viscous[:, 0:1], jb.viscous[:, 1:2]) * IArray(rows.qd_lo, rows.qd_hi)
    deltas = rows.deltas(model)
    d_a, _, d_g = deltas
    ref = rows.ref
    p = IArray(down(g.lower[:, ref] - d_g), up(g.upper[:, ref] + d_g)) \
        + _coulomb_any_speed(model, rows)
    return Split(down(a.lower[:, ref] - d_a), up(a.upper[:, ref] + d_a), beta.lo, beta.hi,
                 p.lo, p.hi, deltas)


def _check_feasible(model: RobotModel, traj: Trajectory, sp: Split, lim: JointLimits,
                    rows: Rows) -> None:
    over_hi = sp.p_hi - lim.torque[:, 1:2]
    over_lo = lim.torque[:, 0:1] - sp.p_lo
    worst = np.maximum(over_hi, over_lo)
    if np.all(worst <= 0):
        return
    i, r = np.unravel_index(int(np.argmax(worst)), worst.shape)
    name = model.chain.names[i]
    side = "upper" if over_hi[i, r] >= over_lo[i, r] else "lower"
    excess = float(worst[i, r])
    t = float(traj.time[rows.ref[r]])
    why = "gravity, static friction and disturbance alone"
    if rows.kind == GUARANTEE_SLABS:
        why += (f" over the time slab [{t:.4g}, {float(traj.time[rows.ref[r] + 1]):.4g}] s "
                "(its interval bound; finer sampling may make it feasible)")
    raise InfeasibleError(
        f"infeasible at any speed: joint {name} at t = {t:.4g} s needs "
        f"{excess:.4g} N·m beyond its {side} limit from {why}", name, t, excess)


def split_factor(sp: Split, lim: JointLimits) -> FloatArray:
    """Per (joint, row) largest safe factor from the split parts (n, R)."""
    hi = lim.torque[:, 1:2]
    lo = lim.torque[:, 0:1]
    r_up = first_root(-sp.alpha_hi, -sp.beta_hi, hi - sp.p_hi)
    r_lo = first_root(sp.alpha_lo, sp.beta_lo, sp.p_lo - lo)
    return np.asarray(np.minimum(r_up, r_lo))


def _split_ok(sp: Split, lim: JointLimits, c: float) -> bool:
    tau = (IArray(sp.alpha_lo, sp.alpha_hi) * (c * c) + IArray(sp.beta_lo, sp.beta_hi) * c
           + IArray(sp.p_lo, sp.p_hi))
    return bool(np.all(tau.hi <= lim.torque[:, 1:2]) and np.all(tau.lo >= lim.torque[:, 0:1]))


class _Bounds:
    """Bounds per row over a range of factors ``[c_a, c_b]`` (module docstring)."""

    def __init__(self, model: RobotModel, q: FloatArray, qd: FloatArray, qdd: FloatArray,
                 rows: Rows, sp: Split | None) -> None:
        self.model, self.q, self.qd, self.qdd, self.rows = model, q, qd, qdd, rows
        self.m_nc = model.with_terms(coulomb=False, disturbance=False)
        # rates of change with c: the split parts of each row (already include the row's
        # variation, so slightly conservative)
        # (without them, only single factors c_a == c_b may be asked)
        z = np.zeros((model.n, len(rows.ref)))
        self.a_pos = np.maximum(sp.alpha_hi, 0.0) if sp is not None else z
        self.a_neg = np.minimum(sp.alpha_lo, 0.0) if sp is not None else z
        self.b_pos = np.maximum(sp.beta_hi, 0.0) if sp is not None else z
        self.b_neg = np.minimum(sp.beta_lo, 0.0) if sp is not None else z
        self.has_rates = sp is not None
        self.d_a, self.d_b, self.d_g = sp.deltas if sp is not None else rows.deltas(model)
        self.evaluations = 0
        self._c: float | None = None
        self._rb: tuple[FloatArray, FloatArray] | None = None

    def rigid(self, c: float) -> tuple[FloatArray, FloatArray]:
        """Exact rigid-body + rotor + viscous envelope at the reference samples, factor c."""
        if self._c != c or self._rb is None:
            r = exact_bounds(self.m_nc, self.q, c * self.qd, c * c * self.qdd,
                             c * c * self.qdd)
            ref = self.rows.ref
            self._c, self._rb = c, (r.lower[:, ref], r.upper[:, ref])
            self.evaluations += 1
        return self._rb

    def over(self, c_a: float, c_b: float) -> tuple[FloatArray, FloatArray]:
        """(lower, upper) (n, R) valid for every factor in ``[c_a, c_b]`` and every state
        of each row."""
        if c_b != c_a and not self.has_rates:
            raise ValueError("_Bounds without split parts: single factors only")
        lo, hi = self.rigid(c_a)
        d2 = c_b * c_b - c_a * c_a
        d1 = c_b - c_a
        fr = _coulomb_over(self.model, self.rows, c_a, c_b)
        grow = c_b * c_b * self.d_a + c_b * self.d_b + self.d_g
        upper = up(hi + d2 * self.a_pos + d1 * self.b_pos + grow) + fr.hi
        lower = down(lo + d2 * self.a_neg + d1 * self.b_neg - grow) + fr.lo
        return down(lower), up(upper)


@dataclass(frozen=True)
class Margins:
    """Worst margin per joint (configured order) over the rows, N·m: ``min(limit_hi -
    upper, lower - limit_lo)``; negative means a violation. ``time`` is the reference
    sample of the worst row (original time, s)."""

    per_joint: tuple[float, ...]
    joint: str
    time: float
    side: str


def margins(model: RobotModel, traj: Trajectory, lim: JointLimits, lower: FloatArray,
            upper: FloatArray, rows: Rows) -> Margins:
    m_hi = lim.torque[:, 1:2] - upper
    m_lo = lower - lim.torque[:, 0:1]
    m = np.minimum(m_hi, m_lo)
    per = m.min(axis=1)
    i, r = np.unravel_index(int(np.argmin(m)), m.shape)
    side = "upper" if m_hi[i, r] <= m_lo[i, r] else "lower"
    return Margins(tuple(float(per[model.perm[k]]) for k in range(model.n)),
                   model.chain.names[i], float(traj.time[rows.ref[r]]), side)


@dataclass(frozen=True)
class UniformResult:
    """Result of :func:`uniform_scale` (factors dimensionless, durations s)."""

    method: str
    c: float
    c_split: float
    c_nominal: float
    duration: float
    margins: Margins
    """Under the box, at ``c``."""
    margins_at_nominal_c: Margins
    """Under the box, at ``c_nominal``: what the traditional factor risks."""
    guarantee: str = GUARANTEE_SAMPLES
    evaluations: int = 0
    limit_source: tuple[str, ...] = field(default=())
    kinematic: tuple[str, str, float] | None = None
    """(joint, "velocity" | "acceleration", time) when a kinematic limit binds instead."""
    c_kinematic: float = float("inf")
    """Largest factor allowed by the velocity and acceleration limits alone."""

    @property
    def scaled_duration(self) -> float:
        return self.duration / self.c


def _largest_factor(model: RobotModel, traj: Trajectory, lim: JointLimits, method: str,
                    rel_tol: float, rows: Rows) -> tuple[float, float, _Bounds]:
    q, qd, qdd = _model_arrays(model, traj)
    sp = split_parts(model, q, qd, qdd, rows)
    _check_feasible(model, traj, sp, lim, rows)
    c_split = float(np.min(split_factor(sp, lim)))
    if not c_split < C_MAX:
        # (outward rounding leaves ~1e-323 where a motion does not move: roots ~1e160)
        raise TrajectoryError("scale: no limit binds at any speed (is the trajectory moving?)")
    for _ in range(100):
        if _split_ok(sp, lim, c_split):
            break
        c_split *= 1.0 - 1e-9
    else:  # pragma: no cover - the root rule is within 1e-12 of the re-checked factor
        # TODO(issue 16): an invariant, so an InternalError (exit 3); kept an IacliError
        # (exit 2) here because these moves change no behaviour
        raise IacliError(f"scale: internal error: split factor {c_split:g} fails its check")
    bounds = _Bounds(model, q, qd, qdd, rows, sp)
    if method == "split":
        return c_split, c_split, bounds

    def safe(c_a: float, c_b: float) -> bool:
        lo, hi = bounds.over(c_a, c_b)
        return bool(np.all(hi <= lim.torque[:, 1:2]) and np.all(lo >= lim.torque[:, 0:1]))

    c_lo = c_split
    h = 0.05 * c_lo
    while h > rel_tol * c_lo:
        # every factor in [c_lo, c_lo + h] is proven safe before the prefix grows
        if safe(c_lo, c_lo + h):
            c_lo += h
            h *= 2.0
        else:
            h *= 0.5
    return c_lo, c_split, bounds


def uniform_scale(model: RobotModel, traj: Trajectory, method: str = "exact",
                  rel_tol: float = 1e-4, rows: Rows | None = None) -> UniformResult:
    """Robust uniform scaling factor of ``traj`` for ``model``'s box and limits.

    ``method`` is ``"exact"`` or ``"split"``; ``rel_tol`` the relative resolution of the
    exact search; ``rows`` what the guarantee covers (default: the samples; see
    :func:`slab_rows` for whole time slabs). Also computes the traditional factor for the
    nominal parameters and the worst margins under the box at both factors. Raises
    :class:`InfeasibleError` when the motion is infeasible at any speed.
    """
    if method not in ("exact", "split"):
        raise UsageError(f"scale: unknown method {method!r} (exact, split)")
    qd = _model_arrays(model, traj)[1]
    rows = rows if rows is not None else Rows.samples(qd)
    lim = JointLimits.from_model(model)
    c_kin, kin_what = kinematic_factor(model, traj, rows)
    c, c_split, bounds = _largest_factor(model, traj, lim, method, rel_tol, rows)
    kin_binds = c_kin < c
    c, c_split = min(c, c_kin), min(c_split, c_kin)
    try:
        c_nom, _, _ = _largest_factor(model.nominal_model(), traj, lim, "exact", rel_tol, rows)
        c_nom = min(c_nom, c_kin)
    except InfeasibleError:
        c_nom = float("nan")
    at_c = margins(model, traj, lim, *bounds.over(c, c), rows)
    at_nom = (margins(model, traj, lim, *bounds.over(c_nom, c_nom), rows)
              if np.isfinite(c_nom) else at_c)
    log.info("scale: c = %.6g (%s, split %.6g, nominal %.6g, %d envelope evaluations)", c,
             method, c_split, c_nom, bounds.evaluations)
    return UniformResult(method, c, c_split, c_nom, traj.duration, at_c, at_nom,
                         guarantee=rows.kind, evaluations=bounds.evaluations,
                         limit_source=lim.source, kinematic=kin_what if kin_binds else None,
                         c_kinematic=c_kin)


def kinematic_factor(model: RobotModel, traj: Trajectory, rows: Rows
                     ) -> tuple[float, tuple[str, str, float]]:
    """Largest c with ``c qd`` within ``limits.velocity`` and ``c^2 qdd`` within
    ``limits.acceleration`` over every row (inf without such limits), and where it binds."""
    cfg = model.config
    best = (float("inf"), ("", "", 0.0))
    qdd = _model_arrays(model, traj)[2]
    ref = rows.ref
    dqdd = rows.dqdd if rows.dqdd is not None else np.zeros((model.n, len(ref)))
    boxes = {
        "velocity": (rows.qd_lo, rows.qd_hi, 1),
        "acceleration": (qdd[:, ref] - dqdd, qdd[:, ref] + dqdd, 2),
    }
    for kind, (lo_b, hi_b, power) in boxes.items():
        lims = getattr(cfg.limits, kind)
        if lims is None:
            continue
        for k, iv in enumerate(lims):
            i = model.perm[k]
            with np.errstate(divide="ignore", over="ignore"):
                # c^power * x <= hi for x > 0 and >= lo for x < 0
                r_hi = np.where(hi_b[i] > 0, iv.hi / hi_b[i], np.inf) if iv.hi > 0 else \
                    np.where(hi_b[i] > 0, 0.0, np.inf)
                r_lo = np.where(lo_b[i] < 0, iv.lo / lo_b[i], np.inf) if iv.lo < 0 else \
                    np.where(lo_b[i] < 0, 0.0, np.inf)
            r = np.minimum(r_hi, r_lo) ** (1.0 / power)
            j = int(np.argmin(r))
            c = float(r[j]) * (1.0 - 1e-12)
            if c < best[0]:
                best = (c, (cfg.joints[k], kind, float(traj.time[ref[j]])))
    return best


def envelope_at(model: RobotModel, q: FloatArray, qd: FloatArray, qdd: FloatArray,
                c: float) -> tuple[FloatArray, FloatArray]:
    """Exact envelope (lower, upper) (n, T) of the scaled motion at its samples, factor c."""
    return _Bounds(model, q, qd, qdd, Rows.samples(qd), None).over(c, c)


def scaled_trajectory(traj: Trajectory, c: float) -> Trajectory:
    """``q_new(t) = q(c t)``: times divided by ``c``, velocities x c, accelerations x c^2."""
    return Trajectory(traj.time / c, traj.q.copy(), traj.qd * c, traj.qdd * (c * c),
                      traj.joints)
