"""What the calibration logs can determine: the excitation of every unknown and the numerical
rank of the filtered regressor (``iacli calibrate``'s identifiability report).

Each column ``k`` of the filtered linear model (:class:`~iacli.calibration.regression.
FilteredModel`) is scaled by its declared width ``w_k``: ``A_k w_k`` is the filtered torque
(N·m) that moving the parameter across its whole declared interval produces at every sample
and joint, compared with each joint's noise level (the bound on what the fit leaves
unexplained):

* the **excitation** of a parameter, ``max |A_k| w_k / (2 noise_j)`` over the used samples
  and joints (the band a fit allows is ``2 noise`` wide): below 1 it is *weakly excited*:
  across its whole interval it moves the torque by less than that band, so a set-membership
  fit narrows it only where the residual happens to lie near an edge of the band (a few
  samples decide it: fragile);
* the **RMS rank**: the singular values of the scaled matrix (each joint's rows divided by
  its band width, normalised to an RMS over the samples) above 1: the parameter
  combinations whose effect over their declared range exceeds the band *on average over
  the samples*, i.e. the ones many samples constrain (robustly determined). A combination
  below it may still be narrowed by the few samples where it is large. The weakest
  combinations are named by their largest columns, and every parameter by the joint where
  it is most excited (the motion that would excite it: that joint, faster or wider).

The noise level per joint is what the fit leaves unexplained: with the declared bound, the
half-width of the filtered declared ``coulomb_extra + disturbance`` plus the mean slack
(velocity error, rounding, Coulomb sign); with ``--noise fit``, level 2's bound plus it.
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
    moves); ``ratio`` name -> that over the band (2 x noise level), largest over joints;
    ``joint`` name -> the joint of that ratio; ``noise`` (n,) N·m the noise level per
    joint; ``rank`` (RMS rank) of ``columns`` free unknowns; ``weak`` the combinations
    below it (their largest columns, up to 3 each); ``singular`` the scaled singular values
    (in band widths, RMS over the samples; > 1: robustly determined)."""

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
        band (twice the noise level) on every joint."""
        return [k for k, v in self.ratio.items() if v < 1.0]


def excitation(fm: FilteredModel, use: BoolArray, noise: FloatArray,
               joints: tuple[str, ...], max_rows: int = 200_000) -> Excitation:
    """:class:`Excitation` of ``fm`` on the ``use`` rows (T,); ``noise`` (n,) N·m the noise
    bound per joint (the half-width of what the fit leaves unexplained)."""
    free = [k for k, c in enumerate(fm.columns) if c.hi > c.lo]
    idx = np.flatnonzero(use)
    n = fm.n
    # the band a fit allows per joint (a zero or unknown noise level: nothing is excited)
    noise = np.where(np.isfinite(noise), np.maximum(noise, 1e-12), np.inf)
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
    scale = 1.0 / (2.0 * noise)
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
