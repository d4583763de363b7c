"""A small structural reader for URDF files (names, tree, inertials, limits).

pinocchio builds the kinematic and dynamic model; this module reads the same XML for
what pinocchio does not give back in a convenient form (each link's own inertial before
fixed joints are merged, joint limits and ``<dynamics>``), and validates what iacli
cannot handle, with clear messages: floating and planar joints, links with two parents
(loops), several roots, a movable joint with a zero axis; :func:`inertial_problem` names
an ``<inertial>`` no rigid body has. A mimic joint (``<mimic joint= multiplier= offset=>``, e.g. a
gripper's second finger) follows its leader: it is locked where the leader's lock puts it
(:func:`lock_mimics`). Meshes are never opened.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from iacli.errors import ModelError

FloatArray = NDArray[np.float64]

MOVABLE = ("revolute", "continuous", "prismatic")
SUPPORTED = (*MOVABLE, "fixed")


@dataclass(frozen=True)
class UrdfInertial:
    """A link's ``<inertial>``: mass (kg), COM (m) and inertia about the COM (kg·m^2).

    ``com`` (3,) and ``inertia`` (3, 3) are expressed in the link frame (the
    ``<origin rpy>`` of the inertial has been applied).
    """

    mass: float
    com: FloatArray
    inertia: FloatArray


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    type: str
    parent: str
    child: str
    lower: float | None
    upper: float | None
    effort: float | None
    velocity: float | None
    damping: float
    friction: float
    mimic: tuple[str, float, float] | None = None
    """``(leader joint, multiplier, offset)``: ``q = multiplier * q_leader + offset``."""


@dataclass(frozen=True)
class UrdfInfo:
    """What iacli reads itself from a URDF file (see module docstring)."""

    path: Path
    name: str
    root: str
    links: dict[str, UrdfInertial | None]
    joints: dict[str, UrdfJoint]

    @property
    def movable_joints(self) -> list[str]:
        return [j.name for j in self.joints.values() if j.type in MOVABLE]

    @property
    def independent_joints(self) -> list[str]:
        """The default actuated set: the movable joints that neither mimic another joint
        nor are mimicked (a gripper's fingers are locked, the arm is actuated)."""
        led = {j.mimic[0] for j in self.joints.values()
               if j.mimic is not None and j.type in MOVABLE}     # a fixed joint follows none
        return [j for j in self.movable_joints
                if self.joints[j].mimic is None and j not in led]


def rpy_matrix(r: float, p: float, y: float) -> FloatArray:
    """Rotation matrix of URDF roll-pitch-yaw (fixed axes X, Y, Z): ``Rz(y) Ry(p) Rx(r)``."""
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _floats(text: str | None, n: int, where: str, path: Path) -> list[float]:
    if text is None:
        return [0.0] * n
    try:
        vals = [float(v) for v in text.split()]
    except ValueError:
        raise ModelError(f"{path}: {where}: expected {n} numbers, got {text!r}") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ModelError(f"{path}: {where}: expected {n} finite numbers, got {text!r}")
    return vals


def _attr_float(el: ET.Element | None, key: str, where: str, path: Path) -> float | None:
    if el is None or el.get(key) is None:
        return None
    return _floats(el.get(key), 1, f"{where} {key}", path)[0]


def _inertial(el: ET.Element, name: str, p: Path) -> UrdfInertial | None:
    """The ``<inertial>`` of link element ``el`` (``None`` without one), inertia rotated
    into the link frame."""
    inertial = el.find("inertial")
    if inertial is None:
        return None
    where = f"link {name!r} inertial"
    origin = inertial.find("origin")
    xyz = _floats(origin.get("xyz") if origin is not None else None, 3, f"{where} xyz", p)
    rpy = _floats(origin.get("rpy") if origin is not None else None, 3, f"{where} rpy", p)
    mass_el = inertial.find("mass")
    mass = _attr_float(mass_el, "value", f"{where} mass", p)
    if mass is None or mass < 0:
        raise ModelError(f"{p}: {where}: missing or negative <mass value>")
    it = inertial.find("inertia")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    vals = {k: (_attr_float(it, k, where, p) or 0.0) for k in keys}
    ic = np.array([
        [vals["ixx"], vals["ixy"], vals["ixz"]],
        [vals["ixy"], vals["iyy"], vals["iyz"]],
        [vals["ixz"], vals["iyz"], vals["izz"]],
    ])
    rot = rpy_matrix(*rpy)
    return UrdfInertial(mass, np.array(xyz), rot @ ic @ rot.T)


def _check_axis(el: ET.Element, name: str, jtype: str, p: Path) -> None:
    """A movable joint's ``<axis xyz>`` (default ``1 0 0``) is not zero (norm >= 1e-9:
    pinocchio normalises the axis, a tinier one underflows)."""
    axis_el = el.find("axis")
    if jtype not in MOVABLE or axis_el is None or axis_el.get("xyz") is None:
        return
    xyz = _floats(axis_el.get("xyz"), 3, f"joint {name!r} axis", p)
    if math.sqrt(sum(v * v for v in xyz)) < 1e-9:
        raise ModelError(f"{p}: joint {name!r}: <axis xyz=\"{axis_el.get('xyz')}\">: a "
                         "movable joint needs a non-zero axis")


def read_urdf(path: str | Path) -> UrdfInfo:
    """Parse and validate a URDF file; raise :class:`ModelError` with a one-line reason."""
    p = Path(path)
    try:
        root_el = ET.parse(p).getroot()
    except FileNotFoundError:
        raise ModelError(f"{p}: URDF file not found") from None
    except ET.ParseError as exc:
        raise ModelError(f"{p}: not a valid XML/URDF file ({exc})") from None
    except OSError as exc:
        raise ModelError(f"{p}: cannot read URDF ({exc.strerror})") from None
    _check_root(root_el, p)

    links: dict[str, UrdfInertial | None] = {}
    for el in root_el.findall("link"):
        name = el.get("name")
        if not name:
            raise ModelError(f"{p}: a <link> has no name")
        if name in links:
            raise ModelError(f"{p}: link {name!r} is defined twice")
        links[name] = _inertial(el, name, p)

    joints: dict[str, UrdfJoint] = {}
    parent_of: dict[str, str] = {}
    for el in root_el.findall("joint"):
        name = el.get("name")
        jtype = el.get("type", "")
        if not name:
            raise ModelError(f"{p}: a <joint> has no name")
        if name in joints:
            raise ModelError(f"{p}: joint {name!r} is defined twice")
        if jtype in ("floating", "planar"):
            raise ModelError(
                f"{p}: joint {name!r} is {jtype}: iacli supports fixed-base chains only "
                "(revolute, continuous, prismatic and fixed joints)"
            )
        if jtype not in SUPPORTED:
            raise ModelError(f"{p}: joint {name!r} has unsupported type {jtype!r}")
        mimic = _mimic(el, name, p)
        _check_axis(el, name, jtype, p)
        par = el.find("parent")
        chi = el.find("child")
        parent = par.get("link") if par is not None else None
        child = chi.get("link") if chi is not None else None
        if not parent or not child:
            raise ModelError(f"{p}: joint {name!r} lacks a parent or child link")
        for lk in (parent, child):
            if lk not in links:
                raise ModelError(f"{p}: joint {name!r} refers to unknown link {lk!r}")
        if child in parent_of:
            raise ModelError(
                f"{p}: link {child!r} has two parent joints ({parent_of[child]!r}, {name!r}):"
                " kinematic loops are not supported"
            )
        parent_of[child] = name
        lim = el.find("limit")
        dyn = el.find("dynamics")
        where = f"joint {name!r}"
        joints[name] = UrdfJoint(
            name=name, type=jtype, parent=parent, child=child,
            lower=_attr_float(lim, "lower", where, p) if jtype != "continuous" else None,
            upper=_attr_float(lim, "upper", where, p) if jtype != "continuous" else None,
            effort=_attr_float(lim, "effort", where, p),
            velocity=_attr_float(lim, "velocity", where, p),
            damping=_attr_float(dyn, "damping", where, p) or 0.0,
            friction=_attr_float(dyn, "friction", where, p) or 0.0,
            mimic=mimic,
        )
    roots = _check_tree(links, joints, parent_of, p)
    return UrdfInfo(path=p, name=root_el.get("name", ""), root=roots[0], links=links,
                    joints=joints)


INERTIA_TOL = 1e-6
"""Relative tolerance of :func:`inertial_problem` (URDFs print rounded moments), with an
absolute floor of 1e-12 kg·m^2 (a point mass written with round-off)."""


def inertial_problem(inert: UrdfInertial) -> str | None:
    """Why no rigid body has this ``<inertial>``, or ``None``: an inertia about the COM
    that is not positive semi-definite (a negative ``ixx`` among others), or principal
    moments that break the triangle inequality (``I1 + I2 >= I3``)."""
    ic = inert.inertia
    lam = np.linalg.eigvalsh(ic)
    tol = INERTIA_TOL * float(np.max(np.abs(lam))) + 1e-12
    moments = ", ".join(f"{v:.6g}" for v in lam)
    if lam[0] < -tol:    # also any negative ixx, iyy, izz
        return (f"its inertia about the COM is not positive semi-definite (principal "
                f"moments {moments} kg·m^2)")
    if lam[0] + lam[1] < lam[2] - tol:
        return (f"its principal moments {moments} kg·m^2 break the triangle inequality "
                "(I1 + I2 >= I3)")
    return None


XACRO_NS = "http://wiki.ros.org/xacro"


def _check_root(root_el: ET.Element, p: Path) -> None:
    """The root is a ``<robot>`` with links: a xacro source (``.xacro``, or ``xacro:``
    elements: macros, includes, properties) or a file without any link is not a URDF iacli
    can read: say what to do."""
    if root_el.tag != "robot":
        raise ModelError(f"{p}: root element is <{root_el.tag}>, expected <robot>")
    tags = {el.tag for el in root_el.iter()}
    if p.suffix == ".xacro" or any(t.startswith("{" + XACRO_NS + "}") for t in tags):
        raise ModelError(f"{p}: a xacro file, not a URDF: expand it first "
                         f"(xacro {p.name} > robot.urdf)")
    if "link" not in tags:
        raise ModelError(f"{p}: the robot has no <link> (an empty or macro-only file?)")


def _check_tree(links: dict[str, UrdfInertial | None], joints: dict[str, UrdfJoint],
                parent_of: dict[str, str], p: Path) -> list[str]:
    """Mimic leaders exist and are movable; one root; every link reachable from it (a cycle
    would leave some unreachable). Returns the root links (one)."""
    for j in joints.values():
        lead = joints.get(j.mimic[0]) if j.mimic is not None else None
        if j.mimic is not None and (lead is None or lead.type not in MOVABLE or lead.mimic):
            raise ModelError(f"{p}: joint {j.name!r} mimics {j.mimic[0]!r}, which is not a "
                             "movable joint of its own")
    roots = [lk for lk in links if lk not in parent_of]
    if len(roots) != 1:
        raise ModelError(
            f"{p}: expected one root link, found {len(roots)} ({', '.join(roots[:5])})"
        )
    # A cycle would leave links unreachable from the root.
    children: dict[str, list[str]] = {}
    for j in joints.values():
        children.setdefault(j.parent, []).append(j.child)
    seen, stack = set(), [roots[0]]
    while stack:
        lk = stack.pop()
        seen.add(lk)
        stack.extend(children.get(lk, []))
    if len(seen) != len(links):
        raise ModelError(f"{p}: the link tree is not connected (kinematic loop?)")
    return roots


def _mimic(el: ET.Element, name: str, p: Path) -> tuple[str, float, float] | None:
    """A joint's ``<mimic joint= multiplier= offset=>`` (defaults 1 and 0), or None."""
    mim = el.find("mimic")
    if mim is None:
        return None
    if not mim.get("joint"):
        raise ModelError(f"{p}: joint {name!r}: <mimic> without a joint= leader")
    mult = _attr_float(mim, "multiplier", f"joint {name!r} mimic", p)
    off = _attr_float(mim, "offset", f"joint {name!r} mimic", p)
    return (str(mim.get("joint")), 1.0 if mult is None else mult, 0.0 if off is None else off)


def lock_mimics(info: UrdfInfo, joints: tuple[str, ...], locked: list[tuple[str, float]],
                named: set[str]) -> list[tuple[str, float]]:
    """The locked positions with every mimic joint where its leader puts it
    (``multiplier * q_leader + offset``, rad or m). ``joints``: the actuated joints,
    ``locked``: (joint, position) of the others, ``named``: the joints the config locks
    explicitly. A mimic joint cannot be actuated, locked on its own, or follow an actuated
    leader (one actuator driving two joints): :class:`~iacli.errors.ModelError`."""
    pos = dict(locked)
    for j in joints:
        m = info.joints[j].mimic
        if m is not None:
            raise ModelError(f"joint {j!r} mimics {m[0]!r}: a mimic joint follows its leader "
                             f"and cannot be actuated (actuate {m[0]!r}, leave {j!r} out)")
    out = []
    for j, q in locked:
        m = info.joints[j].mimic
        if m is None:
            out.append((j, q))
            continue
        if j in named:
            raise ModelError(f"joint {j!r} follows {m[0]!r} (mimic): lock {m[0]!r} instead")
        if m[0] in joints:
            raise ModelError(f"joint {j!r} mimics the actuated joint {m[0]!r}: one actuator "
                             f"driving two joints is not supported; lock {m[0]!r} too")
        out.append((j, m[1] * pos[m[0]] + m[2]))
    return out
