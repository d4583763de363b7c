"""Outlier screening and the disturbance and friction fit (level 1) of ``iacli
calibrate``; level 2 (set membership) is :mod:`iacli.calibration.membership`. See
docs/calibrate.md for the method.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from dataclasses import replace as dc_replace

import numpy as np
from numpy.typing import NDArray

from iacli.calibration.data import CalibrationData
from iacli.calibration.lp import CalibrationError, DenseRows, Problem, solve
from iacli.calibration.regression import FilteredModel, coulomb_sign, filter_all, filter_bounds
from iacli.detection.filters import settle_samples
from iacli.dynamics.envelope import Method, torque_envelope
from iacli.dynamics.interval import down, up
from iacli.dynamics.model import RobotModel

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


# --------------------------------------------------------------------------- outliers


@dataclass(frozen=True)
class OutlierSpan:
    """Samples whose filtered residual is ``score`` robust sigmas beyond the model's
    slack: ``log``, ``t_start``/``t_end`` (s, the log's clock), ``samples``, ``joints``.
    ``declared_exceeded``: the filtered signal also leaves the *declared* filtered
    envelope there (the declared config's detector would alarm too); else the span is
    inside it (a contact smaller than the declared box, or unusual free motion)."""

    log: str
    t_start: float
    t_end: float
    samples: int
    joints: tuple[str, ...]
    score: float
    declared_exceeded: bool = True
    excluded_end: float = math.nan
    """End (s) of the rows excluded with the span: its last flagged row plus the filter's
    settling time (the filtered effect of a contact lags it)."""


def robust_fit(fm: FilteredModel, use: BoolArray, max_rows: int = 120_000
               ) -> tuple[FloatArray, FloatArray]:
    """Bounded least squares of the filtered model on (a subsample of) ``use`` rows:
    ``theta`` (p,) inside the prior bounds, offsets ``c`` (n,)."""
    from scipy.optimize import lsq_linear

    n, p = fm.n, fm.p
    idx = np.flatnonzero(use)
    if idx.size == 0:
        raise CalibrationError("calibrate: no usable sample left")
    stride = max(1, math.ceil(idx.size * n / max_rows))
    idx = idx[::stride]
    k = idx.size
    a = np.zeros((k * n, p + n))
    b = np.empty(k * n)
    for j in range(n):
        rows = slice(j * k, (j + 1) * k)
        a[rows, :fm.nb] = fm.phi[idx, j]
        for f, fj in enumerate(fm.fric_joint):
            if fj == j:
                a[rows, fm.nb + f] = fm.fric[idx, f]
        a[rows, p + j] = 1.0
        b[rows] = fm.y[idx, j]
    lb = np.array([c.lo for c in fm.columns] + [-np.inf] * n)
    ub = np.array([c.hi for c in fm.columns] + [np.inf] * n)
    # columns differ by orders of magnitude (kg against kg·m^2): scale them
    scale = np.sqrt((a * a).sum(axis=0))
    scale[scale == 0] = 1.0
    fixed = lb == ub
    lb_s, ub_s = lb * scale, ub * scale
    ub_s[fixed] = np.nextafter(ub_s[fixed], np.inf)
    res = lsq_linear(a / scale, b, bounds=(lb_s, ub_s), method="trf", lsmr_tol="auto")
    z = np.asarray(res.x) / scale
    return z[:p], z[p:]


def find_outliers(fm: FilteredModel, data: CalibrationData, theta: FloatArray, c: FloatArray,
                  use: BoolArray, threshold: float, merge_gap: float, joints: tuple[str, ...],
                  outside: BoolArray, clean: BoolArray | None = None
                  ) -> tuple[BoolArray, list[OutlierSpan], FloatArray]:
    """Outliers (:class:`OutlierSpan`) of the fit ``theta``, ``c``.

    A row is flagged when its filtered residual is more than ``threshold`` robust sigmas
    beyond the model's slack on some joint; the sigma (n,) is estimated on the ``clean``
    rows (default ``use``) and scaled per row by the filter's noise gain (larger just after
    a restart). Flagged rows are returned in the exclusion mask, dilated by the filter's
    settling time and ``merge_gap``; each span says whether the signal there also leaves
    the declared filtered envelope (``outside`` (T, n)).
    """
    r = fm.y - fm.predict(theta) - c[None, :]
    slack = np.maximum(np.abs(fm.e_lo), np.abs(fm.e_hi))
    ru = r[use if clean is None else clean]
    med = np.median(ru, axis=0)
    sigma = 1.4826 * np.median(np.abs(ru - med), axis=0)
    floor = 1e-9 * np.maximum(np.abs(fm.y[use]).max(axis=0), 1e-300)
    sigma = np.maximum(sigma, floor)
    gain = data.noise_gain()[:, None]
    score = (np.abs(r - med) - slack) / (sigma[None, :] * gain)
    score[~use] = 0.0
    hot = score > threshold
    flag = hot.any(axis=1)
    beyond = (hot & outside).any(axis=1)
    excl = np.zeros(use.shape, dtype=bool)
    spans: list[OutlierSpan] = []
    for lg in data.logs:
        sl = slice(lg.start, lg.stop)
        pre = math.ceil(merge_gap * lg.fs)
        post = settle_samples(lg.h) + pre
        m = lg.stop - lg.start
        hit = np.flatnonzero(flag[sl])
        if hit.size == 0:
            continue
        ev = np.zeros(m + 1)
        np.add.at(ev, np.clip(hit - pre, 0, m), 1.0)
        np.add.at(ev, np.clip(hit + post + 1, 0, m), -1.0)
        mask = np.cumsum(ev)[:m] > 0
        excl[sl] = mask
        edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
        for a, b in zip(edges[0::2], edges[1::2], strict=True):
            inside = hit[(hit >= a) & (hit < b)]
            rows = lg.start + inside
            sc = score[rows]
            js = tuple(joints[k] for k in range(len(joints)) if (sc[:, k] > threshold).any())
            spans.append(OutlierSpan(lg.path, float(data.t[rows[0]]), float(data.t[rows[-1]]),
                                     int(inside.size), js, float(sc.max()),
                                     bool(beyond[rows].any()),
                                     float(data.t[lg.start + b - 1])))
    return excl, spans, sigma


# --------------------------------------------------------------------------- level 1


@dataclass
class Level1:
    """Per joint (configured order): the per-sample term ``coulomb_extra + disturbance``
    that makes the filtered envelope contain every used sample, ``needed`` (n, 2) N·m
    (before the margin) and ``total`` (n, 2) (after it); the friction intervals
    ``viscous``/``coulomb`` (n, 2) when fitted (else None); the tightest mean filtered
    envelope width ``width`` (n,) N·m."""

    total: FloatArray
    needed: FloatArray
    width: FloatArray
    viscous: FloatArray | None = None
    coulomb: FloatArray | None = None
    lp_count: int = 0


@dataclass
class Level1Rows:
    """The filtered envelope as a linear function of level 1's unknowns ``z`` (k,) per
    joint: ``(d_lo, d_hi)`` of the per-sample term, then with friction ``(v_lo, v_hi,
    c_lo, c_hi)``: lower ``fl0 + fa @ z``, upper ``fu0 + fb @ z``; ``fa``, ``fb`` (T, n, k),
    ``fl0``, ``fu0``, ``x_f`` (the filtered signal) (T, n) N·m; ``use`` (T,)."""

    fa: FloatArray
    fb: FloatArray
    fl0: FloatArray
    fu0: FloatArray
    x_f: FloatArray
    use: BoolArray


def without_per_sample_terms(model: RobotModel, friction: bool = False) -> RobotModel:
    """``model`` without ``disturbance`` and ``coulomb_extra`` (level 1 sizes their sum),
    and with ``friction`` without viscous and Coulomb friction either."""
    jb = model.joint_box
    zero = np.zeros_like(jb.disturbance)
    box = dc_replace(jb, disturbance=zero, coulomb_extra=zero)
    if friction:
        box = dc_replace(box, viscous=zero, coulomb=zero)
    return dc_replace(model, joint_box=box)


def level1_rows(model: RobotModel, data: CalibrationData, use: BoolArray, friction: bool,
                method: Method = "exact", backend: str = "auto") -> Level1Rows:
    """:class:`Level1Rows` of the per-sample form (the envelope filtered with the
    detector's ``h+``/``h-`` split; ``backend``: the exact envelope's)."""
    cfg = model.config
    n, t = cfg.n, data.size
    base = without_per_sample_terms(model, friction)
    with np.errstate(all="ignore"):
        env = torque_envelope(base, data.q, data.qd, (data.qdd, data.qdd), method=method,
                              backend=backend)
    finite: BoolArray = np.asarray(np.isfinite(env.lower).all(axis=1)
                                   & np.isfinite(env.upper).all(axis=1), dtype=bool)
    use = use & finite
    lo0 = np.where(finite[:, None], env.lower, 0.0)
    hi0 = np.where(finite[:, None], env.upper, 0.0)
    tau = np.where(finite[:, None], data.tau, 0.0)
    x_f = filter_all(data, tau)
    k = 6 if friction else 2
    # per-sample coefficients of (d_lo, d_hi, v_lo, v_hi, c_lo, c_hi) in lower / upper
    alpha = np.zeros((t, n, k))
    beta = np.zeros((t, n, k))
    alpha[:, :, 0] = 1.0
    beta[:, :, 1] = 1.0
    if friction:
        qd = data.qd
        pos = qd >= 0
        alpha[:, :, 2] = np.where(pos, qd, 0.0)
        alpha[:, :, 3] = np.where(pos, 0.0, qd)
        beta[:, :, 3] = np.where(pos, qd, 0.0)
        beta[:, :, 2] = np.where(pos, 0.0, qd)
        sg = coulomb_sign(cfg, qd)
        alpha[:, :, 4] = np.where(sg > 0, 1.0, 0.0)
        alpha[:, :, 5] = np.where(sg > 0, 0.0, -1.0)
        beta[:, :, 5] = np.where(sg < 0, 0.0, 1.0)
        beta[:, :, 4] = np.where(sg < 0, -1.0, 0.0)
    fl0, fu0 = filter_bounds(data, lo0, hi0)
    if all(np.all(lg.h >= 0) for lg in data.logs):
        fa = filter_all(data, alpha.reshape(t, n * k), "h+").reshape(t, n, k)
        fb = filter_all(data, beta.reshape(t, n * k), "h+").reshape(t, n, k)
    else:
        ap = filter_all(data, alpha.reshape(t, n * k), "h+").reshape(t, n, k)
        am = filter_all(data, alpha.reshape(t, n * k), "h-").reshape(t, n, k)
        bp = filter_all(data, beta.reshape(t, n * k), "h+").reshape(t, n, k)
        bm = filter_all(data, beta.reshape(t, n * k), "h-").reshape(t, n, k)
        fa, fb = ap - bm, bp - am
    return Level1Rows(fa, fb, fl0, fu0, x_f, use)


def _level1_joint(a: FloatArray, b: FloatArray, cobj: FloatArray, lb: FloatArray,
                  ub: FloatArray, what: str) -> tuple[FloatArray | None, int]:
    """Level 1's LP for one joint (rows ``a z <= b``, objective ``cobj``, bounds): the
    narrowest term, then among the equally narrow ones the one with the largest clearance
    ``s`` on both sides (it centres the term when the box alone already covers the data);
    (``z`` or None when infeasible, LPs solved)."""
    k = a.shape[1]
    extra = []
    for lo_i, hi_i in ((0, 1), (2, 3), (4, 5))[: k // 2]:
        e = np.zeros(k)
        e[lo_i], e[hi_i] = 1.0, -1.0
        extra.append(e)
    scale = float(np.abs(b).max()) + 1e-300
    order = np.argsort(b)
    work = set(order[:200].tolist()) | set(
        np.linspace(0, b.size - 1, min(b.size, 200)).astype(int).tolist())
    prob = Problem(cobj, DenseRows(a, b), lb, ub, np.array(extra), np.zeros(len(extra)),
                   work=work, tol=1e-10 * scale)
    sol = solve(prob, what)
    if sol.status != "optimal":
        return None, prob.lp_count
    src2 = DenseRows(np.concatenate([a, np.ones((a.shape[0], 1))], axis=1), b)
    ext2 = np.concatenate([np.array(extra), np.zeros((len(extra), 1))], axis=1)
    ext2 = np.concatenate([ext2, np.concatenate([cobj, [0.0]])[None]], axis=0)
    b2 = np.concatenate([np.zeros(len(extra)), [float(cobj @ sol.z) + 1e-9 * scale]])
    c2 = np.zeros(k + 1)
    c2[-1] = -1.0
    prob2 = Problem(c2, src2, np.concatenate([lb, [0.0]]), np.concatenate([ub, [np.inf]]),
                    ext2, b2, work=set(prob.work), tol=1e-10 * scale)
    sol2 = solve(prob2, what + " (centring)")
    return (sol2.z[:k] if sol2.status == "optimal" else sol.z), prob.lp_count + prob2.lp_count


def level1(rows: Level1Rows, joints: tuple[str, ...], margin: float,
           bounds: FloatArray | None = None, term: FloatArray | None = None) -> Level1:
    """The smallest per-joint per-sample term ``[d_lo, d_hi]`` (and with friction rows,
    viscous and Coulomb intervals inside ``bounds`` (n, 2, 2): declared (lo, hi) of viscous
    and Coulomb) for which the envelope of :class:`Level1Rows` contains every used sample;
    with ``term`` (n, 2) the term stays inside it (the declared ``coulomb_extra +
    disturbance``; none there: :class:`CalibrationError` with what the data need); then
    widened by ``margin`` x the mean envelope width (half on each side), never beyond
    ``term``."""
    fa, fb, fl0, fu0, x_f = rows.fa, rows.fb, rows.fl0, rows.fu0, rows.x_f
    n, k = fa.shape[1], fa.shape[2]
    dist, needed, width = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n)
    fric = np.zeros((n, 2, 2))
    lp_count = 0
    idx = np.flatnonzero(rows.use)
    if idx.size == 0:
        raise CalibrationError("calibrate: no usable sample left")
    for j in range(n):
        # rows: FL(z) <= x  and  x <= FU(z)
        a = np.concatenate([fa[idx, j], -fb[idx, j]])
        b = np.concatenate([x_f[idx, j] - fl0[idx, j], fu0[idx, j] - x_f[idx, j]])
        cobj = (fb[idx, j] - fa[idx, j]).mean(axis=0)
        lb, ub = np.full(k, -np.inf), np.full(k, np.inf)
        if k == 6:
            assert bounds is not None
            lb[2:4], ub[2:4] = bounds[j, 0, 0], bounds[j, 0, 1]
            lb[4:6], ub[4:6] = bounds[j, 1, 0], bounds[j, 1, 1]
        what = f"the disturbance of {joints[j]}"
        if term is not None:
            lb[0:2], ub[0:2] = term[j, 0], term[j, 1]
        z, cnt = _level1_joint(a, b, cobj, lb, ub, what)
        lp_count += cnt
        if z is None and term is not None:
            lb[0:2], ub[0:2] = -np.inf, np.inf
            z, cnt = _level1_joint(a, b, cobj, lb, ub, what)
            lp_count += cnt
            need = "" if z is None else f" [{z[0]:.4g}, {z[1]:.4g}] N·m"
            raise CalibrationError(
                f"calibrate: the declared box does not explain the logs: {joints[j]} needs "
                f"coulomb_extra + disturbance{need}, declared [{term[j, 0]:.4g}, "
                f"{term[j, 1]:.4g}]"
                + (" (with friction inside the declared intervals)" if k == 6 else "")
                + ". Widen disturbance, check the logs for contacts, or run with --noise fit")
        if z is None:
            raise CalibrationError(
                f"calibrate: {joints[j]}: no disturbance interval contains the data"
                + (" with viscous and Coulomb friction inside the declared intervals "
                   "(the declared box does not explain the logs)" if k == 6 else ""))
        w = float((fu0[idx, j] - fl0[idx, j]).mean() + cobj @ z)
        needed[j] = z[0:2]
        # outward: the LP's tolerance, the detector's own rounding margins, the margin
        scale = float(np.abs(x_f[idx, j]).max() + np.abs(fl0[idx, j]).max()
                      + np.abs(fu0[idx, j]).max()) + 1e-300
        eps = 1e-7 * scale
        half = 0.5 * margin * max(w, 0.0)
        dist[j] = [float(down(np.array(z[0] - half - eps))), float(up(np.array(z[1] + half + eps)))]
        if term is not None:
            # never beyond the declared term, which contains z (the LP's bounds): where the
            # data need its edge, the edge contains them as far as the declared config does
            dist[j] = [max(term[j, 0], dist[j, 0]), min(term[j, 1], dist[j, 1])]
        width[j] = w
        if k == 6:
            fric[j, 0] = [max(lb[2], z[2] - eps), min(ub[2], z[3] + eps)]
            fric[j, 1] = [max(lb[4], z[4] - eps), min(ub[4], z[5] + eps)]
    vis, cou = (fric[:, 0].copy(), fric[:, 1].copy()) if k == 6 else (None, None)
    return Level1(dist, needed, width, vis, cou, lp_count)
