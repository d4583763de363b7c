"""The ``iacli bounds`` CSV: ``time``, then ``<joint>/lower``, ``<joint>/upper``,
``<joint>/nominal`` per joint (N·m, N or A as the unit says)."""

from __future__ import annotations

from typing import IO

import numpy as np
from numpy.typing import NDArray

from iacli.dynamics.envelope import Envelope


def bounds_columns(joints: tuple[str, ...]) -> list[str]:
    return ["time"] + [f"{j}/{k}" for j in joints for k in ("lower", "upper", "nominal")]


def write_bounds_csv(fh: IO[str], time: NDArray[np.float64], env: Envelope) -> None:
    """Write the envelope as CSV with full float precision (``repr`` round-trip)."""
    n = len(env.joints)
    data = np.empty((len(time), 1 + 3 * n))
    data[:, 0] = time
    data[:, 1::3] = env.lower
    data[:, 2::3] = env.upper
    data[:, 3::3] = env.nominal
    fh.write(",".join(bounds_columns(env.joints)) + "\n")
    np.savetxt(fh, data, delimiter=",", fmt="%.17g")
