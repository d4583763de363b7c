"""What the calibration logs can determine: the excitation of every unknown and the numerical
rank of the filtered regressor (``iacli calibrate``'s identifiability report).

Each column ``k`` of the filtered linear model (:class:`~iacli.calibration.regression.
FilteredModel`) is scaled by its declared width ``w_k``: ``A_k w_k`` is the filtered torque
(N·m) that moving the parameter across its whole declared interval produces at every sample
and joint, compared with each joint's noise level (the bound on what the fit leaves
unexplained):

* the **excitation** of a parameter, ``max |A_k| w_k / noise_j`` over the used samples and
  joints: below 1 it is *weakly excited*: across its whole interval it moves the torque by
  less than the noise, and a set-membership fit can narrow it only where the residual
  happens to reach the noise bound (a few samples decide it: fragile);
* the **rank**: the singular values of the scaled matrix (each joint's rows divided by its
  noise level, normalised to an RMS over the samples) above 1: the parameter combinations
  that, moved across their declared range, change the filtered torque by more than the
  noise (RMS), i.e. the base parameters the logs determine. The weakest combinations are
  named by their largest columns, and every parameter by the joint whose torque it moves
  most (the motion that would excite it: that joint, faster or over a wider range).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iacli.calibration.regression import FilteredModel

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass
class Excitation:
    """``swing`` name -> N·m (the largest filtered torque the whole declared interval
    moves); ``ratio`` name -> that over the noise level, largest over joints; ``joint`` name
    -> the joint of that ratio; ``noise`` (n,) N·m the noise level per joint; ``rank`` of
    ``columns`` free unknowns; ``weak`` the combinations below the noise (their largest
    columns, up to 3 each); ``singular`` the scaled singular values (in noise levels, RMS;
    > 1: determined)."""

    swing: dict[str, float]
    ratio: dict[str, float]
    joint: dict[str, str]
    noise: FloatArray
    rank: int
    columns: int
    weak: list[list[str]]
    singular: list[float]

    def weakly_excited(self) -> list[str]:
        """Parameters whose whole declared interval moves the torque by less than the
        noise level on every joint."""
        return [k for k, v in self.ratio.items() if v < 1.0]


def excitation(fm: FilteredModel, use: BoolArray, noise: FloatArray,
               joints: tuple[str, ...], max_rows: int = 200_000) -> Excitation:
    """:class:`Excitation` of ``fm`` on the ``use`` rows (T,); ``noise`` (n,) N·m the noise
    bound per joint (the half-width of what the fit leaves unexplained)."""
    free = [k for k, c in enumerate(fm.columns) if c.hi > c.lo]
    idx = np.flatnonzero(use)
    n = fm.n
    if not free or idx.size == 0:
        return Excitation({}, {}, {}, noise, 0, len(free), [], [])
    stride = max(1, -(-idx.size * n // max_rows))
    idx = idx[::stride]
    k = idx.size
    a = np.zeros((k, n, len(free)))
    for c, col in enumerate(free):
        w = fm.columns[col].hi - fm.columns[col].lo
        if col < fm.nb:
            a[:, :, c] = fm.phi[idx, :, col] * w
        else:
            f = col - fm.nb
            a[:, fm.fric_joint[f], c] = fm.fric[idx, f] * w
    mag = np.abs(a).max(axis=0)                               # (n, free)
    names = [fm.columns[col].name for col in free]
    scale = 1.0 / np.maximum(noise, 1e-300)
    rel = mag * scale[:, None]
    swing = {nm: float(mag[:, c].max()) for c, nm in enumerate(names)}
    ratio = {nm: float(rel[:, c].max()) for c, nm in enumerate(names)}
    where = {nm: joints[int(np.argmax(rel[:, c]))] for c, nm in enumerate(names)}
    # rows normalised per joint by its noise level: a unit singular value is one noise RMS
    flat = (a * scale[None, :, None]).reshape(k * n, len(free)) / np.sqrt(k)
    _, s, vt = np.linalg.svd(flat, full_matrices=False)
    rank = int((s > 1.0).sum())
    weak = [[names[c] for c in np.argsort(-np.abs(v))[:3]] for sv, v in zip(s, vt, strict=True)
            if sv <= 1.0]
    return Excitation(swing, ratio, where, noise, rank, len(free), weak, s.tolist())
