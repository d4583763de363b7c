"""From a :class:`~iacli.config.Config` to the arrays the envelope engines work on.

``build_model(cfg)`` loads the URDF with pinocchio (meshes are never loaded), locks the
non-actuated joints, and describes

* the kinematic tree (:class:`Chain`), in pinocchio's model order;
* every URDF link and payload as a rigid body attached to an actuated joint, with its
  barycentric box (:class:`BodyBox`); fixed joints are merged, as pinocchio does;
* the per-joint terms (rotor inertia, friction, disturbance, acceleration error).

Arrays of the public API use the *configured* joint order (``cfg.joints``); the model
keeps the permutation ``perm`` (configured index -> model index).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from fractions import Fraction
from typing import Any

import numpy as np
from numpy.typing import NDArray

from iacli.config import Config, Interval, LinkUncertainty
from iacli.dynamics import urdf
from iacli.dynamics.interval import exact_down, exact_up
from iacli.dynamics.spatial import barycentric_to_pi, six_from_sym, transform_matrix
from iacli.dynamics.urdf import UrdfInertial
from iacli.errors import ModelError

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Chain:
    """Kinematic tree of the actuated joints, model order (parents before children).

    ``parent`` (n,) model index of the parent joint, -1 for the root; ``rot0`` (n, 3, 3)
    and ``pos0`` (n, 3) the joint frame at zero position in its parent joint frame (m);
    ``axis`` (n, 3) unit joint axis in the joint frame; ``prismatic`` (n,) bool;
    ``gravity`` (3,) in the root frame, m/s^2.
    """

    names: tuple[str, ...]
    parent: NDArray[np.int64]
    rot0: FloatArray
    pos0: FloatArray
    axis: FloatArray
    prismatic: NDArray[np.bool_]
    gravity: FloatArray

    @property
    def n(self) -> int:
        return len(self.names)


@dataclass(frozen=True)
class BodyBox:
    """A rigid body fixed to joint ``joint`` (model index), with its barycentric box.

    Frame ``L`` is the body's own frame (the URDF link frame; for a payload, the frame of
    the link it is fixed to). ``rot``/``pos``: ``L`` in the joint frame. ``tmat`` (10, 10)
    maps standard parameters in ``L`` to the joint frame. ``mass`` kg; ``com`` (3, 2)
    lo/hi of the absolute COM in ``L`` (m); inertia about the COM either
    ``inertia_scale`` x ``ic_ref`` (6,) or entries ``ic_box`` (6, 2) (kg·m^2).
    ``*_nom`` are the nominal values (inside the box).
    """

    name: str
    joint: int
    rot: FloatArray
    pos: FloatArray
    tmat: FloatArray
    mass: Interval
    com: FloatArray
    inertia_scale: Interval | None
    ic_ref: FloatArray
    ic_box: FloatArray | None
    mass_nom: float
    com_nom: FloatArray
    ic_nom: FloatArray
    uncertain: bool

    def pi_link(self, mass: float, com: FloatArray, ic6: FloatArray) -> FloatArray:
        """Standard parameters in frame ``L`` for barycentric values."""
        return barycentric_to_pi(mass, com, ic6)

    @property
    def pi_nom_joint(self) -> FloatArray:
        """Nominal standard parameters in the joint frame, (10,)."""
        return np.asarray(self.tmat @ barycentric_to_pi(self.mass_nom, self.com_nom,
                                                        self.ic_nom))


@dataclass(frozen=True)
class JointBox:
    """Per-joint terms as (n, 2) lo/hi arrays in model order.

    Units as in :class:`~iacli.config.JointTerms`.
    """

    rotor: FloatArray
    viscous: FloatArray
    coulomb: FloatArray
    coulomb_extra: FloatArray
    band: FloatArray
    disturbance: FloatArray
    accel_error: FloatArray
    torque_per_amp: FloatArray | None

    @staticmethod
    def nominal(a: FloatArray) -> FloatArray:
        return np.asarray(0.5 * (a[:, 0] + a[:, 1]))


@dataclass(frozen=True)
class RobotModel:
    """Everything the engines need; built once per config by :func:`build_model`."""

    config: Config
    pin_model: Any
    chain: Chain
    perm: NDArray[np.int64]
    """``perm[k]`` is the model index of configured joint ``k``."""
    q_index: NDArray[np.int64]
    """Start index in pinocchio's configuration vector per model joint."""
    q_unbounded: NDArray[np.bool_]
    """Continuous joints (pinocchio stores cos/sin, nq = 2)."""
    bodies: tuple[BodyBox, ...]
    """Every body with mass or a box (certain and uncertain)."""
    joint_box: JointBox

    @property
    def n(self) -> int:
        return self.chain.n

    @property
    def uncertain_bodies(self) -> tuple[BodyBox, ...]:
        return tuple(b for b in self.bodies if b.uncertain)

    def rest_pi(self) -> FloatArray:
        """(n, 10) standard parameters per joint body of all *certain* bodies."""
        out = np.zeros((self.n, 10))
        for b in self.bodies:
            if not b.uncertain:
                out[b.joint] += b.pi_nom_joint
        return out

    def nominal_pi(self) -> FloatArray:
        """(n, 10) nominal standard parameters per joint body (all bodies)."""
        out = np.zeros((self.n, 10))
        for b in self.bodies:
            out[b.joint] += b.pi_nom_joint
        return out

    def nominal_model(self) -> RobotModel:
        """The same robot with every parameter at its nominal value (a point box)."""
        bodies = []
        for b in self.bodies:
            com = np.stack([b.com_nom, b.com_nom], axis=1)
            bodies.append(replace(b, mass=Interval(b.mass_nom, b.mass_nom), com=com,
                                  inertia_scale=None, ic_box=np.stack([b.ic_nom, b.ic_nom], 1),
                                  uncertain=False))
        jb = self.joint_box

        def point(a: FloatArray) -> FloatArray:
            mid = JointBox.nominal(a)
            return np.stack([mid, mid], axis=1)

        nb = JointBox(point(jb.rotor), point(jb.viscous), point(jb.coulomb),
                      point(jb.coulomb_extra), point(jb.band), point(jb.disturbance),
                      point(jb.accel_error),
                      point(jb.torque_per_amp) if jb.torque_per_amp is not None else None)
        return replace(self, bodies=tuple(bodies), joint_box=nb)

    def with_terms(self, *, gravity: bool = True, rotor: bool = True, viscous: bool = True,
                   coulomb: bool = True, disturbance: bool = True) -> RobotModel:
        """A variant with some terms of eq. (1) switched off (for split formulas)."""
        jb = self.joint_box
        zero = np.zeros_like(jb.rotor)
        nb = replace(jb, rotor=jb.rotor if rotor else zero,
                     viscous=jb.viscous if viscous else zero,
                     coulomb=jb.coulomb if coulomb else zero,
                     coulomb_extra=jb.coulomb_extra if coulomb else zero,
                     band=jb.band if coulomb else zero,
                     disturbance=jb.disturbance if disturbance else zero,
                     accel_error=zero)
        chain = self.chain if gravity else replace(self.chain, gravity=np.zeros(3))
        return replace(self, chain=chain, joint_box=nb)

    def to_pin_q(self, q_model: FloatArray) -> FloatArray:
        """pinocchio configuration vector from joint positions (n,) in model order."""
        nq = self.pin_model.nq
        out = np.zeros(nq)
        for i in range(self.n):
            k = self.q_index[i]
            if self.q_unbounded[i]:
                out[k] = np.cos(q_model[i])
                out[k + 1] = np.sin(q_model[i])
            else:
                out[k] = q_model[i]
        return out


def _import_pinocchio() -> Any:
    try:
        import pinocchio as pin
    except ImportError as exc:  # pragma: no cover - dependency missing
        raise ModelError(f"pinocchio is not installed ({exc}); pip install pin") from None
    return pin


def _lh(ivs: tuple[Interval, ...], perm: NDArray[np.int64]) -> FloatArray:
    out = np.zeros((len(ivs), 2))
    for k, iv in enumerate(ivs):
        out[perm[k]] = (iv.lo, iv.hi)
    return out


def build_model(cfg: Config) -> RobotModel:
    """Load the URDF with pinocchio and build the :class:`RobotModel` of ``cfg``."""
    pin = _import_pinocchio()
    try:
        full = pin.buildModelFromUrdf(str(cfg.robot.urdf))
    except (RuntimeError, ValueError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelError(f"{cfg.robot.urdf}: pinocchio cannot load this URDF: {msg}") from None
    lock_ids = []
    qref = pin.neutral(full)
    for name, pos in cfg.robot.locked:
        jid = full.getJointId(name)
        lock_ids.append(jid)
        j = full.joints[jid]
        if j.nq == 2:
            qref[j.idx_q], qref[j.idx_q + 1] = np.cos(pos), np.sin(pos)
        else:
            qref[j.idx_q] = pos
    model = pin.buildReducedModel(full, lock_ids, qref) if lock_ids else full
    model.gravity.linear = np.asarray(cfg.robot.gravity, dtype=float)
    n = model.njoints - 1
    names = tuple(model.names[i] for i in range(1, n + 1))
    if sorted(names) != sorted(cfg.joints):
        raise ModelError(f"{cfg.robot.urdf}: pinocchio joints {names} do not match the "
                         f"configured joints {cfg.joints}")
    for i in range(1, n + 1):
        if model.joints[i].nv != 1:
            raise ModelError(f"{cfg.robot.urdf}: joint {model.names[i]!r} has "
                             f"{model.joints[i].nv} DoF; only 1-DoF joints are supported")
    perm = np.array([names.index(j) for j in cfg.joints], dtype=np.int64)

    parent = np.array([model.parents[i] - 1 for i in range(1, n + 1)], dtype=np.int64)
    rot0 = np.array([model.jointPlacements[i].rotation for i in range(1, n + 1)])
    pos0 = np.array([model.jointPlacements[i].translation for i in range(1, n + 1)])
    axis = np.zeros((n, 3))
    prismatic = np.zeros(n, dtype=bool)
    q_index = np.zeros(n, dtype=np.int64)
    q_unb = np.zeros(n, dtype=bool)
    q0 = pin.neutral(model)
    for i in range(1, n + 1):
        jm = model.joints[i]
        jd = jm.createData()
        jm.calc(jd, q0, np.ones(model.nv))
        w, v = np.array(jd.v.angular), np.array(jd.v.linear)
        if np.linalg.norm(w) > 0.5:
            axis[i - 1] = w
        else:
            axis[i - 1] = v
            prismatic[i - 1] = True
        q_index[i - 1] = jm.idx_q
        q_unb[i - 1] = jm.nq == 2
    chain = Chain(names, parent, rot0, pos0, axis, prismatic,
                  np.asarray(cfg.robot.gravity, dtype=float))

    bodies = _bodies(cfg, model, pin)
    _check_inertias(cfg, model, bodies)
    t = cfg.terms
    tpa = _lh(t.torque_per_amp, perm) if t.torque_per_amp is not None else None
    jbox = JointBox(
        rotor=_lh(t.rotor_inertia, perm), viscous=_lh(t.viscous, perm),
        coulomb=_lh(t.coulomb, perm), coulomb_extra=_lh(t.coulomb_extra, perm),
        band=_lh(t.zero_velocity_band, perm), disturbance=_lh(t.disturbance, perm),
        accel_error=_lh(t.acceleration_error, perm), torque_per_amp=tpa,
    )
    return RobotModel(cfg, model, chain, perm, q_index, q_unb, tuple(bodies), jbox)


def _frame_of(model: Any, pin: Any, link: str) -> tuple[int, FloatArray, FloatArray] | None:
    """(model joint index or -1 for the fixed base, rotation, translation) of a link."""
    fid = model.getFrameId(link, pin.FrameType.BODY)
    if fid >= len(model.frames):
        raise ModelError(f"link {link!r} not found in the pinocchio model")
    fr = model.frames[fid]
    return fr.parentJoint - 1, np.array(fr.placement.rotation), np.array(fr.placement.translation)


def _bodies(cfg: Config, model: Any, pin: Any) -> list[BodyBox]:
    info = cfg.urdf_info
    unc = {lu.link: lu for lu in cfg.links}
    out: list[BodyBox] = []

    def ivarr(ivs: tuple[Interval, ...]) -> FloatArray:
        return np.array([[iv.lo, iv.hi] for iv in ivs])

    for link, inert in info.links.items():
        fr = _frame_of(model, pin, link)
        assert fr is not None
        joint, rot, pos = fr
        lu = unc.get(link)
        if joint < 0:
            if lu is not None:
                log.warning("uncertainty.links.%s: link is fixed to the base; it cannot "
                            "change any joint torque", link)
            continue
        _check_inertial(cfg, link, inert, lu)
        mass0 = inert.mass if inert is not None else 0.0
        com0 = inert.com if inert is not None else np.zeros(3)
        ic0 = six_from_sym(inert.inertia) if inert is not None else np.zeros(6)
        tm = transform_matrix(rot, pos)
        if lu is None:
            if mass0 == 0.0 and not np.any(ic0):
                continue
            out.append(BodyBox(link, joint, rot, pos, tm, Interval(mass0, mass0),
                               np.stack([com0, com0], 1), Interval(1.0, 1.0), ic0, None,
                               mass0, com0, ic0, uncertain=False))
            continue
        # URDF COM + offset, rounded outward so the box is never smaller than declared
        com = np.array([[exact_down(Fraction(com0[k]) + Fraction(lu.com_offset[k].lo)),
                         exact_up(Fraction(com0[k]) + Fraction(lu.com_offset[k].hi))]
                        for k in range(3)])
        com_nom = np.clip(com0 + np.array([lu.com_offset[k].clip(0.0) for k in range(3)]),
                          com[:, 0], com[:, 1])
        if lu.inertia_scale is not None:
            ic_box = None
            ic_nom = lu.inertia_scale.clip(1.0) * ic0
        else:
            assert lu.inertia_entries is not None
            ic_box = ivarr(lu.inertia_entries)
            ic_nom = np.array([iv.clip(ic0[k]) for k, iv in enumerate(lu.inertia_entries)])
        uncertain = not (lu.mass.is_point and all(c.is_point for c in lu.com_offset)
                         and (lu.inertia_scale is None or lu.inertia_scale.is_point)
                         and (ic_box is None or bool(np.all(ic_box[:, 0] == ic_box[:, 1]))))
        out.append(BodyBox(link, joint, rot, pos, tm, lu.mass, com, lu.inertia_scale, ic0,
                           ic_box, lu.mass.clip(mass0), com_nom, ic_nom, uncertain))
    for p in cfg.payloads:
        fr = _frame_of(model, pin, p.link)
        assert fr is not None
        joint, rot, pos = fr
        if joint < 0:
            log.warning("uncertainty.payload %s: link %s is fixed to the base; the payload "
                        "cannot change any joint torque", p.name, p.link)
            continue
        com = np.array([[c.lo, c.hi] for c in p.com])
        ic_box = ivarr(p.inertia)
        uncertain = not (p.mass.is_point and all(c.is_point for c in p.com)
                         and bool(np.all(ic_box[:, 0] == ic_box[:, 1])))
        out.append(BodyBox(p.name, joint, rot, pos, transform_matrix(rot, pos), p.mass, com,
                           None, np.zeros(6), ic_box, p.mass.clip(0.0),
                           np.array([c.mid for c in p.com]),
                           np.array([iv.clip(0.0) for iv in p.inertia]), uncertain))
    return out


def _check_inertial(cfg: Config, link: str, inert: UrdfInertial | None,
                    lu: LinkUncertainty | None) -> None:
    """A moving link's ``<inertial>`` that no rigid body has: an error (exit 2) when an
    uncertainty scales it into the box (a box of impossible bodies), else a warning (the
    model is the URDF's, as pinocchio takes it; several published URDFs do this)."""
    mass0 = inert.mass if inert is not None else 0.0
    if lu is not None and mass0 == 0.0 and lu.mass.hi == 0.0:
        raise ModelError(f"{cfg.robot.urdf}: uncertainty.links.{link}: a body of 0 kg (the "
                         "URDF link has mass 0 and the box gives none), so its COM and "
                         "inertia boxes change no torque: give mass in kg, e.g. mass: [0.5, "
                         "1.0]")
    scaled = (lu is not None and lu.inertia_scale is not None
              and not lu.inertia_scale.is_point)
    if scaled and (inert is None or not np.any(inert.inertia)):
        raise ModelError(f"{cfg.robot.urdf}: uncertainty.links.{link}.inertia: scales an "
                         "inertia of 0 (the URDF's): give the entries as intervals "
                         "(ixx: [lo, hi], ...)")
    why = urdf.inertial_problem(inert) if inert is not None else None
    if why is None:
        return
    if scaled:
        raise ModelError(f"{cfg.robot.urdf}: link {link!r}: {why}; uncertainty.links."
                         f"{link}.inertia scales it: fix the URDF's <inertial> or give the "
                         "inertia entries as intervals")
    log.warning("%s: link %r: %s (used as given)", cfg.robot.urdf, link, why)


def _check_inertias(cfg: Config, model: Any, bodies: list[BodyBox]) -> None:
    """pinocchio's merged inertias must equal the sum of the URDF links (a consistency check)."""
    ours = np.zeros((model.njoints - 1, 10))
    payload_names = {p.name for p in cfg.payloads}
    info = cfg.urdf_info
    for b in bodies:
        if b.name in payload_names and b.name not in info.links:
            continue
        inert = info.links[b.name]
        if inert is None:
            continue
        ours[b.joint] += b.tmat @ barycentric_to_pi(inert.mass, inert.com,
                                                    six_from_sym(inert.inertia))
    for i in range(1, model.njoints):
        theirs = np.asarray(model.inertias[i].toDynamicParameters())
        if not np.allclose(ours[i - 1], theirs, rtol=1e-9, atol=1e-12):
            raise ModelError(
                f"{cfg.robot.urdf}: internal check failed: merged inertia of joint "
                f"{model.names[i]!r} differs from pinocchio's")
