"""``report.mcap`` of ``iacli detect``, laid out for Foxglove, and the Foxglove layout that
opens it (``foxglove-layout.json``).

Channels (JSON messages, ``jsonschema`` schemas, zstd-compressed chunks):

- ``/iacli/envelope`` (schema ``iacli.JointEnvelopes``), one message per kept sample:
  ``t`` (s, log time), ``sample`` (sample number in the log), ``collision`` (1 if any joint
  is outside), and under ``joints.<key>`` per joint ``signal``, ``lower``, ``upper``,
  ``nominal`` (filtered, absolute), ``residual`` (signal - nominal), ``band_lower``,
  ``band_upper`` (bounds - nominal) in the signal unit, ``outside`` (0/1). ``<key>`` is the
  joint name with characters other than letters, digits and ``_`` replaced by ``_`` (so a
  Plot panel path such as ``/iacli/envelope.joints.arm_1_joint.residual`` works).
- ``/iacli/events`` (``foxglove.Log``): one error-level line per event at its start.
- ``/joint_states`` (``foxglove.JointStates``): the logged joint positions (rad) at most
  every 20 ms, for a 3D panel with the robot's URDF.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from iacli import __version__
from iacli.detection.results import DetectedBlock, DetectionResult
from iacli.io.atomic import AtomicFile

ENVELOPE_TOPIC = "/iacli/envelope"
EVENTS_TOPIC = "/iacli/events"
JOINT_STATES_TOPIC = "/joint_states"
FIELDS = ("signal", "lower", "upper", "nominal", "residual", "band_lower", "band_upper")
"""The per-joint number fields of an envelope message, in this order (then ``outside``)."""
JOINT_STATES_PERIOD_S = 0.02

_TIME = {"type": "object", "properties": {"sec": {"type": "integer"},
                                          "nsec": {"type": "integer"}}}
_FOXGLOVE_LOG = {
    "title": "foxglove.Log", "type": "object",
    "properties": {
        "timestamp": _TIME,
        "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error"},
        "message": {"type": "string"}, "name": {"type": "string"},
        "file": {"type": "string"}, "line": {"type": "integer"},
    },
}
_FOXGLOVE_JOINT_STATES = {
    "title": "foxglove.JointStates", "type": "object",
    "properties": {
        "timestamp": _TIME,
        "joints": {"type": "array", "items": {
            "type": "object", "properties": {"name": {"type": "string"},
                                             "position": {"type": "number"}}}},
    },
}


def joint_keys(joints: tuple[str, ...]) -> tuple[str, ...]:
    """The field name of each joint in the envelope messages: the joint name with
    characters other than ASCII letters, digits and ``_`` replaced by ``_``, ``j_`` in
    front of a leading digit, ``_2``, ``_3``, ... after a name already taken."""
    used: set[str] = set()
    keys = []
    for name in joints:
        key = re.sub(r"[^A-Za-z0-9_]", "_", name) or "joint"
        if key[0].isdigit():
            key = "j_" + key
        base, k = key, 1
        while key in used:
            k += 1
            key = f"{base}_{k}"
        used.add(key)
        keys.append(key)
    return tuple(keys)


def _ns(t: float) -> int:
    """Log time in ns for a time stamp in s (clamped to MCAP's unsigned 64-bit range)."""
    if not np.isfinite(t):
        return 0 if t < 0 else 2**64 - 1
    return int(min(max(round(t * 1e9), 0), 2**64 - 1))


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 10**9, "nsec": ns % 10**9}


class McapReport:
    """``report.mcap`` (see the module doc), fed block by block; :meth:`close` adds the
    events and completes the file (written under a temporary name, renamed at the end)."""

    def __init__(self, path: Path, joints: tuple[str, ...], unit: str) -> None:
        from mcap.writer import CompressionType, Writer

        self.f = AtomicFile(path, "wb")
        self.w = Writer(self.f.fh, compression=CompressionType.ZSTD)
        self.w.start(profile="", library=f"iacli {__version__}")
        self.joints = joints
        self.keys = joint_keys(joints)
        num = {"type": "number"}
        per_joint = {"type": "object", "properties": {
            **{f: {**num, "description": f"{f} ({unit})"} for f in FIELDS},
            "outside": {"type": "integer", "description": "1: outside the envelope"}}}
        env_schema = self.w.register_schema(
            name="iacli.JointEnvelopes", encoding="jsonschema",
            data=json.dumps({
                "title": f"iacli.JointEnvelopes ({unit})", "type": "object",
                "properties": {
                    "t": {**num, "description": "log time (s)"},
                    "sample": {"type": "integer", "description": "sample number in the log"},
                    "collision": {"type": "integer",
                                  "description": "1: some joint is outside its envelope"},
                    "joints": {"type": "object", "properties": {
                        k: {**per_joint, "description": f"joint {name}"}
                        for k, name in zip(self.keys, joints, strict=True)}}}}).encode())
        log_schema = self.w.register_schema(
            name="foxglove.Log", encoding="jsonschema", data=json.dumps(_FOXGLOVE_LOG).encode())
        js_schema = self.w.register_schema(
            name="foxglove.JointStates", encoding="jsonschema",
            data=json.dumps(_FOXGLOVE_JOINT_STATES).encode())
        self.env_ch = self.w.register_channel(ENVELOPE_TOPIC, "json", env_schema)
        self.log_ch = self.w.register_channel(EVENTS_TOPIC, "json", log_schema)
        self.js_ch = self.w.register_channel(JOINT_STATES_TOPIC, "json", js_schema)
        joint_tmpl = ",".join(
            f"{json.dumps(k)}:{{" + ",".join(f'"{f}":%.7g' for f in FIELDS) + ',"outside":%d}'
            for k in self.keys)
        self._tmpl = '{"t":%.9f,"sample":%d,"collision":%d,"joints":{' + joint_tmpl + "}}"
        self.seq = 0
        self.messages = 0
        self._js_next = -np.inf

    def push(self, b: DetectedBlock) -> None:
        n = len(self.joints)
        out = b.excess > 0
        cols = np.empty((len(b.t), n, len(FIELDS) + 1))
        for i, arr in enumerate((b.signal, b.lower, b.upper, b.c0, b.signal - b.c0,
                                 b.lower - b.c0, b.upper - b.c0, out)):
            cols[:, :, i] = arr
        rows = cols.reshape(len(b.t), -1)
        finite = np.all(np.isfinite(rows), axis=1) & np.isfinite(b.t)
        collide = np.any(out, axis=1)
        for k in range(len(b.t)):
            t = float(b.t[k])
            ns = _ns(t)
            if finite[k]:
                data = self._tmpl % (t, int(b.index[k]), int(collide[k]), *rows[k].tolist())
            else:
                data = self._json_row(t, int(b.index[k]), bool(collide[k]), rows[k])
            self.w.add_message(self.env_ch, log_time=ns, publish_time=ns,
                               data=data.encode(), sequence=self.seq)
            self.seq += 1
            self.messages += 1
            if b.q is not None and t >= self._js_next - 1e-6:    # 1 us: rounding of t
                self._js_next = t + JOINT_STATES_PERIOD_S
                js = {"timestamp": _stamp(ns),
                      "joints": [{"name": j, "position": float(v)}
                                 for j, v in zip(self.joints, b.q[k], strict=True)]}
                self.w.add_message(self.js_ch, log_time=ns, publish_time=ns,
                                   data=json.dumps(js).encode())

    def _json_row(self, t: float, index: int, collide: bool, row: NDArray[np.float64]) -> str:
        """A message with a non-finite value (``null`` in JSON)."""
        m = len(FIELDS) + 1
        joints = {}
        for j, key in enumerate(self.keys):
            vals = row[j * m:(j + 1) * m]
            joints[key] = {**{f: (float(v) if np.isfinite(v) else None)
                              for f, v in zip(FIELDS, vals[:-1], strict=True)},
                           "outside": int(vals[-1])}
        return json.dumps({"t": t if np.isfinite(t) else None, "sample": index,
                           "collision": int(collide), "joints": joints})

    def close(self, result: DetectionResult) -> None:
        for e in result.events:
            ns = _ns(e.t_start)
            peaks = ", ".join(f"{p.joint} {p.excess:.3g} {result.unit_label} "
                              f"({100 * p.relative:.0f} % of width)" for p in e.peaks.values())
            msg = {"timestamp": _stamp(ns), "level": 4,
                   "message": f"collision {e.t_start:.3f}-{e.t_end:.3f} s: {peaks}",
                   "name": "iacli.detect", "file": result.path, "line": 0}
            self.w.add_message(self.log_ch, log_time=ns, publish_time=ns,
                               data=json.dumps(msg).encode())
        self.w.finish()  # type: ignore[no-untyped-call]
        self.f.commit()

    def abort(self) -> None:
        self.f.abort()


def _stack(ids: list[str], direction: str = "column") -> Any:
    """A Foxglove mosaic splitting ``ids`` evenly along ``direction``."""
    if len(ids) == 1:
        return ids[0]
    half = len(ids) // 2
    return {"first": _stack(ids[:half], direction), "second": _stack(ids[half:], direction),
            "direction": direction, "splitPercentage": 100.0 * half / len(ids)}


def _plot(title: str, paths: list[tuple[str, str]]) -> dict[str, Any]:
    return {"title": title, "paths": [{"value": v, "label": label, "enabled": True,
                                       "timestampMethod": "receiveTime"}
                                      for v, label in paths],
            "showLegend": True, "legendDisplay": "floating", "showXAxisLabels": True,
            "showYAxisLabels": True, "isSynced": True, "xAxisVal": "timestamp"}


def foxglove_layout(joints: tuple[str, ...], unit_label: str,
                    urdf: Path | None = None) -> dict[str, Any]:
    """A Foxglove layout for a detect ``report.mcap``: a tab panel with, per joint, a Plot
    of the residual against the guaranteed band ("residual" tab) and one of the signal, its
    envelope and the nominal model ("absolute" tab); a Log panel of ``/iacli/events``, a
    Plot of ``/iacli/envelope.collision``, and a 3D panel with a URDF layer (``urdf``) driven
    by ``/joint_states``."""
    keys = joint_keys(joints)
    config: dict[str, Any] = {}
    tabs = []
    for tab, fields in (("residual", ("residual", "band_lower", "band_upper")),
                        ("absolute", ("signal", "lower", "upper", "nominal"))):
        ids = []
        for i, (key, name) in enumerate(zip(keys, joints, strict=True)):
            pid = f"Plot!{tab[:3]}{i}"
            config[pid] = _plot(f"{name}: {tab} [{unit_label}]",
                                [(f"{ENVELOPE_TOPIC}.joints.{key}.{f}", f) for f in fields])
            ids.append(pid)
        tabs.append({"title": tab, "layout": _stack(ids)})
    config["Tab!joints"] = {"activeTabIdx": 0, "tabs": tabs}
    config["Plot!collision"] = _plot("collision (1: outside)",
                                     [(f"{ENVELOPE_TOPIC}.collision", "collision")])
    config["RosOut!events"] = {"searchTerms": [], "minLogLevel": 1,
                               "topicToRender": EVENTS_TOPIC}
    config["3D!robot"] = {"followMode": "follow-pose", "layers": {
        "urdf": {"layerId": "foxglove.Urdf", "instanceId": "urdf", "label": "robot",
                 "sourceType": "filePath", "filePath": "" if urdf is None else str(urdf),
                 "controlMode": "jointStates", "jointStateTopic": JOINT_STATES_TOPIC,
                 "visible": True}}}
    side = {"first": "3D!robot", "second": {"first": "Plot!collision",
                                            "second": "RosOut!events",
                                            "direction": "column", "splitPercentage": 40},
            "direction": "column", "splitPercentage": 50}
    return {"configById": config, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0},
            "layout": {"first": "Tab!joints", "second": side, "direction": "row",
                       "splitPercentage": 68}}
