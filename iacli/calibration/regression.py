"""The filtered linear model of the measured torque (``iacli calibrate``, level 2).

Per sample ``t`` and joint ``j`` (configured order), with the acceleration source ``a``
of the detector (``qdd = a + delta``, ``delta`` in ``acceleration_error``):

    tau_meas = kappa + Y_b(q, qd, a) @ pi_b + sum_f col_f * theta_f + c_j + e + d

* ``pi_b`` (10,) standard parameters of each uncertain body in its own frame (kg, kg·m,
  kg·m^2, inertia about the frame origin);
* ``theta_f`` the per-joint terms the config gives as intervals: rotor inertia (column
  ``a_j``), viscous friction (``qd_j``), Coulomb friction (``sgn(qd_j)``, 0 inside the
  zero-velocity band);
* ``kappa`` everything the config fixes: certain bodies (gravity included) and
  point-valued joint terms;
* ``c_j`` a constant offset (the midpoint of ``coulomb_extra + d``);
* ``e`` in ``[e_lo, e_hi]``: a sound bound of what the linear model leaves out, computed
  over the *declared* box: ``M(q) delta + rotor * delta`` (the acceleration error, by the
  envelope engine) and, inside the zero-velocity band, ``[-F_c, F_c]``;
* ``d`` the remaining disturbance and noise, what the calibration bounds.

Everything goes through the detection filter ``h``: the linear part with ``h`` (exactly
what the detector's filter does to a linear function of the data), the slack ``e`` with
``h+ * e_hi - h- * e_lo`` (upper) and ``h+ * e_lo - h- * e_hi`` (lower), the split of
:class:`~iacli.detection.filters.BoundFilter`. A bound on ``d`` found here is therefore a
bound on the disturbance *as the detector sees it through its filter*.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iacli.calibration.data import CalibrationData
from iacli.config import Config
from iacli.detection.filters import fir_segments
from iacli.dynamics.envelope import Method, torque_envelope
from iacli.dynamics.exact import pi_hull, rigid_body_regressor
from iacli.dynamics.model import BodyBox, RobotModel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

PI_NAMES = ("m", "mcx", "mcy", "mcz", "ixx", "ixy", "iyy", "ixz", "iyz", "izz")
"""Standard-parameter order of one body (pinocchio's dynamic parameters)."""
JOINT_TERMS = ("rotor_inertia", "viscous", "coulomb")


@dataclass(frozen=True)
class Column:
    """One unknown of the linear model: body parameter or per-joint term."""

    name: str           # "arm_6_link.m", "viscous.arm_1_joint", ...
    kind: str           # "body" or a JOINT_TERMS entry
    body: int           # index in uncertain_bodies, -1 for joint terms
    joint: int          # configured joint index for joint terms, -1 for body columns
    lo: float           # prior bounds
    hi: float


@dataclass
class FilteredModel:
    """Filtered data and regressor of :func:`build_regression`; T samples, n joints,
    ``nb = 10 * bodies`` body columns, ``F`` joint-term columns.

    ``phi`` (T, n, nb), ``fric`` (T, F) (column ``f`` acts on joint ``columns[nb+f].joint``
    only), ``y`` (T, n) filtered measured minus filtered ``kappa`` (N·m), ``e_lo``/``e_hi``
    (T, n) filtered slack, ``use`` (T,) rows with a finite model.
    """

    columns: list[Column]
    bodies: tuple[BodyBox, ...]
    nb: int
    phi: FloatArray
    fric: FloatArray
    fric_joint: IntArray
    y: FloatArray
    e_lo: FloatArray
    e_hi: FloatArray
    use: BoolArray

    @property
    def p(self) -> int:
        return len(self.columns)

    @property
    def n(self) -> int:
        return int(self.y.shape[1])

    def predict(self, theta: FloatArray) -> FloatArray:
        """Filtered model part ``(T, n)`` for parameters ``theta`` (p,)."""
        out = np.asarray(self.phi @ theta[:self.nb]) if self.nb else np.zeros_like(self.y)
        if self.fric.shape[1]:
            contrib = self.fric * theta[self.nb:][None, :]
            for f, j in enumerate(self.fric_joint):
                out[:, j] += contrib[:, f]
        return out

    def prior_rows(self) -> tuple[FloatArray, FloatArray]:
        """Linear prior ``A theta <= b``: each COM inside its box, ``m c_lo <= h <= m c_hi``."""
        rows = []
        for bi, b in enumerate(self.bodies):
            for a in range(3):
                if b.com[a, 0] == b.com[a, 1] and b.mass.is_point:
                    continue
                up = np.zeros(self.p)
                up[10 * bi + 1 + a], up[10 * bi] = 1.0, -b.com[a, 1]
                lo = np.zeros(self.p)
                lo[10 * bi + 1 + a], lo[10 * bi] = -1.0, b.com[a, 0]
                rows.extend([up, lo])
        if not rows:
            return np.zeros((0, self.p)), np.zeros(0)
        return np.array(rows), np.zeros(len(rows))


def _pm(h: FloatArray) -> tuple[FloatArray, FloatArray]:
    return np.maximum(h, 0.0), np.maximum(-h, 0.0)


def filter_all(data: CalibrationData, x: FloatArray, which: str = "h") -> FloatArray:
    """``x`` (T, ...) through each log's filter taps (``which``: ``h``, ``h+`` or ``h-``)."""
    out = np.zeros(x.shape)
    for lg in data.logs:
        h = lg.h if which == "h" else _pm(lg.h)[0 if which == "h+" else 1]
        rel = [(a - lg.start, b - lg.start) for a, b in lg.segments]
        out[lg.start:lg.stop] = fir_segments(h, x[lg.start:lg.stop], rel)
    return out


def filter_bounds(data: CalibrationData, lo: FloatArray, hi: FloatArray
                  ) -> tuple[FloatArray, FloatArray]:
    """Filtered (lower, upper) of per-sample bounds, the detector's ``h+``/``h-`` split."""
    lp, hp = filter_all(data, lo, "h+"), filter_all(data, hi, "h+")
    if all(np.all(lg.h >= 0) for lg in data.logs):
        return lp, hp
    lm, hm = filter_all(data, lo, "h-"), filter_all(data, hi, "h-")
    return lp - hm, hp - lm


def coulomb_sign(cfg: Config, qd: FloatArray) -> FloatArray:
    """``sgn(qd - band)`` (T, n): +1, -1, or 0 where the band makes it ambiguous."""
    band = cfg.terms.zero_velocity_band
    blo = np.array([iv.lo for iv in band])
    bhi = np.array([iv.hi for iv in band])
    return np.where(qd - bhi > 0, 1.0, np.where(qd - blo < 0, -1.0, 0.0))


def model_columns(model: RobotModel) -> tuple[list[Column], list[int]]:
    """The unknowns of the linear model: 10 standard parameters per uncertain body (prior
    bounds: the hull of ``pi_L`` over the body's box), then every joint term the config
    gives as an interval (:data:`JOINT_TERMS` order); and the joint of each joint-term
    column."""
    cfg = model.config
    columns: list[Column] = []
    for bi, b in enumerate(model.uncertain_bodies):
        c, r = pi_hull(b)
        for k, nm in enumerate(PI_NAMES):
            columns.append(Column(f"{b.name}.{nm}", "body", bi, -1, float(c[k] - r[k]),
                                  float(c[k] + r[k])))
    terms = cfg.terms
    fric_joint: list[int] = []
    for kind in JOINT_TERMS:
        for j, iv in enumerate(getattr(terms, kind)):
            if not iv.is_point:
                columns.append(Column(f"{kind}.{cfg.joints[j]}", kind, -1, j, iv.lo, iv.hi))
                fric_joint.append(j)
    return columns, fric_joint


def build_regression(model: RobotModel, data: CalibrationData, method: Method = "exact",
                     chunk: int = 8192, backend: str = "auto") -> FilteredModel:
    """The filtered linear model of the calibration samples (module docstring);
    ``backend``: the exact envelope's (of the acceleration error)."""
    cfg = model.config
    n, t_all = cfg.n, data.size
    perm = model.perm
    inv = np.argsort(perm)
    bodies = model.uncertain_bodies
    nb = 10 * len(bodies)
    columns, fric_joint = model_columns(model)
    terms = cfg.terms
    nf = len(fric_joint)

    phi = np.zeros((t_all, n, nb))
    kappa = np.zeros((t_all, n))
    for s in range(0, t_all, chunk):
        e = min(t_all, s + chunk)
        q = data.q[s:e, inv].T
        qd = data.qd[s:e, inv].T
        qdd = data.qdd[s:e, inv].T
        with np.errstate(all="ignore"):
            rest, ys = rigid_body_regressor(model, q, qd, qdd)
        kappa[s:e] = rest[perm].T
        for bi, y in enumerate(ys):
            phi[s:e, :, 10 * bi:10 * bi + 10] = y[perm].transpose(2, 0, 1)

    # point-valued joint terms go into kappa, interval ones become columns
    sg = coulomb_sign(cfg, data.qd)
    fric = np.zeros((t_all, nf))
    e_lo = np.zeros((t_all, n))
    e_hi = np.zeros((t_all, n))
    f = 0
    for kind, ivs in (("rotor_inertia", terms.rotor_inertia), ("viscous", terms.viscous),
                      ("coulomb", terms.coulomb)):
        x = {"rotor_inertia": data.qdd, "viscous": data.qd, "coulomb": sg}[kind]
        for j, iv in enumerate(ivs):
            if iv.is_point:
                kappa[:, j] += iv.lo * x[:, j]
            else:
                fric[:, f] = x[:, j]
                f += 1
            if kind == "coulomb":
                amb = sg[:, j] == 0
                e_lo[amb, j] -= iv.hi
                e_hi[amb, j] += iv.hi
    # the acceleration error: M(q) delta + rotor delta over the declared box (sound)
    err = terms.acceleration_error
    if any(not (iv.lo == 0 and iv.hi == 0) for iv in err):
        m_only = model.with_terms(gravity=False, viscous=False, coulomb=False,
                                  disturbance=False)
        dlo = np.broadcast_to(np.array([iv.lo for iv in err]), (t_all, n))
        dhi = np.broadcast_to(np.array([iv.hi for iv in err]), (t_all, n))
        with np.errstate(all="ignore"):
            env = torque_envelope(m_only, data.q, np.zeros((t_all, n)), (dlo, dhi),
                                  method=method, backend=backend)
        e_lo += env.lower
        e_hi += env.upper
    use: BoolArray = np.asarray(np.isfinite(kappa).all(axis=1) & np.isfinite(phi).all(axis=(1, 2))
           & np.isfinite(e_lo).all(axis=1) & np.isfinite(e_hi).all(axis=1)
           & np.isfinite(data.tau).all(axis=1), dtype=bool)
    bad = ~use
    for a in (kappa, e_lo, e_hi):
        a[bad] = 0.0
    phi[bad] = 0.0
    tau = np.where(bad[:, None], 0.0, data.tau)

    y = filter_all(data, tau - kappa)
    phi_f = filter_all(data, phi.reshape(t_all, n * nb)).reshape(t_all, n, nb) if nb else phi
    fric_f = filter_all(data, fric) if nf else fric
    el, eh = filter_bounds(data, e_lo, e_hi)
    # a dropped row spoils the filtered values for the filter's length after it
    if bad.any():
        from iacli.detection.filters import settle_samples

        span = max(settle_samples(lg.h, 0.0) for lg in data.logs)
        spoiled = np.convolve(bad.astype(float), np.ones(span + 1))[:t_all] > 0
        use &= ~spoiled
    return FilteredModel(columns, bodies, nb, phi_f, fric_f, np.array(fric_joint, np.int64),
                         y, el, eh, use)
