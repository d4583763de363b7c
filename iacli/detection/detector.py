"""The filtered interval collision detector (paper sec. III-B, eqs. 20-26).

Per sample of a log: the guaranteed envelope of the measured signal (torque, or current
through ``motors.torque_per_amp``) at the measured position and velocity, with the
acceleration interval ``[qdd] = qdd_source + acceleration_error`` (eq. 20), modified Coulomb
friction (eq. 21) and disturbance ``[d]``; the signal and the bounds go through the same
causal filter (bounds soundly: :mod:`iacli.detection.filters`); a sample whose filtered
signal is outside its filtered bounds on any joint is a collision (no false alarm is
possible while the robot stays inside its declared uncertainty).

Acceleration source (``detection.acceleration``): the controller's desired acceleration
(``desired``); else the backward difference of the desired velocity; else (``measured``)
the backward difference of the measured velocity. A differentiated velocity carries noise
and a lag of half a step: ``acceleration_error`` must cover it. The detector estimates the
noise of the differentiated signal (robust scale of its second difference) and warns when
4 sigma of it exceeds the configured ``acceleration_error``.

Everything streams: a log is processed chunk by chunk with the filter, differentiation
and event state carried over, so memory does not grow with the log.
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from iacli.config import Config, load_config
from iacli.detection.events import EventBuilder
from iacli.detection.filters import BoundFilter, impulse_response
from iacli.detection.momentum_run import MomentumRun
from iacli.detection.results import BlockSink, DetectedBlock, DetectionResult, PreparedBlock
from iacli.dynamics.envelope import torque_envelope
from iacli.dynamics.model import RobotModel, build_model
from iacli.errors import LogError
from iacli.logs.base import LogChunk, LogReader, LogSpec

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------- workers

_WORKER: dict[str, Any] = {}


def _worker_init(cfg: Config) -> None:
    from threadpoolctl import threadpool_limits

    _WORKER["limits"] = threadpool_limits(1)
    _WORKER["model"] = build_model(cfg)


def _cpus() -> int:
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


COMPILED_FROM = 8192
"""The exact envelope of a log runs in the compiled kernel when its first block has this
many samples (a long log: the kernel's ~0.9 s load pays off over the blocks that follow),
else in numpy; one backend per log (see iacli.dynamics.exact.AUTO_MIN_SAMPLES)."""


def _pool(jobs: int, cfg: Config) -> ProcessPoolExecutor:
    """Worker processes, each limited to one BLAS thread (``jobs`` workers must not each
    start a BLAS thread per core: on 2 cores that made ``--jobs 2`` no faster)."""
    return ProcessPoolExecutor(jobs, initializer=_worker_init, initargs=(cfg,))


def _envelope_job(args: tuple[Any, ...]) -> tuple[FloatArray, FloatArray, FloatArray]:
    q, qd, qdd, method, unit, backend = args
    with np.errstate(all="ignore"):     # non-finite rows are dropped by the caller
        env = torque_envelope(_WORKER["model"], q, qd, (qdd, qdd), method=method, unit=unit,
                              backend=backend)
    return env.lower, env.upper, env.nominal


# --------------------------------------------------------------------------- detector


class Detector:
    """Streams logs through the envelope, the filter and the event builder.

    ``model``: built from the config; ``method`` ``"exact"`` or ``"ianea"`` (the per-sample
    form); ``jobs`` > 1 computes per-sample envelopes of consecutive chunks in worker
    processes (per-sample form; started from the second chunk on) or the next block's
    momentum rows in threads (momentum form), with the same results; ``jobs=0``: one per
    available CPU. ``form``: overrides ``detection.form`` (``"momentum"``,
    ``"per_sample"`` or ``"auto"``).
    """

    def __init__(self, model: RobotModel, method: str = "exact", jobs: int = 1,
                 chunk: int = 16384, form: str | None = None) -> None:
        self.model = model
        if form not in (None, "auto", "momentum", "per_sample"):
            raise ValueError(f"form: expected auto, momentum or per_sample, got {form!r}")
        self.form = form or model.config.detection.form
        self.cfg: Config = model.config
        self.spec = self.cfg.detection
        self.method = method
        self.jobs = jobs if jobs > 0 else _cpus()
        self.chunk = chunk
        self.unit = self.spec.signal
        vel = self.cfg.limits.velocity
        # a measured speed 10x above the limit is a glitch, not the robot
        self._vmax = (None if vel is None else
                      10.0 * np.array([max(abs(iv.lo), abs(iv.hi)) for iv in vel]))

    # ------------------------------------------------------------------ public

    def run(self, reader: LogReader, sinks: tuple[BlockSink, ...] = (),
            progress: Callable[[int], None] | None = None) -> DetectionResult:
        """Process one opened log to the end."""
        t0 = time.perf_counter()
        n = self.cfg.n
        res = DetectionResult(reader.report.path, reader.report, self.cfg.joints, self.unit,
                              self.method, "", {}, [])
        builder = EventBuilder(self.cfg.joints, self.spec.merge_gap)
        state = _StreamState(n)
        filt: BoundFilter | None = None
        nom_filt: BoundFilter | None = None
        width_sum = np.zeros(n)
        width_min = np.full(n, np.inf)
        first_t = last_t = math.nan
        pool: ProcessPoolExecutor | None = None
        pending: deque[tuple[PreparedBlock, Future[Any] | tuple[Any, ...]]] = deque()
        chunks = 0
        backend = ""

        def envelope(p: PreparedBlock) -> Future[Any] | tuple[Any, ...]:
            nonlocal pool, chunks, backend
            chunks += 1
            if not backend:     # one backend per log, chosen from its first chunk's size
                backend = "compiled" if len(p.q) >= COMPILED_FROM else "numpy"
            if pool is None and self.jobs > 1 and chunks > 1:
                pool = _pool(self.jobs, self.cfg)      # a log of one chunk needs no workers
            if pool is not None:
                return pool.submit(_envelope_job, (p.q, p.qd, p.qdd, self.method, self.unit,
                                                   backend))
            with np.errstate(all="ignore"):     # non-finite rows are dropped below
                env = torque_envelope(self.model, p.q, p.qd, (p.qdd, p.qdd),
                                      method=self.method,  # type: ignore[arg-type]
                                      unit=self.unit,  # type: ignore[arg-type]
                                      backend=backend)
            return env.lower, env.upper, env.nominal

        def finish_one() -> None:
            nonlocal filt, nom_filt, first_t, last_t
            p, fut = pending.popleft()
            lower, upper, nominal = fut.result() if isinstance(fut, Future) else fut
            finite = (np.isfinite(lower).all(axis=1) & np.isfinite(upper).all(axis=1)
                      & np.isfinite(nominal).all(axis=1))
            if not finite.all():
                # e.g. an absurd measured velocity: drop, restart the filter after it
                self._skip(state, res, "non-finite envelope", ~finite, p.t, p.index)
                restart = p.restart | np.concatenate([[False], ~finite[:-1]])
                keep = np.flatnonzero(finite)
                lower, upper, nominal = lower[keep], upper[keep], nominal[keep]
                p = PreparedBlock(p.t[keep], p.index[keep], p.q[keep], p.qd[keep], p.qdd[keep],
                              p.effort[keep], restart[keep])
                if not finite[-1]:
                    state.pending_filter_restart = True
                if p.t.size == 0:
                    return
            if state.pending_filter_restart:
                p.restart[0] = True
                state.pending_filter_restart = False
            if filt is None or nom_filt is None:
                try:
                    fs = state.rate()
                except LogError as err:
                    raise LogError(f"{res.path}: {err}") from None
                h = impulse_response(self.spec.filter, fs)
                filt = BoundFilter(h, n)
                nom_filt = BoundFilter(h, n)
                res.filter = {**vars(self.spec.filter), "sample_rate_hz": fs, "taps": len(h),
                              "nonnegative_response": filt.nonneg,
                              "delay_s": filt.delay_samples / fs}
            # restart the filter at interruptions: process the block in pieces
            cuts = [0, *np.flatnonzero(p.restart).tolist(), len(p.t)]
            for a, b in itertools.pairwise(cuts):
                if b <= a:
                    continue
                if p.restart[a]:
                    filt.reset()
                    nom_filt.reset()
                sl = slice(a, b)
                xs, lo_f, hi_f = filt.push(p.effort[sl], lower[sl], upper[sl])
                c0, _, _ = nom_filt.push(nominal[sl], nominal[sl], nominal[sl])
                excess = builder.push(p.t[sl], p.index[sl], xs, lo_f, hi_f, c0)
                blk = DetectedBlock(p.t[sl], p.index[sl], xs, lo_f, hi_f, c0, excess, q=p.q[sl])
                for s in sinks:
                    s.push(blk)
                w = hi_f - lo_f
                width_sum[:] += w.sum(axis=0)
                width_min[:] = np.minimum(width_min, w.min(axis=0))
            res.samples += len(p.t)
            if math.isnan(first_t):
                first_t = float(p.t[0])
            last_t = float(p.t[-1])
            if progress is not None:
                progress(res.samples)

        mom: MomentumRun | None = None
        form = ""
        try:
            for chunk in reader.chunks(self.chunk):
                if not form:
                    form = self._form(chunk)
                    res.form = form
                p = self._prepare(chunk, state, res, need_qdd=form == "per_sample")
                if p is None:
                    continue
                if form == "momentum":
                    mom = mom or MomentumRun(self.model, self.spec, self.unit, self.jobs,
                                             state, res, builder, sinks, self._skip, progress)
                    mom.push(p)
                    continue
                pending.append((p, envelope(p)))
                while len(pending) > self.jobs:
                    finish_one()
            while pending:
                finish_one()
            if mom is not None:
                width_sum, width_min, first_t, last_t = mom.finish()
        finally:
            if pool is not None:
                pool.shutdown(cancel_futures=True)
            if mom is not None:
                mom.close()
        if mom is not None:
            res.width_share = {k: (v / max(1, res.samples)).tolist()
                               for k, v in mom.share_sum.items()}
        if res.samples == 0:
            raise LogError(f"{res.path}: no usable samples (read {reader.report.samples}; "
                           f"skipped: {_fmt_skips(reader.report.skipped) or 'none'})")
        res.events = builder.finish()
        res.acceleration_source = (state.source or "none") if form != "momentum" else "none"
        if form == "momentum" and any(iv.lo != 0 or iv.hi != 0
                                      for iv in self.cfg.terms.acceleration_error):
            res.warnings.append("acceleration_error is declared but not used: the momentum "
                                "form needs no acceleration (detection.form: per_sample "
                                "uses it)")
        res.interruptions = state.interruptions
        if res.samples:
            res.width_mean = (width_sum / res.samples).tolist()
            res.width_min = width_min.tolist()
            res.duration_s = last_t - first_t
            res.t_first = first_t
        res.accel_noise = state.noise_estimate()
        self._noise_warning(res, state.median_step())
        note = reader.report.unit_note.lower()
        if note:
            says_current = "current" in note.split(";")[0]
            if says_current != (self.unit == "current"):
                res.warnings.append(
                    f"the log's unit note says {reader.report.unit_note!r} but "
                    f"detection.signal is {self.unit}: check the config")
        if state.zero_velocity and state.moved:
            res.warnings.append("the measured velocity is exactly 0 at every sample while the "
                                "positions move: the log probably does not record velocity")
        for reason, count in state.skipped.items():
            res.skipped[reason] = res.skipped.get(reason, 0) + count
        res.elapsed_s = time.perf_counter() - t0
        return res

    def prepared(self, reader: LogReader) -> tuple[DetectionResult, Iterator[PreparedBlock]]:
        """The detector's input stage alone: the log's samples with time checks, velocity
        and acceleration sources and every skip applied (counted in the returned result,
        filled while the iterator is consumed; ``acceleration_source`` set at the end).
        ``iacli calibrate`` reads logs through this, exactly as ``detect`` does: the form
        (``result.form``) resolved from the first chunk as :meth:`run` resolves it, and in
        the momentum form no acceleration source (no first-sample drop, no velocity
        filled from positions); ``result.filter["sample_rate_hz"]`` is then the rate
        :meth:`run` would set its filter for."""
        res = DetectionResult(reader.report.path, reader.report, self.cfg.joints, self.unit,
                              self.method, "", {}, [])
        state = _StreamState(self.cfg.n)
        res.form = ""

        def gen() -> Iterator[PreparedBlock]:
            for chunk in reader.chunks(self.chunk):
                if not res.form:
                    res.form = self._form(chunk)
                p = self._prepare(chunk, state, res, need_qdd=res.form == "per_sample")
                if p is not None:
                    if res.form == "momentum":      # the velocity-noise estimate run() makes
                        state.note_noise(p.qd, np.diff(p.t, prepend=math.nan), p.restart)
                    yield p
            res.acceleration_source = ((state.source or "none") if res.form == "per_sample"
                                       else "none")
            res.interruptions = state.interruptions
            try:                 # the rate run() sets its filter for: the same statistics
                res.filter = {"sample_rate_hz": state.rate()}
            except LogError:
                res.filter = {}
            res.accel_noise = state.noise_estimate()
            self._noise_warning(res, state.median_step())
            for reason, count in state.skipped.items():
                res.skipped[reason] = res.skipped.get(reason, 0) + count

        return res, gen()

    # ------------------------------------------------------------------ internals

    def _noise_warning(self, res: DetectionResult, step: float = math.nan) -> None:
        if res.form == "momentum":
            if res.accel_noise is not None and math.isfinite(step):
                # the estimate is of the difference quotient: sqrt(2) s / dt
                res.velocity_noise = [x * step / math.sqrt(2.0) for x in res.accel_noise]
                res.accel_noise = None
                eps = self.cfg.terms.velocity_error_bound()
                for name, sig, e in zip(self.cfg.joints, res.velocity_noise, eps,
                                        strict=True):
                    if sig > 0.8 * e:
                        res.warnings.append(
                            f"{name}: the measured velocity has noise ~{sig:.3g} rad/s "
                            f"(1 sigma), close to or above velocity_error ({e:g} rad/s): "
                            "false alarms are possible; declare velocity_error")
            return
        if res.accel_noise is None or res.acceleration_source == "desired_acceleration":
            return
        err = self.cfg.terms.acceleration_error
        for j, (name, sig) in enumerate(zip(self.cfg.joints, res.accel_noise, strict=True)):
            half = min(-err[j].lo, err[j].hi)
            if 4.0 * sig > half:
                res.warnings.append(
                    f"{name}: the differentiated {res.acceleration_source} has noise "
                    f"~{sig:.3g} rad/s^2 (1 sigma), more than a quarter of acceleration_error "
                    f"({err[j]}): false alarms are possible; widen acceleration_error or log "
                    f"desired accelerations")

    def _form(self, chunk: LogChunk) -> str:
        """The envelope form for this log: ``detection.form``, ``auto`` resolved from the
        first chunk (momentum when the log carries measured velocities)."""
        form = self.form
        if form == "auto":
            vel = np.asarray(chunk.velocity, float)
            form = "momentum" if vel.size and not np.isnan(vel).all() else "per_sample"
        log.info("envelope form: %s", form)
        return form

    def _prepare(self, chunk: LogChunk, st: _StreamState, res: DetectionResult,
                 need_qdd: bool = True) -> PreparedBlock | None:
        t = np.asarray(chunk.t, float)
        if t.size == 0:
            return None
        index = (np.asarray(chunk.index, np.int64) if chunk.index is not None
                 else np.arange(st.count, st.count + t.size, dtype=np.int64))
        st.count += t.size
        arrays = {f: getattr(chunk, f) for f in ("position", "velocity", "effort",
                                                  "desired_velocity", "desired_acceleration")}
        # time must increase (readers guarantee it; in-memory logs may not)
        last = -math.inf if math.isnan(st.last_t) else st.last_t
        before = np.maximum.accumulate(np.concatenate([[last], t]))[:-1]
        forward = t > before
        if not forward.all():
            bad = ~forward
            self._skip(st, res, "non-increasing time", bad, t, index)
            t, index = t[forward], index[forward]
            arrays = {k: (None if v is None else np.asarray(v)[forward])
                      for k, v in arrays.items()}
            if t.size == 0:
                return None
        st.observe_rate(t)
        max_step = self.spec.max_step or self.spec.gap_factor * st.median_step()
        prev_t = np.concatenate([[st.last_t], t[:-1]])
        dt = t - prev_t
        restart = ~(dt <= max_step)            # NaN (first sample) -> restart
        for k in np.flatnonzero(restart):
            if not math.isnan(prev_t[k]):
                st.interruptions.append((float(prev_t[k]), float(t[k])))
        restart[0] |= st.pending_restart
        st.last_t = float(t[-1])

        q = np.asarray(arrays["position"], float)
        qd = np.asarray(arrays["velocity"], float)
        if st.zero_velocity and np.any(np.nan_to_num(qd) != 0):
            st.zero_velocity = False
        if not st.moved and q.shape[0] > 1:
            with np.errstate(invalid="ignore"):
                st.moved = bool(np.any(np.ptp(q, axis=0) > 1e-6))
        # velocity: measured, else backward difference of positions
        if need_qdd and np.isnan(qd).any():     # (momentum form: NaN velocity skipped)
            dq = _backward_diff(q, st.last_q, dt, restart)
            qd = np.where(np.isnan(qd), dq, qd)
        st.last_q = q[-1].copy()
        src = self._source(chunk, st, res.path) if need_qdd else "none"
        if not need_qdd:
            qdd = np.zeros_like(qd)
        elif src == "desired_acceleration":
            qdd = np.asarray(arrays["desired_acceleration"], float)
        else:
            dv = arrays["desired_velocity"]
            base = np.asarray(dv, float) if src == "desired_velocity" and dv is not None else qd
            qdd = _backward_diff(base, st.last_v, dt, restart)
            st.note_noise(base, dt, restart)
            st.last_v = base[-1].copy()
        effort = np.asarray(arrays["effort"], float)
        bad_state = ~(np.isfinite(q).all(axis=1) & np.isfinite(qd).all(axis=1))
        bad_qdd = ~np.isfinite(qdd).all(axis=1) & ~bad_state
        bad_effort = ~np.isfinite(effort).all(axis=1) & ~bad_state & ~bad_qdd
        bad_speed = np.zeros(t.size, dtype=bool)
        if self._vmax is not None:
            bad_speed = (np.abs(np.nan_to_num(qd)) > self._vmax).any(axis=1)
            bad_speed &= ~(bad_state | bad_qdd | bad_effort)
        why_qdd = ("no desired acceleration" if src.startswith("desired")
                   else "no derivative (first sample of a segment)")
        for why, mask in (("non-finite position or velocity", bad_state), (why_qdd, bad_qdd),
                          ("non-finite effort", bad_effort),
                          ("velocity above 10x limits.velocity", bad_speed)):
            if mask.any():
                self._skip(st, res, why, mask, t, index)
        ok = ~(bad_state | bad_qdd | bad_effort | bad_speed)
        st.pending_restart = not bool(ok[-1])
        if not ok.all():
            # the sample after a skipped one restarts the filter
            restart = restart | np.concatenate([[False], ~ok[:-1]])
            keep = np.flatnonzero(ok)
            if keep.size == 0:
                return None
            t, index, q, qd, qdd, effort, restart = (a[keep] for a in (t, index, q, qd, qdd,
                                                                        effort, restart))
        return PreparedBlock(t, index, q, qd, qdd, effort, restart)

    @staticmethod
    def _skip(st: _StreamState, res: DetectionResult, why: str, mask: NDArray[np.bool_],
              t: FloatArray, index: NDArray[np.int64]) -> None:
        count = int(mask.sum())
        st.skip(why, count)
        first = int(np.argmax(mask))
        res.log.skip(f"detector: {why}", count, (float(t[first]), int(index[first])))

    def _source(self, chunk: LogChunk, st: _StreamState, path: str) -> str:
        """The acceleration source, fixed for the stream from what the log carries at all
        (desired arrays present), not from the first chunk's values."""
        if st.source is not None:
            return st.source
        mode = self.spec.acceleration
        has_acc = chunk.desired_acceleration is not None
        has_vel = chunk.desired_velocity is not None
        if mode == "desired" and not (has_acc or has_vel):
            raise LogError(f"{path}: detection.acceleration is desired, but the log has no "
                           "desired acceleration or velocity (controller state)")
        if mode == "measured":
            st.source = "measured_velocity"
        elif has_acc:
            st.source = "desired_acceleration"
        elif has_vel:
            st.source = "desired_velocity"
        else:
            st.source = "measured_velocity"
        log.info("acceleration source: %s", st.source)
        return st.source


def _fmt_skips(skipped: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in skipped.items())


def _backward_diff(a: FloatArray, last: FloatArray | None, dt: FloatArray,
                   restart: NDArray[np.bool_]) -> FloatArray:
    """Backward difference (T, n) of ``a`` (T, n) with steps ``dt`` (T,); NaN where the
    previous sample is unknown (stream start or interruption)."""
    prev = np.concatenate([(last if last is not None else np.full(a.shape[1], np.nan))[None],
                           a[:-1]], axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.asarray((a - prev) / dt[:, None], dtype=np.float64)
    d[restart] = np.nan
    return d


class _StreamState:
    """Carry-over between chunks: last values, step statistics, the source, counters."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.count = 0
        self.last_t = math.nan
        self.last_q: FloatArray | None = None
        self.last_qd: FloatArray | None = None
        self.last_v: FloatArray | None = None
        self.source: str | None = None
        self.pending_restart = False
        self.pending_filter_restart = False
        self.zero_velocity = True
        self.moved = False
        self.steps: list[float] = []
        self.interruptions: list[tuple[float, float]] = []
        self.skipped: dict[str, int] = {}
        self._noise: list[FloatArray] = []

    def observe_rate(self, t: FloatArray) -> None:
        if len(self.steps) < 4096 and t.size > 1:
            self.steps.extend(np.diff(t)[:4096].tolist())

    def median_step(self) -> float:
        return float(np.median(self.steps)) if self.steps else math.inf

    def rate(self) -> float:
        m = self.median_step()
        if not (math.isfinite(m) and m > 0):
            raise LogError("the log needs at least 2 samples with increasing time to set "
                           "the filter's sample rate")
        return 1.0 / m

    def skip(self, why: str, count: int) -> None:
        self.skipped[why] = self.skipped.get(why, 0) + count

    def note_noise(self, v: FloatArray, dt: FloatArray, restart: NDArray[np.bool_]) -> None:
        if len(self._noise) >= 64 or v.shape[0] < 8:
            return
        d2 = np.diff(v, 2, axis=0)
        step = np.median(dt[np.isfinite(dt) & ~restart]) if np.any(~restart) else math.nan
        if not math.isfinite(step) or step <= 0:
            return
        d2 = d2[np.isfinite(d2).all(axis=1)]
        if d2.shape[0] < 4:
            return
        mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
        # white velocity noise s: second difference has std sqrt(6) s, the backward
        # difference quotient sqrt(2) s / dt
        self._noise.append(1.4826 * mad / math.sqrt(3.0) / step)

    def noise_estimate(self) -> list[float] | None:
        if not self._noise:
            return None
        return [float(x) for x in np.median(np.stack(self._noise), axis=0)]


def log_spec(cfg: Config) -> LogSpec:
    """The :class:`~iacli.logs.base.LogSpec` for this config's ``detection:`` section."""
    d = cfg.detection
    return LogSpec(cfg.joints, d.joint_states_topic, d.controller_topic,
                   "log" if d.time_source == "log" else "header", d.gap_factor,
                   max_joint_age=d.max_joint_age)


def detect_logs(cfg_path: str | Path, logs: list[str | Path], method: str = "exact",
                jobs: int = 1) -> Iterator[DetectionResult]:
    """Library convenience: run the detector over several logs (no report files)."""
    from iacli.logs import open_log

    cfg = load_config(cfg_path)
    det = Detector(build_model(cfg), method, jobs)
    for p in logs:
        yield det.run(open_log(p, log_spec(cfg)))
