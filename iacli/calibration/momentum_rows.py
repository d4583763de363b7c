"""The filtered linear model of ``iacli calibrate`` in the acceleration-free (momentum) form.

The rows are the detector's own (:class:`~iacli.detection.momentum.MomentumEnvelope` with
``keep_linear``): per step ``m`` of a segment the equation of motion integrated over the
step (docs/method.md), filtered by the detection filter ``h`` from a zero state at every
segment start. Per filtered sample ``k`` and joint ``j`` (configured order):

    s_f = rest_f + sum_b Y_{b,f} pi_b + I_r rotor_f + F_v visc_f + F_c sgn_f
          + h * (F_c2 + d) + e

* ``s_f`` the filtered signal (N·m: a current times ``motors.torque_per_amp``);
* ``rest_f`` the certain bodies (gravity included) and ``Y_{b,f}`` (10 columns per uncertain
  body, link-frame standard parameters): the filtered momentum rows, no acceleration;
* ``rotor_f``, ``visc_f`` the filtered step channels of rotor inertia and viscous friction;
* ``sgn_f`` the midpoint of the step's Coulomb sign interval (the hull of ``sgn(qd - band)``
  at both ends, the band widened by ``velocity_error`` as in the detector) through ``h``; its
  radius through ``|h|`` times ``max |F_c|`` of the declared box goes into the slack;
* ``e`` in ``+-(velocity_error + rounding + Coulomb sign radius)``: the detector's own
  velocity-error and rounding radii over the declared box.

A row's noise is therefore the filtered measurement noise, not a differentiated velocity:
the same rows give the tighter envelope at detection time. Everything the config fixes
(points) is moved into ``rest_f``; ``F_c2 + d`` is the per-sample term level 1 sizes.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iacli.calibration.data import CalibrationData
from iacli.calibration.identify import Level1Rows
from iacli.calibration.regression import FilteredModel, model_columns
from iacli.detection.momentum import FirStream, MomentumEnvelope, SampleRows
from iacli.dynamics.interval import IArray, down, sign_interval, up
from iacli.dynamics.model import RobotModel

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass
class MomentumPass:
    """One pass of the momentum envelope over the calibration samples, configured order,
    (T, n) unless noted: the filtered ``signal``, ``lower``/``upper`` (N·m), the linear
    channels ``linear`` (name -> (T, C), :attr:`MomentumBlock.linear` order), the Coulomb
    sign channels ``sign_mid`` / ``sign_rad`` (through ``h`` / ``|h|``), ``stepped`` (T,)
    rows with at least one step in their segment."""

    signal: FloatArray
    lower: FloatArray
    upper: FloatArray
    linear: dict[str, FloatArray]
    sign_mid: FloatArray
    sign_rad: FloatArray
    stepped: BoolArray


def _envelopes(model: RobotModel, data: CalibrationData) -> list[MomentumEnvelope]:
    cfg = model.config
    eps = np.array(cfg.terms.velocity_error_bound())
    return [MomentumEnvelope(model, cfg.detection.filter, lg.fs, "torque",
                             cfg.detection.effort_timing, eps, keep_linear=True)
            for lg in data.logs]


def sample_rows(model: RobotModel, data: CalibrationData
                ) -> tuple[BoolArray, list[SampleRows]]:
    """The per-sample momentum rows of every log of ``data`` and (T,) the samples whose
    rows are not finite (absurd positions or velocities, or a non-finite signal): the
    detector skips them and restarts its filter after them."""
    bad = np.zeros(data.size, dtype=bool)
    rows = []
    for lg, env in zip(data.logs, _envelopes(model, data), strict=True):
        sl = slice(lg.start, lg.stop)
        r = env.rows(data.q[sl], data.qd[sl], data.tau[sl])
        bad[sl] = ~r.finite
        rows.append(r)
    bad |= ~np.isfinite(data.tau).all(axis=1)
    return bad, rows


def kept_rows(rows: list[SampleRows], data: CalibrationData, bad: BoolArray
              ) -> list[SampleRows]:
    """``rows`` (one per log of ``data``) without the ``bad`` (T,) samples, for the data
    :meth:`~iacli.calibration.data.CalibrationData.drop` leaves (no log left empty)."""
    if not bad.any():
        return rows
    return [r.take(np.flatnonzero(~bad[lg.start:lg.stop]))
            for r, lg in zip(rows, data.logs, strict=True)]


def _sign_steps(env: MomentumEnvelope, qd: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per step of one segment (qd (n, T) model order): midpoint and radius (n, T) of the
    hull of the Coulomb sign intervals at both ends (0 at the segment's first sample)."""
    band = env.model.joint_box.band
    widened = IArray(down(band[:, 0] - env.eps)[:, None], up(band[:, 1] + env.eps)[:, None])
    sg = sign_interval(IArray(qd, qd) - widened)        # the detector's rule (eq. 21)
    s_lo, s_hi = sg.lo, sg.hi
    lo = np.minimum(s_lo, np.concatenate([s_lo[:, :1], s_lo[:, :-1]], axis=1))
    hi = np.maximum(s_hi, np.concatenate([s_hi[:, :1], s_hi[:, :-1]], axis=1))
    mid, rad = 0.5 * (lo + hi), 0.5 * (hi - lo)
    mid[:, 0] = rad[:, 0] = 0.0
    return mid, rad


def momentum_pass(model: RobotModel, data: CalibrationData,
                  rows: list[SampleRows] | None = None) -> MomentumPass:
    """The momentum envelope of ``model``'s box over every segment of ``data`` (every row
    finite: drop the bad samples of :func:`sample_rows` first); ``rows``: the logs'
    per-sample rows of ``model`` if already computed (:func:`sample_rows`,
    :func:`kept_rows`)."""
    rows_in = rows
    n, t_all = model.n, data.size
    perm = model.perm
    out: dict[str, FloatArray] = {k: np.zeros((t_all, n)) for k in
                                  ("signal", "lower", "upper", "sign_mid", "sign_rad")}
    linear: dict[str, FloatArray] = {}
    stepped = np.zeros(t_all, dtype=bool)
    for i, (lg, env) in enumerate(zip(data.logs, _envelopes(model, data), strict=True)):
        sl = slice(lg.start, lg.stop)
        lrows = (rows_in[i] if rows_in is not None
                 else env.rows(data.q[sl], data.qd[sl], data.tau[sl]))
        for a, b in lg.segments:
            env.reset()
            blk = env.push_rows(data.t[a:b], lrows.take(slice(a - lg.start, b - lg.start)))
            out["signal"][a:b], out["lower"][a:b], out["upper"][a:b] = (
                blk.signal, blk.lower, blk.upper)
            stepped[a:b] = np.cumsum(blk.stepped) > 0
            assert blk.linear is not None
            for k, v in blk.linear.items():
                arr = linear.setdefault(k, np.zeros((t_all, v.shape[0])))
                # model order -> configured order for the per-joint groups
                arr[a:b] = (v[perm] if v.shape[0] == n else v).T
            mid, rad = _sign_steps(env, lrows.values["qd"][:, a - lg.start:b - lg.start])
            out["sign_mid"][a:b] = env.filt.apply(mid, None, axis=1)[0][perm].T
            rad_f = (env.filt.apply(rad, None, axis=1)[0] if env.filt.nonneg
                     else FirStream(env.habs).push(rad))
            out["sign_rad"][a:b] = rad_f[perm].T
    return MomentumPass(out["signal"], out["lower"], out["upper"], linear, out["sign_mid"],
                        out["sign_rad"], stepped)


def _body_rows(mp: MomentumPass, model: RobotModel, bi: int) -> FloatArray:
    """(T, n, 10) filtered rows of uncertain body ``bi``, configured joint order."""
    y = mp.linear[f"y{bi}"]                       # (T, n * 10), model joint order
    t_all, n = y.shape[0], model.n
    return np.asarray(y.reshape(t_all, n, 10)[:, model.perm])


def momentum_regression(model: RobotModel, data: CalibrationData, mp: MomentumPass
                        ) -> FilteredModel:
    """The :class:`FilteredModel` of the momentum form (module docstring) from a pass of
    the *declared* box."""
    cfg = model.config
    n, t_all = cfg.n, data.size
    columns, fric_joint = model_columns(model)
    bodies = model.uncertain_bodies
    nb = 10 * len(bodies)
    phi = np.zeros((t_all, n, nb))
    for bi in range(len(bodies)):
        phi[:, :, 10 * bi:10 * bi + 10] = _body_rows(mp, model, bi)
    kappa = mp.linear["rest"].copy()
    channel = {"rotor_inertia": mp.linear["rotor"], "viscous": mp.linear["viscous"],
               "coulomb": mp.sign_mid}
    terms = cfg.terms
    fric = np.zeros((t_all, len(fric_joint)))
    f = 0
    for kind in ("rotor_inertia", "viscous", "coulomb"):
        for j, iv in enumerate(getattr(terms, kind)):
            if iv.is_point:
                kappa[:, j] += iv.lo * channel[kind][:, j]
            else:
                fric[:, f] = channel[kind][:, j]
                f += 1
    fc_max = np.array([max(abs(iv.lo), abs(iv.hi)) for iv in terms.coulomb])
    slack = (mp.linear["velocity_error"] + mp.linear["rounding"]
             + fc_max[None, :] * mp.sign_rad)
    use = mp.stepped & np.isfinite(mp.signal).all(axis=1)
    return FilteredModel(columns, bodies, nb, phi, fric, np.array(fric_joint, np.int64),
                         mp.signal - kappa, -slack, slack, use)


def per_sample_filtered(mp: MomentumPass, lo: FloatArray, hi: FloatArray
                        ) -> tuple[FloatArray, FloatArray]:
    """The filtered (lower, upper) (T, n) of a per-sample interval ``[lo, hi]`` (n,) the
    same at every step (``coulomb_extra + disturbance``), as the detector filters ``[d]``:
    the midpoint through ``h``, the radius through ``|h|``."""
    ones, ones_abs = mp.linear["ones"][:, :1], mp.linear["ones_abs"][:, :1]
    mid, rad = 0.5 * (lo + hi), 0.5 * (hi - lo)
    return (mid[None, :] * ones - rad[None, :] * ones_abs,
            mid[None, :] * ones + rad[None, :] * ones_abs)


def level1_rows_momentum(mp: MomentumPass, use: BoolArray) -> Level1Rows:
    """:class:`~iacli.calibration.identify.Level1Rows` of the momentum form from a pass of
    the box without the per-sample terms: the term ``[d_lo, d_hi]`` enters the detector's
    band as the midpoint through ``h`` and the radius through ``|h|`` (the filtered step
    indicator ``o`` and its ``|h|`` twin ``a``): lower ``+ d_lo (o + a) / 2 + d_hi (o - a) /
    2``, upper ``+ d_lo (o - a) / 2 + d_hi (o + a) / 2``."""
    t_all, n = mp.signal.shape
    o, a = mp.linear["ones"][:, 0], mp.linear["ones_abs"][:, 0]
    plus, minus = 0.5 * (o + a), 0.5 * (o - a)
    fa = np.zeros((t_all, n, 2))
    fb = np.zeros((t_all, n, 2))
    fa[:, :, 0], fa[:, :, 1] = plus[:, None], minus[:, None]
    fb[:, :, 0], fb[:, :, 1] = minus[:, None], plus[:, None]
    return Level1Rows(fa, fb, mp.lower, mp.upper, mp.signal, use & mp.stepped)
