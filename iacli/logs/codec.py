"""Fast codecs for sensor_msgs/JointState and control_msgs/JointTrajectoryControllerState.

Pure numpy + struct; two wire formats: ``"ros1"`` (ROS 1 serialisation) and ``"cdr"``
(ROS 2, little-endian CDR including the 4-byte encapsulation header; alignment counted from
the end of that header). rosbags' generated deserialisers cost ~20 us per JointState on the
2-core CI machine; :class:`JointStateBatch` decodes a run of messages that share one layout
(same length, frame_id, names and array sizes -- the normal case) with one numpy view,
< 1 us per message. Every codec here is checked against rosbags' (de)serialisers in
tests/test_logs.py, and the readers compare the first message of every connection with the
library's decoder and use the library when they differ.

Decoded JointState: ``stamp_ns`` (header stamp, int ns), ``names`` (tuple of str) and
``position``, ``velocity``, ``effort`` float64 arrays (empty when the message has none).
Malformed input raises ``ValueError``.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iacli.logs.base import FloatArray

_U32 = struct.Struct("<I")
_I32 = struct.Struct("<i")
_EMPTY: FloatArray = np.empty(0, dtype=np.float64)
_EMPTY.flags.writeable = False
_NS = 1_000_000_000
IntArray = NDArray[np.int64]


class _In:
    """Sequential reader over one serialised message (``cdr``: aligned, base offset 4)."""

    __slots__ = ("base", "cdr", "d", "pos")

    def __init__(self, raw: bytes | memoryview, cdr: bool) -> None:
        self.d = memoryview(raw)
        self.cdr = cdr
        self.base = 4 if cdr else 0
        if cdr and bytes(self.d[:2]) != b"\x00\x01":
            raise ValueError("not little-endian CDR")
        self.pos = self.base

    def align(self, n: int) -> None:
        if self.cdr:
            self.pos += -(self.pos - self.base) % n

    def u32(self) -> int:
        self.align(4)
        v: int = _U32.unpack_from(self.d, self.pos)[0]
        self.pos += 4
        return v

    def i32(self) -> int:
        self.align(4)
        v: int = _I32.unpack_from(self.d, self.pos)[0]
        self.pos += 4
        return v

    def string(self) -> str:
        n = self.u32()
        end = self.pos + n
        if end > len(self.d):
            raise ValueError("string exceeds message size")
        s = str(self.d[self.pos:end - 1 if self.cdr else end], "utf-8")
        self.pos = end
        return s

    def strings(self) -> tuple[str, ...]:
        n = self.u32()
        if n > len(self.d):
            raise ValueError("sequence length exceeds message size")
        return tuple(self.string() for _ in range(n))

    def f64s(self) -> tuple[int, int]:
        """Skip a float64 sequence; return (data offset, count)."""
        k = self.u32()
        if not k:
            return self.pos, 0
        self.align(8)
        off = self.pos
        self.pos += 8 * k
        if self.pos > len(self.d):
            raise ValueError("array exceeds message size")
        return off, k

    def array(self, off: int, k: int) -> FloatArray:
        return np.frombuffer(self.d, "<f8", k, off) if k else _EMPTY

    def stamp(self) -> int:
        """A header: (seq for ROS 1,) stamp, frame_id; returns the stamp in ns."""
        if not self.cdr:
            self.u32()
            sec = self.u32()
        else:
            sec = self.i32()
        nsec = self.u32()
        self.string()
        return sec * _NS + nsec

    def end(self) -> None:
        if self.pos > len(self.d) or len(self.d) - self.pos > (3 if self.cdr else 0):
            raise ValueError("message size does not match its content")


@dataclass(frozen=True)
class _Layout:
    """Byte layout of one JointState: total length, checked bytes, array slices."""

    length: int
    names: tuple[str, ...]
    checks: tuple[tuple[int, bytes], ...]  # (offset, bytes) that must match
    arrays: tuple[tuple[int, int], ...]  # (data offset, count) of position/velocity/effort
    cdr: bool


def _layout(raw: bytes, cdr: bool) -> _Layout:
    r = _In(raw, cdr)
    r.stamp()
    names = r.strings()
    arrays = []
    checks = []
    start = r.base + (12 if not cdr else 8)  # after (seq,) sec, nsec
    for _ in range(3):
        count_at = r.pos + (-(r.pos - r.base) % 4 if cdr else 0)
        off, k = r.f64s()
        if not arrays:
            checks.append((start, bytes(r.d[start:off])))
        else:
            checks.append((count_at, bytes(r.d[count_at:count_at + 4])))
        arrays.append((off, k))
    r.end()
    return _Layout(len(raw), names, tuple(checks), tuple(arrays), cdr)


def decode_joint_state(raw: bytes | memoryview, fmt: str) -> tuple[
        int, tuple[str, ...], FloatArray, FloatArray, FloatArray]:
    """Decode one JointState (``fmt`` ``"ros1"`` or ``"cdr"``)."""
    try:
        r = _In(raw, fmt == "cdr")
        stamp = r.stamp()
        names = r.strings()
        spans = [r.f64s() for _ in range(3)]
        r.end()
        p, v, e = (r.array(o, k) for o, k in spans)
    except (struct.error, UnicodeDecodeError, IndexError) as exc:
        raise ValueError(f"malformed JointState ({exc})") from None
    return stamp, names, p, v, e


@dataclass
class Run:
    """Consecutive JointState messages with one name list (arrays (N, k) or (N, 0))."""

    names: tuple[str, ...]
    stamp_ns: IntArray
    log_ns: IntArray
    msg_no: IntArray
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


class JointStateBatch:
    """Collects raw or decoded JointState messages and decodes them run by run.

    :meth:`add_raw` costs a length check and two ``bytes`` comparisons when the message
    has the layout of the previous one; :meth:`runs` returns the collected messages as
    :class:`Run` blocks (in arrival order) and empties the batch. Malformed messages are
    returned by :meth:`bad` (message number, reason) instead.
    """

    def __init__(self, fmt: str) -> None:
        self.cdr = fmt == "cdr"
        self._layout: _Layout | None = None
        self._raw: list[bytes] = []
        self._log: list[int] = []
        self._no: list[int] = []
        self._runs: list[Run] = []
        self._dec: list[tuple[int, int, int, tuple[str, ...], FloatArray, FloatArray,
                              FloatArray]] = []
        self.bad: list[tuple[int, str]] = []

    def __len__(self) -> int:
        return len(self._raw) + len(self._dec) + sum(len(r) for r in self._runs)

    def _matches(self, raw: bytes) -> bool:
        lay = self._layout
        if lay is None or len(raw) != lay.length:
            return False
        for off, b in lay.checks:
            if raw[off:off + len(b)] != b:
                return False
        return True

    def add_raw(self, raw: bytes, log_ns: int, msg_no: int) -> None:
        """Add one serialised message (bytes)."""
        if not self._matches(raw):
            self._flush_decoded()
            self._flush_raw()
            try:
                self._layout = _layout(raw, self.cdr)
            except (ValueError, struct.error, UnicodeDecodeError, IndexError) as exc:
                self._layout = None
                self.bad.append((msg_no, f"malformed JointState ({exc})"))
                return
        self._raw.append(raw)
        self._log.append(log_ns)
        self._no.append(msg_no)

    def add_decoded(self, stamp_ns: int, log_ns: int, msg_no: int, names: tuple[str, ...],
                    position: FloatArray, velocity: FloatArray, effort: FloatArray) -> None:
        """Add one message decoded by a library (arrays or lists)."""
        self._flush_raw()
        self._dec.append((stamp_ns, log_ns, msg_no, names, position, velocity, effort))

    def _flush_raw(self) -> None:
        lay = self._layout
        if not self._raw or lay is None:
            return
        n = len(self._raw)
        rows = np.frombuffer(b"".join(self._raw), np.uint8).reshape(n, lay.length)
        if self.cdr:
            sec = rows[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
        else:
            sec = rows[:, 4:8].copy().view("<u4")[:, 0].astype(np.int64)
        nsec = rows[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
        arrs = [rows[:, o:o + 8 * k].copy().view("<f8").astype(np.float64) if k else
                np.empty((n, 0)) for o, k in lay.arrays]
        self._runs.append(Run(lay.names, sec * _NS + nsec, np.array(self._log, np.int64),
                              np.array(self._no, np.int64), arrs[0], arrs[1], arrs[2]))
        self._raw, self._log, self._no = [], [], []

    def _flush_decoded(self) -> None:
        if not self._dec:
            return
        start = 0
        dec = self._dec
        for i in range(1, len(dec) + 1):
            if i == len(dec) or dec[i][3] != dec[start][3] or any(
                    len(dec[i][j]) != len(dec[start][j]) for j in (4, 5, 6)):
                part = dec[start:i]
                k = [len(part[0][j]) for j in (4, 5, 6)]
                arrs = [np.array([m[j] for m in part], dtype=np.float64).reshape(len(part), kk)
                        for j, kk in zip((4, 5, 6), k)]
                self._runs.append(Run(
                    part[0][3], np.array([m[0] for m in part], np.int64),
                    np.array([m[1] for m in part], np.int64),
                    np.array([m[2] for m in part], np.int64), arrs[0], arrs[1], arrs[2]))
                start = i
        self._dec = []

    def runs(self) -> list[Run]:
        """The collected messages as runs of one layout; empties the batch."""
        self._flush_raw()
        self._flush_decoded()
        out, self._runs = self._runs, []
        return out


# -- control_msgs/JointTrajectoryControllerState ------------------------------------------

Desired = tuple[int, tuple[str, ...], FloatArray, FloatArray, FloatArray]


class ControllerDecoder:
    """Decode the desired point of a JointTrajectoryControllerState.

    ``points``: the names of the message's JointTrajectoryPoint fields in order, directly
    after ``header`` and ``joint_names`` (e.g. ``("desired", "actual", "error")`` or
    ``("reference", "feedback", "error", "output", "desired", "actual")``); everything after
    them is ignored. Returns ``(stamp_ns, joint_names, positions, velocities,
    accelerations)`` of ``reference`` when it has positions, else of ``desired``.
    """

    def __init__(self, fmt: str, points: Sequence[str]) -> None:
        self.cdr = fmt == "cdr"
        self.points = tuple(points)
        want = [p for p in ("reference", "desired") if p in self.points]
        if not want:
            raise ValueError("no reference/desired field")
        self.want = [self.points.index(p) for p in want]

    def __call__(self, raw: bytes | memoryview) -> Desired:
        try:
            r = _In(raw, self.cdr)
            stamp = r.stamp()
            names = r.strings()
            best: list[tuple[int, int]] | None = None
            for i in range(max(self.want) + 1):
                spans = [r.f64s() for _ in range(4)]
                r.i32()
                r.u32() if self.cdr else r.i32()
                if i in self.want and (best is None or best[0][1] == 0):
                    best = spans
            assert best is not None
            p, v, a = (r.array(o, k) for o, k in best[:3])
        except (struct.error, UnicodeDecodeError, IndexError) as exc:
            raise ValueError(f"malformed JointTrajectoryControllerState ({exc})") from None
        return stamp, names, p, v, a


# -- encoders -----------------------------------------------------------------------------

class _Out:
    def __init__(self, cdr: bool) -> None:
        self.cdr = cdr
        self.b = bytearray()

    def align(self, n: int) -> None:
        if self.cdr:
            self.b.extend(b"\x00" * (-len(self.b) % n))

    def u32(self, v: int) -> None:
        self.align(4)
        self.b.extend(_U32.pack(v))

    def i32(self, v: int) -> None:
        self.align(4)
        self.b.extend(_I32.pack(v))

    def string(self, s: str) -> None:
        data = s.encode() + (b"\x00" if self.cdr else b"")
        self.u32(len(data))
        self.b.extend(data)

    def strings(self, ss: Sequence[str]) -> None:
        self.u32(len(ss))
        for s in ss:
            self.string(s)

    def f64s(self, arr: FloatArray | Sequence[float]) -> None:
        a = np.ascontiguousarray(arr, dtype="<f8")
        self.u32(a.shape[0])
        if a.shape[0]:
            self.align(8)
            self.b.extend(a.tobytes())

    def header(self, seq: int, stamp_ns: int, frame_id: str) -> None:
        sec, nsec = divmod(int(stamp_ns), _NS)
        if self.cdr:
            self.i32(sec)
        else:
            if sec < 0:
                raise ValueError("ROS 1 time cannot be negative")
            self.u32(seq & 0xFFFFFFFF)
            self.u32(sec)
        self.u32(nsec)
        self.string(frame_id)

    def done(self) -> bytes:
        return (b"\x00\x01\x00\x00" if self.cdr else b"") + bytes(self.b)


def encode_joint_state(fmt: str, stamp_ns: int, names: Sequence[str], position: FloatArray,
                       velocity: FloatArray, effort: FloatArray, *, seq: int = 0,
                       frame_id: str = "") -> bytes:
    """Serialise a JointState (``fmt`` ``"ros1"`` or ``"cdr"``)."""
    o = _Out(fmt == "cdr")
    o.header(seq, stamp_ns, frame_id)
    o.strings(names)
    for arr in (position, velocity, effort):
        o.f64s(arr)
    return o.done()


def encode_controller_state(fmt: str, layout: str, stamp_ns: int, names: Sequence[str],
                            desired: Sequence[FloatArray], actual: Sequence[FloatArray], *,
                            seq: int = 0, frame_id: str = "") -> bytes:
    """Serialise a JointTrajectoryControllerState in ``layout`` ``"ros1"`` or ``"humble"``.

    ``desired``/``actual``: (positions, velocities, accelerations) arrays (n,) (empty for
    none). ROS 1 layout: desired, actual, error = desired - actual. Humble layout: reference
    = desired, feedback = actual, error, output empty, deprecated desired/actual filled the
    same way, multi-DOF fields empty. ``time_from_start`` is 0.
    """
    o = _Out(fmt == "cdr")
    o.header(seq, stamp_ns, frame_id)
    o.strings(names)

    def point(vals: Sequence[FloatArray | Sequence[float]]) -> None:
        for k in range(3):
            o.f64s(vals[k] if k < len(vals) else _EMPTY)
        o.f64s(_EMPTY)  # effort
        o.i32(0)
        o.u32(0) if o.cdr else o.i32(0)

    err = [np.asarray(d, np.float64) - np.asarray(a, np.float64)
           if len(d) and len(d) == len(a) else _EMPTY for d, a in zip(desired, actual)]
    empty = (_EMPTY, _EMPTY, _EMPTY)
    if layout == "ros1":
        for vals in (desired, actual, err):
            point(vals)
    elif layout == "humble":
        for vals in (desired, actual, err, empty, desired, actual):
            point(vals)
        o.strings(())
        for _ in range(6):  # MultiDOFJointTrajectoryPoint: transforms, velocities, accs, t
            o.u32(0)
            o.u32(0)
            o.u32(0)
            o.i32(0)
            o.u32(0)
    else:
        raise ValueError(f"cannot encode controller layout {layout!r}")
    return o.done()


def encode_string(fmt: str, text: str) -> bytes:
    """Serialise a std_msgs/String."""
    o = _Out(fmt == "cdr")
    o.string(text)
    return o.done()
