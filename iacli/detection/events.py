"""Collision events: spans where any joint's filtered signal is outside its filtered bounds.

Spans are merged across joints and across pauses shorter than ``merge_gap`` seconds; each
event keeps, per joint involved, the peak excess (signal unit, and relative to the
filtered envelope width there) and the residual of eq. (25) at that peak.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass
class JointPeak:
    """The largest excess of one joint within one event."""

    joint: str
    t: float
    sample: int
    excess: float
    """Distance outside the filtered bounds (signal unit, > 0)."""
    relative: float
    """``excess`` / filtered envelope width at that sample."""
    side: str
    """``"above"`` (signal > upper bound) or ``"below"``."""
    residual: float
    """Eq. (25): filtered signal minus filtered nominal ``c_0`` at that sample."""
    threshold: float
    """The violated residual threshold (filtered bound minus ``c_0``)."""


@dataclass
class Event:
    """One detected collision: ``t_start``/``t_end`` s, ``first``/``last`` sample numbers of
    the first and last samples outside, ``peaks`` per joint involved."""

    t_start: float
    t_end: float
    first: int
    last: int
    samples_outside: int = 0
    peaks: dict[str, JointPeak] = field(default_factory=dict)

    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(self.peaks)

    @property
    def peak(self) -> JointPeak:
        """The joint peak with the largest excess."""
        return max(self.peaks.values(), key=lambda p: p.excess)

    @property
    def peak_excess(self) -> float:
        return self.peak.excess

    @property
    def max_relative(self) -> float:
        """The largest excess relative to the envelope width, over the joints."""
        return max(p.relative for p in self.peaks.values())

    def as_dict(self) -> dict[str, object]:
        return {
            "t_start": self.t_start, "t_end": self.t_end, "duration": self.t_end - self.t_start,
            "first_sample": self.first, "last_sample": self.last,
            "samples_outside": self.samples_outside, "joints": list(self.joints),
            "peak_joint": self.peak.joint, "peak_excess": self.peak.excess,
            "peak_relative": self.peak.relative, "max_relative": self.max_relative,
            "peaks": [vars(p) for p in self.peaks.values()],
        }


class EventBuilder:
    """Streaming event detection; feed blocks in time order, then :meth:`finish`."""

    def __init__(self, joints: tuple[str, ...], merge_gap: float) -> None:
        self.joints = joints
        self.merge_gap = merge_gap
        self.events: list[Event] = []
        self._open: Event | None = None

    def push(self, t: FloatArray, index: NDArray[np.int64], x: FloatArray, lower: FloatArray,
             upper: FloatArray, c0: FloatArray) -> FloatArray:
        """One block: ``t`` (T,) s, ``index`` (T,) sample numbers, filtered signal, bounds and
        nominal ``c0`` (T, n). Returns the excess (T, n) (0 inside)."""
        above = x - upper
        below = lower - x
        excess = np.maximum(np.maximum(above, below), 0.0)
        out = np.flatnonzero(np.any(excess > 0, axis=1))
        if out.size == 0:
            return excess
        width = upper - lower
        # runs of consecutive flagged samples
        breaks = np.flatnonzero(np.diff(out) > 1)
        starts = np.concatenate([[0], breaks + 1])
        ends = np.concatenate([breaks, [out.size - 1]])
        for a, b in zip(starts, ends, strict=True):
            i0, i1 = int(out[a]), int(out[b])
            ev = self._open
            adjacent = ev is not None and int(index[i0]) == ev.last + 1
            if ev is None or (t[i0] - ev.t_end > self.merge_gap and not adjacent):
                if ev is not None:
                    self.events.append(ev)
                ev = self._open = Event(float(t[i0]), float(t[i1]), int(index[i0]),
                                        int(index[i1]))
            ev.t_end, ev.last = float(t[i1]), int(index[i1])
            ev.samples_outside += i1 - i0 + 1
            seg = excess[i0:i1 + 1]
            for j in np.flatnonzero(np.any(seg > 0, axis=0)):
                k = i0 + int(np.argmax(seg[:, j]))
                name = self.joints[j]
                old = ev.peaks.get(name)
                if old is not None and old.excess >= excess[k, j]:
                    continue
                is_above = bool(above[k, j] > 0)
                bound = upper[k, j] if is_above else lower[k, j]
                ev.peaks[name] = JointPeak(
                    name, float(t[k]), int(index[k]), float(excess[k, j]),
                    float(excess[k, j] / width[k, j]) if width[k, j] > 0 else 1e300,
                    "above" if is_above else "below", float(x[k, j] - c0[k, j]),
                    float(bound - c0[k, j]))
        return excess

    def finish(self) -> list[Event]:
        if self._open is not None:
            self.events.append(self._open)
            self._open = None
        return self.events
