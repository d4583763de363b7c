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

Guarantee: at the trajectory's samples (the path points), for every parameter in the box.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from iacli.dynamics.exact import exact_bounds
from iacli.dynamics.interval import IArray, down, sign_interval, up
from iacli.dynamics.model import RobotModel
from iacli.errors import IacliError
from iacli.scaling.roots import first_root
from iacli.trajectory import Trajectory

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
GUARANTEE_SAMPLES = "samples"


class InfeasibleError(IacliError):
    """The motion violates a limit even infinitely slowly (gravity, static friction and
    disturbance alone). ``joint``, ``time`` (s), ``excess`` (limit units) say where."""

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


def _model_arrays(model: RobotModel, traj: Trajectory) -> tuple[FloatArray, ...]:
    inv = np.argsort(model.perm)
    return tuple(np.ascontiguousarray(a[:, inv].T) for a in (traj.q, traj.qd, traj.qdd))


def _coulomb_over(model: RobotModel, qd: FloatArray, c_lo: float, c_hi: float) -> IArray:
    """Coulomb term (eq. 21) + disturbance for every velocity ``c qd``, c in [c_lo, c_hi]."""
    jb = model.joint_box
    v_lo = np.minimum(c_lo * qd, c_hi * qd)
    v_hi = np.maximum(c_lo * qd, c_hi * qd)
    band = IArray(jb.band[:, 0:1], jb.band[:, 1:2])
    s = sign_interval(IArray(v_lo, v_hi) - band)
    return (IArray(jb.coulomb[:, 0:1], jb.coulomb[:, 1:2]) * s
            + IArray(jb.coulomb_extra[:, 0:1], jb.coulomb_extra[:, 1:2])
            + IArray(jb.disturbance[:, 0:1], jb.disturbance[:, 1:2]))


def _coulomb_any_speed(model: RobotModel, qd: FloatArray) -> IArray:
    """Coulomb + disturbance for every factor c > 0 (velocity c qd, sign kept)."""
    jb = model.joint_box
    b_lo, b_hi = jb.band[:, 0:1], jb.band[:, 1:2]
    # c qd - b over c > 0: (-b_hi, inf) for qd > 0, (-inf, -b_lo) for qd < 0, -band at rest
    s_lo = np.where(qd > 0, np.where(b_hi <= 0, 1.0, -1.0), -1.0)
    s_hi = np.where(qd < 0, np.where(b_lo >= 0, -1.0, 1.0), 1.0)
    rest = sign_interval(IArray(-b_hi + 0 * qd, -b_lo + 0 * qd))
    s = IArray(np.where(qd == 0, rest.lo, s_lo), np.where(qd == 0, rest.hi, s_hi))
    return (IArray(jb.coulomb[:, 0:1], jb.coulomb[:, 1:2]) * s
            + IArray(jb.coulomb_extra[:, 0:1], jb.coulomb_extra[:, 1:2])
            + IArray(jb.disturbance[:, 0:1], jb.disturbance[:, 1:2]))


def split_parts(model: RobotModel, q: FloatArray, qd: FloatArray, qdd: FloatArray) -> Split:
    """Exact enclosures of ``tau_alpha``, ``tau_beta`` and ``tau_p`` (model order, (n, T))."""
    m_alpha = model.with_terms(gravity=False, viscous=False, coulomb=False, disturbance=False)
    a = exact_bounds(m_alpha, q, qd, qdd, qdd)
    m_grav = model.with_terms(rotor=False, viscous=False, coulomb=False, disturbance=False)
    zero = np.zeros_like(q)
    g = exact_bounds(m_grav, q, zero, zero, zero)
    jb = model.joint_box
    beta = IArray(jb.viscous[:, 0:1], jb.viscous[:, 1:2]) * qd
    p = IArray(g.lower, g.upper) + _coulomb_any_speed(model, qd)
    return Split(a.lower, a.upper, beta.lo, beta.hi, p.lo, p.hi)


def _check_feasible(model: RobotModel, traj: Trajectory, sp: Split, lim: JointLimits) -> None:
    over_hi = sp.p_hi - lim.torque[:, 1:2]
    over_lo = lim.torque[:, 0:1] - sp.p_lo
    worst = np.maximum(over_hi, over_lo)
    if np.all(worst <= 0):
        return
    i, t = np.unravel_index(int(np.argmax(worst)), worst.shape)
    name = model.chain.names[i]
    side = "upper" if over_hi[i, t] >= over_lo[i, t] else "lower"
    excess = float(worst[i, t])
    raise InfeasibleError(
        f"infeasible at any speed: joint {name} at t = {traj.time[t]:.4g} s needs "
        f"{excess:.4g} N·m beyond its {side} limit from gravity, static friction and "
        "disturbance alone", name, float(traj.time[t]), excess)


def split_factor(sp: Split, lim: JointLimits) -> FloatArray:
    """Per (joint, sample) largest safe factor from the split parts (n, T)."""
    hi = lim.torque[:, 1:2]
    lo = lim.torque[:, 0:1]
    r_up = first_root(-sp.alpha_hi, -sp.beta_hi, hi - sp.p_hi)
    r_lo = first_root(sp.alpha_lo, sp.beta_lo, sp.p_lo - lo)
    return np.asarray(np.minimum(r_up, r_lo))


def _split_ok(sp: Split, lim: JointLimits, c: float) -> bool:
    tau = (IArray(sp.alpha_lo, sp.alpha_hi) * (c * c) + IArray(sp.beta_lo, sp.beta_hi) * c
           + IArray(sp.p_lo, sp.p_hi))
    return bool(np.all(tau.hi <= lim.torque[:, 1:2]) and np.all(tau.lo >= lim.torque[:, 0:1]))


@dataclass
class _Exact:
    """Envelope of the scaled motion at one factor (n, T), model order."""

    c: float
    lower: FloatArray
    upper: FloatArray


def envelope_at(model: RobotModel, q: FloatArray, qd: FloatArray, qdd: FloatArray, c: float,
                coulomb_c: tuple[float, float] | None = None) -> _Exact:
    """Exact envelope at factor ``c`` (rigid body, rotor, viscous), plus Coulomb friction
    and disturbance over the factors ``coulomb_c`` (default: just ``c``)."""
    m_nc = model.with_terms(coulomb=False, disturbance=False)
    e = exact_bounds(m_nc, q, c * qd, c * c * qdd, c * c * qdd)
    lo_c, hi_c = coulomb_c if coulomb_c is not None else (c, c)
    fr = _coulomb_over(model, qd, lo_c, hi_c)
    tot = IArray(e.lower, e.upper) + fr
    return _Exact(c, tot.lo, tot.hi)


@dataclass(frozen=True)
class Margins:
    """Worst margin per joint (configured order) over the samples, N·m: ``min(limit_hi -
    upper, lower - limit_lo)``; negative means a violation."""

    per_joint: tuple[float, ...]
    joint: str
    time: float
    side: str


def margins(model: RobotModel, traj: Trajectory, lim: JointLimits, lower: FloatArray,
            upper: FloatArray) -> Margins:
    m_hi = lim.torque[:, 1:2] - upper
    m_lo = lower - lim.torque[:, 0:1]
    m = np.minimum(m_hi, m_lo)
    per = m.min(axis=1)
    i, t = np.unravel_index(int(np.argmin(m)), m.shape)
    side = "upper" if m_hi[i, t] <= m_lo[i, t] else "lower"
    return Margins(tuple(float(per[model.perm[k]]) for k in range(model.n)),
                   model.chain.names[i], float(traj.time[t]), side)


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

    @property
    def scaled_duration(self) -> float:
        return self.duration / self.c


def _largest_factor(model: RobotModel, traj: Trajectory, lim: JointLimits, method: str,
                    rel_tol: float) -> tuple[float, float, _Exact, int]:
    q, qd, qdd = _model_arrays(model, traj)
    sp = split_parts(model, q, qd, qdd)
    _check_feasible(model, traj, sp, lim)
    c_split = float(np.min(split_factor(sp, lim)))
    if not np.isfinite(c_split):
        raise IacliError("scale: no limit binds at any speed (is the trajectory moving?)")
    while not _split_ok(sp, lim, c_split):
        c_split *= 1.0 - 1e-9
    if method == "split":
        return c_split, c_split, envelope_at(model, q, qd, qdd, c_split), 0
    a_pos = np.maximum(sp.alpha_hi, 0.0)
    b_pos = np.maximum(sp.beta_hi, 0.0)
    a_neg = np.minimum(sp.alpha_lo, 0.0)
    b_neg = np.minimum(sp.beta_lo, 0.0)
    m_nc = model.with_terms(coulomb=False, disturbance=False)

    def rigid(c: float) -> tuple[FloatArray, FloatArray]:
        r = exact_bounds(m_nc, q, c * qd, c * c * qdd, c * c * qdd)
        return r.lower, r.upper

    c_lo = c_split
    rb_lo, rb_hi = rigid(c_lo)
    evals = 1
    h = 0.05 * c_lo
    while h > rel_tol * c_lo:
        # every factor in [c_lo, c_hi] is safe if this bound holds (module docstring)
        c_hi = c_lo + h
        fr = _coulomb_over(model, qd, c_lo, c_hi)
        d2 = c_hi * c_hi - c_lo * c_lo
        d1 = c_hi - c_lo
        up_b = up(rb_hi + d2 * a_pos + d1 * b_pos) + fr.hi
        lo_b = down(rb_lo + d2 * a_neg + d1 * b_neg) + fr.lo
        if np.all(up_b <= lim.torque[:, 1:2]) and np.all(lo_b >= lim.torque[:, 0:1]):
            c_lo = c_hi
            rb_lo, rb_hi = rigid(c_lo)
            evals += 1
            h *= 2.0
        else:
            h *= 0.5
    cur = envelope_at(model, q, qd, qdd, c_lo)
    return c_lo, c_split, cur, evals


def uniform_scale(model: RobotModel, traj: Trajectory, method: str = "exact",
                  rel_tol: float = 1e-4) -> UniformResult:
    """Robust uniform scaling factor of ``traj`` for ``model``'s box and limits.

    ``method`` is ``"exact"`` or ``"split"``; ``rel_tol`` the relative resolution of the
    exact search. Also computes the traditional factor for the nominal parameters and the
    worst margins under the box at both factors. Raises :class:`InfeasibleError` when the
    motion is infeasible at any speed.
    """
    if method not in ("exact", "split"):
        raise IacliError(f"scale: unknown method {method!r} (exact, split)")
    lim = JointLimits.from_model(model)
    c, c_split, env, evals = _largest_factor(model, traj, lim, method, rel_tol)
    nominal = model.nominal_model()
    try:
        c_nom, _, _, _ = _largest_factor(nominal, traj, lim, "exact", rel_tol)
    except InfeasibleError:
        c_nom = float("nan")
    q, qd, qdd = _model_arrays(model, traj)
    at_c = margins(model, traj, lim, env.lower, env.upper)
    if np.isfinite(c_nom):
        e_nom = envelope_at(model, q, qd, qdd, c_nom)
        at_nom = margins(model, traj, lim, e_nom.lower, e_nom.upper)
    else:
        at_nom = at_c
    log.info("scale: c = %.6g (%s, split %.6g, nominal %.6g, %d envelope evaluations)", c,
             method, c_split, c_nom, evals)
    return UniformResult(method, c, c_split, c_nom, traj.duration, at_c, at_nom,
                         evaluations=evals, limit_source=lim.source)


def scaled_trajectory(traj: Trajectory, c: float) -> Trajectory:
    """``q_new(t) = q(c t)``: times divided by ``c``, velocities x c, accelerations x c^2."""
    return Trajectory(traj.time / c, traj.q.copy(), traj.qd * c, traj.qdd * (c * c),
                      traj.joints)
