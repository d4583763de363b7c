"""Per-joint terms of the model: rotor inertia, viscous and Coulomb friction (eq. 21),
disturbance. Each parameter appears once per joint, so interval evaluation is exact
(up to the outward rounding of :mod:`iacli.dynamics.interval`).

All arrays are (n, T) in model order; torques in N·m (N for prismatic joints).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from iacli.dynamics.interval import IArray, sign_interval
from iacli.dynamics.model import JointBox

FloatArray = NDArray[np.float64]


def _ia(a: FloatArray) -> IArray:
    """(n, 2) lo/hi -> interval array broadcasting against (n, T)."""
    return IArray(a[:, 0:1], a[:, 1:2])


def coulomb_interval(jb: JointBox, qd: FloatArray) -> IArray:
    """``[F_c1] * sgn(qd - [F_c3]) + [F_c2]`` per sample and joint (eq. 21)."""
    s = sign_interval(IArray(qd, qd) - _ia(jb.band))
    return _ia(jb.coulomb) * s + _ia(jb.coulomb_extra)


def velocity_terms(jb: JointBox, qd: FloatArray) -> IArray:
    """Viscous + Coulomb (eq. 21) + disturbance: the terms that do not depend on qdd."""
    return _ia(jb.viscous) * qd + coulomb_interval(jb, qd) + _ia(jb.disturbance)


def velocity_terms_nominal(jb: JointBox, qd: FloatArray) -> FloatArray:
    """Nominal value of :func:`velocity_terms` (interval midpoints, ``sgn(0) = 0``)."""
    def nom(a: FloatArray) -> FloatArray:
        return JointBox.nominal(a)[:, None]

    return np.asarray(nom(jb.viscous) * qd + nom(jb.coulomb) * np.sign(qd - nom(jb.band))
                      + nom(jb.coulomb_extra) + nom(jb.disturbance))


def velocity_terms_abs(jb: JointBox, qd: FloatArray) -> FloatArray:
    """Bound on the magnitude of every summand of :func:`velocity_terms`."""
    def mx(a: FloatArray) -> FloatArray:
        return np.asarray(np.max(np.abs(a), axis=1)[:, None])

    return np.asarray(mx(jb.viscous) * np.abs(qd) + mx(jb.coulomb) + mx(jb.coulomb_extra)
                      + mx(jb.disturbance))


def rotor_interval(jb: JointBox, qdd: FloatArray) -> IArray:
    """``[K_r^2 I_m] * qdd`` for a point acceleration."""
    return _ia(jb.rotor) * qdd


def velocity_terms_float(jb: JointBox, qd: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`velocity_terms` in plain round-to-nearest (lo, hi), for callers that widen
    the final sum by an error bound covering :func:`velocity_terms_abs`."""
    vl, vh = jb.viscous[:, 0:1] * qd, jb.viscous[:, 1:2] * qd
    s_lo = qd - jb.band[:, 1:2]
    s_hi = qd - jb.band[:, 0:1]
    sg_lo = np.where(s_lo > 0.0, 1.0, -1.0)
    sg_hi = np.where(s_hi < 0.0, -1.0, 1.0)
    fc_lo, fc_hi = jb.coulomb[:, 0:1], jb.coulomb[:, 1:2]
    # F_c1 >= 0 (validated): [F_c1] * [sg_lo, sg_hi]
    c_lo = np.where(sg_lo > 0, fc_lo, -fc_hi)
    c_hi = np.where(sg_hi < 0, -fc_lo, fc_hi)
    lo = np.minimum(vl, vh) + c_lo + jb.coulomb_extra[:, 0:1] + jb.disturbance[:, 0:1]
    hi = np.maximum(vl, vh) + c_hi + jb.coulomb_extra[:, 1:2] + jb.disturbance[:, 1:2]
    return np.asarray(lo), np.asarray(hi)
