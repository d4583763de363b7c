"""Log readers and writers of ``iacli detect`` (iacli/logs, docs/logs.md).

Round trips through every writer format; joining JointState messages by name (shuffled
names, subsets of joints, publishers at different rates); desired values interpolated onto
the measured times; header vs log time; stream hygiene (duplicates, non-monotonic stamps,
NaN, gaps); CSV layouts; truncated and garbage files; the fast codecs against rosbags'
(de)serialisers; and files written by other projects' tools (../shared/data/
third-party-logs, skipped when absent).
"""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from iacli.errors import LogError
from iacli.logs import LogChunk, LogReport, LogSpec, codec, msgdefs, open_log
from iacli.logs.stream import select_topics
from iacli.logs.write import (
    ControllerMessage,
    JointStateMessage,
    write_log,
    write_messages,
)

JOINTS = ("j1", "j2", "j3", "j4", "j5", "j6")
SPEC = LogSpec(JOINTS)
BAGS = ("ros1", "ros2-mcap", "ros2-sqlite3", "mcap")
SUFFIX = {"csv": ".csv", "ros1": ".bag", "ros2-mcap": "_mcap", "ros2-sqlite3": "_db3",
          "mcap": ".mcap"}
THIRD = Path(__file__).resolve().parents[2] / "shared" / "data" / "third-party-logs"
NOTE = "effort in A (motor current)"
MS = 1_000_000  # ns


def make_chunk(n: int = 300, t0: float = 50.0, dt: float = 1e-3, desired: bool = True,
               seed: int = 0) -> LogChunk:
    rng = np.random.default_rng(seed)
    t = t0 + np.arange(n) * dt
    pos = np.cumsum(rng.normal(size=(n, 6)) * 1e-2, axis=0)
    vel = rng.normal(size=(n, 6))
    eff = rng.normal(size=(n, 6)) * 10
    if not desired:
        return LogChunk(t, pos, vel, eff)
    return LogChunk(t, pos, vel, eff, pos + 0.01, vel * 0.9, rng.normal(size=(n, 6)))


def read(path: Path, spec: LogSpec = SPEC, size: int = 65536
         ) -> tuple[dict[str, Any], LogReport]:
    """All chunks of a log, concatenated per field, and the report."""
    reader = open_log(path, spec)
    parts = list(reader.chunks(size))
    out: dict[str, Any] = {}
    for f in ("t", "position", "velocity", "effort", "desired_position", "desired_velocity",
              "desired_acceleration", "index"):
        arrs = [getattr(c, f) for c in parts]
        out[f] = None if not arrs or any(a is None for a in arrs) else np.concatenate(arrs)
    out["chunks"] = parts
    return out, reader.report


def write(tmp: Path, fmt: str, chunk: LogChunk, name: str = "log", **kw: Any) -> Path:
    path = tmp / f"{name}{SUFFIX[fmt]}"
    write_log(path, chunk, JOINTS, fmt, **kw)
    return path


def js(stamp_ns: int, names: tuple[str, ...], pos: Any, vel: Any = None, eff: Any = None,
       log_ns: int | None = None) -> JointStateMessage:
    k = len(names)
    p = np.asarray(pos, float)
    return JointStateMessage(stamp_ns, stamp_ns + 300_000 if log_ns is None else log_ns,
                             names, p, np.asarray(vel if vel is not None else np.ones(k) * 0.5,
                                                  float),
                             np.asarray(eff if eff is not None else np.ones(k), float))


def one_line_error(path: Path, spec: LogSpec = SPEC, read_all: bool = False) -> str:
    with pytest.raises(LogError) as info:
        r = open_log(path, spec)
        if read_all:
            list(r.chunks())
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg, msg
    return msg


# ------------------------------------------------------------------------ codecs


def _ros_msgs(store: Any, fmt: str, rng: np.random.Generator, i: int) -> tuple[Any, ...]:
    T = store.types
    n = int(rng.integers(0, 8))
    names = [("j" * int(rng.integers(1, 7))) + str(k) for k in range(n)]
    arrs = [rng.normal(size=n) if rng.random() < 0.7 else np.empty(0) for _ in range(3)]
    fid = "f" * int(rng.integers(0, 5))
    st = int(rng.integers(0, 2**31)) * 10**9 + int(rng.integers(0, 10**9))
    kw = {"seq": i} if fmt == "ros1" else {}
    hdr = T["std_msgs/msg/Header"](**kw, stamp=T["builtin_interfaces/msg/Time"](
        sec=st // 10**9, nanosec=st % 10**9), frame_id=fid)
    msg = T[msgdefs.JOINT_STATE](header=hdr, name=names, position=arrs[0], velocity=arrs[1],
                                 effort=arrs[2])
    return names, arrs, fid, st, hdr, msg


@pytest.mark.parametrize("fmt", ["cdr", "ros1"])
def test_codecs_match_rosbags(fmt: str) -> None:
    """Fast JointState / controller codecs give rosbags' bytes and values (random messages:
    0-7 joints, empty arrays, frame ids), also when batched."""
    store = msgdefs.ros2_typestore("humble") if fmt == "cdr" else msgdefs.ros1_typestore()
    ser = store.serialize_cdr if fmt == "cdr" else store.serialize_ros1
    T = store.types
    rng = np.random.default_rng(1)
    batch = codec.Batch(fmt)
    ref = []
    points = [f[0] for f in store.fielddefs[msgdefs.CONTROLLER_STATE][1]
              if f[1][1] == "trajectory_msgs/msg/JointTrajectoryPoint"]
    parse = codec.controller_parser(fmt, points)
    P, D = T["trajectory_msgs/msg/JointTrajectoryPoint"], T["builtin_interfaces/msg/Duration"]
    for i in range(300):
        names, arrs, fid, st, hdr, msg = _ros_msgs(store, fmt, rng, i)
        raw = bytes(ser(msg, msgdefs.JOINT_STATE))
        assert codec.encode_joint_state(fmt, st, names, *arrs, seq=i, frame_id=fid) == raw
        s, nm, p, v, e = codec.decode_joint_state(raw, fmt)
        assert s == st and list(nm) == names
        assert all(np.array_equal(a, b) for a, b in zip((p, v, e), arrs, strict=True))
        batch.add_raw(raw, i, i)
        ref.append((st, tuple(names), arrs))
        # controller state, desired point possibly without velocities
        n = len(names)
        d = [rng.normal(size=n), np.empty(0) if rng.random() < 0.3 else rng.normal(size=n),
             rng.normal(size=n)]
        a = [rng.normal(size=n) for _ in range(3)]

        def pt(vals: list[Any]) -> Any:
            return P(positions=np.asarray(vals[0], float), velocities=np.asarray(vals[1], float),
                     accelerations=np.asarray(vals[2], float), effort=np.empty(0),
                     time_from_start=D(sec=0, nanosec=0))

        err = [x - y if len(x) and len(x) == len(y) else np.empty(0)
               for x, y in zip(d, a, strict=True)]
        if fmt == "ros1":
            cm = T[msgdefs.CONTROLLER_STATE](header=hdr, joint_names=names, desired=pt(d),
                                             actual=pt(a), error=pt(err))
            layout = "ros1"
        else:
            md = T["trajectory_msgs/msg/MultiDOFJointTrajectoryPoint"](
                transforms=[], velocities=[], accelerations=[],
                time_from_start=D(sec=0, nanosec=0))
            e3 = [np.empty(0)] * 3
            cm = T[msgdefs.CONTROLLER_STATE](
                header=hdr, joint_names=names, reference=pt(d), feedback=pt(a), error=pt(err),
                output=pt(e3), desired=pt(d), actual=pt(a), multi_dof_joint_names=[],
                multi_dof_reference=md, multi_dof_feedback=md, multi_dof_error=md,
                multi_dof_output=md, multi_dof_desired=md, multi_dof_actual=md)
            layout = "humble"
        rawc = bytes(ser(cm, msgdefs.CONTROLLER_STATE))
        assert codec.encode_controller_state(fmt, layout, st, names, d, a, seq=i,
                                             frame_id=fid) == rawc
        s2, nm2, dp, dv, da = parse(rawc)[1]
        assert s2 == st and list(nm2) == names
        assert all(np.array_equal(x, y) for x, y in zip((dp, dv, da), d, strict=True))
    k = 0
    for run in batch.runs():
        for j in range(len(run)):
            st, nm, arrs = ref[k]
            k += 1
            assert run.stamp_ns[j] == st and run.names == nm
            for x, y in zip((run.position[j], run.velocity[j], run.effort[j]), arrs,
                            strict=True):
                assert np.array_equal(x, y)
    assert k == len(ref)
    # vectorised writers' encoders == one message at a time
    st = rng.integers(0, 2**40, 20)
    names = [f"a{i}" for i in range(4)]
    pos, vel, eff = (rng.normal(size=(20, 4)) for _ in range(3))
    many = codec.encode_joint_states(fmt, st, names, pos, vel, eff, seq0=7)
    assert many == [codec.encode_joint_state(fmt, int(st[i]), names, pos[i], vel[i], eff[i],
                                             seq=7 + i) for i in range(20)]
    des = [pos, None, eff]
    many = codec.encode_controller_states(fmt, "ros1" if fmt == "ros1" else "humble", st,
                                          names, des, [vel, eff, None], seq0=3)
    for i in range(20):
        assert many[i] == codec.encode_controller_state(
            fmt, "ros1" if fmt == "ros1" else "humble", int(st[i]), names,
            [pos[i], np.empty(0), eff[i]], [vel[i], eff[i], np.empty(0)], seq=3 + i)



@pytest.mark.parametrize("fmt", ["cdr", "ros1"])
def test_batch_add_raws_equals_add_raw(fmt: str) -> None:
    """Blocks of messages (``add_raws``, as readers feed whole MCAP chunks) decode exactly
    as one message at a time: equal-length messages whose names or array counts differ
    (the vectorised layout check must split there), length changes, garbage messages."""
    rng = np.random.default_rng(7)
    msgs = []
    # equal lengths: 0-1 (names), 2-3 (position count), 3-4 (velocity and effort counts)
    layouts = [(["a0", "a1"], 2, 2, 2), (["b0", "b1"], 2, 2, 2), (["a0", "a1"], 2, 0, 2),
               (["a0", "a1"], 0, 2, 2), (["a0", "a1"], 0, 3, 1), (["a0", "a1", "a2"], 3, 3, 3)]
    order = [0, 1, 2, 3, 4, 3, 5, 0, 2]
    for seg in range(40):
        names, npos, nvel, neff = layouts[order[seg % len(order)]]
        for _ in range(int(rng.integers(1, 150))):
            if rng.random() < 0.01:
                msgs.append(bytes(rng.integers(0, 256, int(rng.integers(0, 40)), np.uint8)))
                continue
            msgs.append(codec.encode_joint_state(
                fmt, int(rng.integers(0, 2**40)), names, rng.normal(size=npos),
                rng.normal(size=nvel), rng.normal(size=neff), seq=len(msgs)))
    one = codec.Batch(fmt)
    for i, raw in enumerate(msgs):
        one.add_raw(raw, 10 * i, i)
    many = codec.Batch(fmt)
    i = 0
    while i < len(msgs):
        j = min(len(msgs), i + int(rng.integers(1, 400)))
        many.add_raws(msgs[i:j], [10 * k for k in range(i, j)], i)
        i = j
    assert len(one) == len(many) and one.bad == many.bad and one.bad
    ra, rb = list(one.runs()), list(many.runs())
    assert len(ra) == len(rb) > len(layouts)
    for x, y in zip(ra, rb, strict=True):
        assert x.names == y.names
        for f in ("stamp_ns", "log_ns", "msg_no", "position", "velocity", "effort"):
            assert np.array_equal(getattr(x, f), getattr(y, f)), f


@pytest.mark.parametrize("layout", msgdefs.ROS2_LAYOUT_ORDER)
def test_batched_controller_codec_matches_rosbags(layout: str) -> None:
    """Batched CDR controller-state decoding (Batch + controller_parser, as the readers use
    it) gives rosbags' deserialised desired point for every control_msgs layout (Foxy
    desired/actual, Humble, Iron, Jazzy): 0-7 joints, empty arrays, runs of one layout."""
    from iacli.logs.bagio import controller_fields

    store = msgdefs.ros2_typestore(layout)
    T = store.types
    fields = store.fielddefs[msgdefs.CONTROLLER_STATE][1]
    points = [f[0] for f in fields if f[1][1] == "trajectory_msgs/msg/JointTrajectoryPoint"]
    parse = codec.controller_parser("cdr", points)
    batch = codec.Batch("cdr", parse)
    P, D = T["trajectory_msgs/msg/JointTrajectoryPoint"], T["builtin_interfaces/msg/Duration"]
    md = T["trajectory_msgs/msg/MultiDOFJointTrajectoryPoint"](
        transforms=[], velocities=[], accelerations=[], time_from_start=D(sec=0, nanosec=0))
    rng = np.random.default_rng(7)
    ref = []
    for i in range(400):
        if i % 5 == 0:  # a new layout every 5 messages
            names, _a, fid, _st, _h, _m = _ros_msgs(store, "cdr", rng, i)
            n = len(names)
            sizes = {f: [n if rng.random() < 0.7 else 0 for _ in range(4)] for f in points}
        st = int(rng.integers(0, 2**31)) * 10**9 + int(rng.integers(0, 10**9))
        hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=st // 10**9, nanosec=st % 10**9), frame_id=fid)
        kw: dict[str, Any] = {}
        for name, desc in fields:
            if name == "header":
                kw[name] = hdr
            elif name == "joint_names":
                kw[name] = names
            elif desc[1] == "trajectory_msgs/msg/JointTrajectoryPoint":
                a = [rng.normal(size=k) for k in sizes[name]]
                kw[name] = P(positions=a[0], velocities=a[1], accelerations=a[2], effort=a[3],
                             time_from_start=D(sec=int(rng.integers(0, 9)), nanosec=5))
            elif desc[1] == "trajectory_msgs/msg/MultiDOFJointTrajectoryPoint":
                kw[name] = md
            elif desc[0].name == "SEQUENCE":
                kw[name] = []
            else:
                kw[name] = float(rng.normal())
        raw = bytes(store.serialize_cdr(T[msgdefs.CONTROLLER_STATE](**kw),
                                        msgdefs.CONTROLLER_STATE))
        want = controller_fields(store.deserialize_cdr(raw, msgdefs.CONTROLLER_STATE))
        got = parse(raw)[1]
        assert got[:2] == want[:2]
        assert all(np.array_equal(x, y) for x, y in zip(got[2:], want[2:], strict=True))
        batch.add_raw(raw, i, i)
        ref.append(want)
    assert not batch.bad
    k = 0
    for run in batch.runs():
        for j in range(len(run)):
            st, nm, dp, dv, da = ref[k]
            k += 1
            assert run.stamp_ns[j] == st and run.names == nm
            for x, y in zip((run.position[j], run.velocity[j], run.effort[j]), (dp, dv, da),
                            strict=True):
                assert np.array_equal(x, y)
    assert k == len(ref)

def test_control_msgs_definitions() -> None:
    """control_msgs registered from .msg text: ROS 1 md5 and the ROS 2 layouts' fields."""
    ros1 = msgdefs.ros1_typestore()
    assert ros1.generate_msgdef(msgdefs.CONTROLLER_STATE)[1] == msgdefs.CONTROLLER_STATE_MD5
    assert ros1.generate_msgdef(msgdefs.JOINT_STATE)[1] == msgdefs.JOINT_STATE_MD5
    fields = {k: [f[0] for f in msgdefs.ros2_typestore(k).fielddefs[
        msgdefs.CONTROLLER_STATE][1]] for k in msgdefs.CONTROLLER_MSG}
    assert fields["humble"][:8] == ["header", "joint_names", "reference", "feedback", "error",
                                    "output", "desired", "actual"]
    assert fields["ros1"] == ["header", "joint_names", "desired", "actual", "error"]
    assert fields["jazzy"][-1] == "speed_scaling_factor"


# ------------------------------------------------------------------------ round trips


@pytest.mark.parametrize("fmt", ["csv", *BAGS])
def test_round_trip(tmp_path: Path, fmt: str) -> None:
    """write_log -> open_log gives the same samples, desired values and unit note."""
    ch = make_chunk()
    path = write(tmp_path, fmt, ch, unit_note=NOTE)
    got, rep = read(path)
    atol = 0.0 if fmt == "csv" else 1e-9
    np.testing.assert_allclose(got["t"], ch.t, rtol=0, atol=atol)
    for f in ("position", "velocity", "effort", "desired_position", "desired_velocity",
              "desired_acceleration"):
        assert np.array_equal(got[f], getattr(ch, f)), f
    assert np.array_equal(got["index"], np.arange(len(ch)))
    assert rep.samples == len(ch) and not rep.skipped and not rep.gaps and not rep.truncated
    assert rep.has_desired == ("desired_position", "desired_velocity", "desired_acceleration")
    assert rep.unit_note == NOTE
    want = {"csv": "csv (iacli)", "ros1": "ros1", "ros2-mcap": "rosbag2 (mcap)",
            "ros2-sqlite3": "rosbag2 (sqlite3)", "mcap": "mcap"}[fmt]
    assert rep.format == want
    if fmt != "csv":
        ctrl = "/arm_controller/state" if fmt == "ros1" else "/arm_controller/controller_state"
        assert rep.topics == {"joint_states": "/joint_states", "controller": ctrl}
        assert rep.time_source == "header"


def test_rosbag2_mcap_file_goes_through_rosbags(tmp_path: Path) -> None:
    """The storage file of a rosbag2 MCAP bag is read via rosbags; plain MCAP via mcap."""
    ch = make_chunk(50, desired=False)
    d = write(tmp_path, "ros2-mcap", ch)
    got, rep = read(d / f"{d.name}.mcap")
    assert rep.format == "rosbag2 (mcap)" and np.array_equal(got["position"], ch.position)
    assert got["desired_position"] is None and rep.has_desired == ()


@pytest.mark.parametrize("fmt", BAGS)
def test_shuffled_names_and_joint_subsets(tmp_path: Path, fmt: str) -> None:
    """Each sample as two messages (j1-j4 and j5-j6, same stamp), names shuffled per
    message: joined by name into the configured order."""
    ch = make_chunk(120)
    path = write(tmp_path, fmt, ch, groups=(JOINTS[:4], JOINTS[4:]), shuffle_seed=3)
    got, rep = read(path)
    for f in ("position", "velocity", "effort", "desired_position"):
        assert np.array_equal(got[f], getattr(ch, f)), f
    assert rep.samples == 120 and not rep.skipped


def test_publishers_at_different_rates(tmp_path: Path) -> None:
    """Arm joints at 1 kHz, j6 at 100 Hz with its own stamps: samples at the arm stamps,
    j6 carried from its latest message; too old (max_joint_age) -> 'missing joints'."""
    t0 = 20 * 10**9
    arm, grip = JOINTS[:5], ("j6",)
    msgs = []
    for k in range(100):
        msgs.append(js(t0 + k * MS, arm, np.full(5, k)))
        if k % 10 == 0:
            msgs.append(js(t0 + k * MS + 400_000, grip, [1000 + k]))
    path = tmp_path / "rates.mcap"
    write_messages(path, "mcap", msgs)
    got, rep = read(path)
    assert rep.skipped == {"missing joints": 1}  # the first arm message: j6 not seen yet
    k = np.arange(1, 100)
    np.testing.assert_allclose(got["t"], 20 + k * 1e-3, rtol=0, atol=1e-9)
    assert np.array_equal(got["position"][:, 0], k)
    assert np.array_equal(got["position"][:, 5], 1000 + ((k - 1) // 10) * 10)
    got, rep = read(path, LogSpec(JOINTS, max_joint_age=0.005))
    # ages 0.6, 1.6, ... 9.6 ms after each j6 message: 5 of 10 too old (first period: 4)
    assert rep.skipped["missing joints"] == 1 + 4 + 9 * 5
    assert rep.samples == 100 - rep.skipped["missing joints"]
    # a joint that first appears after 600 messages is found when the log is opened
    late = [js(t0 + k * MS, arm, np.full(5, k)) for k in range(700)]
    late.append(js(t0 + 700 * MS, grip, [5.0]))
    late += [js(t0 + k * MS, arm, np.full(5, k)) for k in range(701, 710)]
    write_messages(tmp_path / "late.mcap", "mcap", late)
    got, rep = read(tmp_path / "late.mcap")
    assert rep.samples == 9 and rep.skipped == {"missing joints": 700}


def test_desired_interpolation(tmp_path: Path) -> None:
    """Controller states every 2 ms, offset by 0.5 ms, with a 30 ms hole: linear
    interpolation onto the 1 ms JointState stamps; NaN outside and across the hole."""
    t0 = 7 * 10**9
    msgs = [js(t0 + k * MS, JOINTS, np.zeros(6)) for k in range(200)]
    slope = np.arange(1, 7, dtype=float)

    def des(t_ns: int) -> np.ndarray:
        return slope * (t_ns - t0) * 1e-9

    stamps = [t0 + 20 * MS + 500_000 + 2 * k * MS for k in range(66)]
    stamps = [s for s in stamps if not (80 * MS < s - t0 < 110 * MS)]
    ctrl = [ControllerMessage(s, s + 300_000, JOINTS, (des(s), 2 * des(s), np.empty(0)),
                              (np.zeros(6), np.zeros(6), np.empty(0))) for s in stamps]
    path = tmp_path / "interp.bag"
    write_messages(path, "ros1", msgs, ctrl)
    got, rep = read(path)
    assert rep.has_desired == ("desired_position", "desired_velocity")
    assert got["desired_acceleration"] is None
    rel = (got["t"] - 7.0)[:, None]
    last = (stamps[-1] - t0) * 1e-9  # 150.5 ms; the hole: 78.5 -> 110.5 ms
    inside = ((rel[:, 0] > 0.0205) & (rel[:, 0] < 0.0785)) | \
             ((rel[:, 0] > 0.1105) & (rel[:, 0] < last))
    dp = got["desired_position"]
    np.testing.assert_allclose(dp[inside], (rel * slope)[inside], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got["desired_velocity"][inside], 2 * (rel * slope)[inside],
                               rtol=0, atol=1e-9)
    assert np.isnan(dp[~inside]).all()
    assert (~inside).sum() == 21 + 32 + 49


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_time_source_header_vs_log(tmp_path: Path, fmt: str) -> None:
    """header: t = stamps; log: t = receive times (stamp + 0.3 ms), desired alike."""
    ch = make_chunk(100)
    path = write(tmp_path, fmt, ch)
    got_h, rep_h = read(path)
    got_l, rep_l = read(path, LogSpec(JOINTS, time_source="log"))
    assert rep_h.time_source == "header" and rep_l.time_source == "log"
    np.testing.assert_allclose(got_h["t"], ch.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got_l["t"], ch.t + 3e-4, rtol=0, atol=1e-9)
    assert np.array_equal(got_l["desired_position"], ch.desired_position)


def test_zero_header_stamp_uses_log_time(tmp_path: Path) -> None:
    msgs = [js(0 if k < 3 else 5 * 10**9 + k * MS, JOINTS, np.full(6, k),
               log_ns=5 * 10**9 + k * MS + 300_000) for k in range(10)]
    path = tmp_path / "zero.mcap"
    write_messages(path, "mcap", msgs)
    got, rep = read(path)
    np.testing.assert_allclose(got["t"][:3], 5 + np.arange(3) * 1e-3 + 3e-4, atol=1e-9)
    assert any("zero header stamp" in w for w in rep.warnings)


# ------------------------------------------------------------------------ hygiene


def test_stream_hygiene(tmp_path: Path) -> None:
    """Duplicates, non-monotonic stamps, NaN, missing effort/velocity, a gap: counted,
    dropped, strictly increasing output, running index, gap span in sample numbers."""
    t0 = 3 * 10**9
    msgs = []
    for k in range(100):
        if 80 <= k < 90:
            continue  # a 11 ms gap
        pos = np.full(6, float(k))
        m = js(t0 + k * MS, JOINTS, pos)
        if k == 70:
            m = js(t0 + k * MS, JOINTS, np.where(np.arange(6) == 2, np.nan, pos))
        if k == 71:
            m = js(t0 + k * MS, JOINTS, pos, eff=[1, 1, np.inf, 1, 1, 1])
        if k == 72:
            m = JointStateMessage(t0 + k * MS, t0 + k * MS, JOINTS, pos, np.ones(6),
                                  np.empty(0))
        if k == 73:
            m = JointStateMessage(t0 + k * MS, t0 + k * MS, JOINTS, pos, np.empty(0),
                                  np.ones(6))
        msgs.append(m)
        if k == 50:
            msgs.append(js(t0 + k * MS, JOINTS, pos + 0.5))  # duplicate stamp
        if k == 60:
            msgs.append(js(t0 + 30 * MS + 500_000, JOINTS, pos))  # back in time
    path = tmp_path / "hyg.mcap"
    write_messages(path, "mcap", msgs)
    got, rep = read(path, size=16)
    assert rep.skipped == {"duplicate stamp": 1, "non-monotonic stamp": 1,
                           "non-finite position": 1, "non-finite effort": 1,
                           "JointState without effort": 1}
    assert rep.skipped_at["duplicate stamp"][0][0] == pytest.approx(3.05)
    assert rep.skipped_at["non-monotonic stamp"][0][0] == pytest.approx(3.0305)
    assert np.all(np.diff(got["t"]) > 0) and np.array_equal(got["index"], np.arange(rep.samples))
    assert rep.samples == 90 - 3
    assert all(len(c) <= 16 for c in got["chunks"])
    row73 = int(np.flatnonzero(np.isclose(got["t"], 3.073))[0])
    assert np.isnan(got["velocity"][row73]).all() and not np.isnan(got["velocity"]).any(
        axis=1)[np.arange(rep.samples) != row73].any()
    assert got["position"][np.isclose(got["t"], 3.05), 0] == [50.0]  # keeps the first
    assert len(rep.gaps) == 1
    gap = rep.gaps[0]
    assert (gap.t_start, gap.t_end) == pytest.approx((3.079, 3.090))
    assert got["t"][gap.first] == gap.t_start and got["t"][gap.last] == gap.t_end


def test_chunk_sizes_give_the_same_stream(tmp_path: Path) -> None:
    ch = make_chunk(500)
    for fmt in ("csv", "ros2-sqlite3"):
        path = write(tmp_path, fmt, ch, name=f"c_{fmt}")
        small, _ = read(path, size=7)
        big, _ = read(path)
        assert all(len(c) <= 7 for c in small["chunks"]) and len(small["chunks"]) == 72
        for f in ("t", "position", "desired_velocity", "index"):
            assert np.array_equal(small[f], big[f])


def test_csv_hygiene_and_cut_last_row(tmp_path: Path) -> None:
    ch = make_chunk(50, desired=False)
    path = write(tmp_path, "csv", ch)
    lines = path.read_text().splitlines()
    lines[10] = lines[9]  # duplicate of the row before
    lines[20] = lines[5]  # back in time
    lines[30] = lines[30].replace(lines[30].split(",")[1], "nan", 1)  # NaN position
    lines[31] = ",".join([*lines[31].split(",")[:-1], "abc"])  # junk effort
    path.write_text("\n".join(lines) + "\n" + lines[-1][:25])  # a cut last row
    got, rep = read(path)
    assert rep.skipped == {"duplicate stamp": 1, "non-monotonic stamp": 1,
                           "non-finite position": 1, "non-finite effort": 1}
    assert rep.skipped_at["duplicate stamp"][0][1] == 11  # file line (header = 1)
    assert rep.truncated and rep.lost is not None and "partial row" in rep.lost
    assert rep.samples == 50 - 4 and np.all(np.diff(got["t"]) > 0)


# ------------------------------------------------------------------------ CSV layouts


def test_csv_plotjuggler_layout(tmp_path: Path) -> None:
    import pandas as pd

    ch = make_chunk(40, desired=False)
    cols: dict[str, Any] = {"__time": ch.t + 1e-3, "/joint_states/header/stamp": ch.t}
    for k, j in enumerate((*JOINTS, "finger")):
        for f in ("position", "velocity", "effort"):
            cols[f"/joint_states/{j}/{f}"] = getattr(ch, f)[:, k % 6]
    df = pd.DataFrame(cols)
    other = pd.DataFrame({"__time": ch.t[:5] + 5e-4, "/other/x": np.arange(5.0)})
    df = pd.concat([df, other]).sort_values("__time")
    path = tmp_path / "pj.csv"
    df.to_csv(path, index=False)
    got, rep = read(path)
    assert rep.format == "csv (plotjuggler)" and rep.time_source == "header"
    assert rep.skipped == {"row without this topic's values": 5}
    np.testing.assert_array_equal(got["t"], ch.t)
    np.testing.assert_array_equal(got["effort"], ch.effort)
    assert any("finger" in w for w in rep.warnings)
    got, rep = read(path, LogSpec(JOINTS, time_source="log"))
    np.testing.assert_allclose(got["t"], ch.t + 1e-3)
    assert rep.time_source == "column __time"


def test_csv_rostopic_layout_names_per_row(tmp_path: Path) -> None:
    """rostopic echo -p: names per row (shuffled), an extra joint, a row lacking j3."""
    rng = np.random.default_rng(4)
    ch = make_chunk(30, desired=False)
    names7 = (*JOINTS, "finger")
    header = ["%time", "field.header.seq", "field.header.stamp", "field.header.frame_id"]
    for f in ("name", "position", "velocity", "effort"):
        header += [f"field.{f}{i}" for i in range(7)]
    rows = [",".join(header)]
    for i in range(30):
        perm = rng.permutation(7)
        nm = [names7[p] for p in perm]
        if i == 12:
            nm = [("x3" if n == "j3" else n) for n in nm]
        vals = {f: [float(getattr(ch, f)[i, p]) if p < 6 else 9.0 for p in perm]
                for f in ("position", "velocity", "effort")}
        ns = 10**18 + round(i * 1e6)
        rows.append(",".join([str(ns + 5000), str(i), str(ns), ""] + nm
                             + [repr(v) for f in ("position", "velocity", "effort")
                                for v in vals[f]]))
    path = tmp_path / "echo.csv"
    path.write_text("\n".join(rows) + "\n")
    got, rep = read(path)
    assert rep.format == "csv (rostopic)" and rep.skipped == {"missing joints": 1}
    keep = np.arange(30) != 12
    np.testing.assert_array_equal(got["position"], ch.position[keep])
    np.testing.assert_allclose(got["t"], 1e9 + np.flatnonzero(keep) * 1e-3, rtol=0, atol=1e-6)
    assert any("finger" in w and "x3" in w for w in rep.warnings)


def test_csv_errors(tmp_path: Path) -> None:
    ch = make_chunk(5, desired=False)
    path = write(tmp_path, "csv", ch)
    msg = one_line_error(path, LogSpec((*JOINTS, "j7")))
    assert "j7" in msg and "j1, j2" in msg
    text = path.read_text()
    no_eff = tmp_path / "noeff.csv"
    import pandas as pd

    df = pd.read_csv(path)
    df.drop(columns=["j2/effort"]).to_csv(no_eff, index=False)
    assert "j2/effort" in one_line_error(no_eff)
    no_time = tmp_path / "notime.csv"
    no_time.write_text(text.replace("time,", "stamp,", 1))
    assert "time column" in one_line_error(no_time)
    odd = tmp_path / "odd.csv"
    odd.write_text("a,b,c\n1,2,3\n")
    assert "unrecognised CSV header" in one_line_error(odd)
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert "empty" in one_line_error(empty)


# ------------------------------------------------------------------------ topics, names


def test_topics_and_joint_names(tmp_path: Path) -> None:
    ch = make_chunk(20)
    path = write(tmp_path, "ros2-sqlite3", ch)
    msg = one_line_error(path, LogSpec(("shoulder", *JOINTS[1:])))
    assert "shoulder" in msg and "j1" in msg
    msg = one_line_error(path, LogSpec(JOINTS, joint_states_topic="/robot/joint_states"))
    assert "/joint_states (sensor_msgs/msg/JointState)" in msg
    msg = one_line_error(path, LogSpec(JOINTS,
                                       joint_states_topic="/arm_controller/controller_state"))
    assert "not sensor_msgs/msg/JointState" in msg
    assert "/nope" in one_line_error(path, LogSpec(JOINTS, controller_topic="/nope"))
    got, rep = read(path, LogSpec(JOINTS, controller_topic=""))
    assert got["desired_position"] is None and rep.has_desired == ()
    # two JointState topics, neither /joint_states
    two = tmp_path / "two.mcap"
    from iacli.logs import write as w

    with w._sink(two, "mcap") as sink:
        for topic in ("/left/joint_states", "/right/joint_states"):
            conn = sink.add(topic, msgdefs.JOINT_STATE)
            sink.write(conn, 1, codec.encode_joint_state("cdr", 1, JOINTS, np.zeros(6),
                                                         np.zeros(6), np.zeros(6)))
    assert "several JointState topics" in one_line_error(two)
    assert read(two, LogSpec(JOINTS, joint_states_topic="/right/joint_states"))[1].samples == 1


def test_select_topics_prefers_the_controller_of_the_configured_joints() -> None:
    topics = [("/joint_states", msgdefs.JOINT_STATE),
              ("/gripper_controller/controller_state", msgdefs.CONTROLLER_STATE),
              ("/arm_controller/state", msgdefs.CONTROLLER_STATE),
              ("/arm_controller/controller_state", msgdefs.CONTROLLER_STATE)]
    names = {"/gripper_controller/controller_state": ("g1",)}
    got = select_topics("x", SPEC, topics, lambda t: names.get(t, JOINTS))
    assert got == ("/joint_states", "/arm_controller/controller_state")
    only = [("/fake", msgdefs.JOINT_STATE)]
    assert select_topics("x", SPEC, only, lambda t: None) == ("/fake", None)


# ------------------------------------------------------------------------ other MCAPs


def test_json_mcap(tmp_path: Path) -> None:
    """foxglove-style MCAP: JSON-encoded JointState (sec/nsec stamps), mcap library."""
    from mcap.writer import Writer

    ch = make_chunk(30, desired=False)
    path = tmp_path / "json.mcap"
    with path.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        sid = w.register_schema("sensor_msgs/JointState", "jsonschema", b"{}")
        cid = w.register_channel("/joint_states", "json", sid)
        for i in range(30):
            ns = round(ch.t[i] * 1e9)
            msg = {"header": {"stamp": {"sec": ns // 10**9, "nsec": ns % 10**9},
                              "frame_id": ""}, "name": list(JOINTS),
                   "position": ch.position[i].tolist(), "velocity": ch.velocity[i].tolist(),
                   "effort": ch.effort[i].tolist()}
            w.add_message(cid, ns, json.dumps(msg).encode(), ns)
        w.finish()
    got, rep = read(path)
    assert rep.format == "mcap" and np.array_equal(got["position"], ch.position)
    np.testing.assert_allclose(got["t"], ch.t, rtol=0, atol=1e-9)


def test_mcap_written_by_mcap_ros2(tmp_path: Path) -> None:
    """An MCAP encoded by mcap_ros2 (independent CDR encoder), ROS 1/Foxy controller
    layout: decoded through mcap_ros2 and the checked fast codecs."""
    from mcap_ros2.writer import Writer

    ch = make_chunk(40)
    store = msgdefs.ros2_typestore("ros1")
    path = tmp_path / "ros2w.mcap"
    with path.open("wb") as fh:
        w = Writer(fh)
        s_js = w.register_msgdef(msgdefs.JOINT_STATE, store.generate_msgdef(
            msgdefs.JOINT_STATE, ros_version=2)[0])
        s_c = w.register_msgdef(msgdefs.CONTROLLER_STATE, store.generate_msgdef(
            msgdefs.CONTROLLER_STATE, ros_version=2)[0])
        for i in range(40):
            ns = round(ch.t[i] * 1e9)
            hdr = {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": ""}
            w.write_message("/joint_states", s_js, {
                "header": hdr, "name": list(JOINTS), "position": ch.position[i].tolist(),
                "velocity": ch.velocity[i].tolist(), "effort": ch.effort[i].tolist()},
                log_time=ns + 1000)
            assert ch.desired_position is not None
            point = {"positions": ch.desired_position[i].tolist(), "velocities": [],
                     "accelerations": [], "effort": [],
                     "time_from_start": {"sec": 0, "nanosec": 0}}
            w.write_message("/ctrl/state", s_c, {"header": hdr, "joint_names": list(JOINTS),
                                                 "desired": point, "actual": point,
                                                 "error": point}, log_time=ns + 2000)
        w.finish()
    got, rep = read(path)
    assert rep.format == "mcap" and rep.topics["controller"] == "/ctrl/state"
    assert np.array_equal(got["effort"], ch.effort)
    assert np.array_equal(got["desired_position"], ch.desired_position)
    assert rep.has_desired == ("desired_position",)


# ------------------------------------------------------------------------ rosbag2 pitfalls


def test_rosbag2_directory_yielding_no_messages(tmp_path: Path) -> None:
    """metadata.yaml QoS differs from the stored QoS: the directory yields nothing, the
    storage file is read instead (with a warning)."""
    ch = make_chunk(60)
    d = write(tmp_path, "ros2-mcap", ch)
    meta_p = d / "metadata.yaml"
    meta = yaml.safe_load(meta_p.read_text())
    qos = ("- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n"
           "    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n"
           "  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
           "  avoid_ros_namespace_conventions: false")
    for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        t["topic_metadata"]["offered_qos_profiles"] = qos
    meta_p.write_text(yaml.safe_dump(meta))
    got, rep = read(d)
    assert np.array_equal(got["desired_position"], ch.desired_position)
    assert any("yields no JointState message" in w for w in rep.warnings)


@pytest.mark.parametrize("layout", ["humble", "ros1"])
def test_db3_without_type_definitions(tmp_path: Path, layout: str) -> None:
    """Foxy/Humble .db3 carry no definitions: default typestore + control_msgs layouts
    tried in turn (Humble reference/feedback, Foxy desired/actual)."""
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    ch = make_chunk(40)
    d = tmp_path / "nodefs"
    store = msgdefs.ros2_typestore(layout)
    with Writer2(d, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        cj = w.add_connection("/joint_states", msgdefs.JOINT_STATE, typestore=store)
        cc = w.add_connection("/arm/controller_state", msgdefs.CONTROLLER_STATE,
                              typestore=store)
        assert ch.desired_position is not None and ch.desired_velocity is not None
        for i in range(40):
            ns = round(ch.t[i] * 1e9)
            w.write(cj, ns, codec.encode_joint_state("cdr", ns, JOINTS, ch.position[i],
                                                     ch.velocity[i], ch.effort[i]))
            w.write(cc, ns, codec.encode_controller_state(
                "cdr", layout, ns, JOINTS, [ch.desired_position[i], ch.desired_velocity[i],
                                            np.empty(0)], [ch.position[i]] * 3))
    db = sqlite3.connect(d / "nodefs.db3")
    db.execute("DELETE FROM message_definitions")
    db.commit()
    db.close()
    got, rep = read(d)
    assert np.array_equal(got["desired_velocity"], ch.desired_velocity)
    assert np.array_equal(got["position"], ch.position)
    assert rep.has_desired == ("desired_position", "desired_velocity")


# ------------------------------------------------------------------------ damaged files


@pytest.mark.parametrize("case", ["mcap", "ros2-mcap-file", "ros2-mcap-dir", "ros1",
                                  "ros2-sqlite3-file", "csv"])
def test_truncated_files_are_salvaged(tmp_path: Path, case: str) -> None:
    ch = make_chunk(3000)
    fmt = case.split("-file")[0].split("-dir")[0]
    path = write(tmp_path, fmt, ch)
    target = path
    if fmt.startswith("ros2"):
        target = next(path.glob("*.mcap" if "mcap" in fmt else "*.db3"))
    data = target.read_bytes()
    target.write_bytes(data[: int(len(data) * 0.55)])
    got, rep = read(target if case.endswith("-file") else path)
    assert rep.truncated and rep.lost, rep
    assert 500 < rep.samples < 3000, rep.samples
    idx = np.searchsorted(ch.t, got["t"] - 1e-7)
    assert np.array_equal(got["position"], ch.position[idx])
    dp = got["desired_position"]
    if dp is not None:  # CSV rows carry them; bags: up to the cut of the controller topic
        ok = ~np.isnan(dp).any(axis=1)
        assert ok.sum() > 0.9 * len(ok)
        assert ch.desired_position is not None
        assert np.array_equal(dp[ok], ch.desired_position[idx][ok])
    if case == "ros2-mcap-dir":
        assert "of 3000 /joint_states messages (metadata.yaml)" in rep.lost


@pytest.mark.parametrize("suffix", [".bag", ".mcap", ".db3", ".csv"])
def test_garbage_files(tmp_path: Path, suffix: str) -> None:
    rng = np.random.default_rng(5)
    path = tmp_path / f"garbage{suffix}"
    path.write_bytes(rng.bytes(30000))
    one_line_error(path, read_all=True)
    magic = {".bag": b"#ROSBAG V2.0\n", ".mcap": b"\x89MCAP0\r\n",
             ".db3": b"SQLite format 3\x00", ".csv": b"time,j1/position\n"}[suffix]
    path.write_bytes(magic + rng.bytes(30000))
    one_line_error(path, read_all=True)


def test_unusable_paths(tmp_path: Path) -> None:
    assert "not found" in one_line_error(tmp_path / "missing.bag")
    other = tmp_path / "log.txt"
    other.write_text("x")
    assert "unknown log format '.txt'" in one_line_error(other)
    d = tmp_path / "dir"
    d.mkdir()
    assert "metadata.yaml" in one_line_error(d)


# ------------------------------------------------------------------------ third-party logs


def third(rel: str) -> Path:
    path = THIRD / rel
    if not path.exists():
        pytest.skip(f"third-party logs not available ({path} missing; they live in "
                    "../shared/data/third-party-logs next to the repository)")
    return path


FAKE = LogSpec(tuple(f"joint_{k}" for k in range(6)))


def test_third_party_ros1_bag() -> None:
    """PlotJuggler's fake_joint_state.bag (rosbag record, 2017): the only JointState topic
    /fake_joints_state, 2725 messages, 6 joints; velocity and effort logged as zeros."""
    got, rep = read(third("plotjuggler/fake_joint_state.bag"), FAKE)
    assert rep.format == "ros1" and rep.topics == {"joint_states": "/fake_joints_state"}
    assert rep.samples == 2725 and not rep.skipped and not rep.gaps
    # the real bag has zero padding before its index: complete, not truncated
    assert not rep.truncated and rep.lost is None
    assert not got["effort"].any() and not got["velocity"].any()
    assert np.all(np.diff(got["t"]) > 0)
    assert got["t"][0] == pytest.approx(1486559106.139644064, abs=1e-6)
    log_t, _ = read(third("plotjuggler/fake_joint_state.bag"),
                        LogSpec(FAKE.joints, time_source="log"))
    lag = log_t["t"] - got["t"]
    assert lag.min() > 4e-5 and lag.max() < 5e-3  # 0.05-4.9 ms receive delay


def test_third_party_rostopic_csv_equals_bag() -> None:
    """fake_joints.csv (rostopic echo -p) holds the bag's data: same stamps, same values
    to the CSV's 12 digits -- except two cells upstream edited (outliers for PlotJuggler:
    row 0 joint_0 = 5.0875, row 1411 joint_3 = 10)."""
    bag, _ = read(third("plotjuggler/fake_joint_state.bag"), FAKE)
    csv, rep = read(third("plotjuggler/fake_joints.csv"), FAKE)
    assert rep.format == "csv (rostopic)" and rep.samples == 2725
    assert np.array_equal(csv["t"], bag["t"])
    diff = ~np.isclose(csv["position"], bag["position"], rtol=1e-10, atol=1e-11)
    assert sorted(map(tuple, np.argwhere(diff))) == [(0, 0), (1411, 3)]
    assert np.array_equal(csv["effort"], bag["effort"])


@pytest.mark.parametrize("rel", ["converted/fake_js_mcap",
                                 "converted/fake_js_mcap/fake_js_mcap.mcap",
                                 "converted/fake_js_db3",
                                 "converted/fake_js_db3/fake_js_db3.db3"])
def test_third_party_converted_rosbag2(rel: str) -> None:
    bag, _ = read(third("plotjuggler/fake_joint_state.bag"), FAKE)
    got, rep = read(third(rel), FAKE)
    assert rep.format.startswith("rosbag2") and rep.samples == 2725
    assert np.array_equal(got["t"], bag["t"]) and np.array_equal(got["position"],
                                                                 bag["position"])


def test_third_party_talker_has_no_joint_state() -> None:
    """rosbag2's talker test bag (std_msgs/String): a clear LogError listing the topics;
    and the pitfall behind the directory retry: the directory yields 0 messages on
    /topic, the .mcap file 10."""
    d = third("rosbag2/mcap_talker")
    for path in (d, d / "talker.mcap", third("rosbag2/sqlite3_talker")):
        msg = one_line_error(path, FAKE)
        assert "no sensor_msgs/JointState topic" in msg
        assert "/topic (std_msgs/msg/String)" in msg and "/rosout" in msg
    from iacli.logs.rosbag import RosbagsSource

    counts = []
    for p in (d, d / "talker.mcap"):
        src = RosbagsSource([p], ros1=False)
        counts.append(sum(1 for _ in src.messages([c for c in src.conns
                                                   if c.topic == "/topic"])))
        assert sum(1 for _ in src.messages([])) == 0  # no connections -> no messages
        src.close()
    assert counts == [0, 10]


def test_third_party_files_are_not_modified(tmp_path: Path) -> None:
    """Reading never writes next to the input (the shared files are read-only)."""
    src = third("converted/fake_js_db3")
    copy = tmp_path / "copy"
    shutil.copytree(src, copy)
    before = sorted(p.name for p in copy.iterdir())
    read(copy, FAKE)
    assert sorted(p.name for p in copy.iterdir()) == before


@pytest.mark.parametrize("comp", ["bz2", "lz4"])
def test_compressed_ros1_bag(tmp_path: Path, comp: str) -> None:
    """bz2 / lz4 chunks (rosbag record --bz2/--lz4): read whole, and salvaged when cut."""
    from rosbags.rosbag1 import Writer as Writer1

    ch = make_chunk(2000, desired=False)
    path = tmp_path / f"{comp}.bag"
    w = Writer1(path)
    w.set_compression(getattr(Writer1.CompressionFormat, comp.upper()))
    w.chunk_threshold = 64 * 1024  # several chunks: a bz2 chunk is lost whole when cut
    with w:
        conn = w.add_connection("/joint_states", msgdefs.JOINT_STATE,
                                typestore=msgdefs.ros1_typestore())
        for i in range(2000):
            ns = round(ch.t[i] * 1e9)
            w.write(conn, ns, codec.encode_joint_state("ros1", ns, JOINTS, ch.position[i],
                                                       ch.velocity[i], ch.effort[i], seq=i))
    got, rep = read(path)
    assert rep.format == "ros1" and np.array_equal(got["position"], ch.position)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * 0.6)])
    got, rep = read(path)
    assert rep.truncated and rep.lost and 0 < rep.samples < 2000
    assert np.array_equal(got["position"], ch.position[: rep.samples])


@pytest.mark.parametrize("case", ["plain", "zstd", "jitter", "overlap", "message-zstd"])
def test_rosbag2_mcap_fast_messages_match_rosbags(tmp_path: Path, case: str) -> None:
    """iacli's MCAP chunk loop for rosbag2 bags yields exactly what rosbags'
    ``Reader.messages`` does (order, log times, bytes), for the directory and its storage
    file; overlapping chunks and per-message compression are left to rosbags."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
    from rosbags.rosbag2 import Reader as Reader2
    from rosbags.rosbag2 import Writer as Writer2

    from iacli.logs.rosbag import RosbagsSource, _mcap_storages

    rng = np.random.default_rng(len(case))
    d = tmp_path / "bag"
    w = Writer2(d, version=8, storage_plugin=StoragePlugin.MCAP)
    if case in ("zstd", "jitter", "overlap"):
        w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    elif case == "message-zstd":
        w.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    store = msgdefs.ros2_typestore("humble")
    n = 3000  # ~1.3 kB a pair: 4 chunks of 1 MB
    with w:
        cj = w.add_connection("/joint_states", msgdefs.JOINT_STATE, typestore=store)
        cc = w.add_connection("/arm/controller_state", msgdefs.CONTROLLER_STATE,
                              typestore=store)
        cs = w.add_connection("/other", msgdefs.STRING, typestore=store)
        for i in range(n):
            ns = 10**9 + (i // 3) * MS  # repeated log times
            if case == "jitter" and 100 <= i < 500 and i % 7 == 3:
                ns -= 2 * MS  # out of order inside the first chunk (~700 pairs)
            if case == "overlap" and i == n - 1:
                ns = 10**9  # the last chunk overlaps all others in time
            v = rng.normal(size=(3, 6))
            w.write(cj, ns, codec.encode_joint_state("cdr", ns, JOINTS, *v))
            w.write(cc, ns, codec.encode_controller_state(
                "cdr", "humble", ns, JOINTS, list(v), list(v)))
            if i % 100 == 0:
                w.write(cs, ns, codec.encode_string("cdr", f"s{i}"))
    for path in (d, d / "bag.mcap"):
        for topics in (["/joint_states"], ["/arm/controller_state"],
                       ["/joint_states", "/arm/controller_state", "/other"]):
            with Reader2(path) as r:
                want = [(c.topic, t, bytes(raw)) for c, t, raw in r.messages(
                    connections=[c for c in r.connections if c.topic in topics])]
            src = RosbagsSource([path], ros1=False)
            try:
                mine = [c for c in src.conns if c.topic in topics]
                got = [(c.topic, t, bytes(raw)) for c, t, raw in src.messages(mine)]
                r0 = src.readers[0]
                fast = _mcap_storages(r0, [c.handle[1] for c in mine])
            finally:
                src.close()
            assert len(got) == len(want) and got == want, (path, topics)
            if case in ("plain", "zstd", "jitter"):
                assert fast is not None and fast, (path, topics)
            if case in ("overlap", "message-zstd") and (path == d or case == "overlap"):
                assert fast is None, (path, topics)


def test_mcap_record_scan() -> None:
    """The compiled walk over a chunk's records: message records found with channel, log
    time and data span; other records skipped; a cut or a too-short message record
    reported with its offset, after the records before it."""
    import struct

    from iacli.logs.mcapscan import BAD_LENGTH, OK, TRUNCATED, scan_messages

    def msg(cid: int, t: int, data: bytes) -> bytes:
        content = struct.pack("<HIQQ", cid, 7, t, t + 1) + data
        return struct.pack("<BQ", 0x05, len(content)) + content

    other = struct.pack("<BQ", 0x03, 5) + b"12345"
    body = msg(3, 2**62 + 5, b"abc") + other + msg(65535, 9, b"") + msg(1, 10, b"x" * 300)
    start, end, cid, t, status, _ = scan_messages(body)
    assert status == OK
    assert cid.tolist() == [3, 65535, 1] and t.tolist() == [2**62 + 5, 9, 10]
    assert [body[a:b] for a, b in zip(start, end, strict=True)] == [b"abc", b"", b"x" * 300]
    cut = body[:-10]
    start, end, cid, t, status, at = scan_messages(cut)
    assert status == TRUNCATED and cid.tolist() == [3, 65535] and at == len(body) - 331
    assert scan_messages(body + b"\x05\x00")[4] == TRUNCATED
    short = struct.pack("<BQ", 0x05, 10) + b"0123456789"
    start, end, cid, t, status, at = scan_messages(other + short)
    assert status == BAD_LENGTH and at == len(other) and cid.size == 0
    assert scan_messages(b"")[4] == OK


def test_message_runs_groups_and_keeps_messages_before_an_error() -> None:
    """Sources without ``runs()``: consecutive messages of one connection grouped (at
    most bagio.RUN), connection changes split runs, and the messages read before a read
    error are delivered before the error."""
    from iacli.logs.bagio import RUN, Conn, message_runs

    a, b = Conn("/a", "x", "cdr"), Conn("/b", "x", "cdr")

    class Src:
        def __init__(self) -> None:
            self.conns, self.truncated, self.lost = [a, b], False, None

        def messages(self, conns: Any) -> Any:
            for k in range(RUN + 3):
                yield a, k, b"%d" % k
            yield b, 1000, b"b"
            yield a, 1001, b"a"
            raise OSError("cut")

        def close(self) -> None:
            pass

    it = message_runs(Src(), [a, b])   # type: ignore[arg-type]
    got = [next(it) for _ in range(4)]
    assert [(c.topic, len(r)) for c, _t, r in got] == [("/a", RUN), ("/a", 3), ("/b", 1),
                                                     ("/a", 1)]
    assert got[1][1] == [RUN, RUN + 1, RUN + 2] and got[3][2] == [b"a"]
    with pytest.raises(OSError, match="cut"):
        next(it)


# ------------------------------------------------------------------------ time-stamp glitches


def _hyg_blocks(ts: list[list[float]]) -> tuple[np.ndarray, LogReport]:
    from iacli.logs.hygiene import Block, Hygiene

    rep = LogReport("x", "csv")
    hyg = Hygiene(rep, 1, 4, 10.0)
    out: list[np.ndarray] = []
    where = 0
    for t in ts:
        n = len(t)
        b = Block(np.array(t, float), np.zeros((n, 1)), np.zeros((n, 1)), np.zeros((n, 1)),
                  np.arange(where, where + n))
        where += n
        out += [c.t for c in hyg.push(b)]
    out += [c.t for c in hyg.finish()]
    return (np.concatenate(out) if out else np.zeros(0)), rep


@pytest.mark.parametrize("blocks", [
    [[0.0, 0.1, 0.2, 1e6, 0.3, 0.4, 0.5]],              # inside a block
    [[0.0, 0.1, 0.2, 1e6], [0.3, 0.4, 0.5]],            # the last sample of a block
    [[0.0, 0.1, 0.2], [1e6], [0.3, 0.4, 0.5]],          # a block of its own
    [[1e6, 0.0, 0.1, 0.2, 0.3, 0.4, 0.5]],              # the first sample (never accepted)
])
def test_an_isolated_future_stamp_drops_itself_not_the_rest(blocks: list[list[float]]
                                                            ) -> None:
    t, rep = _hyg_blocks(blocks)
    expect = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    np.testing.assert_array_equal(t, expect)
    assert sum(rep.skipped.values()) == 1, rep.skipped


@pytest.mark.parametrize("blocks,expect,skipped", [
    # two stray stamps in a row
    ([[0.0, 0.1, 0.2, 1e6, 1e6 + 0.1, 0.3, 0.4, 0.5]], [0.0, 0.1, 0.2, 0.3, 0.4, 0.5], 2),
    # a stray stamp, then a repeat of the previous stamp (a duplicate)
    ([[0.0, 0.1, 0.2, 1e6, 0.2, 0.3, 0.4]], [0.0, 0.1, 0.2, 0.3, 0.4], 2),
    # a stray stamp as a block's last finite sample, then a NaN time at the boundary
    ([[0.0, 0.1, 0.2, 1e6], [np.nan, 0.3, 0.4]], [0.0, 0.1, 0.2, 0.3, 0.4], 2),
    # a run of stray stamps split over blocks
    ([[0.0, 0.1, 1e6], [1e6 + 1, 1e6 + 2], [0.2, 0.3]], [0.0, 0.1, 0.2, 0.3], 3),
])
def test_runs_of_stray_stamps_drop_themselves(blocks: list[list[float]], expect: list[float],
                                              skipped: int) -> None:
    t, rep = _hyg_blocks(blocks)
    np.testing.assert_array_equal(t, expect)
    assert sum(rep.skipped.values()) == skipped, rep.skipped


def test_a_backward_clock_jump_is_not_a_glitch() -> None:
    """After a real backward jump (a clock reset long after the start), later samples stay
    non-monotonic until the clock passes the last one kept, and a warning says that data
    was not evaluated."""
    before = [0.1 * k for k in range(21)]                  # 0 .. 2 s
    after = [0.05 + 0.1 * k for k in range(25)]            # reset to 0.05 s .. 2.45 s
    t, rep = _hyg_blocks([before + after])
    assert t[:21].tolist() == before and np.all(t[21:] > 2.0)
    assert rep.skipped == {"non-monotonic stamp": 20}
    assert any("non-monotonic" in w for w in rep.warnings)


@pytest.mark.parametrize("fmt", ["mcap", "ros2-mcap"])
def test_a_log_time_beyond_int64_is_skipped_not_an_overflow(tmp_path: Path, fmt: str) -> None:
    """An MCAP log time is a uint64: one message stamped >= 2^63 ns (OverflowError, exit 3
    before) is dropped and counted; the others are read."""
    t0 = 20 * 10**9
    msgs = [js(t0 + k * MS, JOINTS, np.full(6, k)) for k in range(50)]
    msgs.append(js(t0 + 50 * MS, JOINTS, np.full(6, 50), log_ns=2**63 + 5))
    path = tmp_path / ("big" + SUFFIX[fmt])
    write_messages(path, fmt, msgs)
    _, rep = read(path)
    assert rep.samples == 50
    assert rep.skipped == {"log time out of range (>= 2^63 ns)": 1}


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_a_stray_controller_stamp_does_not_end_the_desired_values(tmp_path: Path, fmt: str
                                                                  ) -> None:
    """One controller-state header stamp 1e6 s ahead (receive times in order): that message
    alone is skipped; the desired values go on after it (they ended there before, and the
    per-sample form then skipped every later sample)."""
    t0 = 7 * 10**9
    msgs = [js(t0 + k * MS, JOINTS, np.zeros(6)) for k in range(200)]
    stamps = [t0 + 2 * k * MS for k in range(100)]
    ctrl = [ControllerMessage(10**15 if k == 30 else s, s + 300_000, JOINTS,
                              (np.full(6, k * 1.0), np.zeros(6), np.zeros(6)),
                              (np.zeros(6), np.zeros(6), np.zeros(6)))
            for k, s in enumerate(stamps)]
    path = tmp_path / ("ctrl" + SUFFIX[fmt])
    write_messages(path, fmt, msgs, ctrl)
    got, rep = read(path)
    assert rep.skipped == {"desired: time-stamp glitch (stamped after a later sample)": 1}
    rel = got["t"] - 7.0
    late = (rel > 0.1) & (rel < 0.195)    # after the stray message (60 ms), before the end
    assert np.isfinite(got["desired_position"][late]).all()
