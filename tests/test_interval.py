"""Exact-rational checks of every primitive of :mod:`iacli.dynamics.interval`.

Every test draws random operands over the whole double range (1e-300..1e300 and beyond,
mixed signs, signed zeros, subnormals, values near overflow, small integers, narrow and
degenerate intervals), evaluates the primitive vectorised in numpy and compares the float
results with the exact rational range of the operation:

* ``+``, ``-``, ``*``, ``/``: the exact extremes of the endpoint combinations;
* ``cross``, ``pcross``, ``matvec``, ``matTvec``, ``isum``: exact interval arithmetic in
  rationals. Every variable occurs once in each component, so this is the exact hull of
  the range set; the outward-rounded result must contain it (it may be wider).

Exact arithmetic. Every finite double is an integer multiple of ``2^-1074``, so every
value here (a double, a product of two doubles, sums of such) is an integer over the
common denominator ``2^-1074`` or ``2^-2148``: the tests compute with these integer
numerators (Python ints, in numpy object arrays so the loops run in C). That is rational
arithmetic with a fixed power-of-two denominator, i.e. exactly what
:class:`fractions.Fraction` would compute, only ~50x faster;
:func:`test_integer_encoding_is_fraction_exact` checks the encoding against ``Fraction``.
Division, ``sign_interval`` and ``gamma`` use ``Fraction`` directly.

Each test asserts 0 misses and prints how many bounds were checked (``pytest -s``).
Negative controls run the same computations without the outward step and assert that
they DO miss the exact range in many cases, so these tests are able to fail.
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Any

import numpy as np
import pytest

from iacli.dynamics.exact import error_budget_k
from iacli.dynamics.interval import (
    UNIT_ROUNDOFF,
    IArray,
    cross,
    gamma,
    idiv_pos,
    isum,
    matTvec,
    matvec,
    pcross,
    sign_interval,
    widen,
)

N = 20000  # random cases per scalar primitive
NV = 10000  # random vector cases (3 components each: 30000 component cases)
SEED = 20240611
ObjArray = Any  # numpy object array of Python ints

# --------------------------------------------------------------------------- generators


def rand_floats(rng: np.random.Generator, shape: tuple[int, ...] | int) -> np.ndarray:
    """Finite doubles of every kind, mixed."""
    shape = (shape,) if isinstance(shape, int) else shape
    kind = rng.integers(0, 12, shape)
    sign = np.where(rng.random(shape) < 0.5, -1.0, 1.0)
    mant = rng.uniform(1.0, 2.0, shape)
    out = np.empty(shape)
    # wide range: 2^-1000 .. 2^1000  (~1e-301 .. 1e301)
    wide = sign * np.ldexp(mant, rng.integers(-1000, 1001, shape))
    # moderate magnitudes, where most real computations live
    moderate = sign * np.ldexp(mant, rng.integers(-30, 31, shape))
    # subnormals
    sub = sign * np.ldexp(rng.integers(1, 2**52, shape).astype(np.float64), -1074)
    # near the overflow threshold (sums and products overflow)
    huge = sign * np.ldexp(mant, rng.integers(1000, 1024, shape))
    # small integers and powers of two (exact products: the outward step is not needed)
    small_int = sign * rng.integers(0, 1000, shape).astype(np.float64)
    pow2 = sign * np.ldexp(1.0, rng.integers(-1074, 1024, shape))
    zeros = np.where(rng.random(shape) < 0.5, -0.0, 0.0)
    # tiny normals around the subnormal threshold
    tiny = sign * np.ldexp(mant, rng.integers(-1030, -1000, shape))
    choices = [wide, wide, wide, moderate, moderate, sub, huge, small_int, pow2, zeros,
               tiny, moderate]
    for k, arr in enumerate(choices):
        out[kind == k] = arr[kind == k]
    assert np.all(np.isfinite(out))
    return out


def rand_interval(rng: np.random.Generator, shape: tuple[int, ...] | int) -> IArray:
    """Random intervals: wide, narrow (a few ulps), degenerate, straddling zero."""
    shape = (shape,) if isinstance(shape, int) else shape
    a = rand_floats(rng, shape)
    b = rand_floats(rng, shape)
    kind = rng.integers(0, 5, shape)
    # degenerate
    b = np.where(kind == 0, a, b)
    # a few ulps wide
    steps = rng.integers(1, 8, shape)
    near = a.copy()
    for s in range(1, 8):
        near = np.where(steps >= s, np.nextafter(near, np.inf), near)
    b = np.where(kind == 1, near, b)
    # relative width ~1e-3 (may overflow to inf near the top: then use a)
    with np.errstate(over="ignore"):
        rel = a * (1.0 + rng.uniform(-1e-3, 1e-3, shape))
    rel = np.where(np.isfinite(rel), rel, a)
    b = np.where(kind == 2, rel, b)
    # straddling zero: [-|a|, |b|]
    a = np.where(kind == 3, -np.abs(a), a)
    b = np.where(kind == 3, np.abs(b), b)
    return IArray(np.minimum(a, b), np.maximum(a, b))


# --------------------------------------------------------------------------- exact helpers

E1 = 1074
P1 = 2**E1          # a double times P1 is an integer
BIG = 2**6000       # beyond every exact value used here (|x| < 2^4300 at scale 2^-2148)


def _f2i(v: float) -> int:
    n, d = float(v).as_integer_ratio()
    return n * (P1 // d)


_to_int = np.frompyfunc(_f2i, 1, 1)


def X(a: np.ndarray) -> ObjArray:
    """Exact integer numerators (scale 2^-1074) of finite doubles, elementwise."""
    a = np.asarray(a, dtype=np.float64)
    assert np.all(np.isfinite(a))
    return _to_int(a)


def _bound(a: np.ndarray, lower: bool, degree: int) -> ObjArray:
    """Float bounds -> integers at scale 2^(-1074*degree); inf -> +-BIG; NaN -> failing."""
    a = np.asarray(a, dtype=np.float64)
    fin = np.isfinite(a)
    out = np.empty(a.shape, dtype=object)
    out[fin] = _to_int(a[fin]) * (P1 ** (degree - 1)) if degree > 1 else _to_int(a[fin])
    out[a == np.inf] = BIG
    out[a == -np.inf] = -BIG
    out[np.isnan(a)] = BIG if lower else -BIG
    return out


def omin(*xs: ObjArray) -> ObjArray:
    acc = xs[0]
    for x in xs[1:]:
        acc = np.minimum(acc, x)
    return acc


def omax(*xs: ObjArray) -> ObjArray:
    acc = xs[0]
    for x in xs[1:]:
        acc = np.maximum(acc, x)
    return acc


class EI:
    """Exact interval arrays: integer numerators lo/hi at scale 2^(-1074 * degree)."""

    def __init__(self, lo: ObjArray, hi: ObjArray, degree: int, point: bool = False) -> None:
        self.lo, self.hi, self.degree, self.point = lo, hi, degree, point

    @staticmethod
    def of(x: IArray) -> EI:
        return EI(X(x.lo), X(x.hi), 1)

    @staticmethod
    def pt(p: np.ndarray) -> EI:
        v = X(p)
        return EI(v, v, 1, point=True)

    def __getitem__(self, k: Any) -> EI:
        return EI(self.lo[k], self.hi[k], self.degree, self.point)

    def __add__(self, o: EI) -> EI:
        assert self.degree == o.degree
        return EI(self.lo + o.lo, self.hi + o.hi, self.degree)

    def __sub__(self, o: EI) -> EI:
        assert self.degree == o.degree
        return EI(self.lo - o.hi, self.hi - o.lo, self.degree)

    def __mul__(self, o: EI) -> EI:
        if o.point or self.point:  # interval times a point: two products suffice
            a, s = (self, o.lo) if o.point else (o, self.lo)
            p1, p2 = a.lo * s, a.hi * s
            return EI(np.minimum(p1, p2), np.maximum(p1, p2), self.degree + o.degree)
        p = (self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi)
        return EI(omin(*p), omax(*p), self.degree + o.degree)


def _fmt(v: Fraction) -> str:
    try:
        return repr(float(v))
    except OverflowError:
        return ("-" if v < 0 else "") + "(beyond the double range)"


def count_misses(name: str, res_lo: np.ndarray, res_hi: np.ndarray, ex: EI) -> int:
    """Assert-free: number of cases whose float result does not contain the exact range;
    prints the count of checked bounds and the first misses."""
    rl = _bound(res_lo, True, ex.degree)
    rh = _bound(res_hi, False, ex.degree)
    ok_lo = np.asarray(rl <= ex.lo, dtype=bool)
    ok_hi = np.asarray(rh >= ex.hi, dtype=bool)
    bad = ~(ok_lo & ok_hi)
    nb = int(bad.sum())
    print(f"{name}: {2 * bad.size} bounds checked ({bad.size} cases), {nb} misses")
    for idx in list(zip(*np.nonzero(bad), strict=True))[:5]:
        sc = Fraction(1, P1**ex.degree)
        print(f"   miss at {tuple(int(i) for i in idx)}: result [{res_lo[idx]!r}, "
              f"{res_hi[idx]!r}] vs exact [{_fmt(ex.lo[idx] * sc)}, "
              f"{_fmt(ex.hi[idx] * sc)}] (lo ok {ok_lo[idx]}, hi ok {ok_hi[idx]})")
    return nb


def check(name: str, res: IArray | tuple[np.ndarray, np.ndarray], ex: EI) -> None:
    lo, hi = (res.lo, res.hi) if isinstance(res, IArray) else res
    lo, hi = np.broadcast_arrays(np.asarray(lo), np.asarray(hi))
    assert lo.shape == ex.lo.shape
    assert count_misses(name, lo, hi, ex) == 0


def test_integer_encoding_is_fraction_exact() -> None:
    """The integer numerators are exactly Fraction(float) * 2^1074, products included."""
    rng = np.random.default_rng(SEED)
    a, b = rand_floats(rng, 3000), rand_floats(rng, 3000)
    xa, xb = X(a), X(b)
    for k in range(3000):
        fa, fb = Fraction(a[k]), Fraction(b[k])
        assert Fraction(xa[k], P1) == fa
        assert Fraction(xa[k] * xb[k], P1**2) == fa * fb
        assert Fraction(xa[k] * P1 + xb[k] * P1 - xa[k] * xb[k], P1**2) == fa + fb - fa * fb
    # the bound encoding of infinities and NaN
    enc = _bound(np.array([np.inf, -np.inf, np.nan, 1.5]), True, 2)
    assert list(enc) == [BIG, -BIG, BIG, 3 * P1**2 // 2]


# --------------------------------------------------------------------------- + and -


def _pairs(rng: np.random.Generator) -> tuple[IArray, IArray]:
    x = rand_interval(rng, N)
    y = rand_interval(rng, N)
    # a quarter of the cases: y close to -x (cancellation in x + y, sums of huge values)
    sel = rng.random(N) < 0.25
    fac = 1.0 + rng.uniform(-1e-6, 1e-6, N)
    with np.errstate(over="ignore"):
        ylo = np.where(sel, -x.hi * fac, y.lo)
        yhi = np.where(sel, -x.lo * fac, y.hi)
    ok = np.isfinite(ylo) & np.isfinite(yhi)
    ylo, yhi = np.where(ok, ylo, y.lo), np.where(ok, yhi, y.hi)
    return x, IArray(np.minimum(ylo, yhi), np.maximum(ylo, yhi))


def test_add_interval_interval() -> None:
    x, y = _pairs(np.random.default_rng(SEED + 1))
    with np.errstate(over="ignore"):
        r = x + y
    check("interval + interval", r, EI.of(x) + EI.of(y))


def test_sub_interval_interval() -> None:
    x, y = _pairs(np.random.default_rng(SEED + 2))
    y = -y  # so x - y cancels where x + y did above
    with np.errstate(over="ignore"):
        r = x - y
    check("interval - interval", r, EI.of(x) - EI.of(y))


def test_unary_minus_is_exact() -> None:
    x = rand_interval(np.random.default_rng(SEED + 3), N)
    r = -x
    ex = EI.of(x)
    check("-interval", r, EI(-ex.hi, -ex.lo, 1))
    # negation is exact: no widening at all
    assert np.array_equal(r.lo, -x.hi) and np.array_equal(r.hi, -x.lo)


def test_add_sub_mul_point_array_right() -> None:
    """interval + array, interval - array, interval * array (the point on the right)."""
    rng = np.random.default_rng(SEED + 4)
    x = rand_interval(rng, N)
    p = rand_floats(rng, N)
    # cancellation cases
    sel = rng.random(N) < 0.25
    p = np.where(sel, -x.lo * (1.0 + rng.uniform(-1e-9, 1e-9, N)), p)
    p = np.where(np.isfinite(p), p, 1.0)
    with np.errstate(over="ignore", under="ignore"):
        ra, rs, rm = x + p, x - p, x * p
    ex, ep = EI.of(x), EI.pt(p)
    check("interval + point array", ra, ex + ep)
    check("interval - point array", rs, ex - ep)
    check("interval * point array", rm, ex * ep)


M_LEFT = 2000  # scalars on the left; each against a vector of N // M_LEFT intervals


@pytest.mark.parametrize("scalar_type", [float, np.float64])
def test_point_scalar_left(scalar_type: type) -> None:
    """scalar + interval, scalar - interval, scalar * interval (__radd__/__rsub__/__rmul__)."""
    rng = np.random.default_rng(SEED + 5)
    per = N // M_LEFT
    x = rand_interval(rng, (M_LEFT, per))
    s = rand_floats(rng, M_LEFT)
    out = {op: (np.empty((M_LEFT, per)), np.empty((M_LEFT, per))) for op in "+-*"}
    with np.errstate(over="ignore", under="ignore"):
        for i in range(M_LEFT):
            si = scalar_type(s[i])
            xi = x[i]
            for op, r in (("+", si + xi), ("-", si - xi), ("*", si * xi)):
                assert isinstance(r, IArray), (scalar_type, op, type(r))
                out[op][0][i], out[op][1][i] = r.lo, r.hi
    ex = EI.of(x)
    es = EI.pt(np.repeat(s[:, None], per, axis=1))
    name = scalar_type.__name__
    check(f"{name} + interval", out["+"], es + ex)
    check(f"{name} - interval", out["-"], es - ex)
    check(f"{name} * interval", out["*"], es * ex)


def test_point_array_left() -> None:
    """ndarray + interval, ndarray - interval, ndarray * interval must give an IArray.

    Without ``__array_ufunc__ = None`` (or an ``__array_priority__``) on IArray, numpy's
    ``ndarray.__add__`` does not defer to ``IArray.__radd__``: it wraps the IArray as a
    0-d object and broadcasts, returning an object array whose element ``k`` is the whole
    interval array combined with ``p[k]`` (an outer operation, silently wrong).
    """
    rng = np.random.default_rng(SEED + 6)
    x = rand_interval(rng, 1000)
    p = rand_floats(rng, 1000)
    ex, ep = EI.of(x), EI.pt(p)
    with np.errstate(over="ignore", under="ignore"):
        results = {"+": p + x, "-": p - x, "*": p * x}  # type: ignore[operator]
    for name, r in results.items():
        assert isinstance(r, IArray), (
            f"ndarray {name} IArray returned {type(r).__name__} of dtype "
            f"{getattr(r, 'dtype', None)} and shape {getattr(r, 'shape', None)}, not an "
            f"IArray (IArray lacks __array_ufunc__ = None)")
    check("point array + interval", results["+"], ep + ex)
    check("point array - interval", results["-"], ep - ex)
    check("point array * interval", results["*"], ep * ex)


# --------------------------------------------------------------------------- *


def test_mul_interval_interval() -> None:
    rng = np.random.default_rng(SEED + 7)
    x, y = rand_interval(rng, N), rand_interval(rng, N)
    with np.errstate(over="ignore", under="ignore"):
        r = x * y
    check("interval * interval", r, EI.of(x) * EI.of(y))


def test_mul_point_interval_reflected() -> None:
    rng = np.random.default_rng(SEED + 8)
    x = rand_interval(rng, N)
    p = rand_floats(rng, N)
    with np.errstate(over="ignore", under="ignore"):
        r = x.__rmul__(p)  # point * interval through the reflected operator
    check("point * interval (__rmul__)", r, EI.pt(p) * EI.of(x))


def test_negative_control_mul_without_outward_rounding() -> None:
    """Plain round-to-nearest min/max of the 4 endpoint products misses the exact range."""
    rng = np.random.default_rng(SEED + 7)
    x, y = rand_interval(rng, N), rand_interval(rng, N)
    with np.errstate(over="ignore", under="ignore"):
        p = [x.lo * y.lo, x.lo * y.hi, x.hi * y.lo, x.hi * y.hi]
    lo = np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3]))
    hi = np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3]))
    misses = count_misses("NEGATIVE CONTROL interval * interval without the outward step",
                          lo, hi, EI.of(x) * EI.of(y))
    assert misses > 0.1 * N, misses


# --------------------------------------------------------------------------- vectors


def ecross(a: EI, b: EI) -> EI:
    """Exact interval cross product over the last axis."""
    comps = [a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
             a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
             a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]]
    return EI(np.stack([c.lo for c in comps], -1), np.stack([c.hi for c in comps], -1), 2)


def test_cross_interval_interval() -> None:
    rng = np.random.default_rng(SEED + 9)
    a, b = rand_interval(rng, (NV, 3)), rand_interval(rng, (NV, 3))
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        r = cross(a, b)
    assert r.shape == (NV, 3)
    check("cross(interval, interval)", r, ecross(EI.of(a), EI.of(b)))


def test_cross_interval_point_and_pcross() -> None:
    rng = np.random.default_rng(SEED + 10)
    a = rand_interval(rng, (NV, 3))
    p = rand_floats(rng, (NV, 3))
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        r1 = cross(a, p)   # interval x point
        r2 = pcross(p, a)  # point x interval
    ea, ep = EI.of(a), EI.pt(p)
    check("cross(interval, point)", r1, ecross(ea, ep))
    check("pcross(point, interval)", r2, ecross(ep, ea))


def test_negative_control_cross_without_outward_rounding() -> None:
    """The cross product's endpoint formulas in plain round-to-nearest miss the hull."""
    rng = np.random.default_rng(SEED + 9)
    a, b = rand_interval(rng, (NV, 3)), rand_interval(rng, (NV, 3))

    def pmul(xl: np.ndarray, xh: np.ndarray, yl: np.ndarray,
             yh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ps = [xl * yl, xl * yh, xh * yl, xh * yh]
        return (np.minimum(np.minimum(ps[0], ps[1]), np.minimum(ps[2], ps[3])),
                np.maximum(np.maximum(ps[0], ps[1]), np.maximum(ps[2], ps[3])))

    lo, hi = np.empty((NV, 3)), np.empty((NV, 3))
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        for c, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):
            p_l, p_h = pmul(a.lo[:, i], a.hi[:, i], b.lo[:, j], b.hi[:, j])
            q_l, q_h = pmul(a.lo[:, j], a.hi[:, j], b.lo[:, i], b.hi[:, i])
            lo[:, c], hi[:, c] = p_l - q_h, p_h - q_l
    misses = count_misses("NEGATIVE CONTROL cross without the outward step", lo, hi,
                          ecross(EI.of(a), EI.of(b)))
    assert misses > 0.1 * NV, misses


def _rand_matrix(rng: np.random.Generator, n: int) -> np.ndarray:
    m = rand_floats(rng, (n, 3, 3))
    # a third of the cases: a rotation-like matrix (entries in [-1, 1])
    sel = rng.random(n) < 0.33
    m[sel] = rng.uniform(-1.0, 1.0, (int(sel.sum()), 3, 3))
    return m


@pytest.mark.parametrize("transpose", [False, True])
def test_matvec_and_matTvec(transpose: bool) -> None:
    rng = np.random.default_rng(SEED + 11 + int(transpose))
    m = _rand_matrix(rng, NV)
    x = rand_interval(rng, (NV, 3))
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        r = matTvec(m, x) if transpose else matvec(m, x)
    assert r.shape == (NV, 3)
    ex = EI.of(x)
    rows = []
    for i in range(3):
        terms = [ex[..., j] * EI.pt(m[:, j, i] if transpose else m[:, i, j])
                 for j in range(3)]
        rows.append(terms[0] + terms[1] + terms[2])
    want = EI(np.stack([r_.lo for r_ in rows], -1), np.stack([r_.hi for r_ in rows], -1), 2)
    check("matTvec(point, interval)" if transpose else "matvec(point, interval)", r, want)


def test_isum() -> None:
    rng = np.random.default_rng(SEED + 13)
    nterms = 7
    xs = [rand_interval(rng, N) for _ in range(nterms)]
    # make partial sums cancel in some cases
    sel = rng.random(N) < 0.3
    xs[1] = IArray(np.where(sel, -xs[0].hi, xs[1].lo), np.where(sel, -xs[0].lo, xs[1].hi))
    with np.errstate(over="ignore", invalid="ignore"):
        r = isum(xs)
    acc = EI.of(xs[0])
    for x in xs[1:]:
        acc = acc + EI.of(x)
    check(f"isum of {nterms} intervals", r, acc)


# --------------------------------------------------------------------------- others


def test_idiv_pos() -> None:
    rng = np.random.default_rng(SEED + 14)
    a = rand_interval(rng, N)
    b = rand_interval(rng, N)
    blo, bhi = np.abs(b.lo), np.abs(b.hi)
    blo, bhi = np.minimum(blo, bhi), np.maximum(blo, bhi)
    blo = np.where(blo == 0.0, 5e-324, blo)
    b = IArray(blo, np.maximum(bhi, blo))
    assert np.all(b.lo > 0)
    with np.errstate(over="ignore", under="ignore"):
        r = idiv_pos(a, b)
    misses = 0
    for k in range(N):
        alo, ahi = Fraction(a.lo[k]), Fraction(a.hi[k])
        bl, bh = Fraction(b.lo[k]), Fraction(b.hi[k])
        qs = (alo / bl, alo / bh, ahi / bl, ahi / bh)
        lo_ok = r.lo[k] == -np.inf or (r.lo[k] != np.inf and Fraction(r.lo[k]) <= min(qs))
        hi_ok = r.hi[k] == np.inf or (r.hi[k] != -np.inf and Fraction(r.hi[k]) >= max(qs))
        if not (lo_ok and hi_ok):
            misses += 1
            print(f"   miss {k}: {a.lo[k]!r}..{a.hi[k]!r} / {b.lo[k]!r}..{b.hi[k]!r} -> "
                  f"[{r.lo[k]!r}, {r.hi[k]!r}]")
    print(f"idiv_pos: {2 * N} bounds checked ({N} cases), {misses} misses")
    assert misses == 0


def test_sign_interval() -> None:
    rng = np.random.default_rng(SEED + 15)
    x = rand_interval(rng, N)
    # include exact zeros as endpoints, [0, 0] and [-0.0, -0.0]
    kind = rng.integers(0, 6, N)
    lo = np.where(kind == 0, 0.0, x.lo)
    hi = np.where(kind == 0, np.maximum(0.0, x.hi), x.hi)
    hi = np.where(kind == 1, 0.0, hi)
    lo = np.where(kind == 1, np.minimum(0.0, lo), lo)
    lo = np.where(kind == 2, 0.0, lo)
    hi = np.where(kind == 2, 0.0, hi)
    lo = np.where(kind == 3, -0.0, lo)
    hi = np.where(kind == 3, -0.0, hi)
    x = IArray(lo, hi)
    r = sign_interval(x)
    misses = 0
    for k in range(N):
        xl, xh = Fraction(x.lo[k]), Fraction(x.hi[k])
        # the exact set {sgn(v) : v in [xl, xh]}
        vals = {(v > 0) - (v < 0) for v in (xl, xh)}
        if xl <= 0 <= xh:
            vals.add(0)
        if not (r.lo[k] <= min(vals) and r.hi[k] >= max(vals)):
            misses += 1
        # and the documented form: tight, except [-1, 1] whenever 0 is in the interval
        want = (1.0 if xl > 0 else -1.0, -1.0 if xh < 0 else 1.0)
        assert (r.lo[k], r.hi[k]) == want, (k, x.lo[k], x.hi[k], r.lo[k], r.hi[k])
    print(f"sign_interval: {2 * N} bounds checked ({N} cases), {misses} misses")
    assert misses == 0
    z = sign_interval(IArray(0.0, 0.0))
    assert (float(z.lo), float(z.hi)) == (-1.0, 1.0)


def test_widen() -> None:
    rng = np.random.default_rng(SEED + 16)
    x = rand_interval(rng, N)
    margin = np.abs(rand_floats(rng, N))
    # margins relative to the bounds (the way the engines use it)
    sel = rng.random(N) < 0.5
    margin = np.where(sel, np.abs(x.hi) * 1e-13, margin)
    with np.errstate(over="ignore"):
        lo, hi = widen(x.lo, x.hi, margin)
    em = EI.pt(margin)
    ex = EI.of(x)
    check("widen", (lo, hi), EI(ex.lo - em.lo, ex.hi + em.hi, 1))
    assert np.all(lo < x.lo) and np.all(hi > x.hi)  # always strictly outward


def test_gamma_bounds_k_u_over_1_minus_k_u() -> None:
    u = Fraction(UNIT_ROUNDOFF)
    assert u == Fraction(1, 2**53)
    rng = np.random.default_rng(SEED + 17)
    ks = list(range(1, 5001))
    ks += [error_budget_k(n) for n in range(1, 200)]
    ks += [int(k) for k in rng.integers(1, 2**40, 3000)]
    ks += [2**p for p in range(0, 52)] + [2**p - 1 for p in range(1, 52)]
    ks += [2**p + 1 for p in range(1, 52)]
    worst = Fraction(0)
    for k in ks:
        ku = k * u
        exact = ku / (1 - ku)
        g = gamma(k)
        assert math.isfinite(g) and Fraction(g) >= exact, (k, g, float(exact))
        # and not absurdly loose (a few ulps of relative slack at most)
        assert Fraction(g) <= exact * (1 + 16 * u), (k, g, float(exact))
        worst = max(worst, Fraction(g) / exact - 1)
    print(f"gamma: {len(ks)} values of k checked exactly (gamma(k) >= k u / (1 - k u)), "
          f"0 misses; max relative slack {float(worst):.3g} (u = {UNIT_ROUNDOFF:.3g}); "
          f"gamma(error_budget_k(6)) = {gamma(error_budget_k(6)):.6g}")
