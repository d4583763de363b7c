"""Fast codecs for sensor_msgs/JointState and control_msgs/JointTrajectoryControllerState.

Pure numpy + struct; two wire formats: ``"ros1"`` (ROS 1 serialisation) and ``"cdr"``
(ROS 2, little-endian CDR including the 4-byte encapsulation header; alignment counted from
the end of that header). rosbags' generated deserialisers cost ~20-60 us per message on the
2-core CI machine; :class:`Batch` decodes a run of messages that share one layout (same
frame_id, names and array sizes -- the normal case) with a few numpy gathers, ~2 us per
message. Every codec here is checked against rosbags' (de)serialisers in tests/test_logs.py,
and the readers compare the first message of every connection with the library's decoder
and use the library when they differ.

A decoded message is ``(stamp_ns, names, a, b, c)``: the header stamp (int ns), the name
list (``name`` / ``joint_names``) and three float64 arrays -- JointState ``position``,
``velocity``, ``effort``; controller state: ``positions``, ``velocities``, ``accelerations``
of the desired point (``reference`` when it has positions, else ``desired``). Arrays are
empty when the message has none. Malformed input raises ``ValueError``.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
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
Decoded = tuple[int, tuple[str, ...], FloatArray, FloatArray, FloatArray]
Desired = Decoded


@dataclass(frozen=True)
class Layout:
    """Where the values of one message are: ``checks`` (offset, bytes) hold every
    structural byte (frame_id, names, array counts) up to the last wanted array; messages
    whose bytes match there have the same ``arrays`` (data offset, count) x 3."""

    names: tuple[str, ...]
    checks: tuple[tuple[int, bytes], ...]
    arrays: tuple[tuple[int, int], ...]
    min_len: int


class _Walk:
    """Sequential parse of one message, recording structure for :class:`Layout`."""

    __slots__ = ("base", "cdr", "checks", "d", "pos")

    def __init__(self, raw: bytes | memoryview, cdr: bool) -> None:
        self.d = memoryview(raw)
        self.cdr = cdr
        self.base = 4 if cdr else 0
        if cdr and bytes(self.d[:2]) != b"\x00\x01":
            raise ValueError("not little-endian CDR")
        self.pos = self.base
        self.checks: list[tuple[int, bytes]] = []

    def _u32(self) -> int:
        if self.cdr:
            self.pos += -(self.pos - self.base) % 4
        v: int = _U32.unpack_from(self.d, self.pos)[0]
        self.pos += 4
        return v

    def _string(self) -> str:
        n = self._u32()
        end = self.pos + n
        if end > len(self.d):
            raise ValueError("string exceeds message size")
        s = str(self.d[self.pos:end - 1 if self.cdr and n else end], "utf-8")
        self.pos = end
        return s

    def head(self) -> tuple[int, tuple[str, ...]]:
        """Header (ROS 1 seq,) stamp, frame_id and a string sequence (names)."""
        sec = (_I32 if self.cdr else _U32).unpack_from(self.d, 4)[0]
        nsec = _U32.unpack_from(self.d, 8)[0]
        self.pos = 12
        self._string()
        n = self._u32()
        if n > len(self.d):
            raise ValueError("sequence length exceeds message size")
        names = tuple(self._string() for _ in range(n))
        self.checks.append((12, bytes(self.d[12:self.pos])))
        return sec * _NS + nsec, names

    def array(self) -> tuple[int, int]:
        """A float64 sequence: (data offset, count); its count word is a check."""
        if self.cdr:
            self.pos += -(self.pos - self.base) % 4
        self.checks.append((self.pos, bytes(self.d[self.pos:self.pos + 4])))
        k = self._u32()
        if k and self.cdr:
            self.pos += -(self.pos - self.base) % 8
        off = self.pos
        self.pos += 8 * k
        if self.pos > len(self.d):
            raise ValueError("array exceeds message size")
        return off, k

    def skip(self, n: int) -> None:
        if self.cdr:
            self.pos += -(self.pos - self.base) % 4
        self.pos += n
        if self.pos > len(self.d):
            raise ValueError("message too short")

    def values(self, spans: Sequence[tuple[int, int]]) -> list[FloatArray]:
        return [np.frombuffer(self.d, "<f8", k, o) if k else _EMPTY for o, k in spans]


Parser = Callable[[bytes | memoryview], tuple["Layout", Decoded]]


def joint_state_layout(raw: bytes | memoryview, fmt: str) -> tuple[Layout, Decoded]:
    """Parse one JointState: its :class:`Layout` and decoded values."""
    try:
        w = _Walk(raw, fmt == "cdr")
        stamp, names = w.head()
        spans = [w.array() for _ in range(3)]
        if w.pos > len(w.d) or len(w.d) - w.pos > (3 if w.cdr else 0):
            raise ValueError("message size does not match its content")
        p, v, e = w.values(spans)
    except (struct.error, UnicodeDecodeError, IndexError) as exc:
        raise ValueError(f"malformed JointState ({exc})") from None
    return Layout(names, tuple(w.checks), tuple(spans), w.pos), (stamp, names, p, v, e)


def decode_joint_state(raw: bytes | memoryview, fmt: str) -> Decoded:
    """Decode one JointState (``fmt`` ``"ros1"`` or ``"cdr"``)."""
    return joint_state_layout(raw, fmt)[1]


def controller_parser(fmt: str, points: Sequence[str]) -> Parser:
    """A parser for JointTrajectoryControllerState messages.

    ``points``: the JointTrajectoryPoint fields directly after ``header`` and
    ``joint_names``, in order (``("desired", "actual", "error")``, or Humble's
    ``("reference", "feedback", "error", "output", "desired", "actual")``); later fields
    are not read. The desired point is ``reference`` when it has positions, else
    ``desired`` when it has, else ``reference`` (as :func:`iacli.logs.bagio.controller_fields`).
    """
    cdr = fmt == "cdr"
    order = tuple(points)
    want = [order.index(p) for p in ("reference", "desired") if p in order]  # preference
    if not want:
        raise ValueError("no reference/desired field")
    last = max(want)

    def parse(raw: bytes | memoryview) -> tuple[Layout, Decoded]:
        try:
            w = _Walk(raw, cdr)
            stamp, names = w.head()
            found: dict[int, list[tuple[int, int]]] = {}
            for i in range(last + 1):
                spans = [w.array() for _ in range(4)]
                w.skip(8)  # time_from_start
                if i in want:
                    found[i] = spans[:3]
                    if spans[0][1] and all(j in found for j in want[:want.index(i)]):
                        break  # the preferred point with positions: the rest is not needed
            # like bagio.controller_fields: the first point (in preference order) with
            # positions, else the first one
            best = next((found[j] for j in want if j in found and found[j][0][1]),
                        found[want[0]])
            vals = w.values(best)
        except (struct.error, UnicodeDecodeError, IndexError) as exc:
            raise ValueError(f"malformed JointTrajectoryControllerState ({exc})") from None
        return (Layout(names, tuple(w.checks), tuple(best), w.pos),
                (stamp, names, vals[0], vals[1], vals[2]))

    return parse


@dataclass
class Run:
    """Consecutive messages with one name list: stamps (N,) and arrays (N, k) or (N, 0).

    For JointState ``position, velocity, effort``; for controller states ``position,
    velocity, effort`` hold the desired positions, velocities and accelerations.
    """

    names: tuple[str, ...]
    stamp_ns: IntArray
    log_ns: IntArray
    msg_no: IntArray
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


class Batch:
    """Collects raw or decoded messages and returns them as :class:`Run` blocks.

    ``parse``: raw -> (Layout, Decoded) (:func:`joint_state_layout` or
    :func:`controller_parser`). :meth:`add_raw` costs a few ``bytes`` comparisons when the
    message has the layout of the previous one; a batch of such messages is decoded by
    numpy gathers. Malformed messages are listed in ``bad`` (message number, reason).
    """

    def __init__(self, fmt: str, parse: Parser | None = None) -> None:
        self.cdr = fmt == "cdr"
        self.parse = parse or (lambda raw: joint_state_layout(raw, fmt))
        self._layout: Layout | None = None
        self._p_off = self._p_end = 0
        self._prefix = b""
        self._words = struct.Struct("<")
        self._counts: tuple[int, ...] = ()
        self._raw: list[bytes] = []
        self._log: list[int] = []
        self._no: list[int] = []
        self._runs: list[Run] = []
        self._dec: list[tuple[int, int, int, tuple[str, ...],
                              tuple[FloatArray, FloatArray, FloatArray]]] = []
        self.bad: list[tuple[int, str]] = []
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def _set_layout(self, lay: Layout) -> None:
        """Precompute the check: the names prefix plus one struct over all count words."""
        self._layout = lay
        (p_off, prefix), words = lay.checks[0], lay.checks[1:]
        self._p_off, self._prefix, self._p_end = p_off, prefix, p_off + len(prefix)
        fmt, pos = "<", 0
        for off, _b in words:
            fmt += f"{off - pos}xI" if off > pos else "I"
            pos = off + 4
        self._words = struct.Struct(fmt)
        self._counts = tuple(_U32.unpack(b)[0] for _o, b in words)

    def _matches(self, raw: bytes) -> bool:
        lay = self._layout
        return (lay is not None and len(raw) >= lay.min_len
                and raw[self._p_off:self._p_end] == self._prefix
                and self._words.unpack_from(raw) == self._counts)

    def add_raw(self, raw: bytes, log_ns: int, msg_no: int) -> None:
        """Add one serialised message."""
        if not self._matches(raw):
            self._flush_decoded()
            self._flush_raw()
            try:
                self._set_layout(self.parse(raw)[0])
            except ValueError as exc:
                self._layout = None
                self.bad.append((msg_no, str(exc)))
                return
        self._raw.append(raw)
        self._log.append(log_ns)
        self._no.append(msg_no)
        self._n += 1

    def add_raws(self, raws: list[bytes], log_ns: list[int], msg_no: int) -> None:
        """Add serialised messages numbered ``msg_no``, ``msg_no + 1``, ...: what
        :meth:`add_raw` does for each, with the layout check of a block of equal-length
        messages done by one numpy comparison."""
        n = len(raws)
        if n < 16:      # too few for numpy to pay (sources without long runs: 1 each)
            for k in range(n):
                self.add_raw(raws[k], log_ns[k], msg_no + k)
            return
        i = 0
        lens = np.fromiter(map(len, raws), np.int64, n)
        while i < n:
            raw = raws[i]
            if not self._matches(raw):
                self.add_raw(raw, log_ns[i], msg_no + i)
                i += 1
                continue
            # the following messages of the same length: check the layout all at once
            size = len(raw)
            other = np.flatnonzero(lens[i:] != size)
            j = i + int(other[0]) if other.size else n
            if j - i > 8:
                rows = np.frombuffer(b"".join(raws[i:j]), np.uint8).reshape(j - i, size)
                ok = np.all(rows[:, self._p_off:self._p_end]
                            == np.frombuffer(self._prefix, np.uint8), axis=1)
                for off, word in self._layout.checks[1:] if self._layout else ():
                    ok &= np.all(rows[:, off:off + 4] == np.frombuffer(word, np.uint8), axis=1)
                bad = np.flatnonzero(~ok)
                j = i + int(bad[0]) if bad.size else j
            else:
                j = i + 1
                while j < n and len(raws[j]) == size and self._matches(raws[j]):
                    j += 1
            self._raw.extend(raws[i:j])
            self._log.extend(log_ns[i:j])
            self._no.extend(range(msg_no + i, msg_no + j))
            self._n += j - i
            i = j

    def add_decoded(self, stamp_ns: int, log_ns: int, msg_no: int, names: tuple[str, ...],
                    a: FloatArray, b: FloatArray, c: FloatArray) -> None:
        """Add one message decoded by a library (arrays or lists)."""
        self._flush_raw()
        self._dec.append((stamp_ns, log_ns, msg_no, names, (a, b, c)))
        self._n += 1

    def _flush_raw(self) -> None:
        lay = self._layout
        if not self._raw or lay is None:
            return
        n = len(self._raw)
        lens = [len(r) for r in self._raw]
        buf = np.frombuffer(b"".join(self._raw), np.uint8)
        if min(lens) == max(lens):
            rows = buf.reshape(n, lens[0])

            def cut(off: int, size: int) -> NDArray[np.uint8]:
                out: NDArray[np.uint8] = rows[:, off:off + size].copy()
                return out
        else:
            starts = np.concatenate(([0], np.cumsum(lens[:-1]))).astype(np.int64)

            def cut(off: int, size: int) -> NDArray[np.uint8]:
                out: NDArray[np.uint8] = buf[starts[:, None] + np.arange(off, off + size)[None, :]]
                return out

        sec = cut(4, 4).view("<i4" if self.cdr else "<u4")[:, 0].astype(np.int64)
        nsec = cut(8, 4).view("<u4")[:, 0].astype(np.int64)
        arrs = [cut(o, 8 * k).view("<f8").astype(np.float64) if k else np.empty((n, 0))
                for o, k in lay.arrays]
        self._runs.append(Run(lay.names, sec * _NS + nsec, np.array(self._log, np.int64),
                              np.array(self._no, np.int64), arrs[0], arrs[1], arrs[2]))
        self._raw, self._log, self._no = [], [], []

    def _flush_decoded(self) -> None:
        dec = self._dec
        if not dec:
            return
        start = 0
        for i in range(1, len(dec) + 1):
            if i == len(dec) or dec[i][3] != dec[start][3] or any(
                    len(x) != len(y) for x, y in zip(dec[i][4], dec[start][4], strict=True)):
                part = dec[start:i]
                arrs = [np.array([m[4][j] for m in part], dtype=np.float64).reshape(
                    len(part), len(part[0][4][j])) for j in range(3)]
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
        self._n = 0
        return out


# -- encoders -----------------------------------------------------------------------------

class _Out:
    def __init__(self, cdr: bool) -> None:
        self.cdr = cdr
        self.b = bytearray()
        self.spans: list[tuple[int, int]] = []  # (offset in done(), count) of each f64s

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
        self.spans.append((len(self.b) + (4 if self.cdr else 0), a.shape[0]))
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
           if len(d) and len(d) == len(a) else _EMPTY for d, a in zip(desired, actual, strict=True)]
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


# -- vectorised encoders (writers) --------------------------------------------------------

def _fill(template: _Out, stamps_ns: IntArray, values: Sequence[FloatArray | None],
          seq0: int) -> list[bytes]:
    """Copies of ``template`` with stamps (N,) and the arrays of its f64s spans replaced by
    ``values`` (one (N, k) array or None = keep the template's per span)."""
    tb = np.frombuffer(template.done(), np.uint8)
    n = len(stamps_ns)
    if n == 0:
        return []
    rows = np.tile(tb, (n, 1))
    st = np.asarray(stamps_ns, np.int64)
    sec, nsec = np.divmod(st, _NS)
    if template.cdr:
        rows[:, 4:8] = sec.astype("<i4").view(np.uint8).reshape(n, 4)
    else:
        if (sec < 0).any():
            raise ValueError("ROS 1 time cannot be negative")
        rows[:, 0:4] = ((np.arange(n) + seq0) & 0xFFFFFFFF).astype("<u4").view(
            np.uint8).reshape(n, 4)
        rows[:, 4:8] = sec.astype("<u4").view(np.uint8).reshape(n, 4)
    rows[:, 8:12] = nsec.astype("<u4").view(np.uint8).reshape(n, 4)
    for (off, k), v in zip(template.spans, values, strict=True):
        if v is None or k == 0:
            continue
        a = np.ascontiguousarray(v, dtype="<f8").reshape(n, k)
        rows[:, off:off + 8 * k] = a.view(np.uint8).reshape(n, 8 * k)
    return [r.tobytes() for r in rows]


def encode_joint_states(fmt: str, stamps_ns: IntArray, names: Sequence[str],
                        position: FloatArray, velocity: FloatArray | None,
                        effort: FloatArray, *, seq0: int = 0) -> list[bytes]:
    """Serialise N JointStates at once: arrays (N, k) (``velocity`` None: empty)."""
    k = len(names)
    o = _Out(fmt == "cdr")
    o.header(0, 0, "")
    o.strings(names)
    for arr in (position, velocity, effort):
        o.f64s(np.zeros(k) if arr is not None else _EMPTY)
    return _fill(o, stamps_ns, [position, velocity, effort], seq0)


def encode_controller_states(fmt: str, layout: str, stamps_ns: IntArray, names: Sequence[str],
                             desired: Sequence[FloatArray | None],
                             actual: Sequence[FloatArray | None], *,
                             seq0: int = 0) -> list[bytes]:
    """N controller states at once (:func:`encode_controller_state` layout); ``desired``,
    ``actual``: (positions, velocities, accelerations) arrays (N, k) or None (empty)."""
    k = len(names)
    err = [d - a if d is not None and a is not None else None for d, a in
           zip(desired, actual, strict=True)]
    o = _Out(fmt == "cdr")
    o.header(0, 0, "")
    o.strings(names)
    values: list[FloatArray | None] = []

    def point(vals: Sequence[FloatArray | None]) -> None:
        for j in range(3):
            v = vals[j] if j < len(vals) else None
            o.f64s(np.zeros(k) if v is not None else _EMPTY)
            values.append(v)
        o.f64s(_EMPTY)
        values.append(None)
        o.i32(0)
        o.u32(0) if o.cdr else o.i32(0)

    none: list[FloatArray | None] = [None, None, None]
    if layout == "ros1":
        for vals in (desired, actual, err):
            point(vals)
    elif layout == "humble":
        for vals in (desired, actual, err, none, desired, actual):
            point(vals)
        o.strings(())
        for _ in range(6):
            o.u32(0)
            o.u32(0)
            o.u32(0)
            o.i32(0)
            o.u32(0)
    else:
        raise ValueError(f"cannot encode controller layout {layout!r}")
    return _fill(o, stamps_ns, values, seq0)
