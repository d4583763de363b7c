"""Stream code shared by every reader: hygiene, joining by name, desired values, topics.

- :class:`~iacli.logs.hygiene.Hygiene` (its own module): raw sample blocks -> clean chunks.
- :class:`JointMerger`: JointState message runs -> samples in the configured joint order
  (join by name, subsets of joints per message, docs/logs.md "joining by name").
- :class:`DesiredStream`: controller-state messages -> desired values interpolated onto the
  measured times, streaming.
- :func:`select_topics`: the JointState / controller topics of a bag, or a LogError.

Times: ``t`` in s as float64 (absolute ROS times keep ~0.24 us resolution); bag stamps are
handled as int ns until a sample is emitted.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from iacli.errors import LogError
from iacli.logs.base import FIELDS, FloatArray, LogChunk, LogReport, LogSpec
from iacli.logs.codec import Run
from iacli.logs.hygiene import WARMUP_STEPS, Block, glitch_mask

log = logging.getLogger(__name__)

IntArray = NDArray[np.int64]
DESIRED_FIELDS: tuple[str, ...] = FIELDS[3:]
_NS = 1_000_000_000


def one_line(exc: BaseException) -> str:
    """An exception as one short line (type name when the message is empty)."""
    text = " ".join(str(exc).split())
    return text[:300] if text else type(exc).__name__


def seconds(ns: IntArray) -> FloatArray:
    """int ns (T,) -> float s (T,), exact to the float64 resolution."""
    ns = np.asarray(ns, dtype=np.int64)
    return (ns // _NS).astype(np.float64) + (ns % _NS).astype(np.float64) * 1e-9


# -- joining JointState messages by name --------------------------------------------------

@dataclass(frozen=True)
class _Map:
    src: IntArray  # message column of each mapped configured joint
    dst: IntArray  # configured index of each mapped joint
    full: bool  # all configured joints present
    clock: bool  # the first configured joint is present
    full_src: IntArray | None  # src in configured order when full


class JointMerger:
    """JointState runs -> sample blocks in the configured joint order.

    Rule (docs/logs.md): consecutive messages with the same stamp and disjoint joints form
    one group. A group that contains the first configured joint (the "clock" joint) is a
    sample at its stamp; each configured joint takes its value from the group or, if
    absent there, its latest earlier value when that is at most ``max_joint_age`` old.
    Otherwise the group is skipped as "missing joints". Groups without the clock joint only
    update the latest values. Messages that carry every configured joint (the usual case)
    are handled as whole runs with numpy.
    """

    def __init__(self, spec: LogSpec, report: LogReport) -> None:
        self.joints = spec.joints
        self.n = len(spec.joints)
        self.index = {j: k for k, j in enumerate(spec.joints)}
        self.report = report
        self.header = spec.time_source == "header"
        self.max_age = round(spec.max_joint_age * _NS)
        self._maps: dict[tuple[str, ...], _Map] = {}
        self.extra: set[str] = set()
        self.zero_stamps = 0
        n = self.n
        self.s_pos = np.full(n, np.nan)
        self.s_vel = np.full(n, np.nan)
        self.s_eff = np.full(n, np.nan)
        self.s_t = np.full(n, np.iinfo(np.int64).min // 2, dtype=np.int64)
        self.s_noeff = np.zeros(n, dtype=bool)
        self.s_seen = np.zeros(n, dtype=bool)
        self._g_t: int | None = None  # pending group: stamp, joints, clock, message number
        self._g_joints = np.zeros(n, dtype=bool)
        self._g_clock = False
        self._g_no = 0
        self._rows: list[tuple[int, FloatArray, FloatArray, FloatArray, int]] = []
        self._out: list[Block] = []
        self.seen_joints: set[str] = set()

    def _map(self, names: tuple[str, ...]) -> _Map:
        m = self._maps.get(names)
        if m is None:
            src, dst = [], []
            done: set[str] = set()
            for i, name in enumerate(names):
                if name in done:
                    continue
                done.add(name)
                k = self.index.get(name)
                if k is None:
                    self.extra.add(name)
                else:
                    src.append(i)
                    dst.append(k)
            self.seen_joints.update(names)
            full = len(dst) == self.n
            order = np.argsort(dst)
            m = _Map(np.array(src, np.int64), np.array(dst, np.int64), full, 0 in dst,
                     np.array(src, np.int64)[order] if full else None)
            self._maps[names] = m
        return m

    def _times(self, run: Run) -> IntArray:
        if not self.header:
            return run.log_ns
        zero = run.stamp_ns == 0
        if zero.any():
            self.zero_stamps += int(zero.sum())
            return np.where(zero, run.log_ns, run.stamp_ns)
        return run.stamp_ns

    def push(self, run: Run) -> None:
        """Add one run of messages."""
        k = len(run.names)
        pos, vel, eff = run.position, run.velocity, run.effort
        bad = ""
        if pos.shape[1] != k:
            bad = "JointState without positions" if pos.shape[1] == 0 else \
                "malformed JointState (position and name counts differ)"
        elif vel.shape[1] not in (0, k) or eff.shape[1] not in (0, k):
            bad = "malformed JointState (velocity/effort and name counts differ)"
        t = self._times(run)
        if bad:
            self.report.skip(bad, len(run), (float(seconds(t[:1])[0]), int(run.msg_no[0])))
            return
        m = self._map(run.names)
        if not len(m.dst):
            return
        if m.full and m.full_src is not None:
            self._close()
            self._flush_rows()
            src = m.full_src
            if eff.shape[1] == 0:
                self.report.skip("JointState without effort", len(run),
                                 (float(seconds(t[:1])[0]), int(run.msg_no[0])))
                return
            p = pos[:, src]
            v = vel[:, src] if vel.shape[1] else np.full((len(run), self.n), np.nan)
            e = eff[:, src]
            self._out.append(Block(seconds(t), p, v, e, run.msg_no.copy()))
            self.s_pos[:], self.s_vel[:], self.s_eff[:] = p[-1], v[-1], e[-1]
            self.s_t[:] = t[-1]
            self.s_noeff[:] = False
            self.s_seen[:] = True
            return
        src, dst = m.src, m.dst
        for i in range(len(run)):
            ti = int(t[i])
            if self._g_t is not None and (ti != self._g_t or self._g_joints[dst].any()):
                self._close()
            if self._g_t is None:
                self._g_t, self._g_no, self._g_clock = ti, int(run.msg_no[i]), False
                self._g_joints[:] = False
            self.s_pos[dst] = pos[i, src]
            self.s_vel[dst] = vel[i, src] if vel.shape[1] else np.nan
            if eff.shape[1]:
                self.s_eff[dst] = eff[i, src]
                self.s_noeff[dst] = False
            else:
                self.s_eff[dst] = np.nan
                self.s_noeff[dst] = True
            self.s_t[dst] = ti
            self.s_seen[dst] = True
            self._g_joints[dst] = True
            self._g_clock = self._g_clock or m.clock

    def _close(self) -> None:
        """Close the pending group (emit a sample if it carries the clock joint)."""
        if self._g_t is None:
            return
        t, no = self._g_t, self._g_no
        self._g_t = None
        if not self._g_clock:
            return
        if not self.s_seen.all() or (t - self.s_t > self.max_age).any():
            self.report.skip("missing joints", 1, (float(seconds(np.array([t]))[0]), no))
            return
        if self.s_noeff.any():
            self.report.skip("JointState without effort", 1,
                             (float(seconds(np.array([t]))[0]), no))
            return
        self._rows.append((t, self.s_pos.copy(), self.s_vel.copy(), self.s_eff.copy(), no))

    def _flush_rows(self) -> None:
        if not self._rows:
            return
        r = self._rows
        self._out.append(Block(seconds(np.array([x[0] for x in r], np.int64)),
                               np.array([x[1] for x in r]), np.array([x[2] for x in r]),
                               np.array([x[3] for x in r]), np.array([x[4] for x in r],
                                                                      np.int64)))
        self._rows = []

    def take(self, final: bool = False) -> list[Block]:
        """Blocks completed so far (``final``: also close the pending group)."""
        if final:
            self._close()
        self._flush_rows()
        out, self._out = self._out, []
        return out

    def finish_report(self) -> None:
        """Add the merger's warnings (extra joints, zero stamps) to the report."""
        if self.extra:
            self.report.warnings.append("ignored joints not in the configuration: "
                                        + ", ".join(sorted(self.extra)))
        if self.zero_stamps:
            self.report.warnings.append(f"{self.zero_stamps} JointState messages have a zero "
                                        "header stamp: used their log time")


def check_joints(path: str, spec: LogSpec, have: Sequence[str], what: str = "file") -> None:
    """LogError when a configured joint is absent from ``have`` (names the joints)."""
    missing = [j for j in spec.joints if j not in set(have)]
    if missing:
        shown = ", ".join(have[:12]) + (" ..." if len(have) > 12 else "") if have else "none"
        raise LogError(f"{path}: configured joint(s) {', '.join(missing)} not in the {what} "
                       f"(it has: {shown})")


# -- desired values -----------------------------------------------------------------------

class DesiredStream:
    """Desired values from controller-state runs, interpolated onto measured times.

    ``source`` yields :class:`~iacli.logs.codec.Run` blocks of controller messages in file
    order (``position, velocity, effort`` = desired positions, velocities,
    accelerations). Linear interpolation between the two desired samples that bracket a
    measured time; NaN before the first and after the last desired sample and across a
    desired-stream gap (step > ``gap_factor`` times the median desired step). Only the
    desired samples around the current chunk are held.
    """

    def __init__(self, source: Iterator[Run], spec: LogSpec, report: LogReport,
                 fields: Sequence[str]) -> None:
        self.source = source
        self.joints = spec.joints
        self.index = {j: k for k, j in enumerate(spec.joints)}
        self.n = len(spec.joints)
        self.header = spec.time_source == "header"
        self.report = report
        self.fields = tuple(fields)
        self.gap_factor = spec.gap_factor
        self._td: FloatArray = np.empty(0)
        self._vd: FloatArray = np.empty((0, 3, self.n))
        self._new_t: list[FloatArray] = []  # pulled, not yet merged into _td / _vd
        self._new_v: list[FloatArray] = []
        self._held = 0  # desired samples in _td and the _new lists
        self._done = False
        self._last = -np.inf
        self._limit: float | None = None
        self._maps: dict[tuple[str, ...], tuple[IntArray, IntArray]] = {}
        self.uncovered: set[str] = set()

    def _pull(self) -> None:
        try:
            run = next(self.source)
        except StopIteration:
            self._done = True
            return
        t_ns = np.where(run.stamp_ns != 0, run.stamp_ns, run.log_ns) if self.header \
            else run.log_ns
        t = seconds(t_ns)
        keep = np.isfinite(t)
        glitch = glitch_mask(t, self._last, np.zeros(0))    # a stray stamp drops itself
        tt = np.where(glitch, -np.inf, t)
        prev = np.maximum.accumulate(np.concatenate(([self._last], tt)))[:-1]
        for bad, reason in ((glitch, "desired: time-stamp glitch (stamped after a later "
                                     "sample)"),
                            (~glitch & (t == prev), "desired: duplicate stamp"),
                            (~glitch & (t < prev), "desired: non-monotonic stamp")):
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                self.report.skip(reason, int(bad.sum()), (float(t[k]), int(run.msg_no[k])))
                keep &= ~bad
        if not keep.any():
            return
        names = run.names
        mp = self._maps.get(names)
        if mp is None:
            src = [i for i, nm in enumerate(names) if nm in self.index]
            mp = (np.array(src, np.int64), np.array([self.index[names[i]] for i in src],
                                                    np.int64))
            self._maps[names] = mp
            self.uncovered.update(j for j in self.joints if j not in names)
        vals = np.full((int(keep.sum()), 3, self.n), np.nan)
        for r, arr in enumerate((run.position, run.velocity, run.effort)):
            if arr.shape[1] == len(names) and len(mp[0]):
                vals[:, r, mp[1]] = arr[keep][:, mp[0]]
        self._last = float(t[keep][-1])
        self._new_t.append(t[keep])
        self._new_v.append(vals)
        self._held += len(vals)

    def fill(self, chunk: LogChunk) -> LogChunk:
        """``chunk`` with its desired fields set (NaN where not covered)."""
        tm = chunk.t
        if len(tm) == 0:
            return chunk
        end = tm[-1]
        while not self._done and (not self._held or self._last < end
                                  or (self._limit is None and self._held <= WARMUP_STEPS)):
            self._pull()
        if self._new_t:
            self._td = np.concatenate([self._td, *self._new_t])
            self._vd = np.concatenate([self._vd, *self._new_v])
            self._new_t, self._new_v = [], []
        out = np.full((len(tm), 3, self.n), np.nan)
        td, vd = self._td, self._vd
        if len(td):
            if self._limit is None:
                steps = np.diff(td)
                self._limit = self.gap_factor * float(np.median(steps)) if len(steps) else 0.0
            idx = np.searchsorted(td, tm, side="right") - 1
            exact = (idx >= 0) & (td[np.maximum(idx, 0)] == tm)
            out[exact] = vd[idx[exact]]
            inner = (idx >= 0) & (idx < len(td) - 1) & ~exact
            if inner.any():
                i0 = idx[inner]
                span = td[i0 + 1] - td[i0]
                w = ((tm[inner] - td[i0]) / span)[:, None, None]
                val = vd[i0] * (1 - w) + vd[i0 + 1] * w
                val[span > self._limit] = np.nan
                out[inner] = val
            keep = max(int(np.searchsorted(td, end, side="right")) - 1, 0)
            self._td, self._vd = td[keep:], vd[keep:]
            self._held = len(self._td)
        vals = {f: out[:, k, :] for k, f in enumerate(DESIRED_FIELDS) if f in self.fields}
        return replace(chunk, desired_position=vals.get("desired_position"),
                       desired_velocity=vals.get("desired_velocity"),
                       desired_acceleration=vals.get("desired_acceleration"))

    def finish_report(self) -> None:
        if self.uncovered:
            self.report.warnings.append("controller state lacks joint(s) "
                                        + ", ".join(sorted(self.uncovered))
                                        + ": their desired values are NaN")


# -- topics -------------------------------------------------------------------------------

def select_topics(path: str, spec: LogSpec, topics: Sequence[tuple[str, str]],
                  joint_names: Callable[[str], Sequence[str] | None]) -> tuple[str, str | None]:
    """Choose the JointState and controller-state topics of a bag.

    ``topics``: (topic, normalised message type) of the file. ``joint_names(topic)``: the
    joint names of the first controller message on ``topic`` (for choosing among several
    controllers). Returns (joint_states_topic, controller_topic or None).
    """
    from iacli.logs.msgdefs import CONTROLLER_STATE, JOINT_STATE

    types: dict[str, set[str]] = {}
    for topic, typ in topics:
        types.setdefault(topic, set()).add(typ)

    def listing() -> str:
        if not types:
            return "the file has no topics"
        items = [f"{t} ({', '.join(sorted(ty))})" for t, ty in sorted(types.items())]
        return "topics: " + ", ".join(items[:20]) + (" ..." if len(items) > 20 else "")

    js = sorted(t for t, ty in types.items() if JOINT_STATE in ty)
    want = spec.joint_states_topic
    if want:
        if want not in types:
            raise LogError(f"{path}: no topic {want!r} (joint_states_topic); {listing()}")
        if JOINT_STATE not in types[want]:
            raise LogError(f"{path}: topic {want!r} is {', '.join(sorted(types[want]))}, not "
                           f"sensor_msgs/msg/JointState; {listing()}")
        js_topic = want
    elif "/joint_states" in js:
        js_topic = "/joint_states"
    elif len(js) == 1:
        js_topic = js[0]
    elif not js:
        raise LogError(f"{path}: no sensor_msgs/JointState topic; {listing()}")
    else:
        raise LogError(f"{path}: several JointState topics ({', '.join(js)}) and none is "
                       "/joint_states; set detection.joint_states_topic")

    ctrl = spec.controller_topic
    if ctrl == "":
        return js_topic, None
    if ctrl is not None:
        if ctrl not in types:
            raise LogError(f"{path}: no topic {ctrl!r} (controller_topic); {listing()}")
        if CONTROLLER_STATE not in types[ctrl]:
            raise LogError(f"{path}: topic {ctrl!r} is {', '.join(sorted(types[ctrl]))}, not "
                           f"{CONTROLLER_STATE}; {listing()}")
        return js_topic, ctrl
    cands = sorted(t for t, ty in types.items() if CONTROLLER_STATE in ty
                   and (t.endswith("/controller_state") or t.endswith("/state")))
    if not cands:
        return js_topic, None
    if len(cands) == 1:
        return js_topic, cands[0]
    want_j = set(spec.joints)

    def score(topic: str) -> tuple[int, int, str]:
        names = joint_names(topic) or ()
        return (-len(want_j.intersection(names)),
                0 if topic.endswith("/controller_state") else 1, topic)

    best = min(cands, key=score)
    log.info("controller topic %s chosen among %s", best, cands)
    return js_topic, best
