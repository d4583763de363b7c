"""The root rule for ``f(c) = A c^2 + B c + E >= 0`` (replaces the paper's NaN rule).

The paper's eq. (16)/(18) drops the constraint when the leading coefficient has the
"safe" sign. With viscous friction (``B`` of the opposite sign) ``f`` can dip below zero
between two positive roots (A=1, B=-3, E=1 violates for c in (0.38, 2.62)), so the NaN
rule returns unsafe factors. The correct rule: with ``E >= 0`` (feasible at c -> 0), the
admissible factors from 0 are ``[0, r]`` with ``r`` the smallest positive root at which
``f`` changes sign from feasible to infeasible (inf if none). Taking the minimum over all
constraints gives the largest c for which every slower factor is safe too.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def first_root(a: FloatArray, b: FloatArray, e: FloatArray) -> FloatArray:
    """Largest ``r`` with ``a c^2 + b c + e >= 0`` for all ``c`` in ``[0, r]``.

    Arrays of equal shape; ``e >= 0`` is required (checked by the caller); ``inf`` where
    the constraint never binds. Numerically stable root formulas; the result is reduced by
    a relative 1e-12 so that rounding never puts it past the true root (callers re-check).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    e = np.asarray(e, dtype=float)
    r = np.full(np.broadcast_shapes(a.shape, b.shape, e.shape), np.inf)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        lin = a == 0
        # linear: b c + e >= 0 binds for b < 0 at c = -e / b
        r = np.where(lin & (b < 0), -e / b, r)
        disc = b * b - 4.0 * a * e
        sq = np.sqrt(np.maximum(disc, 0.0))
        # q = -(b + sign(b) sq) / 2; roots q / a and e / q (stable)
        q = -0.5 * (b + np.where(b >= 0, sq, -sq))
        r1 = np.where(q != 0, q / np.where(a != 0, a, 1.0), 0.0)
        r2 = np.where(q != 0, e / q, 0.0)
        lo_root = np.minimum(r1, r2)
        hi_root = np.maximum(r1, r2)
        # a < 0: f -> -inf; with e >= 0 the roots straddle 0: binding root is the positive one
        r = np.where(~lin & (a < 0), np.maximum(hi_root, 0.0), r)
        # a > 0: negative between the roots; binds if both roots are positive (b < 0)
        convex_binds = ~lin & (a > 0) & (disc > 0) & (b < 0)
        r = np.where(convex_binds, np.maximum(lo_root, 0.0), r)
    return np.where(np.isfinite(r), r * (1.0 - 1e-12), r)


def paper_nan_rule(a: FloatArray, b: FloatArray, e: FloatArray) -> FloatArray:
    """The paper's eq. (16) for a lower-limit row written as ``f >= 0``: a root only when
    ``a < 0`` (NaN -> inf otherwise). Kept to demonstrate that it is unsafe."""
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = np.maximum(b * b - 4.0 * a * e, 0.0)
        root = (-b - np.sqrt(disc)) / (2.0 * a)
    return np.where(a < 0, root, np.inf)
