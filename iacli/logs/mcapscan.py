"""Compiled scan of the records of one decompressed MCAP chunk (numba).

A chunk body is a sequence of records ``opcode (u8) | length (u64) | content``; a Message
record (opcode 0x05) starts with ``channel_id (u16) | sequence (u32) | log_time (u64) |
publish_time (u64)`` and then the message bytes. Walking it in Python costs about 2.5 us a
record; :func:`scan_messages` walks it in compiled code and returns, per Message record,
where its message bytes are, its channel and log time.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np
from numpy.typing import NDArray

_F = TypeVar("_F", bound=Callable[..., Any])

OK, TRUNCATED, BAD_LENGTH = 0, 1, 2
"""Status codes of :func:`scan_messages`."""


def _jit(fn: _F) -> _F:
    return cast(_F, numba.njit(cache=True, nogil=True)(fn))


@_jit
def _u(buf: NDArray[np.uint8], pos: int, size: int) -> int:
    v = 0
    for k in range(size - 1, -1, -1):
        v = (v << 8) | int(buf[pos + k])
    return v


@_jit
def _scan(buf: NDArray[np.uint8], start: NDArray[np.int64], end: NDArray[np.int64],
          cid: NDArray[np.int64], time: NDArray[np.int64]) -> tuple[int, int, int]:
    n = buf.shape[0]
    pos = 0
    k = 0
    while pos < n:
        if pos + 9 > n:
            return k, TRUNCATED, pos
        length = _u(buf, pos + 1, 8)
        if length > n - pos - 9:
            return k, TRUNCATED, pos
        stop = pos + 9 + length
        if buf[pos] == 0x05:
            if length < 22:
                return k, BAD_LENGTH, pos
            start[k] = pos + 31
            end[k] = stop
            cid[k] = _u(buf, pos + 9, 2)
            time[k] = _u(buf, pos + 15, 8)
            k += 1
        pos = stop
    return k, OK, pos


def scan_messages(body: bytes) -> tuple[NDArray[np.int64], NDArray[np.int64],
                                        NDArray[np.int64], NDArray[np.int64], int, int]:
    """Message records of a chunk body: (start, end) of the message bytes, channel id, log
    time (ns), each (k,), and the status (:data:`OK`, :data:`TRUNCATED`,
    :data:`BAD_LENGTH`) with the offset of the offending record. The arrays hold the
    records before it when the status is not OK."""
    buf = np.frombuffer(body, np.uint8)
    cap = buf.shape[0] // 31 + 1
    start = np.empty(cap, np.int64)
    end = np.empty(cap, np.int64)
    cid = np.empty(cap, np.int64)
    time = np.empty(cap, np.int64)
    k, status, pos = _scan(buf, start, end, cid, time)
    return start[:k], end[:k], cid[:k], time[:k], int(status), int(pos)
