"""Configuration YAML -> the frozen dataclasses of :mod:`iacli.config.schema`, validated
with key paths.

One YAML file describes one robot set-up: the URDF, the actuated joints, actuator limits,
motor and friction terms and the barycentric parameter box. Every key is documented with
its unit in ``docs/config.md``. Paths are relative to the YAML file.

A *per-joint map* is ``{joint: value}`` with ``all:`` as the default for joints not
named; a *value* is a number (exact) or ``[lo, hi]`` (an interval). Errors are raised as
:class:`~iacli.errors.ConfigError` with the message ``FILE: key.path: what is wrong``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import replace
from fractions import Fraction
from pathlib import Path
from typing import Any

from iacli.config.schema import (
    INERTIA_KEYS,
    Config,
    DetectionSpec,
    FilterSpec,
    Interval,
    JointTerms,
    Limits,
    LinkUncertainty,
    Payload,
    RobotConfig,
    TrajectorySpec,
)
from iacli.dynamics.interval import exact_down, exact_up
from iacli.dynamics.urdf import UrdfInfo, lock_mimics, read_urdf
from iacli.errors import ConfigError, ModelError
from iacli.io.yamlsafe import read_yaml_file

_FLOAT_RE = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)$")
"""Numbers in exponent form without a dot, which YAML 1.1 loads as strings."""


class _Ctx:
    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, what: str) -> ConfigError:
        return ConfigError(f"{self.path}: {key}: {what}" if key else f"{self.path}: {what}")

    def mapping(self, obj: Any, key: str, allowed: tuple[str, ...] | None = None) -> dict[str, Any]:
        if obj is None:
            return {}
        if not isinstance(obj, Mapping):
            raise self.fail(key, f"expected a mapping, got {type(obj).__name__}")
        out = {str(k): v for k, v in obj.items()}
        if allowed is not None:
            for k in out:
                if k not in allowed:
                    raise self.fail(_join(key, k), f"unknown key (allowed: {', '.join(allowed)})")
        return out

    def number(self, obj: Any, key: str) -> float:
        if isinstance(obj, str) and _FLOAT_RE.match(obj.strip()):
            obj = float(obj)  # YAML 1.1 reads 1e-3 (no dot) as a string
        if isinstance(obj, bool) or not isinstance(obj, (int, float)):
            raise self.fail(key, f"expected a number, got {obj!r}")
        try:
            v = float(obj)
        except OverflowError:
            raise self.fail(key, f"must be finite, got {obj!r}") from None
        if not math.isfinite(v):
            raise self.fail(key, f"must be finite, got {obj!r}")
        return v

    def interval(self, obj: Any, key: str) -> Interval:
        if isinstance(obj, str) and _FLOAT_RE.match(obj.strip()):
            obj = float(obj)
        if isinstance(obj, (list, tuple)):
            if len(obj) != 2:
                raise self.fail(key, f"expected a number or [lo, hi], got a list of {len(obj)}")
            lo = self.number(obj[0], key)
            hi = self.number(obj[1], key)
            if lo > hi:
                raise self.fail(key, f"lo > hi ({lo:g} > {hi:g})")
            return Interval(lo, hi)
        if isinstance(obj, bool) or not isinstance(obj, (int, float)):
            raise self.fail(key, f"expected a number or [lo, hi], got {obj!r}")
        v = self.number(obj, key)
        return Interval(v, v)


def _join(a: str, b: str) -> str:
    return f"{a}.{b}" if a else b


def _nonneg(ctx: _Ctx, iv: Interval, key: str, what: str = "must be >= 0") -> Interval:
    if iv.lo < 0:
        raise ctx.fail(key, f"{what}, got {iv}")
    return iv


def _joint_map(
    ctx: _Ctx, obj: Any, key: str, joints: tuple[str, ...], info: UrdfInfo,
    default: tuple[Interval, ...] | None, *, nonneg: bool = False, positive: bool = False,
) -> tuple[Interval, ...] | None:
    """Parse a per-joint map into a tuple in configured-joint order."""
    if obj is None:
        return default
    m = ctx.mapping(obj, key)
    base: Interval | None = None
    if "all" in m:
        base = ctx.interval(m["all"], _join(key, "all"))
    out: list[Interval | None] = [base] * len(joints) if base is not None else (
        list(default) if default is not None else [None] * len(joints))
    for name, val in m.items():
        if name == "all":
            continue
        k = _join(key, name)
        if name not in joints:
            if name in info.joints:
                raise ctx.fail(k, f"joint {name!r} is not actuated (not in robot.joints)")
            raise ctx.fail(k, f"unknown joint {name!r} (not in {info.path.name})")
        out[joints.index(name)] = ctx.interval(val, k)
    missing = [j for j, v in zip(joints, out, strict=False) if v is None]
    if missing:
        raise ctx.fail(key, f"no value for joint(s) {', '.join(missing)} (add them or `all:`)")
    result = tuple(v for v in out if v is not None)
    for j, iv in zip(joints, result, strict=False):
        if positive and iv.lo <= 0:
            raise ctx.fail(_join(key, j), f"must be > 0, got {iv}")
        if nonneg:
            _nonneg(ctx, iv, _join(key, j))
    return result


def _xyz(ctx: _Ctx, obj: Any, key: str) -> tuple[Interval, Interval, Interval]:
    m = ctx.mapping(obj, key, ("x", "y", "z"))
    x, y, z = (ctx.interval(m.get(a, 0.0), _join(key, a)) for a in ("x", "y", "z"))
    return (x, y, z)


def _inertia_entries(
    ctx: _Ctx, m: dict[str, Any], key: str, default: tuple[float, ...]
) -> tuple[Interval, ...]:
    out = []
    for k, d in zip(INERTIA_KEYS, default, strict=False):
        out.append(ctx.interval(m.get(k, d), _join(key, k)))
    return tuple(out)


def _urdf_ic_entries(info: UrdfInfo, link: str) -> tuple[float, ...]:
    inert = info.links[link]
    if inert is None:
        return (0.0,) * 6
    i = inert.inertia
    return (i[0, 0], i[0, 1], i[1, 1], i[0, 2], i[1, 2], i[2, 2])


def _link_uncertainty(
    ctx: _Ctx, link: str, obj: Any, key: str, info: UrdfInfo
) -> LinkUncertainty:
    m = ctx.mapping(obj, key, ("mass", "com", "inertia"))
    inert = info.links[link]
    urdf_mass = inert.mass if inert is not None else 0.0
    mkey = _join(key, "mass")
    if "mass" not in m:
        mass = Interval(urdf_mass, urdf_mass)
    elif isinstance(m["mass"], Mapping):
        mm = ctx.mapping(m["mass"], mkey, ("scale",))
        if "scale" not in mm:
            raise ctx.fail(mkey, "expected a number, [lo, hi] or {scale: ...}")
        s = _nonneg(ctx, ctx.interval(mm["scale"], _join(mkey, "scale")),
                    _join(mkey, "scale"), "scale must be >= 0")
        # outward: the derived endpoints must not shrink the declared box
        mass = Interval(exact_down(Fraction(s.lo) * Fraction(urdf_mass)),
                        exact_up(Fraction(s.hi) * Fraction(urdf_mass)))
    else:
        mass = ctx.interval(m["mass"], mkey)
    _nonneg(ctx, mass, mkey, "negative mass")
    com = _xyz(ctx, m.get("com"), _join(key, "com"))
    ikey = _join(key, "inertia")
    scale: Interval | None = None
    entries: tuple[Interval, ...] | None = None
    if "inertia" in m:
        im = ctx.mapping(m["inertia"], ikey, ("scale", *INERTIA_KEYS))
        if "scale" in im:
            if len(im) > 1:
                raise ctx.fail(ikey, "give either scale or absolute entries, not both")
            scale = _nonneg(ctx, ctx.interval(im["scale"], _join(ikey, "scale")),
                            _join(ikey, "scale"), "scale must be >= 0")
        else:
            entries = _inertia_entries(ctx, im, ikey, _urdf_ic_entries(info, link))
    if scale is None and entries is None:
        scale = Interval(1.0, 1.0)
    return LinkUncertainty(link, mass, com, scale, entries)


def _payloads(ctx: _Ctx, obj: Any, key: str, info: UrdfInfo) -> tuple[Payload, ...]:
    if obj is None:
        return ()
    items = obj if isinstance(obj, list) else [obj]
    out: list[Payload] = []
    for idx, it in enumerate(items):
        k = f"{key}[{idx}]" if isinstance(obj, list) else key
        m = ctx.mapping(it, k, ("name", "link", "mass", "com", "inertia"))
        link = m.get("link")
        if not isinstance(link, str):
            raise ctx.fail(_join(k, "link"), "missing (the URDF link the payload is fixed to)")
        if link not in info.links:
            raise ctx.fail(_join(k, "link"), f"unknown link {link!r} (not in {info.path.name})")
        if "mass" not in m:
            raise ctx.fail(_join(k, "mass"), "missing")
        mass = _nonneg(ctx, ctx.interval(m["mass"], _join(k, "mass")), _join(k, "mass"),
                       "negative mass")
        com = _xyz(ctx, m.get("com"), _join(k, "com"))
        ikey = _join(k, "inertia")
        im = ctx.mapping(m.get("inertia"), ikey, INERTIA_KEYS)
        inertia = _inertia_entries(ctx, im, ikey, (0.0,) * 6)
        name = str(m.get("name", f"payload{idx}" if isinstance(obj, list) else "payload"))
        if any(p.name == name for p in out):
            raise ctx.fail(_join(k, "name"), f"payload name {name!r} is used twice")
        if name in info.links:
            raise ctx.fail(_join(k, "name"), f"payload name {name!r} is a link of "
                           f"{info.path.name}: choose another name")
        out.append(Payload(name, link, mass, com, inertia))
    return tuple(out)


TOP_KEYS = ("robot", "limits", "motors", "friction", "disturbance", "acceleration_error",
            "velocity_error", "uncertainty", "trajectory", "detection")


def _choice(ctx: _Ctx, m: dict[str, Any], key: str, full: str, allowed: tuple[str, ...],
            default: str) -> str:
    v = m.get(key, default)
    if v not in allowed:
        raise ctx.fail(full, f"expected one of {', '.join(allowed)}, got {v!r}")
    return str(v)


def _positive(ctx: _Ctx, obj: Any, key: str) -> float:
    v = ctx.number(obj, key)
    if v <= 0:
        raise ctx.fail(key, f"must be > 0, got {v:g}")
    return v


def _filter(ctx: _Ctx, obj: Any) -> FilterSpec:
    if obj is None:
        return FilterSpec()
    key = "detection.filter"
    m = ctx.mapping(obj, key, ("type", "order", "cutoff_hz", "window_s"))
    kind = _choice(ctx, m, "type", f"{key}.type",
                   ("lowpass", "butterworth", "moving_average", "none"), "lowpass")
    if kind == "none":
        for k in ("order", "cutoff_hz", "window_s"):
            if k in m:
                raise ctx.fail(f"{key}.{k}", "not used by type none")
        return FilterSpec("none", 0, None, None)
    if kind == "moving_average":
        for k in ("order", "cutoff_hz"):
            if k in m:
                raise ctx.fail(f"{key}.{k}", "not used by type moving_average (use window_s)")
        if "window_s" not in m:
            raise ctx.fail(f"{key}.window_s", "missing (needed by type moving_average)")
        return FilterSpec("moving_average", 0, None,
                          _positive(ctx, m["window_s"], f"{key}.window_s"))
    if "window_s" in m:
        raise ctx.fail(f"{key}.window_s", f"not used by type {kind} (use cutoff_hz)")
    order = m.get("order", 1 if kind == "lowpass" else 2)
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= 8:
        raise ctx.fail(f"{key}.order", f"expected an integer 1..8, got {order!r}")
    cutoff = _positive(ctx, m.get("cutoff_hz", 5.0), f"{key}.cutoff_hz")
    return FilterSpec(kind, order, cutoff, None)


def _detection(ctx: _Ctx, obj: Any, tpa: tuple[Interval, ...] | None) -> DetectionSpec:
    if obj is None:
        return DetectionSpec()
    key = "detection"
    m = ctx.mapping(obj, key, ("signal", "acceleration", "filter", "topics", "time_source",
                               "merge_gap", "gap_factor", "max_step", "max_joint_age", "form",
                               "effort_timing"))
    signal = _choice(ctx, m, "signal", f"{key}.signal", ("torque", "current"), "torque")
    if signal == "current" and tpa is None:
        raise ctx.fail("motors.torque_per_amp", "missing, needed by detection.signal: current")
    accel = _choice(ctx, m, "acceleration", f"{key}.acceleration",
                    ("auto", "desired", "measured"), "auto")
    topics = ctx.mapping(m.get("topics"), f"{key}.topics", ("joint_states", "controller"))
    for tk, tv in topics.items():
        if tv is not None and not isinstance(tv, str):
            raise ctx.fail(f"{key}.topics.{tk}", f"expected a topic name, got {tv!r}")
    controller = topics.get("controller")
    if controller in ("auto",):
        controller = None
    elif controller in ("none",):
        controller = ""
    time_source = _choice(ctx, m, "time_source", f"{key}.time_source", ("header", "log"),
                          "header")
    merge_gap = ctx.number(m.get("merge_gap", 0.05), f"{key}.merge_gap")
    if merge_gap < 0:
        raise ctx.fail(f"{key}.merge_gap", f"must be >= 0 s, got {merge_gap:g}")
    gap_factor = ctx.number(m.get("gap_factor", 5.0), f"{key}.gap_factor")
    if gap_factor <= 1:
        raise ctx.fail(f"{key}.gap_factor", f"must be > 1, got {gap_factor:g}")
    max_step = (None if m.get("max_step") is None
                else _positive(ctx, m["max_step"], f"{key}.max_step"))
    max_age = _positive(ctx, m.get("max_joint_age", 0.1), f"{key}.max_joint_age")
    form = _choice(ctx, m, "form", f"{key}.form", ("auto", "momentum", "per_sample"), "auto")
    timing = _choice(ctx, m, "effort_timing", f"{key}.effort_timing", ("sampled", "held"),
                     "sampled")
    return DetectionSpec(signal, accel, _filter(ctx, m.get("filter")), form, timing,
                         topics.get("joint_states"), controller, time_source, merge_gap,
                         gap_factor, max_step, max_age)


def _positions(ctx: _Ctx, obj: Any, key: str, n: int) -> tuple[float, ...]:
    if not isinstance(obj, list) or len(obj) != n:
        raise ctx.fail(key, f"expected a list of {n} joint positions (configured joint order)")
    return tuple(ctx.number(v, f"{key}[{i}]") for i, v in enumerate(obj))


def _trajectory(ctx: _Ctx, obj: Any, n: int) -> TrajectorySpec | None:
    if obj is None:
        return None
    m = ctx.mapping(obj, "trajectory", ("type", "q0", "qf", "duration", "waypoints",
                                         "durations", "samples", "dt"))
    kind = m.get("type", "quintic")
    if kind == "quintic":
        for k in ("waypoints", "durations"):
            if k in m:
                raise ctx.fail(f"trajectory.{k}", "not used by type quintic (use q0, qf)")
        for k in ("q0", "qf", "duration"):
            if k not in m:
                raise ctx.fail(f"trajectory.{k}", "missing (needed by type quintic)")
        wps: tuple[tuple[float, ...], ...] = (_positions(ctx, m["q0"], "trajectory.q0", n),
               _positions(ctx, m["qf"], "trajectory.qf", n))
        durs: tuple[float, ...] = (ctx.number(m["duration"], "trajectory.duration"),)
        dkey = ["trajectory.duration"]
    elif kind == "waypoints":
        for k in ("q0", "qf", "duration"):
            if k in m:
                raise ctx.fail(f"trajectory.{k}", "not used by type waypoints")
        wl = m.get("waypoints")
        if not isinstance(wl, list) or len(wl) < 2:
            raise ctx.fail("trajectory.waypoints", "expected a list of at least 2 waypoints")
        wps = tuple(_positions(ctx, w, f"trajectory.waypoints[{i}]", n)
                    for i, w in enumerate(wl))
        dl = m.get("durations")
        if not isinstance(dl, list) or len(dl) != len(wps) - 1:
            raise ctx.fail("trajectory.durations", f"expected {len(wps) - 1} segment durations")
        durs = tuple(ctx.number(d, f"trajectory.durations[{i}]") for i, d in enumerate(dl))
        dkey = [f"trajectory.durations[{i}]" for i in range(len(durs))]
    else:
        raise ctx.fail("trajectory.type", f"unknown type {kind!r} (quintic, waypoints)")
    for k, d in zip(dkey, durs, strict=True):
        if d <= 0:
            raise ctx.fail(k, f"must be > 0 s, got {d:g}")
    if ("samples" in m) == ("dt" in m):
        raise ctx.fail("trajectory", "give exactly one of samples or dt")
    samples = dt = None
    if "samples" in m:
        sv = m["samples"]
        if isinstance(sv, bool) or not isinstance(sv, int) or sv < 2:
            raise ctx.fail("trajectory.samples", f"expected an integer >= 2, got {sv!r}")
        samples = sv
    else:
        dt = ctx.number(m["dt"], "trajectory.dt")
        if dt <= 0:
            raise ctx.fail("trajectory.dt", f"must be > 0 s, got {dt:g}")
    return TrajectorySpec(str(kind), wps, durs, samples, dt)


def _robot(ctx: _Ctx, obj: Any, path: Path) -> tuple[RobotConfig, UrdfInfo]:
    """The ``robot:`` section and the URDF it names (``path``: the config file)."""
    robot = ctx.mapping(obj, "robot", ("urdf", "joints", "locked", "gravity"))
    if "urdf" not in robot:
        raise ctx.fail("robot.urdf", "missing (path to the URDF, relative to this file)")
    if not isinstance(robot["urdf"], str):
        raise ctx.fail("robot.urdf", f"expected a file path, got {robot['urdf']!r}")
    urdf_path = (path.parent / robot["urdf"]).resolve()
    try:
        info = read_urdf(urdf_path)
    except ModelError as exc:
        raise ConfigError(f"{path}: robot.urdf: {exc}") from None
    movable = info.movable_joints
    if "joints" in robot:
        jl = robot["joints"]
        if not isinstance(jl, list) or not jl:
            raise ctx.fail("robot.joints", "expected a non-empty list of joint names")
        for i, j in enumerate(jl):
            if not isinstance(j, str):
                raise ctx.fail(f"robot.joints[{i}]", f"expected a joint name, got {j!r}")
            if j not in info.joints:
                raise ctx.fail(f"robot.joints[{i}]", f"unknown joint {j!r} (not in "
                               f"{info.path.name})")
            if j not in movable:
                raise ctx.fail(f"robot.joints[{i}]", f"joint {j!r} is {info.joints[j].type},"
                               " not movable")
        if len(set(jl)) != len(jl):
            raise ctx.fail("robot.joints", "a joint is listed twice")
        joints = tuple(str(j) for j in jl)
    else:
        joints = tuple(info.independent_joints)      # mimic joints follow their leader
    if not joints:
        raise ctx.fail("robot.joints", f"{info.path.name} has no movable joint")
    locked_map = ctx.mapping(robot.get("locked"), "robot.locked")
    locked: list[tuple[str, float]] = []
    for j in movable:
        if j in joints:
            continue
        locked.append((j, ctx.number(locked_map.get(j, 0.0), f"robot.locked.{j}")))
    for j in locked_map:
        if j not in info.joints:
            raise ctx.fail(f"robot.locked.{j}", f"unknown joint {j!r}")
        if j not in movable:
            raise ctx.fail(f"robot.locked.{j}", f"joint {j!r} is {info.joints[j].type}, "
                           "not movable: nothing to lock")
        if j in joints:
            raise ctx.fail(f"robot.locked.{j}", "joint is actuated (listed in robot.joints)")
    try:
        locked = lock_mimics(info, joints, locked, set(locked_map))
    except ModelError as exc:
        raise ctx.fail("robot", str(exc)) from None
    g = robot.get("gravity", [0.0, 0.0, -9.81])
    if not isinstance(g, list) or len(g) != 3:
        raise ctx.fail("robot.gravity", "expected [gx, gy, gz] in m/s^2")
    gravity = (ctx.number(g[0], "robot.gravity"), ctx.number(g[1], "robot.gravity"),
               ctx.number(g[2], "robot.gravity"))
    return RobotConfig(urdf_path, joints, tuple(locked), gravity), info


def parse_config(data: Any, path: Path) -> Config:
    """Validate an already-loaded YAML document (``path`` locates the file)."""
    ctx = _Ctx(path)
    top = ctx.mapping(data, "", TOP_KEYS)
    robot_cfg, info = _robot(ctx, top.get("robot"), path)
    joints = robot_cfg.joints

    def jmap(obj: Any, key: str, default: tuple[Interval, ...] | None,
             **kw: bool) -> tuple[Interval, ...] | None:
        return _joint_map(ctx, obj, key, joints, info, default, **kw)

    def zeros() -> tuple[Interval, ...]:
        return tuple(Interval(0.0, 0.0) for _ in joints)

    limits_m = ctx.mapping(top.get("limits"), "limits",
                           ("torque", "current", "velocity", "acceleration"))
    torque_lim = jmap(limits_m.get("torque"), "limits.torque", None)
    current_lim = jmap(limits_m.get("current"), "limits.current", None)
    vel_obj = limits_m.get("velocity")
    if vel_obj == "urdf":
        missing = [j for j in joints if info.joints[j].velocity is None]
        if missing:
            raise ctx.fail("limits.velocity", f"urdf: no <limit velocity> for "
                           f"{', '.join(missing)}")
        vel_lim: tuple[Interval, ...] | None = tuple(
            Interval(-float(info.joints[j].velocity or 0.0), float(info.joints[j].velocity or 0.0))
            for j in joints)
    else:
        vel_lim = jmap(vel_obj, "limits.velocity", None)
    acc_lim = jmap(limits_m.get("acceleration"), "limits.acceleration", None)
    for name, lim in (("torque", torque_lim), ("current", current_lim), ("velocity", vel_lim),
                      ("acceleration", acc_lim)):
        for j, iv in zip(joints, lim or (), strict=False):
            if not iv.lo < iv.hi:
                raise ctx.fail(f"limits.{name}.{j}", f"expected [lower, upper] with lower < "
                               f"upper, got {iv}")
    motors = ctx.mapping(top.get("motors"), "motors", ("torque_per_amp", "rotor_inertia"))
    friction = ctx.mapping(top.get("friction"), "friction",
                           ("viscous", "coulomb", "coulomb_extra", "zero_velocity_band"))
    urdf_damping = tuple(Interval(info.joints[j].damping, info.joints[j].damping)
                         for j in joints)
    urdf_friction = tuple(Interval(info.joints[j].friction, info.joints[j].friction)
                          for j in joints)
    tpa = jmap(motors.get("torque_per_amp"), "motors.torque_per_amp", None, positive=True)
    if current_lim is not None and tpa is None:
        raise ctx.fail("motors.torque_per_amp", "missing, needed by limits.current")
    terms = JointTerms(
        torque_per_amp=tpa,
        rotor_inertia=jmap(motors.get("rotor_inertia"), "motors.rotor_inertia", zeros(),
                           nonneg=True) or zeros(),
        viscous=jmap(friction.get("viscous"), "friction.viscous", urdf_damping,
                     nonneg=True) or zeros(),
        coulomb=jmap(friction.get("coulomb"), "friction.coulomb", urdf_friction,
                     nonneg=True) or zeros(),
        coulomb_extra=jmap(friction.get("coulomb_extra"), "friction.coulomb_extra",
                           zeros()) or zeros(),
        zero_velocity_band=jmap(friction.get("zero_velocity_band"),
                                "friction.zero_velocity_band", zeros()) or zeros(),
        disturbance=jmap(top.get("disturbance"), "disturbance", zeros()) or zeros(),
        acceleration_error=jmap(top.get("acceleration_error"), "acceleration_error",
                                zeros()) or zeros(),
        velocity_error=jmap(top.get("velocity_error"), "velocity_error", zeros()) or zeros(),
    )
    # a plain number e is the bound of a symmetric error: [-e, e]
    terms = replace(terms, velocity_error=tuple(
        Interval(-abs(iv.lo), abs(iv.lo)) if iv.lo == iv.hi else iv
        for iv in terms.velocity_error))
    for j, iv in zip(joints, terms.velocity_error, strict=True):
        if not iv.lo <= 0.0 <= iv.hi:
            raise ctx.fail(f"velocity_error.{j}", f"expected an interval around 0 (a "
                           f"measurement error), got {iv}")
    unc = ctx.mapping(top.get("uncertainty"), "uncertainty", ("links", "payload"))
    links_m = ctx.mapping(unc.get("links"), "uncertainty.links")
    links = []
    for lk, spec in links_m.items():
        key = f"uncertainty.links.{lk}"
        if lk not in info.links:
            raise ctx.fail(key, f"unknown link {lk!r} (not in {info.path.name})")
        links.append(_link_uncertainty(ctx, lk, spec, key, info))
    payloads = _payloads(ctx, unc.get("payload"), "uncertainty.payload", info)
    trajectory = _trajectory(ctx, top.get("trajectory"), len(joints))
    detection = _detection(ctx, top.get("detection"), tpa)
    return Config(
        path=path,
        robot=robot_cfg,
        limits=Limits(torque_lim, current_lim, vel_lim, acc_lim),
        terms=terms,
        links=tuple(links),
        payloads=payloads,
        urdf_info=info,
        trajectory=trajectory,
        detection=detection,
    )




def load_config(path: str | Path) -> Config:
    """Read and validate a configuration YAML file.

    Raises :class:`~iacli.errors.ConfigError` (one line: file, key path, reason).
    """
    p = Path(path)
    data = read_yaml_file(p, "config")    # duplicate keys, aliases, deep nesting: refused
    return parse_config(data, p)
