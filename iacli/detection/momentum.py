"""The filtered envelope in the acceleration-free (generalised momentum) form.

The detector compares *filtered* signals only, and one robot has one parameter vector
``pi`` for the whole log, so the filtered rigid-body torque needs no acceleration
(../shared/reference/real-robots.md sec. 2, docs/method.md). Per step ``m`` of a segment
(samples ``m-1 -> m``, ``w_m = 1 / (t_m - t_{m-1})``) the equation of motion integrated over
the step, with the trapezoidal rule for the smooth state terms, reads

    s_m = (p_m - p_{m-1}) w_m + (beta_{m-1} + beta_m) / 2 + f_m + d_m

with ``p = M(q) qd + I_r qd`` the generalised momentum, ``beta = g - C^T qd + F_v qd``, the
signal ``s_m`` the step's mean measured effort (``detection.effort_timing``: ``sampled``
``(tau_{m-1} + tau_m) / 2``; ``held`` the effort logged at ``m-1``, a command held over the
step), ``f_m`` the Coulomb term (eq. 21; within the hull of its per-sample intervals at both
ends) and ``d_m`` in ``[d]``. Every term but ``f`` and ``d`` is linear in ``pi`` (one robot:
the same ``pi`` at every step), so the filtered model ``y_k = sum_m h_{k-m} x_m`` is
``Y_f(k) pi`` + filtered per-sample intervals, and its bound over the box is exact for the
rigid-body part: the exact machinery of :mod:`iacli.dynamics.exact` on filtered rows (its
compiled form, :func:`iacli.dynamics.momentum_kernel.rigid_extremes`, whose per-coordinate
monotonicity screen avoids most of the numpy version's sound but looser centred-form
fallbacks on ill-conditioned KKT systems: the band is never wider, often slightly
narrower).

The filter state is zero at the start of every segment (stream start, interruption,
skipped sample): the filtered signal and model both sum the steps of the segment only,
as the generalised momentum observer does (De Luca's residual starts at 0).

Guaranteed terms besides the parameters:

* velocity error ``|e| <= eps`` (``terms.velocity_error``): through ``p`` it contributes
  ``sum_i c_{k,i} M_i e_i`` with ``c_{k,i} = h_{k-i} w_i - h_{k-i-1} w_{i+1}``, bounded by
  ``|Dh| * (w B) + |h| * (|Dw| B)`` with ``B_i`` a bound on ``|M_i e|`` over the box;
  through ``beta`` by a bilinear bound per sample (both from
  :func:`iacli.dynamics.momentum_kernel.rows`: ``meps``, ``beps``);
* rounding: rows computed in floating point get ``gamma_K`` times their magnitude bounds
  (the momentum rows through the same ``c`` kernel), the recursive filters
  :data:`FILTER_MARGIN` times ``sum |h|`` times the running maximum of their inputs (the
  radii too: through ``|h|`` they run the filter's own recursion when ``h >= 0``), the
  truncated FIR kernels (``|Dh|``, and ``|h|`` of a filter that changes sign) their tail
  mass.

Arrays: (T, n) in configured joint order, the signal unit (N·m, or A with
``detection.signal: current``), unless stated otherwise.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iacli.config import FilterSpec
from iacli.detection.filters import check_cutoff
from iacli.detection.recursion import sos_filter
from iacli.dynamics import momentum_kernel as mk
from iacli.dynamics import terms
from iacli.dynamics.exact import error_budget_k, pi_absmax
from iacli.dynamics.interval import IArray, down, gamma, idiv_pos, up
from iacli.dynamics.model import JointBox, RobotModel
from iacli.errors import IacliError

FloatArray = NDArray[np.float64]

FILTER_MARGIN = 1e-9
"""Relative rounding margin of the recursive filters: ``FILTER_MARGIN * sum|h| *
max|input|`` (running maximum over the segment). A first-order section's accumulated
error is below ``2u / (1 - a) * max|x|`` (``a`` its pole): 2e-14 at a 1 kHz, 1 Hz cutoff;
the margin is 1e5 times that."""

TAIL = 1e-12
"""Truncation of the FIR kernels (``|h|``, ``|Dh|``): the omitted tail mass is below this
fraction of ``sum |h|`` and is added, times the running maximum of the input."""

# --------------------------------------------------------------------------- filters


class RecursiveFilter:
    """The detection filter as a recursion (second-order sections, or an FIR for the
    moving average), applied along time to blocks with zero initial state: (T, C) with
    ``axis=0``, or channel-major (C, T) with ``axis=1`` (the envelope's layout: time
    contiguous, no transposed copies)."""

    def __init__(self, spec: FilterSpec, fs: float) -> None:
        self.kind = spec.kind
        self.sos: FloatArray | None = None
        self.fir: FloatArray | None = None
        if spec.kind == "none":
            self.fir = np.ones(1)
        elif spec.kind == "moving_average":
            assert spec.window_s is not None
            w = max(1, round(spec.window_s * fs))
            self.fir = np.full(w, 1.0 / w)
        else:
            assert spec.cutoff_hz is not None
            fc = spec.cutoff_hz
            check_cutoff(fc, fs)
            if spec.kind == "lowpass":
                a = math.exp(-2.0 * math.pi * fc / fs)
                self.sos = np.tile(np.array([1.0 - a, 0.0, 0.0, 1.0, -a, 0.0]),
                                   (spec.order, 1))
            else:
                from scipy.signal import butter

                self.sos = np.asarray(butter(spec.order, fc, btype="low", fs=fs,
                                             output="sos"), float)
        self.h = self._impulse(spec, fs)
        self.nonneg = bool(np.all(self.h >= 0))
        self.l1 = float(np.abs(self.h).sum())

    def _impulse(self, spec: FilterSpec, fs: float) -> FloatArray:
        if self.fir is not None:
            return np.array(self.fir, dtype=np.float64)
        n = int(min(1 << 16, max(64, 60 * (fs / float(spec.cutoff_hz or 1.0))
                                 * max(1, spec.order))))
        imp = np.zeros((n, 1))
        imp[0] = 1.0
        h, _ = self.apply(imp, None)
        h = h[:, 0]
        mass = np.abs(h)
        tail = np.cumsum(mass[::-1])[::-1]
        small = tail < TAIL * tail[0]
        if not np.any(small) or not np.all(np.isfinite(h)):
            raise IacliError(f"detection.filter: {spec.kind} order {spec.order} at "
                             f"{spec.cutoff_hz:g} Hz does not decay within {n} samples at "
                             f"{fs:g} Hz; raise cutoff_hz or lower the order")
        return np.asarray(h[:max(1, int(np.argmax(small)))])

    def apply(self, x: FloatArray, state: FloatArray | None, axis: int = 0
              ) -> tuple[FloatArray, FloatArray]:
        """Filter ``x`` along time (``axis`` 0: (T, C); 1: (C, T)) from ``state`` (``None``:
        zero; a state only continues a call with the same layout); returns (y, new
        state)."""
        from scipy.signal import lfilter, sosfilt

        c = x.shape[1 - axis]
        if self.sos is not None:
            if axis == 1:        # the envelope's layout: the compiled recursion
                return sos_filter(self.sos, x, state)
            zi = state if state is not None else np.zeros((self.sos.shape[0], 2, c))
            y, zf = sosfilt(self.sos, x, axis=0, zi=zi)
            return np.asarray(y), np.asarray(zf)
        assert self.fir is not None
        if self.fir.shape[0] == 1:
            return x * self.fir[0], np.zeros((0, c))
        k = self.fir.shape[0] - 1
        zi = state if state is not None else np.zeros((k, c) if axis == 0 else (c, k))
        y, zf = lfilter(self.fir, [1.0], x, axis=axis, zi=zi)
        return np.asarray(y), np.asarray(zf)


class FirStream:
    """Causal FIR ``y_k = sum_j g_j z_{k-j}`` of channel-major (C, T) blocks, zero initial
    state."""

    def __init__(self, g: FloatArray) -> None:
        self.g = np.asarray(g, float)
        self.hist: FloatArray | None = None

    def push(self, z: FloatArray) -> FloatArray:
        from scipy.signal import oaconvolve

        k = self.g.shape[0]
        if self.hist is None:
            self.hist = np.zeros((z.shape[0], k - 1))
        full = np.concatenate([self.hist, z], axis=1)
        self.hist = full[:, full.shape[1] - (k - 1):].copy() if k > 1 else full[:, :0].copy()
        if k == 1:
            return np.asarray(z * self.g[0], dtype=np.float64)
        y = oaconvolve(full, self.g[None, :], axes=1)
        return np.asarray(y[:, k - 1:k - 1 + z.shape[1]])


# --------------------------------------------------------------------------- envelope


@dataclass
class MomentumBlock:
    """Filtered values of one block: ``signal``, ``lower``, ``upper``, ``nominal`` (T, n),
    configured order, signal unit; ``shares`` per term (name -> (T, n) half-widths, N·m);
    ``stepped`` (T,) false at a segment's first sample (no step yet: everything is 0)."""

    signal: FloatArray
    lower: FloatArray
    upper: FloatArray
    nominal: FloatArray
    shares: dict[str, FloatArray]
    stepped: NDArray[np.bool_]
    linear: dict[str, FloatArray] | None = None
    """With ``MomentumEnvelope(keep_linear=True)``: the filtered channel groups of the
    linear model, model order, (C, T) each (``signal``, ``rest``, ``y{b}`` (n * 10, T) per
    uncertain body, ``rotor``, ``viscous``, ``ones``; ``ones_abs`` the step indicator
    through ``|h|``; ``velocity_error`` and ``rounding`` the radii; torque units), for
    ``iacli calibrate``."""

    def width_min(self) -> FloatArray:
        """(n,) smallest ``upper - lower`` over the stepped samples (inf if none)."""
        w = np.where(self.stepped[:, None], self.upper - self.lower, np.inf)
        return np.asarray(w.min(axis=0)) if len(w) else np.full(self.upper.shape[1], np.inf)


@dataclass
class SampleRows:
    """Per-sample rows (model order, (., T) arrays by name) and their finiteness (T,)."""

    values: dict[str, FloatArray]
    finite: NDArray[np.bool_]

    def take(self, sl: slice | NDArray[np.int64]) -> SampleRows:
        return SampleRows({k: v[:, sl] for k, v in self.values.items()}, self.finite[sl])


SHARES = ("parameters", "disturbance", "friction_band", "velocity_error", "rounding")


class _Segment:
    """Carry-over within one segment: last sample's rows and values, filter states."""

    def __init__(self) -> None:
        self.last: dict[str, FloatArray] | None = None
        self.states: dict[str, FloatArray | None] = {}
        self.firs: dict[str, FirStream] = {}
        self.maxes: dict[str, FloatArray] = {}


class MomentumEnvelope:
    """Streams (q, qd, effort) blocks through the momentum form (module docstring).

    ``model``: the robot and its box; ``spec``: the detection filter; ``fs``: the log's
    sample rate (Hz); ``unit``: ``"torque"`` or ``"current"``; ``timing``: ``"sampled"``
    or ``"held"``; ``velocity_error`` (n,) rad/s in configured order; ``threads``: the
    compiled per-sample kernels split each block over that many threads; ``keep_linear``:
    blocks carry their filtered linear channels (:attr:`MomentumBlock.linear`).
    """

    def __init__(self, model: RobotModel, spec: FilterSpec, fs: float, unit: str,
                 timing: str, velocity_error: FloatArray, threads: int = 1,
                 keep_linear: bool = False) -> None:
        self.model = model
        self.keep_linear = keep_linear
        self.threads = max(1, threads)
        self.n = model.n
        self.perm = model.perm
        self.inv = np.argsort(model.perm)
        self.filt = RecursiveFilter(spec, fs)
        self.unit = unit
        self.timing = timing
        self.eps = np.asarray(velocity_error, float)[self.inv]     # model order
        h = self.filt.h
        self.habs = np.abs(h)
        # Dh_j = h_j - h_{j-1} for j = 0..K (h_{-1} = h_K = 0): K + 1 taps
        self.dh_abs = np.abs(np.diff(np.concatenate([[0.0], h, [0.0]])))
        self.bodies = model.uncertain_bodies
        self.absmax = [pi_absmax(b) for b in self.bodies]
        self.pi_nom = [b.pi_link(b.mass_nom, b.com_nom, b.ic_nom) for b in self.bodies]
        self._absmax = np.array(self.absmax).reshape(len(self.bodies), 10)
        self._pinom = np.array(self.pi_nom).reshape(len(self.bodies), 10)
        self.gam = gamma(error_budget_k(self.n))
        band = model.joint_box.band
        self._band_jb = dataclasses.replace(model.joint_box, band=np.stack(
            [down(band[:, 0] - self.eps), up(band[:, 1] + self.eps)], axis=1))
        self._seg = _Segment()
        jb = model.joint_box
        tpa = jb.torque_per_amp
        self.k: IArray | None = None
        if unit == "current":
            if tpa is None:
                raise IacliError("motors.torque_per_amp: missing, needed by "
                                 "detection.signal: current")
            self.k = IArray(tpa[:, 0], tpa[:, 1])

    @property
    def delay_samples(self) -> float:
        s = float(self.filt.h.sum())
        return float(np.arange(self.filt.h.shape[0]) @ self.filt.h / s) if s else 0.0

    def reset(self) -> None:
        """The next sample starts a new segment (zero filter state)."""
        self._seg = _Segment()

    # ------------------------------------------------------------------ per sample

    def _sample_rows(self, q: FloatArray, qd: FloatArray, effort: FloatArray
                     ) -> dict[str, FloatArray]:
        """Per-sample quantities of a block, model order, shape (n, T) unless noted."""
        m = self.model
        rows = mk.rows(m, q, qd, self.eps, self.threads)
        jb = m.joint_box
        # the true velocity is within eps of the measured one: widen the band by it, so the
        # Coulomb sign interval covers the true sign (coulomb_interval includes [F_c2])
        ci = terms.coulomb_interval(self._band_jb, qd)
        fric_lo, fric_hi = ci.lo, ci.hi
        out: dict[str, FloatArray] = {
            "p_rest": rows["p_rest"], "b_rest": rows["b_rest"], "qd": qd,
            "p_abs": rows["p_abs"], "b_abs": rows["b_abs"],
            "fric_lo": np.asarray(fric_lo), "fric_hi": np.asarray(fric_hi),
            "fric_nom": terms.velocity_terms_nominal(jb, qd)
            - JointBox.nominal(jb.viscous)[:, None] * qd
            - JointBox.nominal(jb.disturbance)[:, None],
            "effort": effort,
        }
        for bi in range(len(self.bodies)):
            out[f"py{bi}"] = rows["p_ys"][bi]
            out[f"by{bi}"] = rows["b_ys"][bi]
        # |M e| and |beta(qd) - beta(qd - e)| (rigid body, compiled), plus rotor / viscous
        eps = self.eps[:, None]
        out["meps"] = rows["meps"] + np.max(np.abs(jb.rotor), axis=1)[:, None] * eps
        out["beps"] = rows["beps"] + np.max(np.abs(jb.viscous), axis=1)[:, None] * eps
        return out

    # ------------------------------------------------------------------ public

    def rows(self, q: FloatArray, qd: FloatArray, effort: FloatArray) -> SampleRows:
        """Per-sample rows of a block (``q``, ``qd``, ``effort`` (T, n), configured order),
        for :meth:`push_rows`; ``finite`` (T,) marks the samples whose rows are all finite
        (a glitch can overflow them: the caller skips those and restarts after them)."""
        inv = self.inv
        qm, qdm, em = q[:, inv].T, qd[:, inv].T, effort[:, inv].T
        with np.errstate(all="ignore"):
            cur = self._sample_rows(qm, qdm, em)
        finite = np.ones(q.shape[0], dtype=bool)
        for v in cur.values():
            finite &= np.isfinite(v).all(axis=0)
        return SampleRows(cur, finite)

    def push(self, t: FloatArray, q: FloatArray, qd: FloatArray, effort: FloatArray
             ) -> MomentumBlock:
        """One block of one segment: ``t`` (T,) s, ``q``, ``qd``, ``effort`` (T, n),
        configured order (every row finite). Call :meth:`reset` before a block that starts
        a new segment."""
        return self.push_rows(t, self.rows(q, qd, effort))

    def _rigid_bounds(self, parts: dict[str, FloatArray], y: FloatArray, offs: list[int],
                      n: int, tt: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The rigid-body + rotor + viscous part over the box, exact on the filtered rows
        (``y`` (C, T) the filtered block, ``offs`` the first row of each uncertain
        body's rows): (upper, lower, nominal, magnitude bound), (n, T) each, N·m, model
        order."""
        jb = self.model.joint_box
        rest = parts["rest"]
        up_p, lo_p, nom, mag = rest.copy(), rest.copy(), rest.copy(), np.abs(rest)
        if self.bodies:
            mk.rigid_extremes(self.model, y, offs, self._pinom, self._absmax, up_p, lo_p,
                              nom, mag, self.threads)
        for key, box in (("rotor", jb.rotor), ("viscous", jb.viscous)):
            r = parts[key]
            a_lo, a_hi = box[:, 0:1] * r, box[:, 1:2] * r
            up_p += np.maximum(a_lo, a_hi)
            lo_p += np.minimum(a_lo, a_hi)
            nom += JointBox.nominal(box)[:, None] * r
            mag += np.max(np.abs(box), axis=1)[:, None] * np.abs(r)
        return up_p, lo_p, nom, mag

    def _through_habs(self, seg: _Segment, radii: FloatArray) -> FloatArray:
        """Non-negative radii (C, T) through ``|h|``: the filter's own recursion when
        ``h >= 0`` (untruncated; its rounding is in ``rnd``), else the truncated FIR."""
        if self.filt.nonneg:
            out, seg.states["abs"] = self.filt.apply(radii, seg.states.get("abs"), axis=1)
            return out
        if "habs" not in seg.firs:
            seg.firs["habs"] = FirStream(self.habs)
        return seg.firs["habs"].push(radii)

    def _input_scale(self, cols: list[FloatArray]) -> FloatArray:
        """Scale (n, T) of the recursion's inputs ``cols`` (:meth:`push_rows`' channel
        groups), the sum over channels of ``|x| |pi|max``: its rounding margin (the
        rounding of the inputs themselves is covered by the velocity-error radii)."""
        jb = self.model.joint_box
        n, tt = self.n, cols[0].shape[1]
        scale = np.abs(cols[0]) + np.abs(cols[1]) + 1.0
        o = 2
        for bi in range(len(self.bodies)):
            scale += np.einsum("ipt,p->it", np.abs(cols[o]).reshape(n, 10, tt),
                               self.absmax[bi])
            o += 1
        return np.asarray(scale + np.max(np.abs(jb.rotor), axis=1)[:, None] * np.abs(cols[o])
                          + np.max(np.abs(jb.viscous), axis=1)[:, None] * np.abs(cols[o + 1])
                          + np.abs(cols[o + 2]) + np.abs(cols[o + 3]))

    def push_rows(self, t: FloatArray, rows: SampleRows) -> MomentumBlock:
        """:meth:`push` from rows computed by :meth:`rows` (``t`` (T,) s)."""
        cur = rows.values
        seg = self._seg
        n, tt = self.n, t.shape[0]
        prev = seg.last

        def shifted(key: str) -> FloatArray:
            """The previous sample's values (n', T): carried, then the block shifted."""
            a = cur[key]
            first = prev[key] if prev is not None else a[:, :1]
            return np.concatenate([first, a[:, :-1]], axis=1)

        t_prev = np.concatenate([prev["t"] if prev is not None else [math.nan], t[:-1]])
        with np.errstate(invalid="ignore", divide="ignore"):
            w = 1.0 / (t - t_prev)
        w = np.where(np.isfinite(w) & (w > 0), w, 0.0)   # a segment's first sample: no step
        w_prev = np.concatenate([prev["w"] if prev is not None else [0.0], w[:-1]])
        step = w > 0
        seg.last = {k: v[:, -1:].copy() for k, v in cur.items()}
        seg.last["t"] = t[-1:].copy()
        seg.last["w"] = w[-1:].copy()

        cols: list[FloatArray] = []
        names: list[str] = []

        def add(name: str, a: FloatArray) -> None:
            names.append(name)
            cols.append(np.where(step, a, 0.0))

        eff_prev = shifted("effort")
        add("signal", 0.5 * (cur["effort"] + eff_prev) if self.timing == "sampled"
            else eff_prev)
        add("rest", (cur["p_rest"] - shifted("p_rest")) * w
            + 0.5 * (cur["b_rest"] + shifted("b_rest")))
        for bi in range(len(self.bodies)):
            add(f"y{bi}", (cur[f"py{bi}"] - shifted(f"py{bi}")) * w
                + 0.5 * (cur[f"by{bi}"] + shifted(f"by{bi}")))
        qd_prev = shifted("qd")
        add("rotor", (cur["qd"] - qd_prev) * w)
        add("viscous", 0.5 * (cur["qd"] + qd_prev))
        f_lo = np.minimum(cur["fric_lo"], shifted("fric_lo"))
        f_hi = np.maximum(cur["fric_hi"], shifted("fric_hi"))
        add("fric_mid", 0.5 * (f_lo + f_hi))
        add("fric_nom", 0.5 * (cur["fric_nom"] + shifted("fric_nom")))
        add("ones", np.ones((1, tt)))
        y, seg.states["main"] = self.filt.apply(np.concatenate(cols, axis=0),
                                                seg.states.get("main"), axis=1)
        parts, starts = _split(y, names, [c.shape[0] for c in cols])

        jb = self.model.joint_box
        rm = _running_max(self._input_scale(cols), seg, "scale")
        b_abs2 = cur["b_abs"] + shifted("b_abs")

        # per-step radii through |h| (and the momentum-row errors through |Dh|)
        f_rad = np.where(step, np.nextafter(0.5 * (f_hi - f_lo), np.inf), 0.0)
        big_b = cur["meps"] + self.gam * cur["p_abs"]
        big_b_prev = shifted("meps") + self.gam * shifted("p_abs")
        u1 = np.where(step, w * big_b, 0.0)
        u2 = np.where(step, np.abs(w_prev - w) * big_b_prev, 0.0)
        b_err = np.where(step, 0.5 * (cur["beps"] + shifted("beps"))
                         + 0.5 * self.gam * b_abs2, 0.0)
        ones = step[None, :].astype(float)
        if "dh" not in seg.firs:
            seg.firs["dh"] = FirStream(self.dh_abs)
        ha = self._through_habs(seg, np.concatenate([f_rad, u2, b_err, ones], axis=0))
        rad_f, u2_f, berr_f, s_abs = ha[:n], ha[n:2 * n], ha[2 * n:3 * n], ha[3 * n:]
        u1_f = seg.firs["dh"].push(u1)
        rm_fir = _running_max(f_rad + u2 + b_err + 1.0 + 2.0 * u1, seg, "fir")
        l1 = self.filt.l1
        # the radii's scale (the [d] radius rides on the filtered step indicator)
        r_scale = rm_fir * (1.0 + np.max(np.abs(jb.disturbance), axis=1)[:, None])
        tail = 2.0 * TAIL * l1 * r_scale

        up_p, lo_p, nom, mag = self._rigid_bounds(
            parts, y, [starts[f"y{bi}"] for bi in range(len(self.bodies))], n, tt)
        # [d]: the same interval at every step, filtered (mid through h, radius through |h|)
        d = jb.disturbance
        dm = JointBox.nominal(d)[:, None]
        dr = 0.5 * (d[:, 1:2] - d[:, 0:1])
        s_signed = parts["ones"]
        d_mid, d_rad = dm * s_signed, dr * s_abs
        fm = parts["fric_mid"]
        vel_err = u1_f + u2_f + berr_f
        mag += np.abs(fm) + rad_f + np.abs(d_mid) + d_rad + vel_err
        rnd = self.gam * mag + FILTER_MARGIN * l1 * (rm + r_scale) + tail
        lower = lo_p + fm + d_mid - rad_f - d_rad - vel_err - rnd
        upper = up_p + fm + d_mid + rad_f + d_rad + vel_err + rnd
        nominal = nom + parts["fric_nom"] + d_mid
        shares = {"parameters": 0.5 * (up_p - lo_p), "disturbance": d_rad,
                  "friction_band": rad_f, "velocity_error": vel_err, "rounding": rnd}
        if self.unit == "current":
            k = self.k
            assert k is not None
            cur_iv = idiv_pos(IArray(lower, upper), IArray(k.lo[:, None], k.hi[:, None]))
            lower, upper = cur_iv.lo, cur_iv.hi
            nominal = nominal / (0.5 * (k.lo + k.hi))[:, None]
        nominal = np.clip(nominal, lower, upper)
        perm = self.perm
        linear = ({**parts, "ones_abs": s_abs, "velocity_error": vel_err, "rounding": rnd}
                  if self.keep_linear else None)
        return MomentumBlock(parts["signal"][perm].T, lower[perm].T, upper[perm].T,
                             nominal[perm].T, {k: v[perm].T for k, v in shares.items()},
                             step, linear)


def _split(y: FloatArray, names: list[str], sizes: list[int]
           ) -> tuple[dict[str, FloatArray], dict[str, int]]:
    """The filtered block ``y`` (C, T) by channel group: name -> (size, T) view, and each
    group's first row."""
    parts: dict[str, FloatArray] = {}
    starts: dict[str, int] = {}
    o = 0
    for name, s in zip(names, sizes, strict=True):
        parts[name] = y[o:o + s]
        starts[name] = o
        o += s
    return parts, starts


def _running_max(a: FloatArray, seg: _Segment, key: str) -> FloatArray:
    """Running maximum along time (n, T) of ``a``, carried over the segment's blocks."""
    rm = np.maximum.accumulate(a, axis=1)
    last = seg.maxes.get(key)
    if last is not None:
        rm = np.maximum(rm, last)
    seg.maxes[key] = rm[:, -1:].copy()
    return rm
