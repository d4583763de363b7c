"""What the calibration logs can determine: the excitation of every unknown and the numerical
rank of the filtered regressor (``iacli calibrate``'s identifiability report).

Each column ``k`` of the filtered linear model (:class:`~iacli.calibration.regression.
FilteredModel`) is scaled by its declared half-width ``w_k``: ``A_k w_k`` is the filtered
torque (N·m) that moving the parameter across half its declared interval produces at every
sample and joint. Then:

* the **swing** of a parameter, ``max |A_k| w_k`` over the used samples, against the noise
  level the data are fitted with (the per-joint noise bound): a parameter whose swing stays
  below it cannot be narrowed by any set-membership fit, whatever the other parameters do;
* the **rank**: the singular values of the scaled matrix (each joint's rows divided by its
  noise level, normalised to an RMS over the samples) above 1, i.e. the parameter
  combinations that, moved across half their declared range, change the filtered torque
  by more than the noise level (RMS): the number of base parameters the logs determine.
  The weakest combinations are named by their largest columns, and each unexcited parameter
  by the joint whose torque it moves most (the motion that would excite it: that joint,
  faster or over a wider range).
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
    """``swing`` name -> N·m (the largest filtered torque half the declared interval moves);
    ``joint`` name -> the joint where it is largest; ``noise`` (n,) N·m the noise level per
    joint; ``rank`` of ``columns`` free unknowns; ``weak`` the combinations below the noise
    (their largest columns, up to 3 each); ``singular`` the scaled singular values (in
    noise levels, RMS; > 1: determined)."""

    swing: dict[str, float]
    joint: dict[str, str]
    noise: FloatArray
    rank: int
    columns: int
    weak: list[list[str]]
    singular: list[float]

    def unexcited(self) -> list[str]:
        """Parameters whose swing stays below the smallest noise level."""
        floor = float(np.min(self.noise)) if self.noise.size else 0.0
        return [k for k, v in self.swing.items() if v <= floor]


def excitation(fm: FilteredModel, use: BoolArray, noise: FloatArray,
               joints: tuple[str, ...], max_rows: int = 200_000) -> Excitation:
    """:class:`Excitation` of ``fm`` on the ``use`` rows (T,); ``noise`` (n,) N·m the noise
    bound per joint (the half-width of what the fit leaves unexplained)."""
    free = [k for k, c in enumerate(fm.columns) if c.hi > c.lo]
    idx = np.flatnonzero(use)
    n = fm.n
    if not free or idx.size == 0:
        return Excitation({}, {}, noise, 0, len(free), [], [])
    stride = max(1, -(-idx.size * n // max_rows))
    idx = idx[::stride]
    k = idx.size
    a = np.zeros((k, n, len(free)))
    for c, col in enumerate(free):
        w = 0.5 * (fm.columns[col].hi - fm.columns[col].lo)
        if col < fm.nb:
            a[:, :, c] = fm.phi[idx, :, col] * w
        else:
            f = col - fm.nb
            a[:, fm.fric_joint[f], c] = fm.fric[idx, f] * w
    mag = np.abs(a).max(axis=0)                               # (n, free)
    names = [fm.columns[col].name for col in free]
    swing = {nm: float(mag[:, c].max()) for c, nm in enumerate(names)}
    where = {nm: joints[int(np.argmax(mag[:, c]))] for c, nm in enumerate(names)}
    # rows normalised per joint by its noise level: a unit singular value is one noise RMS
    scale = 1.0 / np.maximum(noise, 1e-300)
    flat = (a * scale[None, :, None]).reshape(k * n, len(free)) / np.sqrt(k)
    _, s, vt = np.linalg.svd(flat, full_matrices=False)
    rank = int((s > 1.0).sum())
    weak = [[names[c] for c in np.argsort(-np.abs(v))[:3]] for sv, v in zip(s, vt, strict=True)
            if sv <= 1.0]
    return Excitation(swing, where, noise, rank, len(free), weak, s.tolist())
