"""The log data model shared by every reader and writer.

A reader turns one file (or rosbag2 directory) into a stream of :class:`LogChunk` blocks
of aligned samples in the *configured* joint order, and fills a :class:`LogReport` with
everything it skipped, repaired or could not read. Readers follow :class:`LogReader`;
:func:`iacli.logs.open_log` picks one from the path's suffix.

Units: time s, position rad (m for prismatic joints), velocity rad/s, acceleration
rad/s^2, effort as logged (N·m or A; the detector's config says which).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
TimeSource = Literal["header", "log"]

#: The fields a chunk can carry, in the order CSV writers use.
FIELDS: tuple[str, ...] = (
    "position", "velocity", "effort",
    "desired_position", "desired_velocity", "desired_acceleration",
)


@dataclass(frozen=True)
class LogSpec:
    """What to read from a log (from the config's ``detection:`` section).

    ``joints``: configured joint names (columns of every array). ``joint_states_topic``:
    the sensor_msgs/JointState topic (``None``: ``/joint_states``, else the only JointState
    topic). ``controller_topic``: the control_msgs/JointTrajectoryControllerState topic for
    desired values (``None``: the first topic ending in ``/controller_state`` or ``/state``
    with that type; ``""``: do not read desired values). ``time_source``: ``"header"``
    (message header stamp; log time where the stamp is zero) or ``"log"`` (receive time).
    ``gap_factor``: a step larger than this times the median step is reported as a gap.
    ``max_joint_age`` (s): when JointState messages carry subsets of the joints, a joint
    missing from a sample's messages is filled with its latest value if that is at most
    this old (docs/logs.md, "joining by name").
    """

    joints: tuple[str, ...]
    joint_states_topic: str | None = None
    controller_topic: str | None = None
    time_source: TimeSource = "header"
    gap_factor: float = 5.0
    max_joint_age: float = 0.1


@dataclass(frozen=True)
class LogChunk:
    """A block of T aligned samples.

    ``t`` (T,) s, strictly increasing within and across the chunks of one stream.
    ``position``, ``velocity``, ``effort`` (T, n) measured values, configured joint order.
    ``desired_*`` (T, n) or ``None`` when the log has no such values at all; inside an
    array, NaN marks samples where the desired stream does not cover the measured time.
    ``velocity`` is NaN where the log has no velocity (the detector then differentiates
    positions). ``index`` (T,) is the 0-based sample number in the whole stream.
    """

    t: FloatArray
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray
    desired_position: FloatArray | None = None
    desired_velocity: FloatArray | None = None
    desired_acceleration: FloatArray | None = None
    index: NDArray[np.int64] | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass
class Span:
    """A stretch of the stream: times (s) and sample numbers (inclusive)."""

    t_start: float
    t_end: float
    first: int
    last: int


@dataclass
class LogReport:
    """What a reader did with one input (filled while the stream is consumed).

    ``samples``: samples delivered; ``skipped``: reason -> count of samples or messages
    dropped (duplicates, non-monotonic stamps, missing joints, non-finite values, ...);
    ``skipped_at``: reason -> first few (time s, sample or message number) where it
    happened; ``gaps``: time steps larger than ``gap_factor`` times the median step;
    ``truncated``: the file ends early (salvaged up to the cut); ``lost``: what the
    truncation cost (e.g. ``"1234 bytes"``); ``topics``: role -> topic actually used;
    ``warnings``: one-line messages for the user; ``unit_note``: the note a writer stored
    with the log (``write_log(..., unit_note=)``, e.g. "effort in A"), "" if none.
    """

    path: str
    format: str
    samples: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    skipped_at: dict[str, list[tuple[float, int]]] = field(default_factory=dict)
    gaps: list[Span] = field(default_factory=list)
    truncated: bool = False
    lost: str | None = None
    topics: dict[str, str] = field(default_factory=dict)
    time_source: str = "header"
    has_desired: tuple[str, ...] = ()
    warnings: list[str] = field(default_factory=list)
    unit_note: str = ""

    def skip(self, reason: str, count: int = 1, where: tuple[float, int] | None = None) -> None:
        """Count ``count`` dropped items under ``reason`` (first 5 locations kept).
        Reasons stay ordered by their first location (sample or message number), so the
        report does not depend on the order the pipeline met them in."""
        new = reason not in self.skipped
        self.skipped[reason] = self.skipped.get(reason, 0) + count
        if where is not None:
            at = self.skipped_at.setdefault(reason, [])
            if len(at) < 5:
                at.append(where)
        if new and len(self.skipped) > 1:
            def first(r: str) -> float:
                loc = self.skipped_at.get(r)
                return float(min(i for _, i in loc)) if loc else math.inf

            order = sorted(self.skipped, key=first)
            self.skipped = {r: self.skipped[r] for r in order}
            self.skipped_at = {r: self.skipped_at[r] for r in order if r in self.skipped_at}


class LogReader(Protocol):
    """One input opened for reading; :meth:`chunks` may be called once."""

    report: LogReport

    def chunks(self, size: int = 65536) -> Iterator[LogChunk]:
        """Yield blocks of at most ``size`` samples until the input is exhausted."""
        ...


class MemoryLog:
    """A :class:`LogReader` over one in-memory :class:`LogChunk` (library use, tests)."""

    def __init__(self, chunk: LogChunk, name: str = "<memory>") -> None:
        self._chunk = chunk
        self.report = LogReport(name, "memory")

    def chunks(self, size: int = 65536) -> Iterator[LogChunk]:
        c = self._chunk
        t = len(c)
        idx = c.index if c.index is not None else np.arange(t, dtype=np.int64)
        for s in range(0, t, size):
            sl = slice(s, min(t, s + size))

            def cut(a: FloatArray | None, sl: slice = sl) -> FloatArray | None:
                return None if a is None else a[sl]

            self.report.samples += sl.stop - sl.start
            yield LogChunk(c.t[sl], c.position[sl], c.velocity[sl], c.effort[sl],
                           cut(c.desired_position), cut(c.desired_velocity),
                           cut(c.desired_acceleration), idx[sl])
