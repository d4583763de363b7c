"""The momentum-form path of the detector: one
:class:`~iacli.detection.momentum.MomentumEnvelope` per log fed with the detector's
prepared blocks, restarted at every interruption or skipped sample, its filtered blocks
sent to the event builder and the report sinks (:mod:`iacli.detection.detector` runs it).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from iacli.config import DetectionSpec
from iacli.detection.events import EventBuilder
from iacli.detection.momentum import SHARES, MomentumEnvelope, SampleRows
from iacli.detection.results import BlockSink, DetectedBlock, DetectionResult, PreparedBlock
from iacli.dynamics.model import RobotModel
from iacli.errors import LogError

FloatArray = NDArray[np.float64]


class StreamState(Protocol):
    """What the momentum path reads and sets of the detector's stream state."""

    pending_filter_restart: bool

    def rate(self) -> float: ...

    def note_noise(self, qd: FloatArray, dt: FloatArray, restart: NDArray[np.bool_]
                   ) -> None: ...


SkipFn = Callable[[Any, DetectionResult, str, NDArray[np.bool_], FloatArray,
                   NDArray[np.int64]], None]
"""``skip(state, result, why, mask, t, index)``: count and locate skipped samples."""


class MomentumRun:
    """The momentum-form path of :meth:`Detector.run`: one
    :class:`~iacli.detection.momentum.MomentumEnvelope` per log, restarted (zero filter
    state) at every interruption or skipped sample."""

    def __init__(self, model: RobotModel, spec: DetectionSpec, unit: str, jobs: int,
                 state: StreamState, res: DetectionResult, builder: EventBuilder,
                 sinks: tuple[BlockSink, ...], skip: SkipFn,
                 progress: Callable[[int], None] | None = None) -> None:
        try:
            fs = state.rate()
        except LogError as err:
            raise LogError(f"{res.path}: {err}") from None
        cfg = model.config
        # jobs > 1: the rows of the next block in a thread (the kernels release the GIL),
        # split over jobs - 1 threads, while this thread filters the current block
        self.env = MomentumEnvelope(model, spec.filter, fs, unit, spec.effort_timing,
                                    np.array(cfg.terms.velocity_error_bound()),
                                    max(1, jobs - 1))
        self.pool = ThreadPoolExecutor(1) if jobs > 1 else None
        self.pending: deque[tuple[PreparedBlock, Future[SampleRows]]] = deque()
        self.res, self.builder, self.sinks, self.state = res, builder, sinks, state
        self.skip, self.progress = skip, progress
        self.stepped = 0             # samples compared (not a segment's first)
        if res.method != "exact":    # the momentum form's rigid-body bound is exact
            res.warnings.append(f"--method {res.method} applies to the per-sample form; the "
                                "momentum form's bound is always exact")
            res.method = "exact"
        n = cfg.n
        self.width_sum = np.zeros(n)
        self.width_min = np.full(n, np.inf)
        self.share_sum = {k: np.zeros(n) for k in SHARES}
        self.first_t = self.last_t = math.nan
        h = self.env.filt.h
        res.filter = {**vars(spec.filter), "sample_rate_hz": fs, "taps": len(h),
                      "nonnegative_response": self.env.filt.nonneg,
                      "delay_s": self.env.delay_samples / fs, "form": "momentum",
                      "effort_timing": spec.effort_timing,
                      "initial_state": "zero at every segment start"}

    def push(self, p: PreparedBlock) -> None:
        """One prepared block; with ``jobs`` > 1 its per-sample rows are computed in a
        worker thread while the previous block is filtered (results identical)."""
        if self.pool is None:
            self._finish(p, self.env.rows(p.q, p.qd, p.effort))
            return
        self.pending.append((p, self.pool.submit(self.env.rows, p.q, p.qd, p.effort)))
        while len(self.pending) > 1:
            self._finish(*self.pending.popleft())

    def finish(self) -> tuple[FloatArray, FloatArray, float, float]:
        """Process what is pending; the sum (n,) and minimum (n,) of the widths, the first
        and last time. A log where no sample could be compared (every sample starts a
        segment) is a :class:`~iacli.errors.LogError`; unchecked segment starts are
        counted in a warning when they are more than 1 % of the samples."""
        while self.pending:
            self._finish(*self.pending.popleft())
        res = self.res
        unchecked = res.samples - self.stepped
        if res.samples and not self.stepped:
            raise LogError(f"{res.path}: no sample could be checked: each of the "
                           f"{res.samples} usable samples starts a new segment (after an "
                           "interruption or a skipped sample), where the momentum form has "
                           "no step yet")
        if unchecked > 0.01 * res.samples:
            res.warnings.append(f"{unchecked} of {res.samples} samples start a segment "
                                "(after an interruption or a skipped sample) and are not "
                                "checked: the momentum form needs the previous sample")
        return (self.width_sum, np.nan_to_num(self.width_min, posinf=0.0), self.first_t,
                self.last_t)

    def close(self) -> None:
        """Stop the worker thread (also after an error; cancels pending rows)."""
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)

    def _finish(self, p: PreparedBlock, rows_in: SampleRows | Future[SampleRows]) -> None:
        if self.state.pending_filter_restart:
            p.restart[0] = True
            self.state.pending_filter_restart = False
        with np.errstate(over="ignore", invalid="ignore"):   # a glitch: skipped below
            self.state.note_noise(p.qd, np.diff(p.t, prepend=math.nan), p.restart)
        rows = rows_in.result() if isinstance(rows_in, Future) else rows_in
        if not rows.finite.all():
            # e.g. an absurd measured velocity: drop, restart the recursion after it
            bad = ~rows.finite
            self.skip(self.state, self.res, "non-finite envelope", bad, p.t, p.index)
            restart = p.restart | np.concatenate([[False], bad[:-1]])
            keep = np.flatnonzero(rows.finite)
            rows = rows.take(keep)
            p = PreparedBlock(p.t[keep], p.index[keep], p.q[keep], p.qd[keep], p.qdd[keep],
                              p.effort[keep], restart[keep])
            if bad[-1]:
                self.state.pending_filter_restart = True
            if p.t.size == 0:
                return
        cuts = [0, *np.flatnonzero(p.restart).tolist(), len(p.t)]
        for a, b in itertools.pairwise(cuts):
            if b <= a:
                continue
            if p.restart[a]:
                self.env.reset()
            sl = slice(a, b)
            mb = self.env.push_rows(p.t[sl], rows.take(sl))
            excess = self.builder.push(p.t[sl], p.index[sl], mb.signal, mb.lower, mb.upper,
                                       mb.nominal)
            blk = DetectedBlock(p.t[sl], p.index[sl], mb.signal, mb.lower, mb.upper,
                                mb.nominal, excess, mb.stepped, p.q[sl])
            self.stepped += int(mb.stepped.sum())
            for s in self.sinks:
                s.push(blk)
            w = mb.upper - mb.lower
            self.width_sum += w.sum(axis=0)
            self.width_min = np.minimum(self.width_min, mb.width_min())
            for k, v in mb.shares.items():
                self.share_sum[k] += v.sum(axis=0)
        self.res.samples += len(p.t)
        if math.isnan(self.first_t):
            self.first_t = float(p.t[0])
        self.last_t = float(p.t[-1])
        if self.progress is not None:
            self.progress(self.res.samples)
