"""Stream hygiene shared by every reader: raw sample blocks -> :class:`LogChunk` of at
most ``size`` samples with strictly increasing ``t``.

Drops (and counts, with the first locations) non-finite times, positions and efforts,
duplicate and non-monotonic stamps; reports gaps; numbers the samples. Times ``t`` in s
(float64); arrays (T, n) in configured joint order.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iacli.logs.base import FloatArray, LogChunk, LogReport, Span

IntArray = NDArray[np.int64]
#: Steps used for the reference (median) step of gap detection.
WARMUP_STEPS = 1024
MAX_GAPS = 1000
GLITCH_WINDOW = 8
"""Samples looked ahead for time-stamp glitches (a run of up to this many stray stamps)."""
MAX_TIME_S = 9.2e9
"""Largest |t| (s) of a sample: times are int64 ns in bags and reports (2^63 ns = 9.22e9 s,
the year 2262); a larger value is a unit mistake."""


@dataclass
class Block:
    """Raw samples before hygiene: ``t`` (T,) s, arrays (T, n), ``where`` (T,) source
    numbers (message number or file line) for the report, ``desired`` field -> (T, n)."""

    t: FloatArray
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray
    where: IntArray
    desired: dict[str, FloatArray] | None = None


def glitch_mask(t: FloatArray, last: float, ahead: FloatArray) -> NDArray[np.bool_]:
    """(T,) the samples of ``t`` (finite stamps, s) that are forward glitches: stamped after
    one of the next :data:`GLITCH_WINDOW` stamps (``ahead``: the stamps after ``t``) while
    that one follows the last in-order stamp before them (``last`` before ``t``)."""
    n = len(t)
    w = GLITCH_WINDOW
    ext = np.concatenate([t, ahead[:w], np.full(w, np.inf)])
    nxt_min = np.lib.stride_tricks.sliding_window_view(ext[1:], w)[:n].min(axis=1)
    cand = t > nxt_min
    if not cand.any():
        return np.asarray(cand, dtype=bool)
    ok = np.maximum.accumulate(np.concatenate([[last], np.where(cand, -np.inf, t)]))[:-1]
    return np.asarray(cand & (nxt_min >= ok))


class Hygiene:
    """Clean raw blocks into chunks of ``size`` samples; fills ``report``.

    ``desired_fields``: the desired fields every block carries (CSV) -- bag readers add
    desired values after hygiene (:class:`DesiredStream`) and pass ``()``.
    """

    def __init__(self, report: LogReport, n: int, size: int, gap_factor: float,
                 desired_fields: Sequence[str] = ()) -> None:
        if size < 1:
            raise ValueError("chunk size must be >= 1")
        self.report = report
        self.n = n
        self.size = size
        self.gap_factor = gap_factor
        self.desired_fields = tuple(desired_fields)
        self._last = -np.inf
        self._held: Block | None = None   # the last raw sample, until the next block
        self._count = 0  # samples delivered (index of the next one)
        self._pending: list[Block] = []
        self._pending_n = 0
        self._warm_t: list[FloatArray] = []
        self._warm_steps = 0
        self._median: float | None = None
        self._gap_last_t = np.nan  # time of the last sample scanned for gaps
        self._inf_velocity = 0
        self._gaps_dropped = 0

    # -- cleaning -------------------------------------------------------------------------

    def _drop(self, b: Block, bad: NDArray[np.bool_], reason: str) -> Block:
        if not bad.any():
            return b
        k = int(np.flatnonzero(bad)[0])
        self.report.skip(reason, int(bad.sum()), (float(b.t[k]), int(b.where[k])))
        keep = ~bad
        des = None if b.desired is None else {f: a[keep] for f, a in b.desired.items()}
        return Block(b.t[keep], b.position[keep], b.velocity[keep], b.effort[keep],
                     b.where[keep], des)

    def _glitches(self, b: Block, ahead: FloatArray) -> Block:
        """Drop forward time-stamp glitches: a sample stamped later than one of the next
        :data:`GLITCH_WINDOW` samples while that one follows the last in-order stamp before
        it (a stray future stamp, or a short run of them, also followed by a repeat of the
        previous stamp): dropping them, not everything after them, restores the order. A
        longer backward jump (a clock reset) is not a glitch: the later samples are then
        dropped as non-monotonic. ``ahead``: the (finite) stamps after ``b``, at most
        :data:`GLITCH_WINDOW` of them (none at the end of the stream)."""
        return self._drop(b, glitch_mask(b.t, self._last, ahead),
                          "time-stamp glitch (stamped after a later sample)")

    def _finite(self, b: Block) -> Block:
        """Drop samples with a non-finite (or absurd) time, position or effort."""
        b = self._drop(b, ~np.isfinite(b.t), "non-finite time")
        b = self._drop(b, np.abs(b.t) > MAX_TIME_S, "time out of range (beyond 9.2e9 s = 2^63 "
                       "ns: a time column in ns or us?)")
        b = self._drop(b, np.asarray(~np.isfinite(b.position).all(axis=1)),
                       "non-finite position")
        b = self._drop(b, np.asarray(~np.isfinite(b.effort).all(axis=1)), "non-finite effort")
        inf = np.isinf(b.velocity)
        if inf.any():
            self._inf_velocity += int(inf.any(axis=1).sum())
            b.velocity[inf] = np.nan
        return b

    def _order(self, b: Block, ahead: FloatArray) -> Block:
        """Glitches, duplicate and non-monotonic stamps of finite samples ``b``."""
        if len(b.t) == 0:
            return b
        b = self._glitches(b, ahead)
        prev = np.maximum.accumulate(np.concatenate(([self._last], b.t)))[:-1]
        b = self._drop(b, b.t == prev, "duplicate stamp")
        prev = np.maximum.accumulate(np.concatenate(([self._last], b.t)))[:-1]
        b = self._drop(b, b.t < prev, "non-monotonic stamp")
        if len(b.t):
            self._last = float(b.t[-1])
        return b

    # -- gaps -----------------------------------------------------------------------------

    def _scan_gaps(self, t: FloatArray, first: int) -> None:
        """Report steps > gap_factor * median step in ``t`` (sample numbers from ``first``)."""
        assert self._median is not None
        if np.isnan(self._gap_last_t):
            full, base = t, first
        else:
            full, base = np.concatenate(([self._gap_last_t], t)), first - 1
        self._gap_last_t = float(t[-1])
        if len(full) < 2:
            return
        steps = np.diff(full)
        gaps = self.report.gaps
        for k in np.flatnonzero(steps > self.gap_factor * self._median):
            i0, i1 = base + int(k), base + int(k) + 1
            if gaps and gaps[-1].last == i0:
                gaps[-1].t_end, gaps[-1].last = float(full[k + 1]), i1
            elif len(gaps) < MAX_GAPS:
                gaps.append(Span(float(full[k]), float(full[k + 1]), i0, i1))
            else:
                self._gaps_dropped += 1

    def _gaps(self, t: FloatArray, first: int, final: bool = False) -> None:
        if self._median is not None:
            if len(t):
                self._scan_gaps(t, first)
            return
        if len(t):
            self._warm_t.append(t)
            self._warm_steps += len(t)
        if self._warm_steps > WARMUP_STEPS or (final and self._warm_t):
            allt = np.concatenate(self._warm_t)
            self._warm_t = []
            steps = np.diff(allt)
            # steps > 0: the stream is strictly increasing after cleaning
            self._median = float(np.median(steps)) if len(steps) else 1.0
            self._scan_gaps(allt, first + len(t) - len(allt))

    # -- output ---------------------------------------------------------------------------

    def push(self, block: Block) -> Iterator[LogChunk]:
        """Clean ``block`` and yield every full chunk now available. The last
        :data:`GLITCH_WINDOW` finite samples are held back until the next block (the
        glitch test looks that far ahead)."""
        block = self._finite(block)
        if self._held is not None:
            block = _concat(self._held, block)
        k = max(0, len(block.t) - GLITCH_WINDOW)
        self._held = _slice(block, slice(k, None))
        yield from self._accept(self._order(_slice(block, slice(0, k)), self._held.t))

    def _accept(self, b: Block) -> Iterator[LogChunk]:
        if len(b.t) == 0:
            return
        self._gaps(b.t, self._count + self._pending_n)
        self._pending.append(b)
        self._pending_n += len(b.t)
        while self._pending_n >= self.size:
            yield self._emit(self.size)

    def finish(self) -> Iterator[LogChunk]:
        """Yield what is left; finalise the report's gaps and warnings."""
        if self._held is not None:
            held, self._held = self._held, None
            yield from self._accept(self._order(held, np.zeros(0)))
        bad = self.report.skipped.get("non-monotonic stamp", 0)
        if bad > 0.01 * (self._count + self._pending_n + bad):
            self.report.warnings.append(
                f"{bad} samples skipped as non-monotonic (stamped before an earlier sample: "
                "a clock reset or a burst of stray stamps?): their data was not evaluated")
        self._gaps(np.empty(0), self._count + self._pending_n, final=True)
        while self._pending_n:
            yield self._emit(min(self.size, self._pending_n))
        if self._gaps_dropped:
            self.report.warnings.append(f"{self._gaps_dropped} more gaps after the first "
                                        f"{MAX_GAPS} are not listed")
        if self._inf_velocity:
            self.report.warnings.append(f"{self._inf_velocity} samples have an infinite "
                                        "velocity: set to NaN (not logged)")

    def _emit(self, k: int) -> LogChunk:
        parts: list[Block] = []
        got = 0
        while got < k:
            b = self._pending[0]
            need = k - got
            if len(b.t) <= need:
                parts.append(self._pending.pop(0))
                got += len(b.t)
            else:
                des = None if b.desired is None else {f: a[:need] for f, a in b.desired.items()}
                parts.append(Block(b.t[:need], b.position[:need], b.velocity[:need],
                                   b.effort[:need], b.where[:need], des))
                rest = None if b.desired is None else {f: a[need:]
                                                       for f, a in b.desired.items()}
                self._pending[0] = Block(b.t[need:], b.position[need:], b.velocity[need:],
                                         b.effort[need:], b.where[need:], rest)
                got = k
        self._pending_n -= k

        def cat(arrs: list[FloatArray]) -> FloatArray:
            return arrs[0].copy() if len(arrs) == 1 else np.concatenate(arrs)

        des = {f: cat([p.desired[f] if p.desired is not None else
                       np.full((len(p.t), self.n), np.nan) for p in parts])
               for f in self.desired_fields}
        index = np.arange(self._count, self._count + k, dtype=np.int64)
        self._count += k
        self.report.samples += k
        return LogChunk(cat([p.t for p in parts]), cat([p.position for p in parts]),
                        cat([p.velocity for p in parts]), cat([p.effort for p in parts]),
                        des.get("desired_position"), des.get("desired_velocity"),
                        des.get("desired_acceleration"), index)


def _slice(b: Block, sl: slice) -> Block:
    des = None if b.desired is None else {f: a[sl] for f, a in b.desired.items()}
    return Block(b.t[sl], b.position[sl], b.velocity[sl], b.effort[sl], b.where[sl], des)


def _concat(a: Block, b: Block) -> Block:
    des = None
    if a.desired is not None or b.desired is not None:
        keys = set(a.desired or {}) | set(b.desired or {})
        n = a.position.shape[1]

        def part(x: Block, f: str) -> FloatArray:
            got = (x.desired or {}).get(f)
            return got if got is not None else np.full((len(x.t), n), np.nan)

        des = {f: np.concatenate([part(a, f), part(b, f)]) for f in keys}
    return Block(np.concatenate([a.t, b.t]), np.concatenate([a.position, b.position]),
                 np.concatenate([a.velocity, b.velocity]),
                 np.concatenate([a.effort, b.effort]), np.concatenate([a.where, b.where]),
                 des)
