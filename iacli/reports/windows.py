"""Which samples a detect report keeps: every sample near an outside sample (the event
windows, always at the log's full rate) and, elsewhere, every ``every``-th sample.

:class:`EventWindows` is a block sink in front of other sinks (envelope.csv, report.mcap,
the event pages): it holds the last ``max(pad, bridge)`` seconds of the stream back until
it knows whether an outside sample follows, so the windows reach ``pad`` s before an
event's first outside sample and ``pad`` s after its last, and span the pauses of up to
``bridge`` s between outside samples (the events' ``merge_gap``: one event, one window).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from iacli.detection.results import BlockSink, DetectedBlock


def concat_blocks(blocks: Sequence[DetectedBlock]) -> DetectedBlock:
    """The blocks one after the other (same joints; ``checked`` / ``q`` kept only if every
    block has them)."""
    if len(blocks) == 1:
        return blocks[0]

    def cat(name: str) -> NDArray[Any] | None:
        parts = [getattr(b, name) for b in blocks]
        return None if any(p is None for p in parts) else np.concatenate(parts)

    arrays = {name: cat(name) for name in ("t", "index", "signal", "lower", "upper", "c0",
                                           "excess", "checked", "q")}
    return DetectedBlock(**arrays)  # type: ignore[arg-type]


class EventWindows:
    """A block sink that passes on to ``sinks`` the samples within ``pad`` s (log time) of
    an outside sample (any joint's excess > 0) or between two outside samples at most
    ``bridge`` s apart and, with ``every`` >= 1, the samples whose log sample number is a
    multiple of ``every``; the others are dropped. ``every = 1`` passes every sample, ``0``
    only the windows. Blocks reach ``sinks`` in log order, ``max(pad, bridge)`` s late;
    :meth:`close` passes the rest on (call it before closing ``sinks``). ``kept`` /
    ``seen`` / ``in_windows`` count samples (for the report)."""

    def __init__(self, sinks: Sequence[BlockSink], pad: float = 0.5, every: int = 0,
                 bridge: float = 0.0) -> None:
        if pad < 0 or every < 0 or bridge < 0:
            raise ValueError("pad, every and bridge must be >= 0")
        self.sinks = tuple(sinks)
        self.pad = float(pad)
        self.bridge = float(bridge)
        self.every = int(every)
        self.kept = 0
        self.seen = 0
        self.in_windows = 0
        self._pending: list[DetectedBlock] = []
        self._last_out = -np.inf         # last outside time among the decided samples

    def push(self, block: DetectedBlock) -> None:
        if len(block.t):
            self._pending.append(block)
            self._decide(final=False)

    def close(self) -> None:
        if self._pending:
            self._decide(final=True)

    def _decide(self, final: bool) -> None:
        blk = concat_blocks(self._pending)
        t = blk.t
        # a sample is decided once the log has passed it by more than pad (time increases)
        ahead = max(self.pad, self.bridge)
        n = len(t) if final else int(np.searchsorted(t, t[-1] - ahead, side="left"))
        self._pending = [blk] if n == 0 else ([blk.take(slice(n, None))] if n < len(t) else [])
        if n == 0:
            return
        out_t = t[blk.outside]
        td = t[:n]
        if len(out_t):
            k = np.searchsorted(out_t, td, side="right")   # outside samples at or before
            prev = np.where(k > 0, out_t[np.maximum(k - 1, 0)], -np.inf)
            j = np.searchsorted(out_t, td, side="left")      # first outside at or after
            nxt = np.where(j < len(out_t), out_t[np.minimum(j, len(out_t) - 1)], np.inf)
        else:
            prev = np.full(n, -np.inf)
            nxt = np.full(n, np.inf)
        prev = np.maximum(prev, self._last_out)
        window = (td - prev <= self.pad) | (nxt - td <= self.pad) | (nxt - prev <= self.bridge)
        keep = window.copy()
        if self.every >= 1:
            keep |= (blk.index[:n] % self.every) == 0
        decided_out = out_t[out_t <= td[-1]]
        if len(decided_out):
            self._last_out = max(self._last_out, float(decided_out[-1]))
        self.seen += n
        self.in_windows += int(window.sum())
        self.kept += int(keep.sum())
        if keep.any():
            sub = blk.take(np.flatnonzero(keep)) if not keep.all() else blk.take(slice(0, n))
            for s in self.sinks:
                s.push(sub)
