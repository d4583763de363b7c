"""Set-membership identification (level 2) of ``iacli calibrate``: the tightest interval of
every uncertain parameter over the parameters that explain every filtered sample within the
noise bound, by linear programs over the samples' rows (a working set of rows grown until
no sample is violated). See docs/calibrate.md for the method.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from dataclasses import replace as dc_replace

import numpy as np
from numpy.typing import NDArray

from iacli.calibration.lp import CalibrationError, Problem, solve
from iacli.calibration.mapper import Mapper, serial_map
from iacli.calibration.regression import FilteredModel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


# --------------------------------------------------------------------------- rows


class SampleRows:
    """Rows of the set-membership LP, two per (sample, joint): with residual
    ``r = y - Phi theta - c_j``, ``r - w_j v <= e_hi`` and ``-r - w_j v <= -e_lo``.

    Variables ``z = [theta (p), c (n), v]``; ``v`` is a variable (the bound to minimise)
    when ``v_fixed`` is None, else the constant ``v_fixed``. Rows of joints outside
    ``joints`` and of samples with ``use`` False are left out. Row index
    ``(t * n + j) * 2 + side`` (side 0: upper, 1: lower).
    """

    def __init__(self, fm: FilteredModel, use: BoolArray, w: FloatArray,
                 joints: BoolArray, v_fixed: float | None = None) -> None:
        self.fm = fm
        self.use = use
        self.w = w
        self.joints = joints
        self.v_fixed = v_fixed
        self.nz = fm.p + fm.n + 1

    @property
    def size(self) -> int:
        return int(2 * self.fm.y.shape[0] * self.fm.n)

    def rows(self, idx: IntArray) -> tuple[FloatArray, FloatArray]:
        fm, n = self.fm, self.fm.n
        t = idx // (2 * n)
        j = (idx // 2) % n
        sg = np.where(idx % 2 == 0, 1.0, -1.0)
        a = np.zeros((idx.size, self.nz))
        a[:, :fm.nb] = -sg[:, None] * fm.phi[t, j]
        for f, fj in enumerate(fm.fric_joint):
            on = j == fj
            a[on, fm.nb + f] = -sg[on] * fm.fric[t[on], f]
        a[np.arange(idx.size), fm.p + j] = -sg
        b = -sg * fm.y[t, j] + np.where(sg > 0, fm.e_hi[t, j], -fm.e_lo[t, j])
        if self.v_fixed is None:
            a[:, -1] = -self.w[j]
        else:
            b = b + self.w[j] * self.v_fixed
        return a, b

    def excess(self, z: FloatArray) -> FloatArray:
        fm = self.fm
        v = z[-1] if self.v_fixed is None else self.v_fixed
        r = fm.y - fm.predict(z[:fm.p]) - z[fm.p:fm.p + fm.n][None, :]
        wv = self.w[None, :] * v
        ex = np.stack([r - wv - fm.e_hi, -r - wv + fm.e_lo], axis=2)
        ex[~self.use] = -np.inf
        ex[:, ~self.joints] = -np.inf
        return ex.ravel()

    def residual(self, theta: FloatArray, c: FloatArray) -> FloatArray:
        return np.asarray(self.fm.y - self.fm.predict(theta) - c[None, :])


# --------------------------------------------------------------------------- level 2


@dataclass
class Level2:
    """Set-membership result: ``rho`` (n,) the noise bound used (N·m), ``rho_min`` (n,) the
    smallest one any parameter in the box explains the data with, ``lo``/``hi`` (p,) the
    tightest interval of every column over the feasible set, ``com`` per body (3, 2)
    (absolute COM in the body frame, m), ``lp_count`` linear programs solved."""

    rho: FloatArray
    rho_min: FloatArray
    lo: FloatArray
    hi: FloatArray
    com: list[FloatArray]
    inflation: float
    lp_count: int = 0
    working_rows: int = 0
    warnings: list[str] = field(default_factory=list)


def _initial_rows(fm: FilteredModel, use: BoolArray, theta: FloatArray, c: FloatArray,
                  per_joint: int = 60) -> set[int]:
    r = fm.y - fm.predict(theta) - c[None, :]
    idx = np.flatnonzero(use)
    out: set[int] = set()
    n = fm.n
    even = idx[np.linspace(0, idx.size - 1, min(idx.size, 120)).astype(int)]
    for j in range(n):
        rj = r[idx, j]
        k = min(per_joint, idx.size)
        top = idx[np.argpartition(-rj, k - 1)[:k]]
        bot = idx[np.argpartition(rj, k - 1)[:k]]
        out.update(((top * n + j) * 2).tolist())
        out.update(((bot * n + j) * 2 + 1).tolist())
        out.update(((even * n + j) * 2).tolist())
        out.update(((even * n + j) * 2 + 1).tolist())
    return out


NOISE_MODES = ("declared", "fit")


@dataclass(frozen=True)
class _LpData:
    """What every linear program of one level-2 phase shares (sent to a worker once):
    the row source, bounds, prior rows, the starting working set (each task grows its
    own copy, so the tasks are independent) and the tolerance."""

    source: SampleRows | None
    lb: FloatArray
    ub: FloatArray
    a_prior: FloatArray
    b_prior: FloatArray
    work: frozenset[int]
    tol: float
    fm: FilteredModel | None = None
    use: BoolArray | None = None


def _noise_lp(d: _LpData, job: tuple[int, str]) -> tuple[str, float, frozenset[int], int]:
    """Phase 1 for joint ``j``: the smallest noise bound (status, bound, working set, LPs)."""
    j, name = job
    assert d.fm is not None and d.use is not None
    n = d.fm.n
    only = np.zeros(n, dtype=bool)
    only[j] = True
    src = SampleRows(d.fm, d.use, np.ones(n), only)
    cobj = np.zeros(d.lb.shape[0])
    cobj[-1] = 1.0
    work = {r for r in d.work if (r // 2) % n == j}
    prob = Problem(cobj, src, d.lb, d.ub, d.a_prior, d.b_prior, work=work, tol=d.tol)
    sol = solve(prob, f"the noise bound of {name}")
    return sol.status, float(sol.z[-1]), frozenset(work), prob.lp_count


LP_GROUPS = 4
"""Level 2's bound LPs run in this many groups (tasks of the mapper); within a group they
share a working set that grows with each LP (the rows one bound needed usually bind the
next), so more groups cost more LP rounds and allow more workers. A fixed number: the
bounds do not depend on the mapper."""


def _bound_group(d: _LpData, jobs: list[tuple[FloatArray, str, int | None]]
                 ) -> tuple[list[float], int, frozenset[int]]:
    """A group of phase 3's bounds, ``min c z`` over the feasible set each, from the
    shared working set (values, LPs solved, the group's final working set)."""
    assert d.source is not None
    work = set(d.work)
    values, count = [], 0
    for cvec, what, norm in jobs:
        pr = Problem(cvec, d.source, d.lb, d.ub, d.a_prior, d.b_prior,
                     homogeneous_norm=norm, work=work, tol=d.tol)
        s = solve(pr, what)
        count += pr.lp_count
        if s.status != "optimal":
            raise CalibrationError(f"calibrate: {what}: the feasible set is empty (the "
                                   "declared box cannot explain the logs)")
        values.append(s.value)
    return values, count, frozenset(work)


def level2(fm: FilteredModel, use: BoolArray, theta0: FloatArray, c0: FloatArray,
           margin: float, noise: str = "declared",
           declared: tuple[FloatArray, FloatArray] | None = None,
           joints: tuple[str, ...] = (), mapper: Mapper = serial_map) -> Level2:
    """Tightest parameter intervals consistent with the data (set membership).

    ``noise="declared"``: the residual must lie in the filtered declared
    ``coulomb_extra + disturbance`` (``declared``: (lower, upper) (T, n), filtered) plus
    the slack: the true parameters are inside whenever the declared model holds.
    ``noise="fit"``: in ``c_j +- rho_j`` with ``rho_j`` the smallest bound any parameter
    of the box achieves, times ``1 + margin`` (tighter, no guarantee: the true noise may
    exceed it). ``mapper`` runs the independent LPs (each joint's noise bound, the
    :data:`LP_GROUPS` groups of parameter bounds; :mod:`iacli.calibration.mapper`).
    """
    n, p = fm.n, fm.p
    nz = p + n + 1
    a_pr, b_pr = fm.prior_rows()
    a_prior = np.concatenate([a_pr, np.zeros((a_pr.shape[0], n + 1))], axis=1)
    lb = np.array([col.lo for col in fm.columns] + [-np.inf] * n + [0.0])
    ub = np.array([col.hi for col in fm.columns] + [np.inf] * n + [np.inf])
    scale = float(np.abs(fm.y[use]).max()) + 1e-300
    tol = 1e-9 * scale
    lp_count = 0
    warnings: list[str] = []
    names = joints or tuple(f"joint {j}" for j in range(n))

    # 1. per joint, the smallest noise bound the model can explain the data with
    rho_min = np.zeros(n)
    init = frozenset(_initial_rows(fm, use, theta0, c0))
    phase1 = mapper(_noise_lp, [(j, names[j]) for j in range(n)],
                    _LpData(None, lb, ub, a_prior, b_pr, init, tol, fm, use))
    for j, (status, bound, _, count) in enumerate(phase1):
        lp_count += count
        if status != "optimal":
            raise CalibrationError(f"calibrate: {names[j]}: no parameter of the declared "
                                   "box explains the logs")
        rho_min[j] = bound
    work_all: set[int] = set().union(*(w for _, _, w, _ in phase1))
    every = np.ones(n, dtype=bool)
    inflation = 1.0
    if noise == "declared":
        if declared is None:
            raise ValueError("noise='declared' needs the declared bounds")
        # residual in [declared] + [e]: fold the declared bounds into the slack
        fm = dc_replace(fm, e_lo=fm.e_lo + declared[0], e_hi=fm.e_hi + declared[1])
        rho = np.zeros(n)
        lb[p:p + n] = 0.0
        ub[p:p + n] = 0.0
        fixed = SampleRows(fm, use, np.zeros(n), every, v_fixed=0.0)
        probe = Problem(np.zeros(nz), fixed, lb, ub, a_prior, b_pr, work=work_all, tol=tol)
        sol = solve(probe, "the feasible set")
        lp_count += probe.lp_count
        if sol.status != "optimal":
            half = 0.5 * (declared[1] - declared[0])[use].max(axis=0)
            short = [f"{names[j]} needs +-{rho_min[j]:.3g} N·m (declared +-{half[j]:.3g})"
                     for j in range(n) if rho_min[j] > half[j]]
            raise CalibrationError(
                "calibrate: no robot in the declared box explains the logs within the "
                "declared disturbance and coulomb_extra"
                + (": " + "; ".join(short) if short else " (jointly)")
                + ". Widen disturbance (or run with --noise fit), or check the logs for "
                "contacts")
    else:
        # the polytope with every joint's bound inflated by the margin; if the joints
        # together need more, one common factor lam >= 1 on top
        rho = rho_min * (1.0 + margin) + tol
        cobj = np.zeros(nz)
        cobj[-1] = 1.0
        src = SampleRows(fm, use, rho, every)
        prob = Problem(cobj, src, lb, ub, a_prior, b_pr, work=work_all, tol=tol)
        sol = solve(prob, "the common noise factor")
        lp_count += prob.lp_count
        lam = float(sol.z[-1])
        if lam > 1.0:
            inflation = lam * (1.0 + 1e-9)
            rho = rho * inflation
            warnings.append(f"the joints together need a {inflation:.4g}x larger noise "
                            "bound than each alone: used that")
        fixed = SampleRows(fm, use, rho, every, v_fixed=1.0)
    lo = np.array([col.lo for col in fm.columns])
    hi = np.array([col.hi for col in fm.columns])
    com: list[FloatArray] = [b.com.copy() for b in fm.bodies]

    jobs: list[tuple[FloatArray, str, int | None]] = []
    for k, col in enumerate(fm.columns):
        if col.lo == col.hi:
            continue
        for sign, side in ((1.0, "lower"), (-1.0, "upper")):
            cvec = np.zeros(nz)
            cvec[k] = sign
            jobs.append((cvec, f"the {side} bound of {col.name}", None))
    com_jobs: list[tuple[int, int]] = []
    for bi, b in enumerate(fm.bodies):
        if b.mass.lo <= 0:
            continue        # the COM is h / m: not bounded by an LP when m can be 0
        for a in range(3):
            if b.com[a, 0] == b.com[a, 1]:
                continue
            com_jobs.append((bi, a))
            for sign, side in ((1.0, "lower"), (-1.0, "upper")):
                cvec = np.zeros(nz)
                cvec[10 * bi + 1 + a] = sign
                jobs.append((cvec, f"the {side} bound of {b.name}.com.{'xyz'[a]}", 10 * bi))
    # LP_GROUPS groups of consecutive bounds, each from the probe's working set
    cuts = np.linspace(0, len(jobs), min(LP_GROUPS, len(jobs)) + 1).astype(int)
    groups = mapper(_bound_group, [jobs[a:b] for a, b in itertools.pairwise(cuts) if b > a],
                    _LpData(fixed, lb, ub, a_prior, b_pr, frozenset(work_all), tol))
    lp_count += sum(c for _, c, _ in groups)
    work_all.update(*(w for _, _, w in groups))
    values = iter(v for vs, _, _ in groups for v in vs)
    for col_k, col in enumerate(fm.columns):
        if col.lo == col.hi:
            continue
        lo[col_k] = max(col.lo, next(values))
        hi[col_k] = min(col.hi, -next(values))
    for bi, a in com_jobs:
        b = fm.bodies[bi]
        clo, chi = next(values), -next(values)
        com[bi][a] = [max(b.com[a, 0], clo), min(b.com[a, 1], chi)]
    # LP tolerances: step every bound outward by a tiny fraction of the prior width
    pad = 1e-7 * (np.array([c.hi - c.lo for c in fm.columns]) + np.abs(lo) + np.abs(hi))
    lo = np.maximum(np.array([c.lo for c in fm.columns]), lo - pad)
    hi = np.minimum(np.array([c.hi for c in fm.columns]), hi + pad)
    for bi, b in enumerate(fm.bodies):
        w = b.com[:, 1] - b.com[:, 0]
        com[bi][:, 0] = np.maximum(b.com[:, 0], com[bi][:, 0] - 1e-7 * w - 1e-12)
        com[bi][:, 1] = np.minimum(b.com[:, 1], com[bi][:, 1] + 1e-7 * w + 1e-12)
    return Level2(rho, rho_min, lo, hi, com, inflation, lp_count, len(work_all), warnings)
