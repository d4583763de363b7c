"""ROS 1 bags (:class:`Ros1Scan`) and rosbag2 (directories, ``.db3``, rosbag2 ``.mcap``).

rosbag2 goes through rosbags' ``rosbag2.Reader`` (what ``AnyReader`` wraps), used directly
so that type definitions are only parsed for the topics iacli reads: one unusable
definition of an unrelated topic must not make a bag unreadable; the messages of MCAP
storage are taken out of the chunks by :func:`_mcap_chunks` (rosbags' order and checks,
~6x cheaper per message) unless chunks overlap in time. ROS 1 bags are streamed
record by record by :class:`Ros1Scan` (rosbags' ``rosbag1.Reader`` holds an index entry
per message: ~200 MB per million); their definitions go through rosbags' typestore.
Fallbacks (docs/logs.md):

- a rosbag2 directory that yields no JointState message (metadata QoS differs from the
  stored QoS) is re-read through its storage files, with a warning;
- a ``.bag`` without a usable index (cut, never closed) is scanned completely, salvaging
  every complete message;
- a cut ``.db3`` is padded to its page count and read with sqlite3 up to the first
  missing page (:class:`SqliteSalvage`); a cut MCAP is read sequentially by
  :class:`iacli.logs.mcaplog.McapSource`.
"""

from __future__ import annotations

import bz2
import contextlib
import itertools
import logging
import shutil
import sqlite3
import struct
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from numpy.typing import NDArray

from iacli.errors import LogError
from iacli.logs import msgdefs
from iacli.logs.bagio import BagReader, Conn, Source, SourceError, group_runs, message_runs
from iacli.logs.base import LogReport, LogSpec
from iacli.logs.stream import one_line

log = logging.getLogger(__name__)

ROS1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"


# -- rosbags ------------------------------------------------------------------------------

class RosbagsSource:
    """Bags opened with rosbags: rosbag2 paths read one after another (or ROS 1 files)."""

    def __init__(self, paths: Sequence[Path], ros1: bool) -> None:
        from rosbags.interfaces import MessageDefinitionFormat
        from rosbags.rosbag1 import Reader as Reader1
        from rosbags.rosbag2 import Reader as Reader2

        self.ros1 = ros1
        self.truncated = False
        self.lost: str | None = None
        self.readers: list[Any] = []
        self.conns: list[Conn] = []
        self._by_handle: dict[int, Conn] = {}
        fmts = {MessageDefinitionFormat.MSG: "msg", MessageDefinitionFormat.IDL: "idl"}
        try:
            for p in paths:
                r = Reader1(p) if ros1 else Reader2(p)
                r.open()
                self.readers.append(r)
                for c in r.connections:
                    conn = Conn(c.topic, msgdefs.normalize_type(c.msgtype),
                                "ros1" if ros1 else "cdr", c.msgdef.data,
                                fmts.get(c.msgdef.format, ""), c.msgcount, (r, c))
                    self.conns.append(conn)
                    self._by_handle[id(c)] = conn
        except BaseException:
            self.close()
            raise

    def messages(self, conns: Sequence[Conn]) -> Iterator[tuple[Conn, int, bytes]]:
        for conn, times, raws in self.runs(conns):
            for t, raw in zip(times, raws, strict=True):
                yield conn, t, raw

    def runs(self, conns: Sequence[Conn]) -> Iterator[tuple[Conn, list[int], list[bytes]]]:
        """Runs of consecutive messages of one connection (see
        :func:`iacli.logs.bagio.message_runs`): whole MCAP chunks when iacli reads them
        (:func:`_mcap_storages`), else rosbags' messages grouped."""
        if not conns:
            return
        for r in self.readers:
            mine = [c.handle[1] for c in conns if c.handle[0] is r]
            if not mine:  # an empty list would select every connection
                continue
            by = self._by_handle
            fast = None if self.ros1 else _mcap_storages(r, mine)
            if fast is None:
                yield from group_runs((by[id(c)], t, raw)
                                      for c, t, raw in r.messages(connections=mine))
                continue
            for storage, cmap in fast:
                for cs, ts, raws, cids in _mcap_chunks(storage, cmap):
                    cut = [0, *(np.flatnonzero(np.diff(cids)) + 1).tolist(), len(cs)]
                    for a, b in itertools.pairwise(cut):
                        if b > a:
                            yield by[id(cs[a])], ts[a:b], raws[a:b]

    def close(self) -> None:
        for r in self.readers:
            with contextlib.suppress(Exception):
                r.close()
        self.readers = []


def _mcap_storages(reader: Any, conns: Sequence[Any]) -> list[tuple[Any, dict[int, Any]]] | None:
    """The MCAP storages of an open rosbag2 ``Reader`` with, per storage, channel id ->
    the reader's connection (rosbags' own matching), or None when :func:`_mcap_chunks`
    cannot reproduce rosbags' ``messages()`` (then rosbags is used)."""
    from rosbags.rosbag2.reader import DirectoryReader
    from rosbags.rosbag2.storage_mcap import McapReader

    storage = getattr(reader, "storage", None)
    if isinstance(storage, McapReader):
        return [(storage, {c.id: c for c in conns})] if _mcap_plain(storage) else None
    if not isinstance(storage, DirectoryReader) or \
            storage.metadata.compression_mode == "message":
        return None
    out = []
    for st in storage.storages:
        if not isinstance(st, McapReader) or not _mcap_plain(st):
            return None
        cmap = {}
        for x in st.connections:  # as DirectoryReader.messages matches them
            y = next((y for y in conns if y.topic == x.topic and y.msgtype == x.msgtype
                      and y.ext == x.ext
                      and (not x.digest or not y.digest or y.digest == x.digest)), None)
            if y is not None:
                cmap[x.id] = y
        if cmap:
            out.append((st, cmap))
    return out


def _mcap_plain(storage: Any) -> bool:
    """Chunked, known compressions, and chunks that follow one another in time and file
    order (so rosbags' heap merge of the chunks is plain chunk order)."""
    from rosbags.rosbag2.storage_mcap import DECOMPRESSORS

    chunks = storage.chunks
    if not chunks or storage.bio is None:
        return False
    if any(c.compression not in DECOMPRESSORS for c in chunks):
        return False
    order = sorted(chunks, key=lambda c: (c.message_start_time, c.chunk_start_offset))
    end = -1
    for a, b in itertools.pairwise(order):
        end = max(end, a.message_end_time)
        if b.message_start_time < end or b.chunk_start_offset <= a.chunk_start_offset:
            return False
    return True




def _mcap_chunks(storage: Any, cmap: dict[int, Any]
                 ) -> Iterator[tuple[list[Any], list[int], list[bytes], NDArray[np.int64]]]:
    """What rosbags' ``McapReader.messages(connections)`` yields (chunks selected,
    decompressed and CRC-checked the same way; messages outside a chunk's time range
    dropped; each chunk stably sorted by log time), one MCAP chunk at a time as parallel
    lists (connection, log time, raw message) and the channel ids (array). The records
    are walked by :func:`iacli.logs.mcapscan.scan_messages` instead of one BytesIO and one
    generator step per record. A damaged chunk raises before any of its messages is
    yielded."""
    from rosbags.rosbag2.errors import ReaderError
    from rosbags.rosbag2.storage_mcap import decompress

    from iacli.logs.mcapscan import BAD_LENGTH, TRUNCATED, scan_messages

    bio = storage.bio
    chunks = sorted((c for c in storage.chunks
                     if any(c.channel_count.get(cid, 0) for cid in cmap)),
                    key=lambda c: (c.message_start_time, c.chunk_start_offset))
    for chunk in chunks:
        bio.seek(chunk.chunk_start_offset + 9 + 24)
        crc = _U32.unpack(_read_exact(bio, 4, ReaderError))[0]
        bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
        data = _read_exact(bio, chunk.compressed_size, ReaderError)
        body = decompress(data, chunk.compression, chunk.uncompressed_size, crc)
        lo, hi = chunk.message_start_time, chunk.message_end_time
        start, end, cid, t, status, bad_at = scan_messages(body)
        if status == TRUNCATED:
            raise ReaderError(f"Truncated record at offset {bad_at}.")
        if status == BAD_LENGTH:
            raise ReaderError(f"Invalid message record length at offset {bad_at}.")
        keep = ((t >= lo) & (t <= hi)) | (t < 0)   # t < 0: >= 2^63 ns, counted downstream
        keep &= np.isin(cid, np.fromiter(cmap, np.int64, len(cmap)))
        idx = np.flatnonzero(keep)
        times: list[int] = t[idx].tolist()
        conns: list[Any] = [cmap[c] for c in cid[idx].tolist()]
        raws: list[bytes] = [body[a:b] for a, b in zip(start[idx].tolist(), end[idx].tolist(),
                                                       strict=True)]
        ordered = bool(np.all(np.diff(t[idx]) >= 0))
        cids = cid[idx]
        if not ordered:
            order = sorted(range(len(times)), key=times.__getitem__)   # stable
            conns = [conns[k] for k in order]
            times = [times[k] for k in order]
            raws = [raws[k] for k in order]
            cids = cids[np.asarray(order, np.int64)]
        yield conns, times, raws, cids


def _read_exact(bio: BinaryIO, size: int, error: type[Exception]) -> bytes:
    at = bio.tell()
    data = bio.read(size)
    if len(data) != size:
        raise error(f"Truncated record at offset {at}: expected {size} bytes, got "
                    f"{len(data)}.")
    return data


# -- ROS 1 record scanner (salvage) -------------------------------------------------------

def _fields(data: bytes) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    pos = 0
    while pos + 4 <= len(data):
        n = struct.unpack_from("<I", data, pos)[0]
        pos += 4
        item = data[pos:pos + n]
        pos += n
        key, sep, val = item.partition(b"=")
        if not sep:
            raise ValueError("malformed record header")
        out[key.decode("latin-1")] = val
    return out


def _records(buf: bytes) -> Iterator[tuple[dict[str, bytes], bytes, int]]:
    """Complete records in ``buf``: (header, data, end offset)."""
    pos = 0
    while pos + 4 <= len(buf):
        hl = struct.unpack_from("<I", buf, pos)[0]
        if pos + 8 + hl > len(buf):
            return
        head = _fields(buf[pos + 4:pos + 4 + hl])
        dl = struct.unpack_from("<I", buf, pos + 4 + hl)[0]
        start = pos + 8 + hl
        if start + dl > len(buf):
            return
        yield head, buf[start:start + dl], start + dl
        pos = start + dl


_HEADER_LAYOUTS: dict[int, tuple[int, int, int]] = {}  # len -> offsets of op, conn, time


def _msg_header(hb: bytes) -> tuple[int, int] | None:
    """(connection id, time ns) of a message-data record header, None for other records.

    The field offsets of a header length seen before are tried first (all messages of a
    bag share one layout), else the fields are parsed one by one.
    """
    lay = _HEADER_LAYOUTS.get(len(hb))
    if lay is not None:
        o, c, t = lay
        if hb[o - 3:o + 1] == b"op=\x02" and hb[c - 5:c] == b"conn=" and \
                hb[t - 5:t] == b"time=":
            sec, nsec = _TIME.unpack_from(hb, t)
            return _U32.unpack_from(hb, c)[0], sec * 1_000_000_000 + nsec
    pos, conn, time = 0, -1, -1
    offs = [-1, -1, -1]
    op = b""
    n = len(hb)
    while pos + 4 <= n:
        ln = _U32.unpack_from(hb, pos)[0]
        key_end = hb.find(b"=", pos + 4, pos + 4 + ln)
        if key_end < 0:
            raise ValueError("malformed record header")
        key = hb[pos + 4:key_end]
        if key == b"op":
            op = hb[key_end + 1:key_end + 2]
            offs[0] = key_end + 1
        elif key == b"conn":
            conn = _U32.unpack_from(hb, key_end + 1)[0]
            offs[1] = key_end + 1
        elif key == b"time":
            sec, nsec = _TIME.unpack_from(hb, key_end + 1)
            time = sec * 1_000_000_000 + nsec
            offs[2] = key_end + 1
        pos += 4 + ln
    if op != b"\x02":
        return None
    if min(offs) >= 5:
        _HEADER_LAYOUTS[n] = (offs[0], offs[1], offs[2])
    return conn, time


_U32 = struct.Struct("<I")
_TIME = struct.Struct("<II")


class Ros1Scan:
    """A ROS 1 bag streamed record by record, in file order.

    rosbags' ``rosbag1.Reader`` keeps one index entry per message in memory (~200 MB per
    million messages); this reads the connection records from the bag's index section
    and then the chunks one after another (memory: one chunk). A bag without a usable
    index (cut, or never closed) is scanned completely first for its connections, and
    every complete message up to the cut is returned, including those of a partial chunk
    (uncompressed, bz2; lz4 as far as it decompresses); ``truncated`` is then set.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = path.stat().st_size
        self.truncated = False
        self.lost: str | None = None
        self.conns: list[Conn] = []
        self._by_id: dict[int, Conn] = {}
        self.index_pos = 0
        self.conn_count = -1
        with path.open("rb") as fh:
            if fh.read(len(ROS1_MAGIC)) != ROS1_MAGIC:
                raise LogError(f"{path}: not a ROS 1 bag (no '#ROSBAG V2.0' magic)")
            first = next(self._top(fh, want_data=False), None)
            if first is None or first[0].get("op") != b"\x03":
                raise LogError(f"{path}: no bag header record (damaged ROS 1 bag)")
            head = first[0]
            self.index_pos = struct.unpack("<Q", head.get("index_pos", b"\0" * 8))[0]
            self.conn_count = struct.unpack("<I", head.get("conn_count", b"\0" * 4))[0]
            self.data_start = fh.tell()
            if 0 < self.index_pos < self.size:
                fh.seek(self.index_pos)
                try:
                    for h, data, _end in self._top(fh, want_data=True):
                        if h.get("op") == b"\x07":
                            self._conn(h, data)
                except (ValueError, struct.error, KeyError):
                    self.conns, self._by_id = [], {}
            if not self.conns or len(self.conns) < self.conn_count or self.truncated:
                self.truncated = True  # no usable index: find the connections by scanning
                self.conns, self._by_id = [], {}
                if not self.lost:
                    self.lost = "unknown (the bag has no index: cut or never closed)"
                fh.seek(self.data_start)
                for h, data, _end in self._top(fh, want_data=True):
                    op = h.get("op", b"")
                    if op == b"\x07":
                        self._conn(h, data)
                    elif op == b"\x05":
                        for h2, d2, _e in _records(self._chunk(h, data)):
                            if h2.get("op") == b"\x07":
                                self._conn(h2, d2)
        if not self.conns:
            raise LogError(f"{path}: no readable connection records (damaged ROS 1 bag)")

    def _conn(self, head: dict[str, bytes], data: bytes) -> None:
        cid = struct.unpack("<I", head["conn"])[0]
        if cid in self._by_id:
            return
        f = _fields(data)
        topic = head.get("topic", f.get("topic", b"")).decode()
        typ = f.get("type", b"").decode()
        conn = Conn(topic, msgdefs.normalize_type(typ), "ros1",
                    f.get("message_definition", b"").decode("utf-8", "replace"), "msg", -1,
                    cid)
        self._by_id[cid] = conn
        self.conns.append(conn)

    def _top(self, fh: BinaryIO, want_data: bool
             ) -> Iterator[tuple[dict[str, bytes], bytes, int]]:
        """Top-level records from the current position: (header, data, end offset).

        Only chunk and connection data are read unless ``want_data``; a record cut by the
        end of the file is returned with the bytes present and ``"_partial"`` set.
        """
        while True:
            start = fh.tell()
            lenb = fh.read(4)
            if len(lenb) < 4:
                if lenb:
                    self._cut(start)
                return
            hl = struct.unpack("<I", lenb)[0]
            if hl == 0 and self._zero_padding(fh, start):
                return      # zero padding before the index (seen in real bags): no record
            if hl > 1 << 24:
                raise LogError(f"{self.path}: damaged record header at byte {start}")
            hb = fh.read(hl)
            dlb = fh.read(4)
            if len(hb) < hl or len(dlb) < 4:
                self._cut(start)
                return
            head = _fields(hb)
            dl = struct.unpack("<I", dlb)[0]
            keep = want_data or head.get("op") in (b"\x05", b"\x07")
            if keep:
                data = fh.read(dl)
            else:
                data = b""
                fh.seek(dl, 1)
            if fh.tell() > self.size or (keep and len(data) < dl):
                self._cut(start)
                if keep:
                    head["_partial"] = b"1"
                    yield head, data, start
                return
            yield head, data, fh.tell()

    def _zero_padding(self, fh: BinaryIO, start: int) -> bool:
        """True if only zero bytes follow ``start`` up to the index (or the end of the file);
        ``fh`` is then left at that point."""
        stop = self.index_pos if start < self.index_pos <= self.size else self.size
        if stop - start > 1 << 20:
            return False
        fh.seek(start)
        rest = fh.read(stop - start)
        if rest.count(0) != len(rest):
            fh.seek(start + 4)
            return False
        return True

    def _cut(self, at: int) -> None:
        self.truncated = True
        if self.index_pos > self.size:
            self.lost = (f"{self.index_pos - self.size} bytes of message data (the file ends "
                         f"at byte {self.size}, inside the record at byte {at}; its index "
                         f"would start at byte {self.index_pos})")
        elif self.index_pos > at:
            self.lost = f"{self.index_pos - at} bytes of message data (file cut at byte " \
                        f"{at}, its index starts at byte {self.index_pos})"
        else:
            self.lost = f"{self.size - at} bytes (incomplete record at byte {at})"

    def _chunk(self, head: dict[str, bytes], data: bytes) -> bytes:
        comp = head.get("compression", b"none")
        partial = "_partial" in head
        try:
            if comp == b"none":
                return data
            if comp == b"bz2":
                return bz2.BZ2Decompressor().decompress(data) if partial else \
                    bz2.decompress(data)
            if comp == b"lz4":
                import lz4.frame  # type: ignore[import-untyped]

                if partial:
                    return bytes(lz4.frame.LZ4FrameDecompressor().decompress(data))
                return bytes(lz4.frame.decompress(data))
        except Exception as exc:  # a damaged chunk ends the salvage
            log.info("%s: chunk not decompressible (%s)", self.path, one_line(exc))
            self.truncated = True
            return b""
        raise LogError(f"{self.path}: unsupported chunk compression {comp.decode()!r}")

    def messages(self, conns: Sequence[Conn]) -> Iterator[tuple[Conn, int, bytes]]:
        want = {c.handle: c for c in conns}
        if not want:
            return
        end = self.index_pos if 0 < self.index_pos <= self.size and not self.truncated \
            else self.size
        unpack = _U32.unpack_from
        with self.path.open("rb") as fh:
            fh.seek(self.data_start)
            for head, data, rec_end in self._top(fh, want_data=False):
                if head.get("op") == b"\x05":
                    body = self._chunk(head, data)
                    pos, n = 0, len(body)
                    while pos + 4 <= n:  # the chunk's records, parsed in place
                        hl = unpack(body, pos)[0]
                        if pos + 8 + hl > n:
                            break
                        hdr = _msg_header(body[pos + 4:pos + 4 + hl])
                        dl = unpack(body, pos + 4 + hl)[0]
                        start = pos + 8 + hl
                        if start + dl > n:
                            break
                        if hdr is not None and hdr[0] in want:
                            yield want[hdr[0]], hdr[1], body[start:start + dl]
                        pos = start + dl
                if rec_end >= end:
                    return

    def close(self) -> None:
        pass


# -- sqlite3 salvage ----------------------------------------------------------------------

class SqliteSalvage:
    """A rosbag2 ``.db3`` read with sqlite3 directly, up to its first unreadable page.

    A cut file is first copied to a temporary file padded with zeros to the page count in
    its header (sqlite refuses a short file).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.truncated = False
        self.lost: str | None = None
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        with path.open("rb") as fh:
            head = fh.read(100)
        if not head.startswith(SQLITE_MAGIC):
            raise LogError(f"{path}: not an sqlite3 database (rosbag2 .db3)")
        page = struct.unpack(">H", head[16:18])[0]
        page = 65536 if page == 1 else page
        pages = struct.unpack(">I", head[28:32])[0]
        size = path.stat().st_size
        db = path
        if pages * page > size:
            self.truncated = True
            self.lost = f"{pages * page - size} bytes of sqlite pages (file cut at byte {size})"
            self._tmp = tempfile.TemporaryDirectory(prefix="iacli-db3-")
            db = Path(self._tmp.name) / "salvage.db3"
            with path.open("rb") as src, db.open("wb") as dst:
                shutil.copyfileobj(src, dst)
                dst.write(b"\0" * (pages * page - size))
        try:
            self.db = sqlite3.connect(f"file:{db}?mode=ro&immutable=1", uri=True)
            rows = self.db.execute("SELECT id, name, type, serialization_format FROM topics"
                                   ).fetchall()
            defs: dict[str, tuple[str, str]] = {}
            with contextlib.suppress(sqlite3.Error):
                for typ, enc, text in self.db.execute(
                        "SELECT topic_type, encoding, encoded_message_definition "
                        "FROM message_definitions"):
                    defs[str(typ)] = (str(enc), str(text))
        except sqlite3.Error as exc:
            self.close()
            raise LogError(f"{path}: unreadable sqlite3 bag ({one_line(exc)})") from None
        self.conns = []
        for tid, name, typ, _ser in rows:
            enc, text = defs.get(str(typ), ("", ""))
            deffmt = {"ros2msg": "msg", "ros2idl": "idl"}.get(enc, "")
            self.conns.append(Conn(str(name), msgdefs.normalize_type(str(typ)), "cdr",
                                   text if deffmt else "", deffmt, -1, int(tid)))

    def messages(self, conns: Sequence[Conn]) -> Iterator[tuple[Conn, int, bytes]]:
        by = {c.handle: c for c in conns}
        if not by:
            return
        marks = ",".join("?" * len(by))
        cur = self.db.execute(f"SELECT topic_id, timestamp, data FROM messages "
                              f"WHERE topic_id IN ({marks}) ORDER BY id", list(by))
        while True:
            try:
                rows = cur.fetchmany(1024)
            except sqlite3.DatabaseError as exc:
                self.truncated = True
                self.lost = self.lost or f"unreadable database pages ({one_line(exc)})"
                return
            if not rows:
                return
            for tid, ts, data in rows:
                yield by[tid], int(ts), bytes(data)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.db.close()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


# -- opening ------------------------------------------------------------------------------

def _storage_files(d: Path) -> list[Path]:
    """Storage files of a rosbag2 directory (metadata order, else sorted)."""
    import yaml

    try:
        meta = yaml.safe_load((d / "metadata.yaml").read_text())
        rel = meta["rosbag2_bagfile_information"]["relative_file_paths"]
        files = [d / Path(str(x)).name for x in rel]
        if files and all(f.exists() for f in files):
            return files
    except Exception:
        pass
    return sorted([*d.glob("*.mcap"), *d.glob("*.db3")])


def _one_file_source(f: Path) -> Source:
    """A rosbag2 storage file: rosbags, else salvage (sqlite3 / mcap library)."""
    try:
        return RosbagsSource([f], ros1=False)
    except Exception as exc:
        err = exc
    if f.suffix == ".db3":
        return SqliteSalvage(f)
    if f.suffix == ".mcap":
        from iacli.logs.mcaplog import McapSource

        return McapSource(f, salvage=True)
    raise LogError(f"{f}: cannot read ({one_line(err)})")


class ChainSource:
    """Several sources read one after another (the storage files of one bag)."""

    def __init__(self, parts: Sequence[Callable[[], Source]]) -> None:
        self.sources: list[Source] = []
        try:
            for make in parts:
                self.sources.append(make())
        except BaseException:
            self.close()
            raise
        self.conns = [c for s in self.sources for c in s.conns]

    @property
    def truncated(self) -> bool:
        return any(s.truncated for s in self.sources)

    @truncated.setter
    def truncated(self, value: bool) -> None:
        if self.sources:
            self.sources[-1].truncated = value

    @property
    def lost(self) -> str | None:
        return "; ".join(s.lost for s in self.sources if s.lost) or None

    @lost.setter
    def lost(self, value: str | None) -> None:
        if self.sources:
            self.sources[-1].lost = value

    def messages(self, conns: Sequence[Conn]) -> Iterator[tuple[Conn, int, bytes]]:
        for conn, times, raws in self.runs(conns):
            for t, raw in zip(times, raws, strict=True):
                yield conn, t, raw

    def runs(self, conns: Sequence[Conn]) -> Iterator[tuple[Conn, list[int], list[bytes]]]:
        ids = {id(c) for c in conns}
        for s in self.sources:
            mine = [c for c in s.conns if id(c) in ids]
            if mine:
                yield from message_runs(s, mine)

    def close(self) -> None:
        for s in self.sources:
            s.close()


def _files_source(files: Sequence[Path]) -> Source:
    if len(files) == 1:
        return _one_file_source(files[0])
    return ChainSource([lambda f=f: _one_file_source(f) for f in files])  # type: ignore[misc]


def RosbagReader(path: Path, spec: LogSpec) -> BagReader:
    """Open a ``.bag``, ``.db3``, rosbag2 ``.mcap`` or rosbag2 directory (see module doc)."""
    if path.is_dir():
        return _open_dir(path, spec)
    if path.suffix == ".bag":
        return _open_ros1(path, spec)
    return _open_ros2_file(path, spec)


def _open_ros1(path: Path, spec: LogSpec) -> BagReader:
    """A ``.bag``: streamed by :class:`Ros1Scan` (flat memory; salvages a cut bag)."""
    with path.open("rb") as fh:
        magic = fh.read(len(ROS1_MAGIC))
    if magic != ROS1_MAGIC:
        raise LogError(f"{path}: not a ROS 1 bag (no '#ROSBAG V2.0' magic)")
    report = LogReport(str(path), "ros1")
    reader = BagReader(path, spec, "ros1", lambda: Ros1Scan(path), report)
    if reader.report.truncated or _scan_truncated(reader):
        reader.report.truncated = True
        reader.report.format = "ros1 (scanned: no usable index)"
        reader.report.warnings.append("the bag has no usable index (cut or never closed): "
                                      "read record by record up to its end")
    return reader


def _scan_truncated(reader: BagReader) -> bool:
    src = reader._src
    return isinstance(src, Ros1Scan) and src.truncated


def _reason(exc: LogError) -> str:
    return str(exc).split(": cannot read (", 1)[-1].rstrip(")")


def _open_ros2_file(path: Path, spec: LogSpec) -> BagReader:
    kind = "rosbag2 (sqlite3)" if path.suffix == ".db3" else "rosbag2 (mcap)"
    if path.suffix == ".db3":
        with path.open("rb") as fh:
            if not fh.read(16).startswith(SQLITE_MAGIC):
                raise LogError(f"{path}: not an sqlite3 database (rosbag2 .db3)")
    try:
        return BagReader(path, spec, kind, lambda: RosbagsSource([path], ros1=False))
    except SourceError as exc:
        report = LogReport(str(path), kind)
        report.warnings.append(f"rosbags cannot open the file ({_reason(exc)}): salvaged")
        return BagReader(path, spec, kind + " (salvaged)", lambda: _one_file_source(path),
                         report)


def _open_dir(path: Path, spec: LogSpec) -> BagReader:
    files = _storage_files(path)
    kind = "rosbag2 (sqlite3)" if files and files[0].suffix == ".db3" else "rosbag2 (mcap)"
    try:
        reader = BagReader(path, spec, kind, lambda: RosbagsSource([path], ros1=False))
    except SourceError as exc:
        msg = _reason(exc)
        if "metadata" in msg.lower() or not files:
            raise LogError(f"{path}: unreadable rosbag2 directory ({msg})") from None
        report = LogReport(str(path), kind)
        report.warnings.append(f"rosbags cannot open the bag ({msg}): read its storage "
                               "files directly")
        reader = BagReader(path, spec, kind + " (salvaged)", lambda: _files_source(files),
                           report)
    except LogError as exc:
        if "has no readable messages" not in str(exc) or not files:
            raise
        report = LogReport(str(path), kind)
        report.warnings.append("the rosbag2 directory yields no JointState message "
                               "(metadata QoS differs from the stored QoS?): read its "
                               "storage files directly")
        reader = BagReader(path, spec, kind, lambda: _files_source(files), report)
    _metadata_loss(path, reader)
    return reader


def _metadata_loss(path: Path, reader: BagReader) -> None:
    """Remember the JointState message count of metadata.yaml (for report.lost)."""
    import yaml

    try:
        meta = yaml.safe_load((path / "metadata.yaml").read_text())
        for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
            if t["topic_metadata"]["name"] == reader.js_topic:
                reader.expected = int(t["message_count"])
    except Exception:
        pass
