"""Outward-rounded interval arithmetic on numpy arrays (inf-sup representation).

numpy computes in round-to-nearest. Every primitive here computes the endpoint
expressions in floating point and then moves each endpoint at least one ulp outward
(:func:`down`, :func:`up`). For a single operation ``x op y`` (IEEE 754, correctly
rounded) the exact real result lies within half an ulp of the computed one, so one ulp
outward encloses it: the returned interval always contains the exact set
``{x op y : x in [x], y in [y]}`` (checked against exact rationals in
``tests/test_interval.py``).

The FPU rounding mode is never changed (it is thread-global and unsafe around libm).

An :class:`IArray` holds two arrays ``lo`` and ``hi`` of the same shape. Vectors are
stored with their components on the last axis (shape ``(..., 3)``).
"""

from __future__ import annotations

from fractions import Fraction
from typing import Any, Union

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Operand = Union["IArray", FloatArray, float]

_NINF = -np.inf
_PINF = np.inf


# Rump, Zimmermann, Boldo, Melquiond, "Computing predecessor and successor in rounding to
# nearest", BIT 49 (2009), Alg. 2: in binary64 round-to-nearest, with phi = u (1 + 2u) and
# eta the smallest subnormal, fl(x + fl(fl(phi |x|) + eta)) >= succ(x) and
# fl(x - fl(fl(phi |x|) + eta)) <= pred(x). Four vectorised operations instead of
# np.nextafter, which is a per-element libm call ~8x slower here.
_PHI = 2.0**-53 + 2.0**-105
_ETA = 2.0**-1074


def down(x: FloatArray) -> FloatArray:
    """A float <= the predecessor of ``x`` (elementwise): an outward step for a lower bound.

    An overflowed ``+inf`` (``inf - inf`` is NaN) becomes ``-inf``: sound, if useless.
    """
    with np.errstate(invalid="ignore"):
        return np.fmax(x - (np.abs(x) * _PHI + _ETA), -np.inf)


def up(x: FloatArray) -> FloatArray:
    """A float >= the successor of ``x`` (elementwise): an outward step for an upper bound.

    An overflowed ``-inf`` becomes ``+inf``.
    """
    with np.errstate(invalid="ignore"):
        return np.fmin(x + (np.abs(x) * _PHI + _ETA), np.inf)


class IArray:
    """An array of closed intervals ``[lo, hi]`` with outward-rounded operations.

    Supported: ``+``, ``-`` (binary and unary), ``*`` with another :class:`IArray` or a
    point array/float (broadcasting as numpy does), indexing along any axis.
    """

    __slots__ = ("hi", "lo")
    # make ``ndarray op IArray`` defer to our reflected operators instead of building an
    # object array elementwise
    __array_ufunc__ = None

    def __init__(self, lo: FloatArray | float, hi: FloatArray | float | None = None) -> None:
        lo_a = np.asarray(lo, dtype=np.float64)
        self.lo: FloatArray = lo_a
        self.hi: FloatArray = lo_a if hi is None else np.asarray(hi, dtype=np.float64)

    @staticmethod
    def point(x: FloatArray | float) -> IArray:
        """A degenerate interval array ``[x, x]`` (exact: no widening)."""
        a = np.asarray(x, dtype=np.float64)
        return IArray(a, a)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(np.broadcast_shapes(self.lo.shape, self.hi.shape))

    @property
    def mid(self) -> FloatArray:
        return 0.5 * (self.lo + self.hi)

    @property
    def rad(self) -> FloatArray:
        return 0.5 * (self.hi - self.lo)

    def __getitem__(self, key: Any) -> IArray:
        return IArray(self.lo[key], self.hi[key])

    def __neg__(self) -> IArray:
        return IArray(-self.hi, -self.lo)

    def __add__(self, other: Operand) -> IArray:
        if isinstance(other, IArray):
            return IArray(down(self.lo + other.lo), up(self.hi + other.hi))
        o = np.asarray(other, dtype=np.float64)
        return IArray(down(self.lo + o), up(self.hi + o))

    __radd__ = __add__

    def __sub__(self, other: Operand) -> IArray:
        if isinstance(other, IArray):
            return IArray(down(self.lo - other.hi), up(self.hi - other.lo))
        o = np.asarray(other, dtype=np.float64)
        return IArray(down(self.lo - o), up(self.hi - o))

    def __rsub__(self, other: Operand) -> IArray:
        return (-self) + other

    def __mul__(self, other: Operand) -> IArray:
        if isinstance(other, IArray):
            p1 = self.lo * other.lo
            p2 = self.lo * other.hi
            p3 = self.hi * other.lo
            p4 = self.hi * other.hi
            lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
            hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
            return IArray(down(lo), up(hi))
        o = np.asarray(other, dtype=np.float64)
        p1 = self.lo * o
        p2 = self.hi * o
        return IArray(down(np.minimum(p1, p2)), up(np.maximum(p1, p2)))

    __rmul__ = __mul__

    def contains(self, x: FloatArray | float) -> NDArray[np.bool_]:
        """Elementwise ``lo <= x <= hi``."""
        return (self.lo <= x) & (x <= self.hi)


def stack(items: list[IArray], axis: int = -1) -> IArray:
    """Stack interval arrays along a new axis (like ``np.stack``)."""
    return IArray(
        np.stack([np.broadcast_to(i.lo, i.shape) for i in items], axis=axis),
        np.stack([np.broadcast_to(i.hi, i.shape) for i in items], axis=axis),
    )


def isum(items: list[IArray]) -> IArray:
    """Outward-rounded sum of a list of interval arrays (rounded after each addition)."""
    acc = items[0]
    for it in items[1:]:
        acc = acc + it
    return acc


def cross(a: IArray, b: IArray | FloatArray) -> IArray:
    """Interval cross product ``a x b`` over the last axis (length 3)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    if isinstance(b, IArray):
        bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
        return stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])
    pb = np.asarray(b)
    px, py, pz = pb[..., 0], pb[..., 1], pb[..., 2]
    return stack([ay * pz - az * py, az * px - ax * pz, ax * py - ay * px])


def pcross(a: FloatArray, b: IArray) -> IArray:
    """Cross product of a point vector ``a`` with an interval vector ``b``."""
    return -cross(b, a)


def matvec(m: FloatArray, x: IArray) -> IArray:
    """Point matrix (shape ``(..., 3, 3)``) times interval vector (``(..., 3)``)."""
    rows = []
    for i in range(3):
        rows.append(isum([x[..., k] * m[..., i, k] for k in range(3)]))
    return stack(rows)


def matTvec(m: FloatArray, x: IArray) -> IArray:
    """Transpose of a point matrix times an interval vector: ``m^T x``."""
    rows = []
    for i in range(3):
        rows.append(isum([x[..., k] * m[..., k, i] for k in range(3)]))
    return stack(rows)


def idiv_pos(a: IArray, b: IArray) -> IArray:
    """``a / b`` for an interval ``b`` with ``b.lo > 0`` (checked by the caller)."""
    q1 = a.lo / b.lo
    q2 = a.lo / b.hi
    q3 = a.hi / b.lo
    q4 = a.hi / b.hi
    lo = np.minimum(np.minimum(q1, q2), np.minimum(q3, q4))
    hi = np.maximum(np.maximum(q1, q2), np.maximum(q3, q4))
    return IArray(down(lo), up(hi))


def sign_interval(x: IArray) -> IArray:
    """The set ``{sgn(v) : v in [x]}`` hulled: 1 if ``lo > 0``, -1 if ``hi < 0``, else [-1, 1].

    An interval that touches or contains 0 (including ``[0, 0]``) gives ``[-1, 1]``:
    at zero velocity static friction can take any value in ``[-F_c, F_c]``.
    """
    lo = np.where(x.lo > 0.0, 1.0, -1.0)
    hi = np.where(x.hi < 0.0, -1.0, 1.0)
    return IArray(lo, hi)


# Unit roundoff of IEEE double precision.
UNIT_ROUNDOFF = 2.0**-53


def gamma(k: int) -> float:
    """Higham's ``gamma_k = k u / (1 - k u)``, rounded up (bounds k rounding errors)."""
    ku = k * UNIT_ROUNDOFF
    return float(up(np.float64(ku / (1.0 - ku)) * (1.0 + 4 * UNIT_ROUNDOFF)))


def widen(lo: FloatArray, hi: FloatArray, margin: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Move ``lo`` down and ``hi`` up by ``margin`` (>= 0), with outward rounding."""
    return down(lo - margin), up(hi + margin)


def exact_down(x: Fraction) -> float:
    """Largest float <= the rational ``x`` (for box endpoints derived at load time)."""
    f = float(x)
    return f if Fraction(f) <= x else float(np.nextafter(f, -np.inf))


def exact_up(x: Fraction) -> float:
    """Smallest float >= the rational ``x``."""
    f = float(x)
    return f if Fraction(f) >= x else float(np.nextafter(f, np.inf))
