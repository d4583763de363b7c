"""The message-level bag reader shared by the rosbags and the mcap-library back ends.

A back end is a :class:`Source`: its connections (:class:`Conn`) and
``messages(conns) -> (conn, log_ns, raw bytes)`` in file order. :class:`BagReader` picks the
topics, decodes JointState (fast codec, checked against the library on the first message of
every connection) and controller-state messages, joins joints by name
(:class:`~iacli.logs.stream.JointMerger`), cleans the stream
(:class:`~iacli.logs.stream.Hygiene`) and interpolates desired values
(:class:`~iacli.logs.stream.DesiredStream`, read through a second source so the bag is
streamed, never loaded).
"""

from __future__ import annotations

import contextlib
import json
import logging
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from iacli.errors import LogError
from iacli.logs import codec, msgdefs
from iacli.logs.base import LogChunk, LogReport, LogSpec
from iacli.logs.hygiene import Hygiene
from iacli.logs.stream import (
    DESIRED_FIELDS,
    DesiredStream,
    JointMerger,
    check_joints,
    one_line,
    select_topics,
)

log = logging.getLogger(__name__)

BATCH = 4096  # JointState messages decoded per numpy batch
RUN = 256  # messages grouped by message_runs for sources without runs()
PEEK = 20000  # JointState messages read at most at open to find every configured joint
UNIT_NOTE_TOPIC = "/iacli/unit_note"


class SourceError(LogError):
    """The back end cannot open the file (callers may fall back to a salvage reader)."""


@dataclass
class Conn:
    """One connection (topic + type) of a bag.

    ``encoding``: ``"ros1"``, ``"cdr"`` or ``"json"``. ``msgdef``/``deffmt``: the definition
    stored in the file (``deffmt`` ``"msg"``, ``"idl"`` or ``""`` when the bag has none).
    ``count``: messages according to the file's index/metadata (-1: unknown). ``handle``:
    the back end's own connection object. ``library``: decoder for the message (set by the
    back end for plain MCAP: mcap_ros2; else rosbags from ``msgdef``).
    """

    topic: str
    msgtype: str
    encoding: str
    msgdef: str = ""
    deffmt: str = ""
    count: int = -1
    handle: Any = None
    library: Callable[[bytes], Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class Source(Protocol):
    """A bag opened by a back end (a context manager)."""

    conns: list[Conn]
    truncated: bool
    lost: str | None

    def messages(self, conns: Sequence[Conn]) -> Iterator[tuple[Conn, int, bytes]]:
        """Messages of ``conns`` (none if ``conns`` is empty) in file order."""
        ...

    def close(self) -> None:
        """Release the file."""
        ...


MAX_LOG_NS = 2**63 - 1
"""Largest log time (ns) a message may carry: stamps are int64 ns downstream (292 years)."""


def message_runs(src: Source, conns: Sequence[Conn], report: LogReport | None = None
                 ) -> Iterator[tuple[Conn, list[int], list[bytes]]]:
    """``src.messages(conns)`` as runs of consecutive messages of one connection: (conn,
    log times ns, raw messages). A source may implement ``runs(conns)`` to yield long
    runs (whole MCAP chunks) that are decoded as blocks; the messages of the others are
    grouped by :func:`group_runs`. Read errors are raised between runs, as between
    messages. With ``report``, messages whose log time is beyond :data:`MAX_LOG_NS` (an
    MCAP log time is a uint64) are dropped and counted."""
    runs = getattr(src, "runs", None)
    it = runs(conns) if runs is not None else group_runs(src.messages(conns))
    if report is None:
        yield from it
        return
    for conn, times, raws in it:
        # a uint64 >= 2^63 read as int64 (the compiled chunk scan) is negative
        if times and (max(times) > MAX_LOG_NS or min(times) < 0):
            keep = [k for k, t in enumerate(times) if 0 <= t <= MAX_LOG_NS]
            bad = len(times) - len(keep)
            report.skip("log time out of range (>= 2^63 ns)", bad)
            if not keep:
                continue
            times, raws = [times[k] for k in keep], [raws[k] for k in keep]
        yield conn, times, raws


def group_runs(messages: Iterable[tuple[Conn, int, bytes]]
               ) -> Iterator[tuple[Conn, list[int], list[bytes]]]:
    """Consecutive messages of one connection grouped, at most :data:`RUN` a run; what
    was read before an error is yielded before it."""
    cur: Conn | None = None
    times: list[int] = []
    raws: list[bytes] = []
    try:
        for conn, t, raw in messages:
            if conn is not cur or len(raws) >= RUN:
                if cur is not None and raws:
                    yield cur, times, raws
                cur, times, raws = conn, [], []
            times.append(t)
            raws.append(raw)
    except Exception:      # not GeneratorExit: a closed generator must not yield
        if cur is not None and raws:
            yield cur, times, raws
        raise
    if cur is not None and raws:
        yield cur, times, raws


def _get(obj: Any, name: str, default: Any = None) -> Any:
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


def _stamp(obj: Any) -> int:
    st = _get(_get(obj, "header", {}), "stamp", {})
    sec = _get(st, "sec", _get(st, "secs", 0))
    nsec = _get(st, "nanosec", _get(st, "nsec", _get(st, "nsecs", 0)))
    return int(sec) * 1_000_000_000 + int(nsec)


def _arr(x: Any) -> Any:
    return np.asarray(x if x is not None else (), dtype=np.float64)


def _names(x: Any) -> tuple[str, ...]:
    return tuple(str(n) for n in x) if x is not None else ()


def joint_state_fields(obj: Any) -> codec.Decoded:
    """(stamp_ns, names, position, velocity, effort) of a library-decoded JointState."""
    return (_stamp(obj), _names(_get(obj, "name")),
            _arr(_get(obj, "position")), _arr(_get(obj, "velocity")),
            _arr(_get(obj, "effort")))


def controller_fields(obj: Any) -> codec.Desired:
    """(stamp_ns, joint_names, positions, velocities, accelerations) of the desired point:
    ``reference`` (Humble+) when it has positions, else ``desired`` (ROS 1 / Foxy)."""
    point = None
    for name in ("reference", "desired"):
        p = _get(obj, name)
        if p is not None and len(_arr(_get(p, "positions"))):
            point = p
            break
        if point is None and p is not None:
            point = p
    names = _names(_get(obj, "joint_names"))
    if point is None:
        return _stamp(obj), names, _arr(()), _arr(()), _arr(())
    return (_stamp(obj), names, _arr(_get(point, "positions")),
            _arr(_get(point, "velocities")), _arr(_get(point, "accelerations")))


def _equal(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    if a[0] != b[0] or tuple(a[1]) != tuple(b[1]):
        return False
    return all(np.array_equal(np.asarray(x, np.float64), np.asarray(y, np.float64),
                              equal_nan=True) for x, y in zip(a[2:], b[2:], strict=True))


def _ckey(conn: Conn) -> tuple[str, str, str, int]:
    """A key for a connection that survives reopening the file."""
    return conn.topic, conn.msgtype, conn.encoding, hash(conn.msgdef)


def library_decoder(conn: Conn) -> Callable[[bytes], Any]:
    """rosbags (or json) decoder for ``conn``; definition-less CDR controller messages are
    decoded by trying the control_msgs layouts of :data:`msgdefs.ROS2_LAYOUT_ORDER`."""
    if conn.library is None:
        conn.library = _library_decoder(conn)
    return conn.library


def _library_decoder(conn: Conn) -> Callable[[bytes], Any]:
    if conn.encoding == "json":
        return lambda raw: json.loads(bytes(raw))
    if conn.deffmt in ("msg", "idl"):
        store = msgdefs.typestore_from_definition(conn.msgtype, conn.msgdef, conn.deffmt)
        if conn.encoding == "ros1":
            return lambda raw: store.deserialize_ros1(raw, conn.msgtype)
        return lambda raw: store.deserialize_cdr(raw, conn.msgtype)
    if conn.encoding == "ros1":
        ros1 = msgdefs.ros1_typestore()
        return lambda raw: ros1.deserialize_ros1(raw, conn.msgtype)
    if conn.msgtype != msgdefs.CONTROLLER_STATE:
        store2 = msgdefs.ros2_typestore("humble")
        return lambda raw: store2.deserialize_cdr(raw, conn.msgtype)
    chosen: list[str] = []

    def trial(raw: bytes) -> Any:
        order = chosen or list(msgdefs.ROS2_LAYOUT_ORDER)
        last: Exception | None = None
        for layout in order:
            try:
                msg = msgdefs.ros2_typestore(layout).deserialize_cdr(raw, conn.msgtype)
            except Exception as exc:
                last = exc
                continue
            if not chosen:
                chosen.append(layout)
                conn.extra["layout"] = layout
                log.info("%s: decoding %s with the %s layout", conn.topic, conn.msgtype, layout)
            return msg
        raise ValueError(f"no control_msgs layout fits ({one_line(last or ValueError())})")

    return trial


def _points(conn: Conn) -> tuple[str, ...] | None:
    """Names of the JointTrajectoryPoint fields right after header/joint_names."""
    try:
        if conn.deffmt in ("msg", "idl"):
            store = msgdefs.typestore_from_definition(conn.msgtype, conn.msgdef, conn.deffmt)
        elif "layout" in conn.extra:  # chosen by trial for a bag without definitions
            store = msgdefs.ros2_typestore(conn.extra["layout"])
        else:
            return None
        fields = store.fielddefs[conn.msgtype][1]
    except Exception:
        return None
    if len(fields) < 3 or fields[0][0] != "header" or fields[1][0] != "joint_names":
        return None
    out = []
    for name, desc in fields[2:]:
        if desc[1] != "trajectory_msgs/msg/JointTrajectoryPoint":
            break
        out.append(name)
    return tuple(out) or None


class BagReader:
    """A bag opened for reading (``LogReader``); ``open_source()`` opens the file anew."""

    def __init__(self, path: Path, spec: LogSpec, fmt: str,
                 open_source: Callable[[], Source], report: LogReport | None = None) -> None:
        self.path = path
        self.spec = spec
        self.open_source = open_source
        self.report = report or LogReport(str(path), fmt)
        self.report.format = fmt
        self.report.time_source = spec.time_source
        self._used = False
        self._fast: dict[tuple[str, str, str, int], bool] = {}
        self._ctrl_fast: dict[tuple[str, str, str, int], codec.Parser | None] = {}
        self.expected: int | None = None  # JointState messages per metadata.yaml
        self._js_read = 0
        src = self._open()
        try:
            self._setup(src)
        except BaseException:
            src.close()
            raise
        self._src: Source | None = src  # kept open for the JointState pass of chunks()

    def _open(self) -> Source:
        try:
            return self.open_source()
        except LogError:
            raise
        except Exception as exc:
            raise SourceError(f"{self.path}: cannot read ({one_line(exc)})") from None

    # -- opening --------------------------------------------------------------------------

    def _setup(self, src: Source) -> None:
        spec = self.spec
        topics = [(c.topic, c.msgtype) for c in src.conns]
        self.ctrl_fields: tuple[str, ...] = ()

        def ctrl_names(topic: str) -> Sequence[str] | None:
            conns = self._conns(src, topic, msgdefs.CONTROLLER_STATE)
            for conn, _log, raw in self._safe(src, conns, 1):
                try:
                    return self._ctrl_decode(conn, raw)[1]
                except Exception:
                    return None
            return None

        js_topic, ctrl_topic = select_topics(str(self.path), spec, topics, ctrl_names)
        self.js_topic, self.ctrl_topic = js_topic, ctrl_topic
        self.report.topics["joint_states"] = js_topic
        js_conns = self._conns(src, js_topic, msgdefs.JOINT_STATE)
        names: set[str] = set()
        ordered: list[str] = []
        want = set(spec.joints)
        seen = 0
        for conn, _log, raw in self._safe(src, js_conns, PEEK):
            seen += 1
            try:
                fields = self._js_check(conn, raw)
            except Exception as exc:
                raise LogError(f"{self.path}: cannot decode {js_topic} "
                               f"({one_line(exc)})") from None
            for nm in fields[1]:
                if nm not in names:
                    names.add(nm)
                    ordered.append(nm)
            if want <= names:
                break
        if seen == 0:
            raise LogError(f"{self.path}: topic {js_topic} has no readable messages")
        check_joints(str(self.path), spec, ordered, f"{js_topic} messages")
        if ctrl_topic is not None:
            self.report.topics["controller"] = ctrl_topic
            conns = self._conns(src, ctrl_topic, msgdefs.CONTROLLER_STATE)
            for conn, _log, raw in self._safe(src, conns, 1):
                try:
                    d = self._ctrl_decode(conn, raw)
                except Exception as exc:
                    raise LogError(f"{self.path}: cannot decode {ctrl_topic} "
                                   f"({one_line(exc)})") from None
                self.ctrl_fields = tuple(f for f, a in zip(DESIRED_FIELDS, d[2:], strict=True)
                                         if len(a))
            if not self.ctrl_fields:
                self.report.warnings.append(f"{ctrl_topic} has no desired values")
                self.ctrl_topic = None
        self.report.has_desired = self.ctrl_fields
        notes = [c for c in src.conns if c.topic == UNIT_NOTE_TOPIC
                 and c.msgtype == msgdefs.STRING]
        for conn, _log, raw in self._safe(src, notes, 1):
            with contextlib.suppress(Exception):  # the note is optional
                self.report.unit_note = str(_get(library_decoder(conn)(raw), "data", ""))

    def _conns(self, src: Source, topic: str, msgtype: str) -> list[Conn]:
        return [c for c in src.conns if c.topic == topic and c.msgtype == msgtype]

    def _safe(self, src: Source, conns: Sequence[Conn], limit: int
              ) -> Iterator[tuple[Conn, int, bytes]]:
        """Up to ``limit`` messages; read errors at open become LogError."""
        if not conns:
            return
        it = src.messages(conns)
        try:
            for k, item in enumerate(it):
                if k >= limit:
                    break
                yield item
        except LogError:
            raise
        except Exception as exc:
            if src.truncated:
                return
            raise LogError(f"{self.path}: cannot read messages ({one_line(exc)})") from None
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                close()

    def _js_check(self, conn: Conn, raw: bytes) -> codec.Decoded:
        """Decode a message of ``conn``; the first one of each connection is decoded both
        ways and decides whether the fast codec is used (it must give the library's
        result)."""
        key = _ckey(conn)
        if self._fast.get(key):
            return codec.decode_joint_state(raw, conn.encoding)
        lib = joint_state_fields(library_decoder(conn)(raw))
        if key not in self._fast:
            fast = False
            if conn.encoding in ("ros1", "cdr"):
                try:
                    fast = _equal(codec.decode_joint_state(raw, conn.encoding), lib)
                except ValueError:
                    fast = False
            self._fast[key] = fast
        return lib

    def _ctrl_parser(self, conn: Conn, raw: bytes) -> codec.Parser | None:
        """The fast controller parser for ``conn`` if it reproduces the library's decoding
        of ``raw`` (the connection's first message), else None."""
        key = _ckey(conn)
        if key in self._ctrl_fast:
            return self._ctrl_fast[key]
        parser = None
        lib = controller_fields(library_decoder(conn)(raw))  # may choose a layout by trial
        points = _points(conn) if conn.encoding in ("ros1", "cdr") else None
        if points is not None and ("reference" in points or "desired" in points):
            p = codec.controller_parser(conn.encoding, points)
            try:
                parser = p if _equal(p(raw)[1], lib) else None
            except ValueError:
                parser = None
        self._ctrl_fast[key] = parser
        return parser

    def _ctrl_decode(self, conn: Conn, raw: bytes) -> codec.Decoded:
        parser = self._ctrl_parser(conn, raw)
        if parser is not None:
            return parser(raw)[1]
        return controller_fields(library_decoder(conn)(raw))

    # -- reading --------------------------------------------------------------------------

    def _desired_source(self) -> Iterator[codec.Run]:
        """Controller-state runs read through a second opening of the file."""
        src = self._open()
        try:
            conns = self._conns(src, self.ctrl_topic or "", msgdefs.CONTROLLER_STATE)
            batch: codec.Batch | None = None
            fast_conn: Conn | None = None  # last connection whose messages take add_raw
            no = 0
            it = message_runs(src, conns, self.report) if conns else iter(())
            while True:
                try:
                    conn, times, raws = next(it)
                except StopIteration:
                    break
                except Exception as exc:
                    if not src.truncated:
                        self.report.warnings.append(f"{self.ctrl_topic}: read error "
                                                    f"({one_line(exc)}); desired values end")
                    break
                k = 0
                if batch is not None and conn is fast_conn:  # the common case
                    for at in range(0, len(raws), BATCH):  # drained every BATCH messages
                        part = raws[at:at + BATCH]
                        batch.add_raws(part, times[at:at + BATCH], no + at)
                        if len(batch) >= BATCH:
                            yield from self._ctrl_runs(batch)
                    k = len(raws)
                for log_ns, raw in zip(times[k:], raws[k:], strict=True):
                    try:
                        if batch is not None and conn is fast_conn:
                            batch.add_raw(raw, log_ns, no)
                        else:
                            parser = self._ctrl_parser(conn, raw)
                            if batch is None:
                                batch = codec.Batch(conn.encoding, parser)
                            fast_conn = None
                            if parser is not None and parser is batch.parse:
                                fast_conn = conn
                                batch.add_raw(raw, log_ns, no)
                            else:
                                stamp, names, p, v, a = self._ctrl_decode(conn, raw)
                                batch.add_decoded(stamp, log_ns, no, names, p, v, a)
                    except Exception:
                        self.report.skip("undecodable controller state", 1,
                                         (float("nan"), no))
                    no += 1
                no += k
                if batch is not None and len(batch) >= BATCH:
                    yield from self._ctrl_runs(batch)
            if batch is not None:
                yield from self._ctrl_runs(batch)
        finally:
            src.close()

    def _ctrl_runs(self, batch: codec.Batch) -> Iterator[codec.Run]:
        for bad_no, _reason in batch.bad:
            self.report.skip("undecodable controller state", 1, (float("nan"), bad_no))
        batch.bad.clear()
        yield from batch.runs()

    def fraction(self) -> float | None:
        """The share of the JointState messages read so far, where the bag's metadata
        gives their number (rosbag2 metadata.yaml), else ``None``."""
        if not self.expected:
            return None
        return min(1.0, self._js_read / self.expected)

    def chunks(self, size: int = 65536) -> Iterator[LogChunk]:
        """Yield chunks of at most ``size`` samples (see :class:`iacli.logs.LogReader`)."""
        if self._used:
            raise RuntimeError("chunks() may be called once")
        self._used = True
        spec, report = self.spec, self.report
        hyg = Hygiene(report, len(spec.joints), size, spec.gap_factor)
        merger = JointMerger(spec, report)
        desired = DesiredStream(self._desired_source(), spec, report, self.ctrl_fields) \
            if self.ctrl_topic else None
        src = self._src or self._open()
        self._src = None
        try:
            conns = self._conns(src, self.js_topic, msgdefs.JOINT_STATE)
            yield from self._read(src, conns, hyg, merger, desired)
            report.truncated = report.truncated or src.truncated
            lost = []
            if report.truncated and self.expected is not None and \
                    self.expected > self._js_read:
                lost.append(f"{self.expected - self._js_read} of {self.expected} "
                            f"{self.js_topic} messages (metadata.yaml)")
            if src.lost:
                lost.append(src.lost)
            if lost:
                report.lost = "; ".join(lost)
        finally:
            src.close()
            if desired is not None:
                desired.source.close()  # type: ignore[attr-defined]
        merger.finish_report()
        if desired is not None:
            desired.finish_report()
        if report.samples == 0:
            report.warnings.append("no usable samples")

    def _read(self, src: Source, conns: list[Conn], hyg: Hygiene, merger: JointMerger,
              desired: DesiredStream | None) -> Iterator[LogChunk]:
        fmt = conns[0].encoding if conns else "cdr"
        batch = codec.Batch("ros1" if fmt == "ros1" else "cdr")
        lib: dict[int, Callable[[bytes], Any]] = {}
        fast: dict[int, bool] = {}
        no = 0
        undecodable = 0

        def drain(final: bool) -> Iterator[LogChunk]:
            for bad_no, reason in batch.bad:
                log.debug("%s: JointState message %d: %s", self.path, bad_no, reason)
                self.report.skip("undecodable JointState", 1, (float("nan"), bad_no))
            batch.bad.clear()
            for run in batch.runs():
                merger.push(run)
            for block in merger.take(final):
                for chunk in hyg.push(block):
                    yield desired.fill(chunk) if desired is not None else chunk
            if final:
                for chunk in hyg.finish():
                    yield desired.fill(chunk) if desired is not None else chunk

        it = message_runs(src, conns, self.report)
        while True:
            try:
                conn, times, raws = next(it)
            except StopIteration:
                break
            except Exception as exc:
                if not src.truncated:
                    src.truncated = True
                    src.lost = src.lost or f"the rest of the file after message {no} " \
                                           f"({one_line(exc)})"
                self.report.warnings.append(f"read error after {no} messages: "
                                            f"{one_line(exc)}")
                break
            key = id(conn)
            if key not in fast:
                lib[key] = library_decoder(conn)
                if _ckey(conn) not in self._fast:
                    try:
                        self._js_check(conn, raws[0])
                    except Exception:
                        self._fast[_ckey(conn)] = False
                fast[key] = self._fast[_ckey(conn)] and conn.encoding == fmt
            if fast[key]:
                for at in range(0, len(raws), BATCH):   # drained every BATCH messages
                    part = raws[at:at + BATCH]
                    batch.add_raws(part, times[at:at + BATCH], no)
                    no += len(part)
                    if len(batch) >= BATCH:
                        yield from drain(False)
            else:
                for log_ns, raw in zip(times, raws, strict=True):
                    try:
                        stamp, names, p, v, e = joint_state_fields(lib[key](raw))
                    except Exception:
                        undecodable += 1
                        self.report.skip("undecodable JointState", 1, (float("nan"), no))
                    else:
                        batch.add_decoded(stamp, log_ns, no, names, p, v, e)
                    no += 1
            self._js_read = no
            if len(batch) >= BATCH:
                yield from drain(False)
        self._js_read = no
        yield from drain(True)
        if undecodable:
            log.info("%s: %d undecodable JointState messages", self.path, undecodable)
