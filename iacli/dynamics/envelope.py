"""One interface to both envelope methods: :func:`torque_envelope`.

Arrays cross this boundary in the *configured* joint order (``cfg.joints``); internally
the engines use pinocchio's model order. Work is done in chunks of samples so memory
stays bounded and arrays stay cache-sized.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iacli.config import Config
from iacli.dynamics.exact import AUTO_MIN_SAMPLES, BACKENDS, QDD_TOL, exact_bounds
from iacli.dynamics.interval import IArray, down, idiv_pos, up
from iacli.dynamics.model import RobotModel, build_model
from iacli.errors import InputShapeError

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
Method = Literal["exact", "ianea"]
Unit = Literal["torque", "current"]
METHODS: tuple[str, ...] = ("exact", "ianea")
CHUNK = 8192


@dataclass(frozen=True)
class Envelope:
    """Guaranteed bounds per sample and joint.

    ``lower``, ``upper``, ``nominal``: (T, n) arrays in configured joint order; N·m (N for
    prismatic joints), or A when ``unit == "current"``. For every parameter value in the
    box (and every acceleration in the qdd interval) the true value lies in
    ``[lower, upper]``; ``nominal`` is the value for the nominal parameters.
    """

    lower: FloatArray
    upper: FloatArray
    nominal: FloatArray
    joints: tuple[str, ...]
    method: str
    unit: str

    @property
    def width(self) -> FloatArray:
        return np.asarray(self.upper - self.lower)


def _as_2d(name: str, a: ArrayLike, n: int, t: int | None) -> FloatArray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == n:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != n:
        raise InputShapeError(f"{name}: expected shape (T, {n}), got {arr.shape}")
    if t is not None and arr.shape[0] != t:
        raise InputShapeError(f"{name}: expected {t} samples, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InputShapeError(f"{name}: non-finite value at sample {bad[0]}, joint {bad[1]}")
    return arr


def torque_envelope(
    cfg: Config | RobotModel,
    q: ArrayLike,
    qd: ArrayLike,
    qdd: ArrayLike | tuple[ArrayLike, ArrayLike],
    method: Method = "exact",
    unit: Unit = "torque",
    *,
    qdd_tol: float | None = None,
    chunk: int = CHUNK,
    backend: str = "auto",
) -> Envelope:
    """Guaranteed torque (or current) envelope of a sampled motion.

    Parameters
    ----------
    cfg:
        A :class:`~iacli.config.Config` (the model is built from it) or an already built
        :class:`~iacli.dynamics.model.RobotModel` (reuse it for repeated calls).
    q, qd:
        (T, n) joint positions (rad, m) and velocities (rad/s, m/s), configured order.
    qdd:
        (T, n) accelerations (rad/s^2), or a ``(lower, upper)`` pair of (T, n) arrays.
        The configured ``acceleration_error`` is added in either case (eq. 20).
    method:
        ``"exact"`` (the tightest bounds for the box) or ``"ianea"`` (the paper's
        interval Newton-Euler, an over-approximation).
    unit:
        ``"torque"`` or ``"current"`` (divides by ``motors.torque_per_amp``).
    qdd_tol:
        ``exact`` with an interval qdd: a bound may be a proven over-approximation by at
        most this fraction of the envelope width (default 0.01) where enumerating the
        acceleration vertices would be costly; 0 makes every bound exact.
    chunk:
        Samples per block of work (memory stays bounded).
    backend:
        ``exact`` only: ``"compiled"`` (the numba kernel of :mod:`iacli.dynamics.kernel`),
        ``"numpy"`` (the array implementation, the readable reference; same bounds to
        rounding, several times slower on long motions) or ``"auto"`` (default: compiled
        for motions of :data:`~iacli.dynamics.exact.AUTO_MIN_SAMPLES` samples or more).
    """
    model = cfg if isinstance(cfg, RobotModel) else build_model(cfg)
    n = model.n
    q_a = _as_2d("q", q, n, None)
    t = q_a.shape[0]
    qd_a = _as_2d("qd", qd, n, t)
    if isinstance(qdd, tuple):
        if len(qdd) != 2:
            raise InputShapeError("qdd: expected an array or a (lower, upper) pair")
        lo_a = _as_2d("qdd lower", qdd[0], n, t)
        hi_a = _as_2d("qdd upper", qdd[1], n, t)
        if np.any(lo_a > hi_a):
            bad = np.argwhere(lo_a > hi_a)[0]
            raise InputShapeError(f"qdd: lower > upper at sample {bad[0]}, joint {bad[1]}")
    else:
        lo_a = hi_a = _as_2d("qdd", qdd, n, t)
    if method not in METHODS:
        raise InputShapeError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    if backend not in BACKENDS:
        raise InputShapeError(f"backend: expected one of {', '.join(BACKENDS)}, "
                              f"got {backend!r}")
    if backend == "auto":     # decided on the whole motion, not per chunk
        backend = "compiled" if t >= AUTO_MIN_SAMPLES else "numpy"
    perm = model.perm
    inv = np.argsort(perm)
    qm, qdm = q_a[:, inv], qd_a[:, inv]
    err = model.joint_box.accel_error
    # adding an exact 0 must not widen a point acceleration into an interval
    lo_m = np.where(err[:, 0] == 0.0, lo_a[:, inv], down(lo_a[:, inv] + err[:, 0]))
    hi_m = np.where(err[:, 1] == 0.0, hi_a[:, inv], up(hi_a[:, inv] + err[:, 1]))
    lower = np.empty((t, n))
    upper = np.empty((t, n))
    nominal = np.empty((t, n))
    for s in range(0, t, chunk):
        e = min(t, s + chunk)
        if method == "exact":
            r = exact_bounds(model, qm[s:e].T, qdm[s:e].T, lo_m[s:e].T, hi_m[s:e].T,
                             qdd_tol=QDD_TOL if qdd_tol is None else qdd_tol,
                             backend=backend)
            lower[s:e], upper[s:e], nominal[s:e] = r.lower.T, r.upper.T, r.nominal.T
        else:
            from iacli.dynamics.ianea import ianea_bounds

            lo_c, hi_c, nom_c = ianea_bounds(
                model, qm[s:e].T, qdm[s:e].T, lo_m[s:e].T, hi_m[s:e].T)
            lower[s:e], upper[s:e], nominal[s:e] = lo_c.T, hi_c.T, nom_c.T
    lower, upper, nominal = lower[:, perm], upper[:, perm], nominal[:, perm]
    if unit == "current":
        tpa = model.config.require_torque_per_amp("--unit current")
        k = IArray(np.array([iv.lo for iv in tpa]), np.array([iv.hi for iv in tpa]))
        cur = idiv_pos(IArray(lower, upper), k)
        lower, upper = cur.lo, cur.hi
        nominal = np.clip(nominal / k.mid, lower, upper)
    elif unit != "torque":
        raise InputShapeError(f"unit: expected torque or current, got {unit!r}")
    return Envelope(lower, upper, nominal, model.config.joints, method, unit)
