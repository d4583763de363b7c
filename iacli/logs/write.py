"""Log writers: a :class:`LogChunk` as CSV, ROS 1 bag, rosbag2 (MCAP / sqlite3) or MCAP.

Used by the round-trip tests and the sample simulator. Messages written:

- ``sensor_msgs/JointState`` on ``/joint_states``: header stamp = sample time, log (receive)
  time = sample time + ``log_delay`` (0.3 ms). Velocity is written as an empty array when a
  sample has no finite velocity.
- when the chunk has desired values, ``control_msgs/JointTrajectoryControllerState``: ROS 1
  layout (``desired/actual/error``) on ``/arm_controller/state`` for ``ros1``; Humble layout
  (``reference/feedback/error/output`` + deprecated ``desired/actual``) on
  ``/arm_controller/controller_state`` for the ROS 2 formats; one per sample with a finite
  desired value, same stamps as the JointState.
- ``unit_note`` (if given): one ``std_msgs/String`` on ``/iacli/unit_note`` (bags), a
  leading ``# unit_note: ...`` line (CSV). Readers return it as ``LogReport.unit_note``.

Stamps are ns integers (``round(t * 1e9)``); a sample at t = 0 is stamped 1 ns, since a
zero stamp means "unset" in ROS (readers would use the log time instead).
"""

from __future__ import annotations

import heapq
import logging
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from iacli.logs import codec, msgdefs
from iacli.logs.base import FIELDS, FloatArray, LogChunk

log = logging.getLogger(__name__)

FORMATS: tuple[str, ...] = ("csv", "ros1", "ros2-mcap", "ros2-sqlite3", "mcap")
JOINT_STATES_TOPIC = "/joint_states"
ROS1_CONTROLLER_TOPIC = "/arm_controller/state"
ROS2_CONTROLLER_TOPIC = "/arm_controller/controller_state"
UNIT_NOTE_TOPIC = "/iacli/unit_note"
LOG_DELAY = 3e-4  # s, log time - header stamp
_EMPTY = np.empty(0)


@dataclass(frozen=True)
class JointStateMessage:
    """One sensor_msgs/JointState: stamps in ns, arrays (len(names),) or empty."""

    stamp_ns: int
    log_ns: int
    names: tuple[str, ...]
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray


@dataclass(frozen=True)
class ControllerMessage:
    """One JointTrajectoryControllerState: ``desired``/``actual`` = (pos, vel, acc) arrays."""

    stamp_ns: int
    log_ns: int
    names: tuple[str, ...]
    desired: tuple[FloatArray, FloatArray, FloatArray]
    actual: tuple[FloatArray, FloatArray, FloatArray]


def _ns(t: float) -> int:
    return round(float(t) * 1e9)


def joint_state_messages(chunk: LogChunk, joints: Sequence[str], *,
                         groups: Sequence[Sequence[str]] | None = None,
                         shuffle_seed: int | None = None,
                         log_delay: float = LOG_DELAY) -> Iterator[JointStateMessage]:
    """The JointState messages of ``chunk`` (columns in ``joints`` order).

    ``groups``: publish each sample as one message per group of joint names (same stamp,
    log times 1 us apart), like several drivers sharing /joint_states. ``shuffle_seed``:
    shuffle the name order of every message.
    """
    rng = np.random.default_rng(shuffle_seed) if shuffle_seed is not None else None
    col = {j: k for k, j in enumerate(joints)}
    parts = [tuple(g) for g in groups] if groups else [tuple(joints)]
    idx = [np.array([col[j] for j in g], dtype=np.int64) for g in parts]
    delay = _ns(log_delay)
    for i in range(len(chunk)):
        stamp = _ns(chunk.t[i]) or 1
        vel_row = chunk.velocity[i]
        for g, (names, cols) in enumerate(zip(parts, idx, strict=True)):
            if rng is not None:
                perm = rng.permutation(len(cols))
                names, cols = tuple(names[p] for p in perm), cols[perm]
            v = vel_row[cols]
            yield JointStateMessage(stamp, stamp + delay + 1000 * g, names,
                                    chunk.position[i, cols],
                                    v if np.isfinite(v).any() else _EMPTY,
                                    chunk.effort[i, cols])


def controller_messages(chunk: LogChunk, joints: Sequence[str], *,
                        log_delay: float = LOG_DELAY) -> Iterator[ControllerMessage]:
    """Controller-state messages for the samples of ``chunk`` with a finite desired value."""
    des = [chunk.desired_position, chunk.desired_velocity, chunk.desired_acceleration]
    if all(d is None for d in des):
        return
    delay = _ns(log_delay)
    names = tuple(joints)
    nan = np.full(len(joints), np.nan)
    for i in range(len(chunk)):
        vals = [d[i] if d is not None else None for d in des]
        if not any(v is not None and np.isfinite(v).any() for v in vals):
            continue
        stamp = _ns(chunk.t[i]) or 1
        d3 = tuple(v if v is not None else _EMPTY for v in vals)
        act = (chunk.position[i], chunk.velocity[i] if np.isfinite(chunk.velocity[i]).any()
               else nan, _EMPTY)
        yield ControllerMessage(stamp, stamp + delay, names, (d3[0], d3[1], d3[2]),
                                (act[0], act[1], act[2]))


def write_log(path: Path, chunk: LogChunk, joints: tuple[str, ...], fmt: str, *,
              unit_note: str = "", groups: Sequence[Sequence[str]] | None = None,
              shuffle_seed: int | None = None, log_delay: float = LOG_DELAY) -> None:
    """Write ``chunk`` (columns in ``joints`` order) to ``path`` in ``fmt``.

    ``fmt``: one of :data:`FORMATS`. ``csv``: iacli's detect layout (docs/logs.md);
    ``ros1``: a ``.bag`` (ROS1_NOETIC types); ``ros2-mcap`` / ``ros2-sqlite3``: a rosbag2
    directory (``path`` must not exist; rosbag2 version 8); ``mcap``: a plain MCAP file with
    ros2msg schemas and CDR messages. ``groups``/``shuffle_seed``: see
    :func:`joint_state_messages`. Raises ``ValueError`` for an unknown format.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown log format {fmt!r} (use one of {', '.join(FORMATS)})")
    path = Path(path)
    if fmt == "csv":
        write_csv(path, chunk, joints, unit_note=unit_note)
        return
    if groups is None and shuffle_seed is None:
        _write_fast(path, fmt, chunk, joints, unit_note, log_delay)
        return
    js = joint_state_messages(chunk, joints, groups=groups, shuffle_seed=shuffle_seed,
                              log_delay=log_delay)
    ctrl = controller_messages(chunk, joints, log_delay=log_delay)
    write_messages(path, fmt, js, ctrl, unit_note=unit_note)


def write_csv(path: Path, chunk: LogChunk, joints: Sequence[str], *,
              unit_note: str = "", digits: int | None = None) -> None:
    """The detect CSV layout: ``time``, then ``<joint>/<field>`` for the fields present.

    Values are written with ``repr`` (shortest round-trip form, ``nan`` for NaN): reading
    gives back the same float64 values; ``digits``: ``%.<digits>g`` instead (smaller files;
    round the values first for an exact round trip).
    """
    fmt = repr if digits is None else f"%.{digits}g".__mod__
    names = ["time"]
    blocks: list[FloatArray] = [np.asarray(chunk.t, np.float64)[:, None]]
    for f in FIELDS:
        arr = getattr(chunk, f)
        if arr is None:
            continue
        names += [f"{j}/{f}" for j in joints]
        blocks.append(np.asarray(arr, np.float64))
    data = np.concatenate(blocks, axis=1)
    with Path(path).open("w", newline="", encoding="utf-8") as fh:
        if unit_note:
            fh.write(f"# unit_note: {' '.join(unit_note.split())}\n")
        fh.write(",".join(names) + "\n")
        for a in range(0, len(data), 4096):
            fh.write("".join(",".join(map(fmt, row)) + "\n"
                             for row in data[a:a + 4096].tolist()))


def write_messages(path: Path, fmt: str, joint_states: Iterable[JointStateMessage],
                   controller: Iterable[ControllerMessage] = (), *, unit_note: str = "",
                   joint_states_topic: str = JOINT_STATES_TOPIC,
                   controller_topic: str | None = None) -> None:
    """Write message streams (each sorted by log time) to a bag / MCAP in ``fmt``.

    Messages are interleaved by log time. ``controller_topic`` defaults to
    ``/arm_controller/state`` (ros1) or ``/arm_controller/controller_state`` (ROS 2).
    """
    if fmt not in FORMATS or fmt == "csv":
        raise ValueError(f"write_messages: unsupported format {fmt!r}")
    ros1 = fmt == "ros1"
    ctrl_topic = controller_topic or (ROS1_CONTROLLER_TOPIC if ros1 else ROS2_CONTROLLER_TOPIC)
    wire = "ros1" if ros1 else "cdr"
    layout = "ros1" if ros1 else "humble"
    merged = heapq.merge(((m.log_ns, 0, m) for m in joint_states),
                         ((m.log_ns, 1, m) for m in controller), key=lambda x: (x[0], x[1]))
    with _sink(Path(path), fmt) as sink:
        js_conn = sink.add(joint_states_topic, msgdefs.JOINT_STATE)
        ctrl_conn: object | None = None
        first: int | None = None
        seq = [0, 0]
        for log_ns, kind, m in merged:
            if first is None:
                first = log_ns
            if kind == 0:
                assert isinstance(m, JointStateMessage)
                raw = codec.encode_joint_state(wire, m.stamp_ns, m.names, m.position,
                                               m.velocity, m.effort, seq=seq[0])
                sink.write(js_conn, log_ns, raw)
            else:
                assert isinstance(m, ControllerMessage)
                if ctrl_conn is None:
                    ctrl_conn = sink.add(ctrl_topic, msgdefs.CONTROLLER_STATE)
                raw = codec.encode_controller_state(wire, layout, m.stamp_ns, m.names,
                                                    m.desired, m.actual, seq=seq[1])
                sink.write(ctrl_conn, log_ns, raw)
            seq[kind] += 1
        if unit_note:
            note = sink.add(UNIT_NOTE_TOPIC, msgdefs.STRING)
            sink.write(note, first if first is not None else 1, codec.encode_string(wire,
                                                                                    unit_note))


def _write_fast(path: Path, fmt: str, chunk: LogChunk, joints: Sequence[str], unit_note: str,
                log_delay: float, block: int = 8192) -> None:
    """write_log for one message per sample: messages serialised block-wise with numpy."""
    ros1 = fmt == "ros1"
    wire = "ros1" if ros1 else "cdr"
    layout = "ros1" if ros1 else "humble"
    names = tuple(joints)
    delay = _ns(log_delay)
    des = [chunk.desired_position, chunk.desired_velocity, chunk.desired_acceleration]
    has_des = any(d is not None for d in des)
    with _sink(Path(path), fmt) as sink:
        js_conn = sink.add(JOINT_STATES_TOPIC, msgdefs.JOINT_STATE)
        ctrl_conn = sink.add(ROS1_CONTROLLER_TOPIC if ros1 else ROS2_CONTROLLER_TOPIC,
                             msgdefs.CONTROLLER_STATE) if has_des else None
        n_ctrl = 0
        for a in range(0, len(chunk), block):
            b = min(a + block, len(chunk))
            stamps = np.rint(np.asarray(chunk.t[a:b], np.float64) * 1e9).astype(np.int64)
            stamps[stamps == 0] = 1  # a zero stamp means "unset" in ROS
            vel = chunk.velocity[a:b]
            has_v = np.asarray(np.isfinite(vel).any(axis=1), dtype=bool)
            raws: list[bytes] = [b""] * (b - a)
            for mask, v in ((has_v, vel), (~has_v, None)):
                idx = np.flatnonzero(mask)
                if len(idx):
                    enc = codec.encode_joint_states(
                        wire, stamps[idx], names, chunk.position[a:b][idx],
                        None if v is None else v[idx], chunk.effort[a:b][idx], seq0=a)
                    for k, raw in zip(idx.tolist(), enc, strict=True):
                        raws[k] = raw
            ctrl: dict[int, bytes] = {}
            if ctrl_conn is not None:
                rows = [d[a:b] if d is not None else None for d in des]
                fin = np.zeros(b - a, dtype=bool)
                for d_rows in rows:
                    if d_rows is not None:
                        fin |= np.asarray(np.isfinite(d_rows).any(axis=1))
                idx = np.flatnonzero(fin)
                act_v = np.where(has_v[:, None], vel, np.nan)
                enc = codec.encode_controller_states(
                    wire, layout, stamps[idx], names, [r[idx] if r is not None else None
                                                       for r in rows],
                    [chunk.position[a:b][idx], act_v[idx], None], seq0=n_ctrl)
                n_ctrl += len(idx)
                ctrl = dict(zip(idx.tolist(), enc, strict=True))
            for j in range(b - a):
                t_log = int(stamps[j]) + delay
                sink.write(js_conn, t_log, raws[j])
                c = ctrl.get(j)
                if c is not None:
                    sink.write(ctrl_conn, t_log, c)
        if unit_note:
            note = sink.add(UNIT_NOTE_TOPIC, msgdefs.STRING)
            first = _ns(chunk.t[0]) + delay if len(chunk) else 1
            sink.write(note, first, codec.encode_string(wire, unit_note))


class _Sink:
    """A bag or MCAP being written: add(topic, type) -> connection; write(conn, ns, raw)."""

    def __init__(self, path: Path, fmt: str) -> None:
        self.path = path
        self.fmt = fmt
        self._w: object | None = None
        self._fh: object | None = None

    def __enter__(self) -> _Sink:
        p, fmt = self.path, self.fmt
        if fmt == "ros1":
            from rosbags.rosbag1 import Writer as Writer1

            w1 = Writer1(p)
            w1.open()
            self._w = w1
        elif fmt in ("ros2-mcap", "ros2-sqlite3"):
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Writer2

            plugin = StoragePlugin.MCAP if fmt == "ros2-mcap" else StoragePlugin.SQLITE3
            w2 = Writer2(p, version=8, storage_plugin=plugin)
            w2.open()
            self._w = w2
        else:
            from mcap.writer import CompressionType
            from mcap.writer import Writer as McapWriter

            fh = p.open("wb")
            self._fh = fh
            w3 = McapWriter(fh, compression=CompressionType.ZSTD)
            w3.start(profile="ros2", library="iacli")
            self._w = w3
        return self

    def add(self, topic: str, msgtype: str) -> object:
        from mcap.writer import Writer as McapWriter
        from rosbags.rosbag1 import Writer as Writer1
        from rosbags.rosbag2 import Writer as Writer2

        w = self._w
        if isinstance(w, Writer1):
            return w.add_connection(topic, msgtype, typestore=msgdefs.ros1_typestore())
        store = msgdefs.ros2_typestore("humble")
        if isinstance(w, Writer2):
            return w.add_connection(topic, msgtype, typestore=store)
        assert isinstance(w, McapWriter)
        text, _ = store.generate_msgdef(msgtype, ros_version=2)
        schema = w.register_schema(msgtype, "ros2msg", text.encode())
        return w.register_channel(topic, "cdr", schema)

    def write(self, conn: object, log_ns: int, raw: bytes) -> None:
        from mcap.writer import Writer as McapWriter
        from rosbags.interfaces import Connection

        w = self._w
        if isinstance(w, McapWriter):
            assert isinstance(conn, int)
            w.add_message(conn, log_ns, raw, log_ns)
        else:
            assert isinstance(conn, Connection)
            w.write(conn, log_ns, raw)  # type: ignore[attr-defined]

    def __exit__(self, *exc: object) -> None:
        from mcap.writer import Writer as McapWriter

        w = self._w
        if isinstance(w, McapWriter):
            w.finish()  # type: ignore[no-untyped-call]
        elif w is not None:
            w.close()  # type: ignore[attr-defined]
        if self._fh is not None:
            self._fh.close()  # type: ignore[attr-defined]


def _sink(path: Path, fmt: str) -> _Sink:
    return _Sink(path, fmt)
