"""Compiled (numba) second-order-section recursion for channel-major blocks.

The momentum envelope filters ~100 channels of every block (the regressor rows and the
per-sample radii); :func:`scipy.signal.sosfilt` costs ~13 ns per channel and sample there,
this loop ~2. The recursion is scipy's (direct form II transposed, ``a0 = 1``), per
channel and section::

    y = b0 x + z0;   z0 = b1 x - a1 y + z1;   z1 = b2 x - a2 y

so the values agree with ``sosfilt`` to rounding (tests/test_momentum.py); its rounding
error is covered like any recursion's by
:data:`iacli.detection.momentum.FILTER_MARGIN`.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from iacli.dynamics.kernel import _jit

FloatArray = NDArray[np.float64]


LANES = 8
"""Channels run together (independent recursions side by side: one channel's recursion is
a chain of dependent multiply-adds, several hide each other's latency)."""


@_jit
def _sos_kernel(sos: FloatArray, x: FloatArray, z: FloatArray, y: FloatArray) -> None:
    """Filter ``x`` (C, T) into ``y`` (C, T) through the sections ``sos`` (S, 6), state
    ``z`` (C, S, 2) updated in place."""
    c_n, t_n = x.shape
    s_n = sos.shape[0]
    z0 = np.empty(LANES)
    z1 = np.empty(LANES)
    for c in range(c_n):
        for t in range(t_n):
            y[c, t] = x[c, t]
    for c0 in range(0, c_n, LANES):
        m = min(LANES, c_n - c0)
        for k in range(s_n):
            b0, b1, b2 = sos[k, 0], sos[k, 1], sos[k, 2]
            a1, a2 = sos[k, 4], sos[k, 5]
            for j in range(m):
                z0[j] = z[c0 + j, k, 0]
                z1[j] = z[c0 + j, k, 1]
            for t in range(t_n):
                for j in range(m):
                    xi = y[c0 + j, t]
                    yi = b0 * xi + z0[j]
                    z0[j] = b1 * xi - a1 * yi + z1[j]
                    z1[j] = b2 * xi - a2 * yi
                    y[c0 + j, t] = yi
            for j in range(m):
                z[c0 + j, k, 0] = z0[j]
                z[c0 + j, k, 1] = z1[j]


def sos_filter(sos: FloatArray, x: FloatArray, state: FloatArray | None
               ) -> tuple[FloatArray, FloatArray]:
    """Filter the channel-major block ``x`` (C, T) along time through the normalised
    second-order sections ``sos`` (S, 6) (``a0 = 1``) from ``state`` (C, S, 2) (``None``:
    zero); returns ``y`` (C, T) and the new state."""
    sos = np.ascontiguousarray(sos, dtype=np.float64)
    if not np.all(sos[:, 3] == 1.0):
        raise ValueError("sos_filter: sections must be normalised (a0 = 1)")
    xc = np.ascontiguousarray(x, dtype=np.float64)
    z = (np.zeros((xc.shape[0], sos.shape[0], 2)) if state is None
         else np.array(state, dtype=np.float64))
    y = np.empty_like(xc)
    cast(Any, _sos_kernel)(sos, xc, z, y)
    return y, z
