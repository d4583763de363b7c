"""Linear programs over very many rows, by constraint generation (HiGHS via scipy).

A calibration LP has one pair of rows per sample and joint (10^5-10^6) but few variables
(tens), and only a few hundred rows are active at the optimum. :func:`solve` keeps a
working set of rows, solves the LP on it with HiGHS, adds the rows the solution violates
(most violated first) and repeats until no row outside the working set is violated by
more than ``tol`` (rows inside it hold to HiGHS's own tolerance, 1e-9 after its scaling):
the result is then optimal for the full LP. The working set is shared across calls (the polytope is
the same; only the objective changes).

A *row source* gives the rows ``A z <= b`` implicitly: :meth:`RowSource.rows` for a subset
and :meth:`RowSource.excess` (``A z - b`` for every row) to find violations.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from iacli.errors import IacliError

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

HIGHS_OPTIONS = {"primal_feasibility_tolerance": 1e-9, "dual_feasibility_tolerance": 1e-9}


class CalibrationError(IacliError):
    """The calibration cannot be done with these logs and this config (e.g. the data
    contradict the declared box), or an LP failed; the message says which."""


class RowSource(Protocol):
    """Rows ``A z <= b`` of an LP, given implicitly."""

    @property
    def size(self) -> int: ...

    def rows(self, idx: IntArray) -> tuple[FloatArray, FloatArray]:
        """``A[idx]`` (k, nz) and ``b[idx]`` (k,)."""
        ...

    def excess(self, z: FloatArray) -> FloatArray:
        """``A z - b`` for every row, (size,); ``-inf`` for rows not in use."""
        ...


@dataclass
class DenseRows:
    """An explicit ``A`` (R, nz), ``b`` (R,) (``use`` (R,) False: row ignored)."""

    a: FloatArray
    b: FloatArray
    use: NDArray[np.bool_] | None = None

    @property
    def size(self) -> int:
        return int(self.b.shape[0])

    def rows(self, idx: IntArray) -> tuple[FloatArray, FloatArray]:
        return self.a[idx], self.b[idx]

    def excess(self, z: FloatArray) -> FloatArray:
        e = np.asarray(self.a @ z - self.b)
        if self.use is not None:
            e[~self.use] = -np.inf
        return e


@dataclass
class Problem:
    """``min c z`` s.t. source rows, ``a_ub z <= b_ub``, ``a_eq z = b_eq``, bounds.

    ``homogeneous_norm``: solve the Charnes-Cooper transform of the linear-fractional
    objective ``min (c z) / z[k]`` (``z[k] > 0`` on the feasible set) for ``k`` this index.
    """

    c: FloatArray
    source: RowSource
    lb: FloatArray
    ub: FloatArray
    a_ub: FloatArray | None = None
    b_ub: FloatArray | None = None
    homogeneous_norm: int | None = None
    work: set[int] = field(default_factory=set)
    tol: float = 1e-9
    batch: int = 400
    max_rounds: int = 60
    lp_count: int = 0


@dataclass(frozen=True)
class Solution:
    status: str          # "optimal" or "infeasible"
    z: FloatArray
    value: float
    rounds: int


def _linprog(c: FloatArray, a: FloatArray | None, b: FloatArray | None,
             a_eq: FloatArray | None, b_eq: FloatArray | None,
             bounds: list[tuple[float | None, float | None]]) -> tuple[int, FloatArray, str]:
    from scipy.optimize import linprog

    res = linprog(c, A_ub=a, b_ub=b, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs",
                  options=HIGHS_OPTIONS)
    x = np.asarray(res.x, float) if res.x is not None else np.full(len(c), np.nan)
    return int(res.status), x, str(res.message)


def solve(p: Problem, what: str) -> Solution:
    """Solve ``p`` to optimality over every source row (``what`` names it in errors)."""
    nz = p.c.shape[0]
    work = p.work
    rounds = 0
    while True:
        rounds += 1
        idx = np.fromiter(sorted(work), dtype=np.int64, count=len(work))
        a_w, b_w = p.source.rows(idx) if idx.size else (np.zeros((0, nz)), np.zeros(0))
        blocks_a = [a_w] + ([p.a_ub] if p.a_ub is not None else [])
        blocks_b = [b_w] + ([p.b_ub] if p.b_ub is not None else [])
        a_all = np.concatenate(blocks_a)
        b_all = np.concatenate(blocks_b)
        p.lp_count += 1
        if p.homogeneous_norm is None:
            bounds = [(None if not np.isfinite(lo) else float(lo),
                       None if not np.isfinite(hi) else float(hi))
                      for lo, hi in zip(p.lb, p.ub, strict=True)]
            status, z, msg = _linprog(p.c, a_all if a_all.size else None,
                                      b_all if a_all.size else None, None, None, bounds)
            t = 1.0
        else:
            # variables (y, t): A y - b t <= 0, bounds as rows, y[k] = 1, t >= 0
            rows = [np.concatenate([a_all, -b_all[:, None]], axis=1)]
            for i in range(nz):
                e = np.zeros(nz + 1)
                if np.isfinite(p.ub[i]):
                    e[i], e[nz] = 1.0, -p.ub[i]
                    rows.append(e[None].copy())
                if np.isfinite(p.lb[i]):
                    e[:] = 0.0
                    e[i], e[nz] = -1.0, p.lb[i]
                    rows.append(e[None].copy())
            a_h = np.concatenate(rows)
            a_eq = np.zeros((1, nz + 1))
            a_eq[0, p.homogeneous_norm] = 1.0
            bounds_h: list[tuple[float | None, float | None]] = [(None, None)] * nz + [(0, None)]
            status, yt, msg = _linprog(np.concatenate([p.c, [0.0]]), a_h, np.zeros(len(a_h)),
                                       a_eq, np.ones(1), bounds_h)
            t = float(yt[nz])
            z = yt[:nz] / t if t > 0 else np.full(nz, np.nan)
        if status == 2:
            return Solution("infeasible", z, np.nan, rounds)
        if status != 0 or not np.all(np.isfinite(z)):
            raise CalibrationError(f"calibrate: the linear program for {what} failed "
                                   f"(HiGHS: {msg})")
        ex = p.source.excess(z)
        bad = np.flatnonzero(ex > p.tol)
        if bad.size:
            # rows already in the working set are violated only within HiGHS's own
            # tolerance: not new information
            bad = bad[~np.isin(bad, idx)]
        if bad.size == 0:
            value = float(p.c @ z)
            if p.homogeneous_norm is not None:
                value /= float(z[p.homogeneous_norm])
            return Solution("optimal", z, value, rounds)
        if rounds >= p.max_rounds:
            raise CalibrationError(f"calibrate: the linear program for {what} did not "
                                   f"converge in {rounds} rounds ({bad.size} rows violated)")
        if bad.size > p.batch:
            bad = bad[np.argpartition(-ex[bad], p.batch)[:p.batch]]
        work.update(bad.tolist())
