"""Robust time-optimal path parameterisation (``iacli scale --method topp``).

The geometric path ``q(s)`` is kept and the timing ``s(t)`` is chosen freely. Along the
path ``tau = a(s) sdd + b(s) sd^2 + c(s)`` with interval coefficients from the exact
engine over the parameter box (each enclosed exactly, combined as independent intervals):

* ``a = M(q) q' + K_r^2 I_m q'`` (inertia, rotor),
* ``b = M(q) q'' + C(q, q') q' + K_r^2 I_m q''``,
* ``c = g(q)`` + Coulomb friction (sign of ``q'``; at the two ends, at rest, the whole
  static interval) + disturbance,
* viscous friction ``F_v q' sd`` is bounded with ``sd <= (lam + sd^2 / lam) / 2`` (any
  ``lam > 0``) and goes into ``b`` and ``c``.

With ``u = sdd`` (either sign) and ``x = sd^2 >= 0`` each joint gives four linear rows
(no split by the sign of ``u``): ``a_hi u + b_hi x + c_hi <= tau+``,
``a_lo u + b_hi x + c_hi <= tau+``, ``a_lo u + b_lo x + c_lo >= tau-``,
``a_hi u + b_lo x + c_lo >= tau-``. toppra (TOPP-RA, constant-acceleration
parametriser) solves the time-optimal problem with these rows and the velocity and
acceleration limits. The output is re-checked with the exact envelope at dense samples;
if the largest torque / limit ratio exceeds 1 (the solver sees the rows only at its grid
points), the limits are tightened by that ratio and the problem is solved again. Robust
uniform scaling is one point of the same feasible set, so the result is never slower:
if it were, the uniform result is returned. The path is cut at full rests and each piece
retimed rest to rest; the re-check (20000 samples per piece, plus every written sample)
also rejects motions that change faster than its samples resolve, falling back to the
uniform result. The guarantee is that dense re-check, not a bound between its samples.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from iacli.dynamics.exact import exact_bounds
from iacli.dynamics.model import RobotModel
from iacli.errors import TrajectoryError
from iacli.scaling.uniform import JointLimits, Rows, _coulomb_any_speed
from iacli.trajectory import Trajectory

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ToppResult:
    """Durations in s; ``max_ratio`` the largest torque/limit ratio found by the dense
    re-check of the returned motion (<= 1); ``trajectory`` the retimed motion (configured
    joint order)."""

    duration: float
    duration_topp: float
    uniform_duration: float
    max_ratio: float
    used_uniform: bool
    iterations: int
    gridpoints: int
    recheck_samples: int
    trajectory: Trajectory


def geometric_path(points: FloatArray) -> tuple[Any, FloatArray]:
    """A spline through ``points`` (K, n) (model order) with chord-length parameter in
    [0, 1]; repeated consecutive points are dropped. Returns (path, parameters)."""
    import toppra as ta

    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-12])
    pts = points[keep]
    if len(pts) < 2:
        raise TrajectoryError("scale --method topp: the path does not move")
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    ss = chord / chord[-1]
    return ta.SplineInterpolator(ss, pts), ss


def _coefficients(model: RobotModel, path: Any, grid: FloatArray, lam: float
                  ) -> tuple[FloatArray, ...]:
    q = np.asarray(path(grid)).T
    qs = np.asarray(path(grid, 1)).T
    qss = np.asarray(path(grid, 2)).T
    m_alpha = model.with_terms(gravity=False, viscous=False, coulomb=False, disturbance=False)
    zero = np.zeros_like(q)
    a = exact_bounds(m_alpha, q, zero, qs, qs)
    b = exact_bounds(m_alpha, q, qs, qss, qss)
    m_grav = model.with_terms(rotor=False, viscous=False, coulomb=False, disturbance=False)
    g = exact_bounds(m_grav, q, zero, zero, zero)
    # Coulomb with the sign of q' while moving; at the ends the motion is at rest (sd = 0),
    # where static friction can take any value in [-F_c, F_c]
    qs_lo, qs_hi = qs.copy(), qs.copy()
    for end in (0, -1):
        qs_lo[:, end], qs_hi[:, end] = -np.abs(qs[:, end]), np.abs(qs[:, end])
    fr = _coulomb_any_speed(model, Rows("samples", np.arange(qs.shape[1]), qs_lo, qs_hi))
    jb = model.joint_box
    v_hi = np.maximum(np.maximum(jb.viscous[:, 0:1] * qs, jb.viscous[:, 1:2] * qs), 0.0)
    v_lo = np.minimum(np.minimum(jb.viscous[:, 0:1] * qs, jb.viscous[:, 1:2] * qs), 0.0)
    # F_v q' sd within [v_lo, v_hi] * sd and sd <= lam / 2 + x / (2 lam)
    b_hi = b.upper + v_hi / (2 * lam)
    b_lo = b.lower + v_lo / (2 * lam)
    c_hi = g.upper + fr.hi + v_hi * lam / 2
    c_lo = g.lower + fr.lo + v_lo * lam / 2
    # tiny relative slack: the solver's own rounding
    pad = 1e-9
    return (a.lower, a.upper, b_lo - pad * np.abs(b_lo), b_hi + pad * np.abs(b_hi),
            c_lo - pad * np.abs(c_lo), c_hi + pad * np.abs(c_hi))


def _constraint(model: RobotModel, coeffs: tuple[FloatArray, ...], tau: FloatArray) -> Any:
    import toppra.constraint as tc

    a_lo, a_hi, b_lo, b_hi, c_lo, c_hi = coeffs
    hi, lo = tau[:, 1:2], tau[:, 0:1]
    a = np.concatenate([a_hi, a_lo, -a_lo, -a_hi]).T
    b = np.concatenate([b_hi, b_hi, -b_lo, -b_lo]).T
    c = np.concatenate([c_hi - hi, c_hi - hi, lo - c_lo, lo - c_lo]).T
    m = a.shape[1]

    class IntervalTorque(tc.LinearConstraint):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__()
            # rows at both ends of every grid interval (with that interval's sdd): the
            # deceleration into the last grid point is constrained too
            self.discretization_type = tc.DiscretizationType.Interpolation
            self.identical = True
            self.dof = model.n
            self._format_string = "    interval torque rows (4 per joint)\n"

        def compute_constraint_params(self, path: Any, gridpoints: Any, *args: Any,
                                      **kwargs: Any) -> tuple[Any, ...]:
            params: tuple[Any, ...] = tc.canlinear_colloc_to_interpolate(
                a, b, c, np.eye(m), np.zeros(m), None, None, np.asarray(gridpoints),
                identical=True)
            return params

    return IntervalTorque()


def _rest_splits(qd: FloatArray) -> list[int]:
    """Sample indices where the motion is at a full rest (all joints), ends included."""
    scale = max(float(np.max(np.abs(qd))), 1e-300)
    rest = np.flatnonzero(np.all(np.abs(qd) <= 1e-12 * scale, axis=1))
    cuts = sorted({0, len(qd) - 1, *rest.tolist()})
    # consecutive rest samples (a dwell) collapse to one cut
    out = [cuts[0]]
    for c in cuts[1:]:
        if c - out[-1] > 1:
            out.append(c)
        else:
            out[-1] = c
    if out[0] != 0:
        out.insert(0, 0)
    return out


def _extra_constraints(model: RobotModel) -> list[Any]:
    import toppra.constraint as tc

    extra = []
    cfg = model.config
    if cfg.limits.velocity is not None:
        v = np.zeros((model.n, 2))
        for k, iv in enumerate(cfg.limits.velocity):
            v[model.perm[k]] = (iv.lo, iv.hi)
        extra.append(tc.JointVelocityConstraint(v))
    if cfg.limits.acceleration is not None:
        acc = np.zeros((model.n, 2))
        for k, iv in enumerate(cfg.limits.acceleration):
            acc[model.perm[k]] = (iv.lo, iv.hi)
        extra.append(tc.JointAccelerationConstraint(acc))
    return extra


def _piece(model: RobotModel, points: FloatArray, lim: JointLimits, lam: float,
           gridpoints: int, recheck: int, max_iter: int) -> tuple[Any, float, int] | None:
    """Rest-to-rest TOPP-RA of one path piece; (output, max ratio, iterations) or None."""
    import toppra.algorithm as algo

    path, knots = geometric_path(points)
    # the grid holds the spline knots too: the rows must see every piece of the spline
    step = max(1, len(knots) // 1000)
    grid = np.unique(np.concatenate([np.linspace(0.0, 1.0, gridpoints + 1), knots[::step],
                                     knots[-1:]]))
    coeffs = _coefficients(model, path, grid, lam)
    extra = _extra_constraints(model)
    tau = lim.torque.copy()
    for it in range(1, max_iter + 1):
        cons = [_constraint(model, coeffs, tau), *extra]
        inst = algo.TOPPRA(cons, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
        out = inst.compute_trajectory(0.0, 0.0)
        if out is None:
            log.warning("topp: TOPP-RA found no parameterisation (iteration %d)", it)
            return None
        ratio = _recheck(model, out, recheck, lim)
        log.info("topp: iteration %d, duration %.4g s, max torque/limit %.6f", it,
                 out.duration, ratio)
        if ratio <= 1.0:
            return out, ratio, it
        # tighten the torque limits by the ratio seen (towards zero), then solve again
        tau = tau / (ratio * (1.0 + 1e-3))
    return None


def topp_scale(model: RobotModel, traj: Trajectory, uniform_c: float, *,
               gridpoints: int = 200, recheck: int = 20000, max_iter: int = 6) -> ToppResult:
    """Robust time-optimal retiming of ``traj``'s path (see module docstring).

    The path is cut at full rests (each piece is retimed rest to rest: a spline through a
    stop would loop). ``uniform_c`` is the robust uniform factor (the never-slower
    comparison and the viscous bound); ``gridpoints`` the uniform part of the TOPP-RA grid
    (the spline knots are added); ``recheck`` the dense samples of the re-check per piece.
    Any failure (no solution, a ratio above 1 after ``max_iter`` tightenings, a slower
    result) returns the robust uniform motion instead.
    """
    from iacli.scaling.uniform import scaled_trajectory

    inv = np.argsort(model.perm)
    points = traj.q[:, inv]
    lim = JointLimits.from_model(model)
    uniform_duration = traj.duration / uniform_c
    lam = 1.0 / max(uniform_duration, 1e-9)  # about the mean path speed of the uniform motion
    cuts = _rest_splits(traj.qd)
    outs: list[Any] = []
    worst = 0.0
    iters = 0
    for a, b in itertools.pairwise(cuts):
        if np.max(np.abs(points[b] - points[a])) == 0 and b - a < 2:
            continue
        res = _piece(model, points[a : b + 1], lim, lam, gridpoints, recheck, max_iter)
        if res is None:
            outs = []
            break
        outs.append(res[0])
        worst = max(worst, res[1])
        iters = max(iters, res[2])
    total = float(sum(o.duration for o in outs)) if outs else float("nan")
    if not outs or not total <= uniform_duration:
        uni = scaled_trajectory(traj, uniform_c)
        return ToppResult(traj.duration, total, uniform_duration, float("nan"), True, iters,
                          gridpoints, recheck, uni)
    # output samples: as many as the input, shared out by duration; re-checked as written
    n_out = max(len(traj.time), 2 * len(outs))
    ts_all, qs, qds, qdds = [], [], [], []
    offset = 0.0
    for k, o in enumerate(outs):
        m = max(2, round(n_out * o.duration / total))
        ts = np.linspace(0.0, float(o.duration), m)
        if k > 0:
            ts = ts[1:]
        ts_all.append(ts + offset)
        qs.append(np.asarray(o(ts)))
        qds.append(np.asarray(o(ts, 1)))
        qdds.append(np.asarray(o(ts, 2)))
        offset += float(o.duration)
    q = np.concatenate(qs)
    qd = np.concatenate(qds)
    qdd = np.concatenate(qdds)
    e = exact_bounds(model, q.T, qd.T, qdd.T, qdd.T)
    worst = max(worst, _ratio(e.lower, e.upper, lim))
    if worst > 1.0:
        uni = scaled_trajectory(traj, uniform_c)
        return ToppResult(traj.duration, total, uniform_duration, float("nan"), True, iters,
                          gridpoints, recheck, uni)
    retimed = Trajectory(np.concatenate(ts_all), q[:, model.perm], qd[:, model.perm],
                         qdd[:, model.perm], traj.joints)
    return ToppResult(traj.duration, total, uniform_duration, worst, False, iters, gridpoints,
                      recheck, retimed)


def _ratio(lower: FloatArray, upper: FloatArray, lim: JointLimits) -> float:
    hi, lo = lim.torque[:, 1:2], lim.torque[:, 0:1]
    r_hi = np.where(hi > 0, upper / hi, np.where(upper > hi, np.inf, 0.0))
    r_lo = np.where(lo < 0, lower / lo, np.where(lower < lo, np.inf, 0.0))
    return float(np.max(np.maximum(r_hi, r_lo)))


def _recheck(model: RobotModel, out: Any, samples: int, lim: JointLimits) -> float:
    """Largest torque / limit ratio of the exact envelope along ``out`` at ``samples``
    uniform times; inf if the samples are too sparse for the motion (the velocity changes
    more between two samples than their accelerations allow)."""
    ts = np.linspace(0.0, float(out.duration), samples)
    q = np.asarray(out(ts)).T
    qd = np.asarray(out(ts, 1)).T
    qdd = np.asarray(out(ts, 2)).T
    dt = ts[1] - ts[0]
    jump = np.abs(np.diff(qd, axis=1))
    # |qdd| around each step (two samples either side), generous: piecewise-constant path
    # accelerations make qdd jump between samples; only unresolved spikes must trip this
    a = np.abs(qdd)
    pad = np.pad(a, ((0, 0), (1, 1)), mode="edge")
    near = np.maximum.reduce([pad[:, 0:-2], pad[:, 1:-1], pad[:, 2:]])
    near = np.maximum(near[:, :-1], near[:, 1:])
    allowed = dt * (2.0 * near + 1e-3 * np.max(a, axis=1, keepdims=True)) + 1e-12
    if np.any(jump > allowed):
        log.warning("topp: the retimed motion changes faster than %d samples resolve", samples)
        return float("inf")
    e = exact_bounds(model, q, qd, qdd, qdd)
    return _ratio(e.lower, e.upper, lim)
