"""Fast sensor_msgs/JointState codecs (ROS 1 and little-endian CDR), numpy + struct only.

rosbags' generated deserialisers cost ~10 us per JointState; these take ~2-3 us, which is
most of the reading time of a bag. They are checked against rosbags' (de)serialisers in
tests/test_logs.py, and the readers compare the first message of every connection with
the library decoder and fall back to it on any difference.

Decoded form: ``(stamp_ns, names, position, velocity, effort)`` with ``stamp_ns`` the header
stamp in ns (int), ``names`` a tuple of str and three float64 arrays (views into the raw
buffer; empty when the message has no such values). Malformed input raises ``ValueError``.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from iacli.logs.base import FloatArray

_U32 = struct.Struct("<I")
_I32U32 = struct.Struct("<iI")
_ROS1_HEAD = struct.Struct("<III")
_EMPTY: FloatArray = np.empty(0, dtype=np.float64)
_EMPTY.flags.writeable = False

Decoded = tuple[int, tuple[str, ...], FloatArray, FloatArray, FloatArray]


class JointStateDecoder:
    """Decoder for one connection; caches the name list of the previous message.

    ``fmt``: ``"cdr"`` (ROS 2, little-endian CDR with the 4-byte encapsulation header) or
    ``"ros1"``. Big-endian CDR raises ``ValueError`` (callers use rosbags for it).
    """

    def __init__(self, fmt: str) -> None:
        if fmt not in ("cdr", "ros1"):
            raise ValueError(f"unknown JointState encoding {fmt!r}")
        self.fmt = fmt
        self._names_raw = b""
        self._names: tuple[str, ...] = ()

    def __call__(self, raw: bytes | memoryview) -> Decoded:
        try:
            return self._cdr(raw) if self.fmt == "cdr" else self._ros1(raw)
        except (struct.error, UnicodeDecodeError, IndexError) as exc:
            raise ValueError(f"malformed JointState ({exc})") from None

    def _names_at(self, d: memoryview, pos: int, cdr: bool) -> int:
        """Parse the name list at ``pos`` (cached by its raw bytes); return the end offset."""
        size = len(self._names_raw)
        if size and d[pos:pos + size] == self._names_raw:
            return pos + size
        start = pos
        count = _U32.unpack_from(d, pos)[0]
        pos += 4
        if count > len(d):
            raise ValueError("name count exceeds message size")
        names = []
        for _ in range(count):
            if cdr:
                pos = (pos + 3) & ~3
            length = _U32.unpack_from(d, pos)[0]
            pos += 4
            end = pos + length
            if end > len(d):
                raise ValueError("name exceeds message size")
            names.append(str(d[pos:end - 1 if cdr else end], "utf-8"))
            pos = end
        self._names = tuple(names)
        self._names_raw = bytes(d[start:pos])
        return pos

    def _cdr(self, raw: bytes | memoryview) -> Decoded:
        if bytes(raw[:2]) != b"\x00\x01":
            raise ValueError("not little-endian CDR")
        d = memoryview(raw)[4:]
        sec, nsec = _I32U32.unpack_from(d, 0)
        pos = 12 + _U32.unpack_from(d, 8)[0]
        pos = self._names_at(d, (pos + 3) & ~3, True)
        out: list[FloatArray] = []
        for _ in range(3):
            pos = (pos + 3) & ~3
            k = _U32.unpack_from(d, pos)[0]
            pos += 4
            if k:
                pos = (pos + 7) & ~7
                if pos + 8 * k > len(d):
                    raise ValueError("array exceeds message size")
                out.append(np.frombuffer(d, "<f8", k, pos))
                pos += 8 * k
            else:
                out.append(_EMPTY)
        if pos + 3 < len(d):
            raise ValueError("trailing bytes after JointState")
        return sec * 1_000_000_000 + nsec, self._names, out[0], out[1], out[2]

    def _ros1(self, raw: bytes | memoryview) -> Decoded:
        d = memoryview(raw)
        _seq, sec, nsec = _ROS1_HEAD.unpack_from(d, 0)
        pos = 16 + _U32.unpack_from(d, 12)[0]
        pos = self._names_at(d, pos, False)
        out: list[FloatArray] = []
        for _ in range(3):
            k = _U32.unpack_from(d, pos)[0]
            pos += 4
            if k:
                if pos + 8 * k > len(d):
                    raise ValueError("array exceeds message size")
                out.append(np.frombuffer(d, "<f8", k, pos))
                pos += 8 * k
            else:
                out.append(_EMPTY)
        if pos != len(d):
            raise ValueError("trailing bytes after JointState")
        return sec * 1_000_000_000 + nsec, self._names, out[0], out[1], out[2]


def _stamp(stamp_ns: int) -> tuple[int, int]:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return sec, nsec


def encode_joint_state_cdr(stamp_ns: int, names: Sequence[str], position: FloatArray,
                           velocity: FloatArray, effort: FloatArray,
                           frame_id: str = "") -> bytes:
    """Little-endian CDR of a JointState (with the 4-byte encapsulation header)."""
    body = bytearray(_I32U32.pack(*_stamp(stamp_ns)))

    def string(s: str) -> None:
        b = s.encode() + b"\x00"
        body.extend(b"\x00" * (-len(body) % 4))
        body.extend(_U32.pack(len(b)))
        body.extend(b)

    string(frame_id)
    body.extend(b"\x00" * (-len(body) % 4))
    body.extend(_U32.pack(len(names)))
    for name in names:
        string(name)
    for arr in (position, velocity, effort):
        a = np.ascontiguousarray(arr, dtype="<f8")
        body.extend(b"\x00" * (-len(body) % 4))
        body.extend(_U32.pack(a.shape[0]))
        if a.shape[0]:
            body.extend(b"\x00" * (-len(body) % 8))
            body.extend(a.tobytes())
    return b"\x00\x01\x00\x00" + bytes(body)


def encode_joint_state_ros1(seq: int, stamp_ns: int, names: Sequence[str],
                            position: FloatArray, velocity: FloatArray, effort: FloatArray,
                            frame_id: str = "") -> bytes:
    """ROS 1 serialisation of a JointState (``stamp_ns`` >= 0)."""
    sec, nsec = _stamp(stamp_ns)
    if sec < 0:
        raise ValueError("ROS 1 time cannot be negative")
    fid = frame_id.encode()
    parts = [_ROS1_HEAD.pack(seq & 0xFFFFFFFF, sec, nsec), _U32.pack(len(fid)), fid,
             _U32.pack(len(names))]
    for name in names:
        b = name.encode()
        parts += [_U32.pack(len(b)), b]
    for arr in (position, velocity, effort):
        a = np.ascontiguousarray(arr, dtype="<f8")
        parts += [_U32.pack(a.shape[0]), a.tobytes()]
    return b"".join(parts)
