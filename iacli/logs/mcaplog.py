"""Plain MCAP files through the mcap library (ros2msg/CDR via mcap_ros2, JSON).

Which reader a ``.mcap`` gets is decided by :func:`iacli.logs.mcapopen.open_mcap`: every
MCAP not written by rosbag2 -- and any MCAP rosbags cannot open -- is read here.

Reading: the mcap library parses the header, summary (schemas, channels, chunk indexes)
and the Schema/Channel records; message records are taken out of the (decompressed)
chunks with ``struct`` here -- the library's per-record Python objects and its log-time
heap cost ~35 us per message, this ~2 us. Chunks are read in index order when they do
not overlap in time (else the library's ``iter_messages(log_time_order=True)`` is used).
A file without a readable summary (cut) is read sequentially record by record up to the
cut, including the complete messages of a partial last chunk -- what
``NonSeekingReader(log_time_order=False)`` does, minus its loss of that chunk.
"""

from __future__ import annotations

import io
import logging
import struct
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, BinaryIO

from iacli.errors import LogError
from iacli.logs import msgdefs
from iacli.logs.bagio import Conn
from iacli.logs.stream import one_line

log = logging.getLogger(__name__)

MCAP_MAGIC = b"\x89MCAP0\r\n"
_ENCODINGS = {"cdr": "cdr", "json": "json", "ros1": "ros1"}
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQ")
_CHUNK = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length


def _decompress(compression: str, data: bytes, partial: bool) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        if partial:
            return bytes(zstandard.ZstdDecompressor().decompressobj().decompress(data))
        return bytes(zstandard.ZstdDecompressor().decompress(data, max_output_size=1 << 31))
    if compression == "lz4":
        import lz4.frame  # type: ignore[import-untyped]

        if partial:
            return bytes(lz4.frame.LZ4FrameDecompressor().decompress(data))
        return bytes(lz4.frame.decompress(data))
    raise LogError(f"unsupported MCAP chunk compression {compression!r}")


def _chunk_body(content: bytes, partial: bool) -> bytes:
    """The decompressed records of a Chunk record's content (a cut one: what there is)."""
    clen = _CHUNK.unpack_from(content, 0)[4]
    comp = content[_CHUNK.size:_CHUNK.size + clen].decode()
    off = _CHUNK.size + clen
    (rlen,) = struct.unpack_from("<Q", content, off)
    data = content[off + 8:off + 8 + rlen]
    try:
        return _decompress(comp, data, partial or len(data) < rlen)
    except LogError:
        raise
    except Exception:
        if partial:
            return b""
        raise


def _records(body: bytes | memoryview) -> Iterator[tuple[int, memoryview]]:
    """(opcode, content) of the complete records in ``body``."""
    mv = memoryview(body)
    pos, n = 0, len(mv)
    while pos + 9 <= n:
        op, length = _REC.unpack_from(mv, pos)
        end = pos + 9 + length
        if end > n:
            return
        yield op, mv[pos + 9:end]
        pos = end


def _messages(body: bytes, want: set[int]) -> Iterator[tuple[int, int, bytes]]:
    """(channel id, log time ns, data) of the wanted messages in a chunk's records."""
    mv = memoryview(body)
    pos, n = 0, len(mv)
    rec, msg = _REC.unpack_from, _MSG.unpack_from
    while pos + 9 <= n:
        op, length = rec(mv, pos)
        end = pos + 9 + length
        if end > n:
            return
        if op == _OP_MESSAGE:
            cid, _seq, log_time = msg(mv, pos + 9)
            if cid in want:
                yield cid, log_time, bytes(mv[pos + 31:end])
        pos = end


def _stream(data: bytes | memoryview) -> Any:
    from mcap.data_stream import ReadDataStream

    return ReadDataStream(io.BytesIO(bytes(data)))


class McapSource:
    """An MCAP file read with the mcap library's summary and records (see module doc).

    ``salvage``: read sequentially (no summary). Channels with message encodings other
    than cdr/json/ros1 are listed (in errors) but not decoded.
    """

    def __init__(self, path: Path, salvage: bool = False) -> None:
        from mcap.reader import SeekingReader

        self.path = path
        self.size = path.stat().st_size
        self.truncated = False
        self.lost: str | None = None
        self.salvage = salvage
        self.chunks: list[Any] = []
        self.ordered = True
        self.profile = ""
        self.conns: list[Conn] = []
        schemas: dict[int, Any] = {}
        channels: dict[int, Any] = {}
        summary = None
        if not salvage:
            with path.open("rb") as fh:
                try:
                    reader = SeekingReader(fh)
                    self.profile = reader.get_header().profile
                    summary = reader.get_summary()
                except Exception as exc:
                    log.info("%s: no readable summary (%s)", path, one_line(exc))
                    summary = None
            if summary is None:
                self.salvage = True
        if summary is not None:
            schemas, channels = dict(summary.schemas), dict(summary.channels)
            self.chunks = sorted(summary.chunk_indexes,
                                 key=lambda c: (c.message_start_time, c.chunk_start_offset))
            ends = [c.message_end_time for c in self.chunks]
            self.ordered = all(self.chunks[i + 1].message_start_time >= max(ends[:i + 1])
                               for i in range(len(self.chunks) - 1))
            if not self.chunks:  # messages outside chunks: read sequentially
                self.salvage = True
        if self.salvage and not channels:
            schemas, channels = self._scan_channels()
        for cid, ch in sorted(channels.items()):
            sc = schemas.get(ch.schema_id)
            name = sc.name if sc is not None else ""
            enc = _ENCODINGS.get(ch.message_encoding, "")
            deffmt = {"ros2msg": "msg", "ros2idl": "idl", "ros1msg": "msg"}.get(
                sc.encoding if sc is not None else "", "")
            text = sc.data.decode("utf-8", "replace") if sc is not None and deffmt else ""
            conn = Conn(ch.topic, msgdefs.normalize_type(name) if name else "(no schema)",
                        enc or ch.message_encoding, text, deffmt, -1, cid)
            if enc == "cdr" and sc is not None and sc.encoding == "ros2msg":
                conn.library = _mcap_ros2_decoder(sc)
            self.conns.append(conn)

    # -- sequential reading ---------------------------------------------------------------

    def _top(self, fh: BinaryIO) -> Iterator[tuple[int, bytes, bool]]:
        """Top-level records (opcode, content, partial); sets ``truncated``/``lost``."""
        if fh.read(8) != MCAP_MAGIC:
            raise LogError(f"{self.path}: not an MCAP file (bad magic bytes)")
        while True:
            at = fh.tell()
            head = fh.read(9)
            if len(head) < 9:
                if head or at < self.size:
                    self._cut(at)
                else:
                    self._cut(at, "no footer")
                return
            op, length = _REC.unpack(head)
            if length > self.size:
                self._cut(at, "damaged record length")
                return
            content = fh.read(length)
            if len(content) < length:
                self._cut(at)
                yield op, content, True
                return
            yield op, content, False
            if op == _OP_FOOTER:
                return

    def _cut(self, at: int, why: str = "incomplete record") -> None:
        self.truncated = True
        self.lost = f"{self.size - at} bytes after byte {at} ({why})"

    def _scan_channels(self) -> tuple[dict[int, Any], dict[int, Any]]:
        """Schemas and channels by reading the file sequentially (stops at a cut)."""
        from mcap.records import Channel, Header, Schema

        schemas: dict[int, Any] = {}
        channels: dict[int, Any] = {}

        def take(op: int, content: bytes | memoryview) -> None:
            if op == _OP_SCHEMA:
                s = Schema.read(_stream(content))
                schemas[s.id] = s
            elif op == _OP_CHANNEL:
                c = Channel.read(_stream(content))
                channels[c.id] = c

        with self.path.open("rb") as fh:
            try:
                for op, content, partial in self._top(fh):
                    if op == _OP_HEADER:
                        self.profile = Header.read(_stream(content)).profile
                    elif op == _OP_CHUNK:
                        for op2, c2 in _records(_chunk_body(content, partial)):
                            take(op2, c2)
                    elif not partial:
                        take(op, content)
            except LogError:
                raise
            except Exception as exc:
                self.truncated = True
                log.info("%s: sequential scan stopped (%s)", self.path, one_line(exc))
        if not channels:
            raise LogError(f"{self.path}: no readable MCAP channel records (damaged or cut "
                           "before the first message)")
        return schemas, channels

    def messages(self, conns: Sequence[Conn]) -> Iterator[tuple[Conn, int, bytes]]:
        by = {c.handle: c for c in conns}
        if not by:
            return
        want = set(by)
        if self.salvage:
            yield from self._sequential(by, want)
        elif not self.ordered:
            yield from self._library(by)
        else:
            with self.path.open("rb") as fh:
                for ci in self.chunks:
                    if not want.intersection(ci.message_index_offsets):
                        continue
                    fh.seek(ci.chunk_start_offset)
                    head = fh.read(9)
                    op, length = _REC.unpack(head)
                    if op != _OP_CHUNK:
                        raise LogError(f"{self.path}: chunk index points to opcode {op}")
                    for cid, t, data in _messages(_chunk_body(fh.read(length), False), want):
                        yield by[cid], t, data

    def _sequential(self, by: dict[int, Conn], want: set[int]
                    ) -> Iterator[tuple[Conn, int, bytes]]:
        with self.path.open("rb") as fh:
            for op, content, partial in self._top(fh):
                if op == _OP_CHUNK:
                    try:
                        body = _chunk_body(content, partial)
                    except LogError:
                        raise
                    except Exception as exc:
                        self.truncated = True
                        self.lost = self.lost or f"a damaged chunk ({one_line(exc)})"
                        return
                    for cid, t, data in _messages(body, want):
                        yield by[cid], t, data
                elif op == _OP_MESSAGE and not partial:
                    cid, _seq, t = _MSG.unpack_from(content, 0)
                    if cid in want:
                        yield by[cid], t, bytes(content[22:])

    def _library(self, by: dict[int, Conn]) -> Iterator[tuple[Conn, int, bytes]]:
        """Chunks overlap in time: let the mcap library merge them by log time."""
        from mcap.reader import SeekingReader

        topics = sorted({c.topic for c in by.values()})
        with self.path.open("rb") as fh:
            for _schema, channel, msg in SeekingReader(fh).iter_messages(
                    topics=topics, log_time_order=True):
                conn = by.get(channel.id)
                if conn is not None:
                    yield conn, int(msg.log_time), bytes(msg.data)

    def close(self) -> None:
        pass


def _mcap_ros2_decoder(schema: Any) -> Any:
    from mcap_ros2.decoder import DecoderFactory

    dec = DecoderFactory().decoder_for("cdr", schema)
    if dec is None:  # pragma: no cover -- checked by the caller
        raise LogError(f"no decoder for schema {schema.name}")
    return dec
