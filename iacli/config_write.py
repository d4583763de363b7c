"""A :class:`~iacli.config.Config` back to YAML (``iacli calibrate`` writes one).

:func:`dump_config` writes every section explicitly (no ``all:`` shortcuts), each joint
by name, intervals as ``[lo, hi]`` and exact values as numbers, floats in their shortest
round-trip form: ``load_config(dump_config(cfg))`` gives the same intervals. ``notes``
adds an end-of-line comment to a key path (``disturbance.arm_1_joint``,
``uncertainty.links.arm_6_link.mass``); ``header`` lines open the file as comments.
The URDF path is written relative to the output file.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

from iacli.config import INERTIA_KEYS, Config, Interval


def fnum(x: float) -> str:
    """Shortest round-trip float that YAML 1.1 reads as a float (``1.0e-05``, not ``1e-05``)."""
    if not math.isfinite(x):
        raise ValueError(f"not a finite number: {x!r}")
    if x == int(x) and abs(x) < 1e15:
        return f"{int(x)}.0" if x != 0 or math.copysign(1.0, x) > 0 else "-0.0"
    s = repr(float(x))
    if "e" in s:
        mant, exp = s.split("e")
        if "." not in mant:
            mant += ".0"
        sign = exp[0] if exp[0] in "+-" else "+"
        s = f"{mant}e{sign}{exp.lstrip('+-')}"
    return s


def fival(iv: Interval) -> str:
    return fnum(iv.lo) if iv.is_point else f"[{fnum(iv.lo)}, {fnum(iv.hi)}]"


def _q(s: str) -> str:
    """A YAML scalar for a name: plain when YAML reads it back as the same string, else
    double-quoted with every non-printable character escaped."""
    import yaml

    plain = bool(s) and all(c.isalnum() or c in "_-./" for c in s) and s[0] not in "-."
    if plain:
        try:
            plain = yaml.safe_load(s) == s
        except yaml.YAMLError:
            plain = False
    if plain:
        return s
    out = ['"']
    for ch in s:
        code = ord(ch)
        if ch in '"\\':
            out.append("\\" + ch)
        elif ch.isprintable() and ch not in "\x85\u2028\u2029\ufeff":
            out.append(ch)
        elif code <= 0xFF:
            out.append(f"\\x{code:02x}")
        elif code <= 0xFFFF:
            out.append(f"\\u{code:04x}")
        else:
            out.append(f"\\U{code:08x}")
    out.append('"')
    return "".join(out)


class _Writer:
    def __init__(self, notes: dict[str, str]) -> None:
        self.lines: list[str] = []
        self.notes = notes
        self.used: set[str] = set()

    def line(self, depth: int, text: str, key: str | None = None) -> None:
        note = self.notes.get(key or "")
        if note:
            self.used.add(key or "")
            text = f"{text}   # {note}"
        self.lines.append("  " * depth + text)

    def joint_map(self, depth: int, name: str, key: str, joints: Sequence[str],
                  values: Sequence[Interval]) -> None:
        self.line(depth, f"{name}:", key)
        for j, iv in zip(joints, values, strict=True):
            self.line(depth + 1, f"{_q(j)}: {fival(iv)}", f"{key}.{j}")


def _write_robot(w: _Writer, cfg: Config, path: Path) -> None:
    """The ``robot:`` section (the URDF path relative to the written file)."""
    joints = cfg.joints
    # the directory the file lands in: its own symlinks resolved, not the file's (a
    # symlinked file is replaced by the written one)
    rel = os.path.relpath(cfg.robot.urdf, Path(path).absolute().parent.resolve())
    w.line(0, "robot:")
    w.line(1, f"urdf: {_q(Path(rel).as_posix())}")
    w.line(1, "joints: [" + ", ".join(_q(j) for j in joints) + "]")
    # a mimic joint's lock follows from its leader's (and may not be written: it is refused)
    own = [(j, v) for j, v in cfg.robot.locked if cfg.urdf_info.joints[j].mimic is None]
    if own:
        w.line(1, "locked:")
        for j, v in own:
            w.line(2, f"{_q(j)}: {fnum(v)}")
    w.line(1, "gravity: [" + ", ".join(fnum(g) for g in cfg.robot.gravity) + "]")


def dump_config(cfg: Config, path: Path, *, header: Sequence[str] = (),
                notes: dict[str, str] | None = None) -> str:
    """YAML text of ``cfg`` as it would be written to ``path`` (module docstring)."""
    w = _Writer(notes or {})
    for h in header:
        w.lines.append(f"# {h}" if h else "#")
    if header:
        w.lines.append("")
    joints = cfg.joints
    _write_robot(w, cfg, path)
    lim = cfg.limits
    if any(x is not None for x in (lim.torque, lim.current, lim.velocity, lim.acceleration)):
        w.line(0, "limits:")
        for name in ("torque", "current", "velocity", "acceleration"):
            vals = getattr(lim, name)
            if vals is not None:
                w.joint_map(1, name, f"limits.{name}", joints, vals)
    t = cfg.terms
    w.line(0, "motors:")
    if t.torque_per_amp is not None:
        w.joint_map(1, "torque_per_amp", "motors.torque_per_amp", joints, t.torque_per_amp)
    w.joint_map(1, "rotor_inertia", "motors.rotor_inertia", joints, t.rotor_inertia)
    w.line(0, "friction:")
    for name in ("viscous", "coulomb", "coulomb_extra", "zero_velocity_band"):
        w.joint_map(1, name, f"friction.{name}", joints, getattr(t, name))
    w.joint_map(0, "disturbance", "disturbance", joints, t.disturbance)
    w.joint_map(0, "acceleration_error", "acceleration_error", joints, t.acceleration_error)
    if t.velocity_error:
        w.joint_map(0, "velocity_error", "velocity_error", joints, t.velocity_error)
    if cfg.links or cfg.payloads:
        w.line(0, "uncertainty:")
    if cfg.links:
        w.line(1, "links:")
        for lu in cfg.links:
            key = f"uncertainty.links.{lu.link}"
            w.line(2, f"{_q(lu.link)}:", key)
            w.line(3, f"mass: {fival(lu.mass)}", f"{key}.mass")
            w.line(3, "com: {" + ", ".join(f"{a}: {fival(c)}" for a, c in
                                           zip("xyz", lu.com_offset, strict=True)) + "}",
                   f"{key}.com")
            if lu.inertia_scale is not None:
                w.line(3, f"inertia: {{scale: {fival(lu.inertia_scale)}}}", f"{key}.inertia")
            else:
                assert lu.inertia_entries is not None
                w.line(3, "inertia: {" + ", ".join(
                    f"{k}: {fival(v)}" for k, v in zip(INERTIA_KEYS, lu.inertia_entries,
                                                       strict=True)) + "}", f"{key}.inertia")
    if cfg.payloads:
        w.line(1, "payload:")
        for p in cfg.payloads:
            key = f"uncertainty.payload.{p.name}"
            w.line(2, f"- name: {_q(p.name)}", key)
            w.line(2, f"  link: {_q(p.link)}")
            w.line(2, f"  mass: {fival(p.mass)}", f"{key}.mass")
            w.line(2, "  com: {" + ", ".join(f"{a}: {fival(c)}" for a, c in
                                             zip("xyz", p.com, strict=True)) + "}",
                   f"{key}.com")
            w.line(2, "  inertia: {" + ", ".join(
                f"{k}: {fival(v)}" for k, v in zip(INERTIA_KEYS, p.inertia, strict=True))
                + "}", f"{key}.inertia")
    tr = cfg.trajectory
    if tr is not None:
        w.line(0, "trajectory:")
        w.line(1, f"type: {tr.kind}")

        def pos(v: Sequence[float]) -> str:
            return "[" + ", ".join(fnum(x) for x in v) + "]"

        if tr.kind == "quintic":
            w.line(1, f"q0: {pos(tr.waypoints[0])}")
            w.line(1, f"qf: {pos(tr.waypoints[1])}")
            w.line(1, f"duration: {fnum(tr.durations[0])}")
        else:
            w.line(1, "waypoints:")
            for wp in tr.waypoints:
                w.line(2, f"- {pos(wp)}")
            w.line(1, "durations: " + pos(tr.durations))
        if tr.samples is not None:
            w.line(1, f"samples: {tr.samples}")
        else:
            assert tr.dt is not None
            w.line(1, f"dt: {fnum(tr.dt)}")
    d = cfg.detection
    w.line(0, "detection:")
    w.line(1, f"signal: {d.signal}")
    w.line(1, f"acceleration: {d.acceleration}")
    w.line(1, f"form: {d.form}")
    w.line(1, f"effort_timing: {d.effort_timing}")
    f = d.filter
    if f.kind == "none":
        w.line(1, "filter: {type: none}", "detection.filter")
    elif f.kind == "moving_average":
        assert f.window_s is not None
        w.line(1, f"filter: {{type: moving_average, window_s: {fnum(f.window_s)}}}",
               "detection.filter")
    else:
        assert f.cutoff_hz is not None
        w.line(1, f"filter: {{type: {f.kind}, order: {f.order}, cutoff_hz: "
               f"{fnum(f.cutoff_hz)}}}", "detection.filter")
    topics = []
    if d.joint_states_topic is not None:
        topics.append(f"joint_states: {_q(d.joint_states_topic)}")
    if d.controller_topic is not None:
        topics.append(f"controller: {_q(d.controller_topic) if d.controller_topic else 'none'}")
    if topics:
        w.line(1, "topics: {" + ", ".join(topics) + "}")
    w.line(1, f"time_source: {d.time_source}")
    w.line(1, f"merge_gap: {fnum(d.merge_gap)}")
    w.line(1, f"gap_factor: {fnum(d.gap_factor)}")
    if d.max_step is not None:
        w.line(1, f"max_step: {fnum(d.max_step)}")
    w.line(1, f"max_joint_age: {fnum(d.max_joint_age)}")
    unused = set(w.notes) - w.used
    if unused:
        raise ValueError(f"notes for unknown keys: {', '.join(sorted(unused))}")
    return "\n".join(w.lines) + "\n"
