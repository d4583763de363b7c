"""A robot simulator that writes logs with known collisions, for testing the detector.

:func:`simulate` draws a *true* robot inside the configuration's parameter box, lets a
realistic joint controller track a smooth random motion at the log's sampling period and
records what a real set-up logs: quantised positions, noisy velocities, the effort (motor
current or torque) commanded during each period with measurement noise, and the desired
values. External joint torques of known start and end (:class:`Collision`, paper
Fig. 8/9) act on the robot; the detector sees them only through the controller's reaction
in the effort.

Physics
    True rigid-body model: a copy of the configured pinocchio model with the drawn
    inertias, rotor inertia as ``armature``. Friction per eq. (21) with the true ``F_v``,
    ``F_c1`` and a constant ``F_c2``; the Coulomb sign is smoothed (a C^1 cubic) only for
    ``|qd| < w``, ``w`` inside the zero-velocity band minus the velocity noise bound, so the
    exact sign holds wherever the detector's model uses it. A smooth true disturbance (sum
    of sinusoids, 0.1-2 Hz) inside a fraction of ``[d]``. Zero-order hold of the command;
    explicit midpoint (or RK4) substeps of pinocchio's ABA.
Controller (one update per log period)
    Computed torque with the *nominal* model (RNEA at the measured state), nominal friction
    feed-forward on the desired velocity, PD on the position and velocity errors, and a
    generalised-momentum disturbance observer (De Luca's residual ``r``) subtracted from the
    command. Current = torque / nominal ``torque_per_amp``, saturated at the limits.
Measurement
    Bounded noise with deterministic bounds (never Gaussian, so the detector's guarantee
    can hold at every sample): position rounded to the encoder resolution, uniform velocity
    and effort noise. The logged effort at sample ``k`` is the command held during
    ``[t_k, t_k+1)`` plus the effort noise.

Self-checks (``truth["checks"]``, free-motion samples)
    * ``accel_error_*``: ``|qdd_true(t_k+) - qdd_d(t_k)|`` against ``acceleration_error``.
      With a nominal-model controller this cannot hold near a velocity reversal or a start
      from rest: the Coulomb mismatch (±30 % of ``F_c1`` in configs/lwa4p_detect_paper.yaml)
      flips sign with the velocity faster than a 2 ms feedback loop can follow: the error reaches
      ~1-2 rad/s^2 for a few tens of ms. The flagged check therefore covers the *settled*
      samples (no joint inside its zero-velocity band within ``reversal_window``).
    * ``certificate``: the logged effort lies in the box for every free sample, with an
      explicit witness: the true rigid-body parameters, the true acceleration clipped into
      ``qdd_d + [delta_qdd]``, and ``F_c1``, ``F_c2``, ``d`` anywhere in their intervals
      (the band makes the sign interval). This covers the reversals: the effort there is
      the controller's nominal-friction command, which some robot of the box explains.
      A sufficient condition for containment in the exact envelope.
    * the momentum form (``detection.form`` not ``per_sample``) uses no acceleration: the
      two checks above are reported but not required; the velocity noise must lie within
      ``velocity_error`` instead.
    * ``residual``: logged effort minus the true model at the measured state, the true
      acceleration and the true friction, i.e. what ``[d]`` must explain (disturbance,
      effort noise, effects of the position and velocity noise).

Arrays in the public API use the configured joint order (``cfg.joints``). Units: rad,
rad/s, rad/s^2 (m, m/s, m/s^2 prismatic), N·m (N), A, s.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from iacli.config import INERTIA_KEYS, Config, Interval
from iacli.dynamics.model import JointBox, RobotModel, build_model
from iacli.dynamics.spatial import barycentric_to_pi, sym_from6
from iacli.errors import IacliError
from iacli.logs.base import LogChunk
from iacli.trajectory import Trajectory, waypoint_trajectory

if TYPE_CHECKING:
    pass

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Unit = Literal["torque", "current"]
ParamsMode = Literal["random", "vertex", "nominal"]

__all__ = [
    "BodyParams",
    "Collision",
    "ControllerSettings",
    "Motion",
    "MotionSettings",
    "NoiseSettings",
    "SimResult",
    "SimulationError",
    "TrueParams",
    "draw_true_params",
    "random_motion",
    "simulate",
]


class SimulationError(IacliError):
    """Simulator settings that cannot satisfy the detector's model, bad inputs, or a failed
    self-check (the latter only with ``strict=True``)."""


# --------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class Collision:
    """An external joint torque of known duration (paper Fig. 8/9).

    ``kind``: ``"hit"`` (a half-sine pulse over ``[t_start, t_end]``) or ``"push"``
    (raised-cosine ramp up over ``ramp`` x span, hold, ramp down over ``ramp`` x span).
    ``torque`` (n,): peak external torque per joint, configured order, N·m (N), acting like
    the motor torque (``M qdd + ... = tau_motor + tau_ext``). Times (s) on the log's clock;
    the torque is exactly 0 outside ``[t_start, t_end]``.
    """

    kind: Literal["hit", "push"]
    t_start: float
    t_end: float
    torque: tuple[float, ...]
    ramp: float = 0.25

    def shape(self, t: FloatArray) -> FloatArray:
        """Profile in [0, 1] at times ``t`` (s, any shape); 0 outside the span."""
        x = (np.asarray(t, dtype=np.float64) - self.t_start) / (self.t_end - self.t_start)
        inside = (x >= 0.0) & (x <= 1.0)
        if self.kind == "hit":
            out = np.sin(np.pi * np.clip(x, 0.0, 1.0))
        else:
            up = 0.5 - 0.5 * np.cos(np.pi * np.clip(x / self.ramp, 0.0, 1.0))
            down = 0.5 - 0.5 * np.cos(np.pi * np.clip((1.0 - x) / self.ramp, 0.0, 1.0))
            out = np.minimum(up, down)
        return np.asarray(np.where(inside, out, 0.0))


@dataclass(frozen=True)
class ControllerSettings:
    """The joint controller (one update per log period) and the integrator.

    ``omega`` (rad/s), ``zeta``: PD gains ``Kp = omega^2`` (1/s^2), ``Kd = 2 zeta omega``
    (1/s) of the computed-torque loop. ``observer_gain`` (1/s): bandwidth ``K_O`` of the
    momentum disturbance observer (0: plain computed torque + PD). ``friction_width``
    (rad/s): smoothing of the nominal Coulomb feed-forward on the desired velocity.
    ``substeps`` per period of the ``integrator`` (``"midpoint"``: explicit midpoint, 2 ABA
    calls per substep; ``"rk4"``: 4). ``preroll`` (s): the controller holds the start pose
    this long before the log starts, so the observer and the tracking error settle.
    """

    omega: float = 25.0
    zeta: float = 1.0
    observer_gain: float = 150.0
    friction_width: float = 0.005
    substeps: int = 8
    integrator: Literal["midpoint", "rk4"] = "midpoint"
    preroll: float = 1.0


@dataclass(frozen=True)
class NoiseSettings:
    """Bounded measurement noise and the true disturbance.

    ``position_resolution`` (rad or m): encoder step; the logged position is the true one
    rounded to it (error <= half a step). ``velocity`` (rad/s): bound of the uniform
    velocity noise. ``effort``: bound of the uniform noise on the logged effort, in the
    log's unit (A or N·m). ``disturbance_fraction``: the true disturbance stays within
    this fraction of ``[d]``'s half-width around its midpoint.
    """

    position_resolution: float = 2 * math.pi / 2**19
    velocity: float = 2e-4
    effort: float = 0.02
    disturbance_fraction: float = 0.3


@dataclass(frozen=True)
class MotionSettings:
    """The random desired motion: quintic segments through random waypoints.

    Waypoints lie in the middle ``span`` fraction of each joint's position range (URDF
    limits; ±pi for continuous joints, ±0.5 m for unlimited prismatic ones); segments last
    ``segment`` s; a joint moves at most ``max_step`` (rad) per segment and its peak speed
    stays near ``speed`` (rad/s) or below; the motion starts with ``rest`` s and ends with
    at least ``rest`` s at rest; the box's envelope stays inside ``static_fraction`` x
    the actuator limits at the waypoints (at rest) and inside ``limit_fraction`` x them
    along the motion.
    """

    speed: float = 0.6
    max_step: float = 1.2
    segment: tuple[float, float] = (1.5, 3.0)
    span: float = 0.7
    rest: float = 0.5
    limit_fraction: float = 0.8
    static_fraction: float = 0.6


@dataclass(frozen=True)
class BodyParams:
    """True barycentric parameters of one body of :attr:`RobotModel.bodies`.

    ``mass`` kg; ``com`` (3,) absolute COM in the body's frame (m); ``inertia`` (6,) about
    the COM in :data:`~iacli.config.INERTIA_KEYS` order (kg·m^2).
    """

    name: str
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, ...]


@dataclass(frozen=True)
class TrueParams:
    """One robot of the box. Per-joint tuples in configured joint order.

    ``rotor_inertia`` kg·m^2; ``viscous`` N·m·s/rad; ``coulomb`` (F_c1) and
    ``coulomb_extra`` (F_c2, a constant offset) N·m; ``torque_per_amp`` N·m/A or ``None``.
    """

    bodies: tuple[BodyParams, ...]
    rotor_inertia: tuple[float, ...]
    viscous: tuple[float, ...]
    coulomb: tuple[float, ...]
    coulomb_extra: tuple[float, ...]
    torque_per_amp: tuple[float, ...] | None

    def body(self, name: str) -> BodyParams:
        for b in self.bodies:
            if b.name == name:
                return b
        raise SimulationError(f"true params: no body {name!r} "
                              f"(bodies: {', '.join(b.name for b in self.bodies)})")

    def with_body(self, name: str, *, mass: float | None = None,
                  com: Sequence[float] | None = None,
                  inertia: Sequence[float] | None = None) -> TrueParams:
        """A copy with values of body ``name`` replaced (units as in :class:`BodyParams`)."""
        old = self.body(name)
        new = replace(old, mass=old.mass if mass is None else float(mass),
                      com=old.com if com is None else _xyz(com),
                      inertia=old.inertia if inertia is None else tuple(map(float, inertia)))
        return replace(self, bodies=tuple(new if b.name == name else b for b in self.bodies))


def _xyz(v: Sequence[float] | FloatArray) -> tuple[float, float, float]:
    a = [float(x) for x in v]
    if len(a) != 3:
        raise SimulationError(f"expected 3 coordinates, got {len(a)}")
    return (a[0], a[1], a[2])


@dataclass(frozen=True)
class SimResult:
    """A simulated log and what produced it.

    ``log``: the measured samples (``effort`` in ``unit``, A or N·m). ``truth``: JSON-able
    description (true parameters, controller, noise, motion, collisions, self-checks).
    ``q_true``, ``qd_true`` (T, n): true state at the sample instants; ``qdd_true`` (T, n):
    true acceleration just after each sample (t_k+); ``tau_ext`` (T, n): external torque at
    the samples (N·m); ``disturbance`` (T, n): the true ``d`` (N·m). ``free`` (T,): samples
    of free motion (outside every collision and its recovery time), the ones the
    self-checks cover.
    """

    log: LogChunk
    joints: tuple[str, ...]
    unit: Unit
    truth: dict[str, Any]
    q_true: FloatArray
    qd_true: FloatArray
    qdd_true: FloatArray
    tau_ext: FloatArray
    disturbance: FloatArray
    free: BoolArray
    params: TrueParams = field(repr=False)


# --------------------------------------------------------------------------- true parameters


def _ic_valid(ic6: FloatArray) -> bool:
    """A physically consistent inertia about the COM (eigenvalues >= 0, triangle rule)."""
    ev = np.linalg.eigvalsh(sym_from6(np.asarray(ic6, dtype=np.float64)))
    tol = 1e-12 * max(1.0, float(np.max(np.abs(ev))))
    return bool(ev[0] >= -tol and ev[0] + ev[1] >= ev[2] - tol)


def draw_true_params(cfg: Config | RobotModel, mode: ParamsMode = "random", *,
                     rng: np.random.Generator | None = None) -> TrueParams:
    """A robot of the box: ``"nominal"`` values, ``"random"`` (uniform in every interval)
    or ``"vertex"`` (every uncertain value at a random end of its interval: a corner).

    Inertias given as entry boxes are redrawn until physically consistent.
    """
    model = cfg if isinstance(cfg, RobotModel) else build_model(cfg)
    gen = rng if rng is not None else np.random.default_rng(0)
    if mode not in ("random", "vertex", "nominal"):
        raise SimulationError(f"true_params: expected random, vertex, nominal or a "
                              f"TrueParams, got {mode!r}")

    def pick(lo: float, hi: float, nom: float) -> float:
        if mode == "nominal" or lo == hi:
            return float(nom) if lo <= nom <= hi else float(lo)
        if mode == "vertex":
            return float(lo) if gen.uniform() < 0.5 else float(hi)
        return float(gen.uniform(lo, hi))

    bodies = []
    for b in model.bodies:
        if not b.uncertain:
            bodies.append(BodyParams(b.name, float(b.mass_nom), _xyz(b.com_nom),
                                     tuple(map(float, b.ic_nom))))
            continue
        mass = pick(b.mass.lo, b.mass.hi, b.mass_nom)
        com = _xyz([pick(b.com[k, 0], b.com[k, 1], b.com_nom[k]) for k in range(3)])
        if b.ic_box is None:
            assert b.inertia_scale is not None
            sc = b.inertia_scale
            ic = pick(sc.lo, sc.hi, sc.clip(1.0)) * b.ic_ref
        else:
            box = b.ic_box
            for _ in range(1000):
                ic = np.array([pick(box[k, 0], box[k, 1], b.ic_nom[k]) for k in range(6)])
                if mode == "nominal" or _ic_valid(ic):
                    break
            else:
                raise SimulationError(f"true params: no physically consistent inertia found "
                                      f"in the box of {b.name} ({mode})")
        bodies.append(BodyParams(b.name, mass, com, tuple(map(float, ic))))
    jb, perm = model.joint_box, model.perm

    def terms(a: FloatArray) -> tuple[float, ...]:
        nom = JointBox.nominal(a)
        return tuple(pick(float(a[perm[k], 0]), float(a[perm[k], 1]), float(nom[perm[k]]))
                     for k in range(model.n))

    tpa = terms(jb.torque_per_amp) if jb.torque_per_amp is not None else None
    return TrueParams(tuple(bodies), terms(jb.rotor), terms(jb.viscous), terms(jb.coulomb),
                      terms(jb.coulomb_extra), tpa)


def outside_box(model: RobotModel, p: TrueParams) -> list[str]:
    """Every value of ``p`` outside the model's box (one message each; [] if inside):
    body masses, COMs and inertias, and the per-joint terms."""
    out: list[str] = []
    for box in model.bodies:
        tb = p.body(box.name)
        where = f"true params: body {box.name}"
        if not box.mass.lo <= tb.mass <= box.mass.hi:
            out.append(f"{where}: mass {tb.mass:g} kg outside {box.mass}")
        for k in range(3):
            if not box.com[k, 0] <= tb.com[k] <= box.com[k, 1]:
                out.append(f"{where}: com {'xyz'[k]} {tb.com[k]:g} m outside "
                           f"[{box.com[k, 0]:g}, {box.com[k, 1]:g}]")
        ic = np.array(tb.inertia, dtype=np.float64)
        if box.ic_box is not None:
            bad = (ic < box.ic_box[:, 0]) | (ic > box.ic_box[:, 1])
            out.extend(f"{where}: inertia {INERTIA_KEYS[k]} {ic[k]:g} outside the box"
                       for k in np.flatnonzero(bad))
        else:
            sc = box.inertia_scale
            assert sc is not None
            k = int(np.argmax(np.abs(box.ic_ref)))
            s = ic[k] / box.ic_ref[k] if box.ic_ref[k] != 0 else 1.0
            if not (sc.lo * (1 - 1e-12) <= s <= sc.hi * (1 + 1e-12)
                    and np.allclose(ic, s * box.ic_ref, rtol=1e-9, atol=1e-15)):
                out.append(f"{where}: inertia must be scale x the URDF inertia with scale "
                           f"in {sc}")
    jb, perm = model.joint_box, model.perm
    checks: list[tuple[str, tuple[float, ...] | None, FloatArray | None]] = [
        ("rotor_inertia", p.rotor_inertia, jb.rotor), ("viscous", p.viscous, jb.viscous),
        ("coulomb", p.coulomb, jb.coulomb), ("coulomb_extra", p.coulomb_extra, jb.coulomb_extra),
        ("torque_per_amp", p.torque_per_amp, jb.torque_per_amp)]
    for key, vals, box_a in checks:
        if box_a is None or vals is None:
            continue
        for k, v in enumerate(vals):
            lo, hi = box_a[perm[k]]
            if not lo <= v <= hi:
                out.append(f"true params: {key}.{model.config.joints[k]} {v:g} "
                           f"outside [{lo:g}, {hi:g}]")
    return out


def _check_inside(model: RobotModel, p: TrueParams) -> None:
    """Raise :class:`SimulationError` unless ``p`` is a robot of the box."""
    names = sorted(b.name for b in model.bodies)
    if names != sorted(b.name for b in p.bodies):
        raise SimulationError(f"true params: bodies {sorted(b.name for b in p.bodies)} do "
                              f"not match the model's {names}")
    jb = model.joint_box
    for key, vals, box_a in (("rotor_inertia", p.rotor_inertia, jb.rotor),
                             ("viscous", p.viscous, jb.viscous),
                             ("coulomb", p.coulomb, jb.coulomb),
                             ("coulomb_extra", p.coulomb_extra, jb.coulomb_extra),
                             ("torque_per_amp", p.torque_per_amp, jb.torque_per_amp)):
        if box_a is None or vals is None:
            if box_a is not None:
                raise SimulationError(f"true params: {key} missing")
            if vals is not None:
                raise SimulationError(f"true params: {key} given, the config has none")
            continue
        if len(vals) != model.n:
            raise SimulationError(f"true params: {key} needs {model.n} values")
    miss = outside_box(model, p)
    if miss:
        raise SimulationError(miss[0])
    for box in model.bodies:
        if not _ic_valid(np.array(p.body(box.name).inertia, dtype=np.float64)):
            raise SimulationError(f"true params: body {box.name}: inertia is not physically "
                                  "consistent")


def _pin_model_with(model: RobotModel, bodies: Sequence[BodyParams],
                    rotor_model: FloatArray) -> Any:
    """A copy of ``model.pin_model`` with these bodies' inertias and ``armature``
    ``rotor_model`` (n,) (model order)."""
    import pinocchio as pin

    pm = pin.Model(model.pin_model)
    by_name = {b.name: b for b in bodies}
    pis = np.zeros((model.n, 10))
    for box in model.bodies:
        tb = by_name[box.name]
        pis[box.joint] += box.tmat @ barycentric_to_pi(tb.mass, np.array(tb.com),
                                                       np.array(tb.inertia))
    for j in range(model.n):
        pm.inertias[j + 1] = pin.Inertia.FromDynamicParameters(pis[j])
    pm.armature = np.asarray(rotor_model, dtype=np.float64).copy()
    return pm


# --------------------------------------------------------------------------- motion


@dataclass(frozen=True)
class Motion:
    """A random desired motion: the sampled ``trajectory`` (configured order) and the
    ``waypoints`` (K, n) and segment ``durations`` (K - 1,) (s) it was built from."""

    trajectory: Trajectory
    waypoints: FloatArray
    durations: FloatArray


def _position_range(cfg: Config, joint: str) -> tuple[float, float]:
    uj = cfg.urdf_info.joints[joint]
    if uj.type == "continuous" or uj.lower is None or uj.upper is None:
        return (-0.5, 0.5) if uj.type == "prismatic" else (-math.pi, math.pi)
    return float(uj.lower), float(uj.upper)


PIECE_S = 10.0
"""Long motions are drawn as rest-to-rest pieces of about this many seconds (a single draw
of many segments is rejected too often)."""


def random_motion(cfg: Config, rng: np.random.Generator, samples: int, dt: float,
                  settings: MotionSettings | None = None, *,
                  model: RobotModel | None = None, start: FloatArray | None = None) -> Motion:
    """A smooth random motion of ``samples`` points every ``dt`` s, at rest at both ends.

    Quintic segments (:func:`~iacli.trajectory.waypoint_trajectory`) through random
    waypoints inside the joint limits. A draw is rejected when its velocity changes sign
    inside a segment (reversals then happen at waypoints, at zero acceleration, and cross
    the zero-velocity band slowly, like the paper's motions) or when the guaranteed
    envelope of the box (every 5th sample) leaves ``settings.limit_fraction`` of the
    configured current (else torque) limits: every robot of the box can follow it, with
    room for the controller's feedback.
    """
    ms = settings or MotionSettings()
    total = (samples - 1) * dt
    if total > 1.5 * PIECE_S:
        return _piecewise_motion(cfg, rng, samples, dt, ms, model, start)
    ranges = np.array([_position_range(cfg, j) for j in cfg.joints])
    mid = ranges.mean(axis=1)
    half = 0.5 * ms.span * (ranges[:, 1] - ranges[:, 0])
    moving = total - 2 * ms.rest
    if moving < 0.2:
        raise SimulationError(f"duration {total + dt:g} s leaves no time to move between the "
                              f"{ms.rest:g} s rests")
    seg_lo = min(ms.segment[0], moving)
    limits = cfg.limits.current or cfg.limits.torque
    rm = model if model is not None or limits is None else build_model(cfg)
    for _ in range(200):
        durs: list[float] = []
        while sum(durs) + seg_lo <= moving:
            durs.append(float(rng.uniform(seg_lo, max(seg_lo, ms.segment[1]))))
        durs[-1] = min(durs[-1], moving - sum(durs[:-1]))
        lo, hi = mid - half, mid + half
        wps = [np.asarray(start, float) if start is not None else
               _pose(cfg, rm, limits, rng, lo, hi, ms.static_fraction)]
        for d in durs:
            reach = np.minimum(ms.speed * d / 1.875, ms.max_step)  # quintic peak = 1.875 mean
            wps.append(_pose(cfg, rm, limits, rng, np.maximum(lo, wps[-1] - reach),
                             np.minimum(hi, wps[-1] + reach), ms.static_fraction))
        all_wps = np.array([wps[0], *wps, wps[-1]])
        all_durs = np.array([ms.rest, *durs, total - ms.rest - sum(durs)])
        traj = waypoint_trajectory(all_wps, list(all_durs), cfg.joints, samples=samples)
        knots = np.concatenate([[0.0], np.cumsum(all_durs)])
        if not _reversals_at_knots(traj, knots, dt):
            continue
        if rm is not None and limits is not None and not _within_limits(
                cfg, rm, traj, limits, ms.limit_fraction):
            continue
        return Motion(traj, all_wps, all_durs)
    raise SimulationError("could not draw a motion without fast velocity reversals and "
                          "inside the actuator limits in 200 tries; try another seed "
                          "(--seed) or slower motion settings (MotionSettings)")


def _piecewise_motion(cfg: Config, rng: np.random.Generator, samples: int, dt: float,
                      ms: MotionSettings, model: RobotModel | None,
                      start: FloatArray | None) -> Motion:
    """Rest-to-rest pieces of about :data:`PIECE_S` s, each starting where the last ended."""
    steps = samples - 1
    n_p = math.ceil(steps * dt / PIECE_S)
    per = [steps // n_p + (1 if i < steps % n_p else 0) for i in range(n_p)]
    times, qs, qds, qdds = [], [], [], []
    wps: list[FloatArray] = []
    durs: list[float] = []
    offset = 0.0
    pose = start
    for k, st in enumerate(per):
        mo = random_motion(cfg, rng, st + 1, dt, ms, model=model, start=pose)
        tr = mo.trajectory
        cut = 0 if k == 0 else 1          # the junction sample is the previous piece's last
        times.append(tr.time[cut:] - tr.time[0] + offset)
        qs.append(tr.q[cut:])
        qds.append(tr.qd[cut:])
        qdds.append(tr.qdd[cut:])
        wps.extend(mo.waypoints if k == 0 else mo.waypoints[1:])
        durs.extend(mo.durations.tolist())
        offset += st * dt
        pose = mo.waypoints[-1]
    traj = Trajectory(np.concatenate(times), np.concatenate(qs), np.concatenate(qds),
                      np.concatenate(qdds), cfg.joints)
    return Motion(traj, np.array(wps), np.array(durs))


def _pose(cfg: Config, rm: RobotModel | None, limits: tuple[Interval, ...] | None,
          rng: np.random.Generator, lo: FloatArray, hi: FloatArray,
          fraction: float) -> FloatArray:
    """A random pose (n,) in [lo, hi] where the box's envelope at rest stays inside
    ``fraction`` x the limits (the first of 32 candidates that does; else the best)."""
    cand = rng.uniform(lo, hi, (32, cfg.n))
    if rm is None or limits is None:
        return np.asarray(cand[0])
    from iacli.dynamics.envelope import torque_envelope

    unit: Unit = "current" if cfg.limits.current is not None else "torque"
    zero = np.zeros_like(cand)
    env = torque_envelope(rm, cand, zero, (zero, zero), unit=unit)
    lim = np.array([max(-iv.lo, iv.hi) for iv in limits])
    use = np.max(np.maximum(np.abs(env.lower), np.abs(env.upper)) / lim, axis=1)
    ok = np.flatnonzero(use <= fraction)
    return np.asarray(cand[ok[0]] if ok.size else cand[np.argmin(use)])


def _within_limits(cfg: Config, rm: RobotModel, traj: Trajectory,
                   limits: tuple[Interval, ...], fraction: float) -> bool:
    """True if the box's envelope along ``traj`` stays inside ``fraction`` x limits."""
    from iacli.dynamics.envelope import torque_envelope

    sel = slice(None, None, 5)
    unit: Unit = "current" if cfg.limits.current is not None else "torque"
    env = torque_envelope(rm, traj.q[sel], traj.qd[sel], (traj.qdd[sel], traj.qdd[sel]),
                          unit=unit)
    lo = np.array([iv.lo for iv in limits]) * fraction
    hi = np.array([iv.hi for iv in limits]) * fraction
    return bool(np.all(env.lower >= lo) and np.all(env.upper <= hi))


def _reversals_at_knots(traj: Trajectory, knots: FloatArray, dt: float) -> bool:
    """True if every velocity sign change happens within a few samples of a waypoint."""
    s = np.sign(np.where(np.abs(traj.qd) < 1e-9, 0.0, traj.qd))
    for j in range(s.shape[1]):
        nz = np.flatnonzero(s[:, j])
        flips = nz[1:][s[nz[1:], j] != s[nz[:-1], j]]
        for k in flips:
            if np.min(np.abs(knots - traj.time[k])) > 0.1 + 2 * dt:
                return False
    return True


# --------------------------------------------------------------------------- simulation


def _smooth_sign(v: FloatArray, width: FloatArray) -> FloatArray:
    """C^1 sign: ``1.5 x - 0.5 x^3`` with ``x = v / width`` inside, the exact sign outside."""
    x = np.clip(v / width, -1.0, 1.0)
    return np.asarray(x * (1.5 - 0.5 * x * x))


def _disturbance(rng: np.random.Generator, jb: JointBox, frac: float,
                 times: FloatArray) -> tuple[FloatArray, dict[str, Any]]:
    """True disturbance (len(times), n), model order, N·m: the midpoint of ``[d]`` plus
    ``frac`` x half-width x a sum of 3 sinusoids (0.1-2 Hz) normalised to [-1, 1]."""
    n = jb.disturbance.shape[0]
    freq = rng.uniform(0.1, 2.0, (3, n))
    phase = rng.uniform(0, 2 * np.pi, (3, n))
    amp = rng.uniform(0.2, 1.0, (3, n))
    amp /= amp.sum(axis=0)
    mid = JointBox.nominal(jb.disturbance)
    half = 0.5 * (jb.disturbance[:, 1] - jb.disturbance[:, 0]) * frac
    s = np.zeros((len(times), n))
    for c in range(3):
        s += amp[c] * np.sin(2 * np.pi * freq[c] * times[:, None] + phase[c])
    return mid + half * s, {"freq_hz": freq.T.tolist(), "phase_rad": phase.T.tolist(),
                            "amp": (amp * half).T.tolist(), "offset": mid.tolist()}


def _limits(cfg: Config, unit: str, inv: NDArray[np.int64]) -> tuple[FloatArray, FloatArray]:
    """Command limits (model order) in the effort's unit; ±inf when not configured."""
    lim: tuple[Interval, ...] | None = (cfg.limits.current if unit == "current"
                                        else cfg.limits.torque)
    if lim is None:
        return np.full(cfg.n, -np.inf), np.full(cfg.n, np.inf)
    return np.array([iv.lo for iv in lim])[inv], np.array([iv.hi for iv in lim])[inv]


def _validate(cfg: Config, jb: JointBox, ns: NoiseSettings, cs: ControllerSettings,
              collisions: Sequence[Collision], t0: float, duration: float, dt: float,
              friction_smoothing: float, tpa_t: FloatArray) -> FloatArray:
    """Reject settings the detector's model cannot explain; return the true friction
    smoothing width (n,) (rad/s, model order)."""
    n = cfg.n
    band = jb.band
    w_avail = np.minimum(band[:, 1] - ns.velocity, -(band[:, 0] + ns.velocity))
    if np.any(w_avail <= 0):
        raise SimulationError(
            f"noise.velocity = {ns.velocity:g} rad/s: the zero-velocity band "
            f"(friction.zero_velocity_band) must contain 0 with more than the velocity noise "
            f"on both sides, else measured and true Coulomb signs can differ outside it")
    if not 0 < friction_smoothing <= 1:
        raise SimulationError("friction_smoothing must be in (0, 1]")
    if not 0 <= ns.disturbance_fraction <= 1:
        raise SimulationError("noise.disturbance_fraction must be in [0, 1]")
    if min(ns.velocity, ns.effort, ns.position_resolution) < 0:
        raise SimulationError("noise bounds must be >= 0")
    d_half = 0.5 * (jb.disturbance[:, 1] - jb.disturbance[:, 0])
    vis_hi = np.max(np.abs(jb.viscous), axis=1)
    need = ns.disturbance_fraction * d_half + ns.effort * tpa_t + vis_hi * ns.velocity
    if np.any((need > 0) & (need >= d_half)):
        raise SimulationError(
            f"noise: effort noise {ns.effort:g} (x torque_per_amp), viscous x velocity noise "
            f"and {ns.disturbance_fraction:g} x the disturbance do not fit inside [d] "
            f"(disturbance) of every joint")
    if cs.integrator not in ("rk4", "midpoint") or cs.substeps < 1:
        raise SimulationError(f"controller: integrator must be rk4 or midpoint with substeps "
                              f">= 1, got {cs.integrator!r}, {cs.substeps}")
    if cs.observer_gain * dt >= 1.0:
        raise SimulationError(f"controller.observer_gain x dt = {cs.observer_gain * dt:g} "
                              f"must be < 1 (the discrete observer is unstable otherwise)")
    for c in collisions:
        if c.kind not in ("hit", "push"):
            raise SimulationError(f"collision kind {c.kind!r}: expected hit or push")
        if len(c.torque) != n:
            raise SimulationError(f"collision at {c.t_start:g} s: torque needs {n} values "
                                  f"(configured joint order)")
        if not t0 <= c.t_start < c.t_end <= t0 + duration:
            raise SimulationError(f"collision [{c.t_start:g}, {c.t_end:g}] s must lie in the "
                                  f"log [{t0:g}, {t0 + duration:g}] s with start < end")
        if c.kind == "push" and not 0 < c.ramp <= 0.5:
            raise SimulationError("collision ramp must be in (0, 0.5]")
    return np.asarray(friction_smoothing * w_avail)


@dataclass
class _Run:
    """Outputs of the control loop, (steps, n) model order, all periods incl. pre-roll."""

    q_meas: FloatArray
    v_meas: FloatArray
    q_true: FloatArray
    v_true: FloatArray
    a_true: FloatArray
    cmd: FloatArray
    sat: BoolArray
    observer: FloatArray


def simulate(
    cfg: Config,
    *,
    duration: float = 10.0,
    dt: float = 0.002,
    t0: float = 0.0,
    seed: int = 0,
    true_params: ParamsMode | TrueParams = "random",
    collisions: Sequence[Collision] = (),
    controller: ControllerSettings | None = None,
    noise: NoiseSettings | None = None,
    motion: MotionSettings | Trajectory | None = None,
    unit: Unit | None = None,
    recovery: float = 0.5,
    friction_smoothing: float = 0.5,
    reversal_window: float = 0.06,
    strict: bool = False,
    model: RobotModel | None = None,
) -> SimResult:
    """Simulate ``duration`` s of the configured robot, controlled and sampled every ``dt``
    s: T = round(duration / dt) samples at ``t_k = t0 + k dt`` (the log's clock, s; collision
    times are on it).

    ``seed`` fixes everything drawn (true parameters, motion, disturbance, noise), each from
    its own stream: the same seed with and without ``collisions`` gives the same robot,
    motion and noise. ``true_params``: a mode of :func:`draw_true_params` or an explicit
    :class:`TrueParams` (checked to lie in the box). ``motion``: settings of
    :func:`random_motion`, or a desired :class:`~iacli.trajectory.Trajectory` with T
    samples at ``t_k`` (configured order). ``unit`` of the logged effort: default
    the config's ``detection.signal`` (what the detector will read it as).
    ``recovery`` (s): samples this long after a collision are left out of the free-motion
    checks. ``friction_smoothing``: the true Coulomb sign is smoothed over ``|qd| < w``,
    ``w`` this fraction of (band half-width - velocity noise bound). ``reversal_window``
    (s): see the module docstring (settled samples). ``strict``: raise
    :class:`SimulationError` when a self-check fails (else a warning, and
    ``truth["checks"]["ok"]`` says which). ``model``: ``build_model(cfg)``, to reuse.

    Raises :class:`SimulationError` up front for settings the detector's model cannot
    explain: velocity noise not inside the zero-velocity band, effort noise + disturbance
    not inside ``[d]``, collisions outside the log, an unstable observer gain.
    """
    t_wall = time.perf_counter()
    rm = model if model is not None else build_model(cfg)
    cs = controller or ControllerSettings()
    ns = noise or NoiseSettings()
    n, perm, jb = rm.n, rm.perm, rm.joint_box
    inv = np.argsort(perm)
    if unit is None:
        unit = "current" if cfg.detection.signal == "current" else "torque"
    if unit == "current":
        cfg.require_torque_per_amp("a simulated current log")
    elif unit != "torque":
        raise SimulationError(f"unit: expected torque or current, got {unit!r}")
    steps = round(duration / dt)
    if steps < 2 or abs(steps * dt - duration) > 1e-9 * max(1.0, duration):
        raise SimulationError(f"duration {duration:g} s must be a whole number (>= 2) of "
                              f"dt = {dt:g} s")
    rng_par, rng_mot, rng_dist, rng_noise = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4))

    # ---- the true robot and the controller's nominal one
    if isinstance(true_params, TrueParams):
        tp, mode = true_params, "explicit"
        _check_inside(rm, tp)
    else:
        tp, mode = draw_true_params(rm, true_params, rng=rng_par), str(true_params)
    nom = draw_true_params(rm, "nominal")

    def mord(vals: Sequence[float]) -> FloatArray:
        return np.asarray(vals, dtype=np.float64)[inv]

    truej = {"rotor": mord(tp.rotor_inertia), "viscous": mord(tp.viscous),
             "coulomb": mord(tp.coulomb), "coulomb_extra": mord(tp.coulomb_extra)}
    if unit == "current":
        assert tp.torque_per_amp is not None and jb.torque_per_amp is not None
        tpa_t, tpa_n = mord(tp.torque_per_amp), JointBox.nominal(jb.torque_per_amp)
    else:
        tpa_t = tpa_n = np.ones(n)
    width = _validate(cfg, jb, ns, cs, collisions, t0, duration, dt, friction_smoothing,
                      tpa_t)
    pm_true = _pin_model_with(rm, tp.bodies, truej["rotor"])
    pm_nom = _pin_model_with(rm, nom.bodies, JointBox.nominal(jb.rotor))

    # ---- desired motion, configured order -> model order, with the pre-roll hold
    if isinstance(motion, Trajectory):
        traj = motion
        motion_info: dict[str, Any] = {"kind": "given"}
        if traj.q.shape != (steps, n) or not np.allclose(
                traj.time - traj.time[0], np.arange(steps) * dt, atol=1e-9):
            raise SimulationError(f"motion: the trajectory must have {steps} samples every "
                                  f"{dt:g} s")
    else:
        mo = random_motion(cfg, rng_mot, steps, dt, motion, model=rm)
        traj = mo.trajectory
        motion_info = {"kind": "random quintic segments", "waypoints": mo.waypoints.tolist(),
                       "durations": mo.durations.tolist(),
                       "settings": asdict(motion or MotionSettings())}
    pre = round(cs.preroll / dt)
    total = pre + steps
    q_des = np.concatenate([np.repeat(traj.q[:1, inv], pre, axis=0), traj.q[:, inv]])
    qd_des = np.concatenate([np.zeros((pre, n)), traj.qd[:, inv]])
    a_des = np.concatenate([np.zeros((pre, n)), traj.qdd[:, inv]])

    # ---- forces on the grid of half substeps (every integrator stage time)
    sub = cs.substeps
    grid_t = (t0 - pre * dt) + np.arange(total * 2 * sub + 1, dtype=np.float64) * (0.5 * dt
                                                                                   / sub)
    dist_grid, dist_info = _disturbance(rng_dist, jb, ns.disturbance_fraction, grid_t)
    ext_grid = np.zeros_like(dist_grid)
    for c in collisions:
        ext_grid += c.shape(grid_t)[:, None] * np.asarray(c.torque, dtype=np.float64)[inv]
    vnoise = rng_noise.uniform(-ns.velocity, ns.velocity, (total, n))
    enoise = rng_noise.uniform(-ns.effort, ns.effort, (total, n))

    run = _control_loop(rm, cs, ns, pm_true, pm_nom, truej, jb, tpa_t, tpa_n, width,
                        _limits(cfg, unit, inv), q_des, qd_des, a_des,
                        dist_grid + ext_grid, vnoise, dt)
    wall = time.perf_counter() - t_wall

    # ---- the logged part
    sl = slice(pre, total)
    at_samples = np.arange(pre, total) * 2 * sub
    effort = run.cmd[sl] + enoise[sl]
    t_log = t0 + np.arange(steps, dtype=np.float64) * dt
    free = np.ones(steps, dtype=bool)
    for c in collisions:
        free &= ~((t_log >= c.t_start - 1e-12) & (t_log <= c.t_end + recovery))
    checks = _self_checks(rm, pm_true, unit, run.q_meas[sl], run.v_meas[sl], run.v_true[sl],
                          run.a_true[sl], effort, a_des[sl], tpa_t, truej, width, free,
                          run.sat[sl], ns, dist_grid[at_samples], dt, reversal_window)

    def cfg_order(a: FloatArray) -> FloatArray:
        return np.ascontiguousarray(a[:, perm])

    chunk = LogChunk(
        t=t_log, position=cfg_order(run.q_meas[sl]), velocity=cfg_order(run.v_meas[sl]),
        effort=cfg_order(effort), desired_position=cfg_order(q_des[sl]),
        desired_velocity=cfg_order(qd_des[sl]), desired_acceleration=cfg_order(a_des[sl]),
        index=np.arange(steps, dtype=np.int64))
    truth = _truth(cfg, rm, tp, mode, seed, t_log, dt, unit, cs, ns, width, dist_info,
                   collisions, motion_info, checks, wall, recovery)
    failed = [k for k, ok in checks["ok"].items() if not ok]
    if failed:
        msg = (f"simulation self-check failed: {', '.join(failed)} (figures in "
               f"truth['checks'])")
        if strict:
            raise SimulationError(msg)
        log.warning("%s", msg)
    log.info("simulated %d samples (+%d pre-roll) in %.2f s", steps, pre, wall)
    return SimResult(chunk, cfg.joints, unit, truth, cfg_order(run.q_true[sl]),
                     cfg_order(run.v_true[sl]), cfg_order(run.a_true[sl]),
                     cfg_order(ext_grid[at_samples]), cfg_order(dist_grid[at_samples]),
                     free, tp)


def _pin_q(rm: RobotModel) -> Callable[[FloatArray], FloatArray]:
    """Joint positions (n,) model order -> pinocchio's configuration vector."""
    if (rm.pin_model.nq == rm.n and not np.any(rm.q_unbounded)
            and np.array_equal(rm.q_index, np.arange(rm.n))):
        return lambda q: q
    return rm.to_pin_q


def _control_loop(rm: RobotModel, cs: ControllerSettings, ns: NoiseSettings, pm_true: Any,
                  pm_nom: Any, truej: dict[str, FloatArray], jb: JointBox,
                  tpa_t: FloatArray, tpa_n: FloatArray, width: FloatArray,
                  limits: tuple[FloatArray, FloatArray], q_des: FloatArray,
                  qd_des: FloatArray, a_des: FloatArray, force_grid: FloatArray,
                  vnoise: FloatArray, dt: float) -> _Run:
    """The sampled controller and the integrated true dynamics (arrays model order).

    ``force_grid`` (2 substeps x periods + 1, n): disturbance + external torque (N·m) at
    every half substep. Per period k: measure, compute the command, hold it for ``dt``
    while integrating ``M qdd + C qd + g + friction = tpa_true x cmd + force``.
    """
    import pinocchio as pin

    total, n = q_des.shape
    d_true, d_nom = pm_true.createData(), pm_nom.createData()
    pq = _pin_q(rm)
    visc_n, fc1_n = JointBox.nominal(jb.viscous), JointBox.nominal(jb.coulomb)
    fc2_n = JointBox.nominal(jb.coulomb_extra)
    fw = np.full(n, cs.friction_width)
    kp, kd, ko = cs.omega**2, 2 * cs.zeta * cs.omega, cs.observer_gain
    cmd_lo, cmd_hi = limits
    res = ns.position_resolution
    sub = cs.substeps
    h = dt / sub
    hh, h6 = 0.5 * h, h / 6.0
    rk4 = cs.integrator == "rk4"
    visc_t, fc2_t = truej["viscous"], truej["coulomb_extra"]
    inv_w = 1.0 / width
    c1, c3 = 1.5 * truej["coulomb"], -0.5 * truej["coulomb"]
    aba, vmax, vmin = pin.aba, np.maximum, np.minimum

    def accel(q: FloatArray, v: FloatArray, base: FloatArray) -> FloatArray:
        """True acceleration; ``base`` (n,) = drive torque - F_c2 + disturbance + external
        torque, N·m; F_v v + F_c1 sgn~(v) (eq. 21, C^1 cubic sign) is subtracted here."""
        x = vmin(vmax(v * inv_w, -1.0), 1.0)
        return np.asarray(aba(pm_true, d_true, pq(q), v,
                              base - visc_t * v - x * (c1 + c3 * (x * x))))

    def new() -> FloatArray:
        return np.empty((total, n))

    out = _Run(new(), new(), new(), new(), new(), new(), np.zeros((total, n), dtype=bool),
               new())
    q, v = q_des[0].copy(), np.zeros(n)
    obs_sum = np.zeros(n)
    p0: FloatArray | None = None
    for k in range(total):
        qm = res * np.round(q / res) if res > 0 else q.copy()
        vm = v + vnoise[k]
        qp = pq(qm)
        # momentum observer on the nominal model: p_dot = tau - beta + delta, r -> delta
        mn = pin.crba(pm_nom, d_nom, qp)
        p = (np.triu(mn) + np.triu(mn, 1).T) @ vm
        cor = pin.computeCoriolisMatrix(pm_nom, d_nom, qp, vm)
        grav = pin.computeGeneralizedGravity(pm_nom, d_nom, qp)
        ff = visc_n * qd_des[k] + fc1_n * _smooth_sign(qd_des[k], fw) + fc2_n
        beta = grav + ff - cor.T @ vm
        if p0 is None:
            p0 = p.copy()
        r = ko * (p - p0 - obs_sum) if ko > 0 else np.zeros(n)
        u = a_des[k] + kp * (q_des[k] - qm) + kd * (qd_des[k] - vm)
        cmd = (np.asarray(pin.rnea(pm_nom, d_nom, qp, vm, u)) + ff - r) / tpa_n
        out.sat[k] = (cmd < cmd_lo) | (cmd > cmd_hi)
        cmd = np.clip(cmd, cmd_lo, cmd_hi)
        obs_sum += dt * (tpa_n * cmd - beta + r)
        out.q_meas[k], out.v_meas[k], out.q_true[k], out.v_true[k] = qm, vm, q, v
        out.cmd[k], out.observer[k] = cmd, r
        stage = force_grid[2 * sub * k: 2 * sub * (k + 1) + 1] + (tpa_t * cmd - fc2_t)
        for s in range(sub):
            a1 = accel(q, v, stage[2 * s])
            if s == 0:
                out.a_true[k] = a1
            v2 = v + hh * a1
            a2 = accel(q + hh * v, v2, stage[2 * s + 1])
            if rk4:
                v3 = v + hh * a2
                a3 = accel(q + hh * v2, v3, stage[2 * s + 1])
                v4 = v + h * a3
                a4 = accel(q + h * v3, v4, stage[2 * s + 2])
                q = q + h6 * (v + 2.0 * (v2 + v3) + v4)
                v = v + h6 * (a1 + 2.0 * (a2 + a3) + a4)
            else:
                q = q + h * v2
                v = v + h * a2
    return out


def _self_checks(rm: RobotModel, pm_true: Any, unit: str, qm: FloatArray, vm: FloatArray,
                 vt: FloatArray, at: FloatArray, effort: FloatArray, a_des: FloatArray,
                 tpa_t: FloatArray, truej: dict[str, FloatArray], width: FloatArray,
                 free: BoolArray, sat: BoolArray, ns: NoiseSettings, dist: FloatArray,
                 dt: float, window: float) -> dict[str, Any]:
    """The realised model assumptions (module docstring), arrays (T, n) model order;
    figures per configured joint, over the free-motion samples."""
    import pinocchio as pin

    perm, jb, names = rm.perm, rm.joint_box, rm.config.joints
    t_n = qm.shape[0]
    data = pm_true.createData()
    pq = _pin_q(rm)
    acc_lo, acc_hi = jb.accel_error[:, 0], jb.accel_error[:, 1]
    qdd_c = np.clip(at, a_des + acc_lo, a_des + acc_hi)
    tau_eff = effort * tpa_t
    rb_true = np.empty_like(qm)
    rb_clip = np.empty_like(qm)
    for k in range(t_n):
        qp = pq(qm[k])
        rb_true[k] = pin.rnea(pm_true, data, qp, vm[k], at[k])
        rb_clip[k] = pin.rnea(pm_true, data, qp, vm[k], qdd_c[k])
    friction = (truej["viscous"] * vm + truej["coulomb"] * _smooth_sign(vt, width)
                + truej["coulomb_extra"])
    resid = tau_eff - rb_true - friction
    d_lo, d_hi = jb.disturbance[:, 0], jb.disturbance[:, 1]
    resid_margin = np.minimum(resid - d_lo, d_hi - resid)
    # witness: true rigid body, clipped qdd; viscous, Coulomb (eq. 21), [d] as intervals
    need = tau_eff - rb_clip
    v_lo = np.minimum(jb.viscous[:, 0] * vm, jb.viscous[:, 1] * vm)
    v_hi = np.maximum(jb.viscous[:, 0] * vm, jb.viscous[:, 1] * vm)
    sg_lo = np.where(vm - jb.band[:, 1] > 0, 1.0, -1.0)
    sg_hi = np.where(vm - jb.band[:, 0] < 0, -1.0, 1.0)
    c_lo = np.where(sg_lo > 0, jb.coulomb[:, 0], -jb.coulomb[:, 1])
    c_hi = np.where(sg_hi < 0, -jb.coulomb[:, 0], jb.coulomb[:, 1])
    cert = np.minimum(need - (v_lo + c_lo + jb.coulomb_extra[:, 0] + d_lo),
                      (v_hi + c_hi + jb.coulomb_extra[:, 1] + d_hi) - need)
    # settled samples: no joint inside its zero-velocity band within +-window
    in_band = np.any((vm <= jb.band[:, 1]) & (vm >= jb.band[:, 0]), axis=1)
    w = round(window / dt)
    near = np.convolve(in_band.astype(np.float64), np.ones(2 * w + 1), mode="same") > 0.5
    f = free
    settled = f & ~near
    abs_err = np.abs(at - a_des)
    over = abs_err > np.maximum(np.abs(acc_lo), np.abs(acc_hi))

    def per_joint(a: FloatArray, mask: BoolArray,
                  fn: Callable[[FloatArray], FloatArray]) -> dict[str, float | None]:
        if not np.any(mask):
            return {j: None for j in names}
        vals = fn(a[mask])
        return {names[k]: float(vals[perm[k]]) for k in range(len(names))}

    def amax(a: FloatArray) -> FloatArray:
        return np.asarray(np.max(a, axis=0))

    def amin(a: FloatArray) -> FloatArray:
        return np.asarray(np.min(a, axis=0))

    def p99(a: FloatArray) -> FloatArray:
        return np.asarray(np.quantile(a, 0.99, axis=0))

    cert_f = np.where(f[:, None], cert, np.inf)
    worst = int(np.argmin(np.min(cert_f, axis=1))) if np.any(f) else -1
    checks: dict[str, Any] = {
        "samples_free": int(f.sum()),
        "samples_settled": int(settled.sum()),
        "reversal_window_s": window,
        "accel_error_allowed": {names[k]: [float(acc_lo[perm[k]]), float(acc_hi[perm[k]])]
                                for k in range(len(names))},
        "accel_error_max_settled": per_joint(abs_err, settled, amax),
        "accel_error_max": per_joint(abs_err, f, amax),
        "accel_error_p99": per_joint(abs_err, f, p99),
        "accel_error_exceeded_samples": int(np.sum(np.any(over & f[:, None], axis=1))),
        "accel_error_exceeded_settled_samples": int(np.sum(np.any(over & settled[:, None],
                                                                  axis=1))),
        "residual_max_abs": per_joint(np.abs(resid), f, amax),
        "residual_margin_min": per_joint(resid_margin, f, amin),
        "certificate_margin_min": per_joint(cert, f, amin),
        "certificate_worst_sample": worst,
        "velocity_noise_max": float(np.max(np.abs(vm - vt))),
        "disturbance_max_abs": per_joint(np.abs(dist), np.ones(t_n, dtype=bool), amax),
        "effort_noise_bound": ns.effort,
        "saturated_samples": int(np.sum(np.any(sat & f[:, None], axis=1))),
        "units": {"accel": "rad/s^2", "residual, certificate, disturbance": "N·m",
                  "velocity_noise": "rad/s", "effort_noise_bound": unit},
    }
    checks["ok"] = _verdicts(rm, checks, over & settled[:, None], resid_margin[f], cert[f],
                             np.abs(vm - vt))
    return checks


def _verdicts(rm: RobotModel, checks: dict[str, Any], over_settled: BoolArray,
              resid_margin: FloatArray, cert: FloatArray, vnoise: FloatArray
              ) -> dict[str, bool]:
    """The pass/fail self-checks of the detector form the config uses (module docstring):
    the per-sample form (eq. 20) needs the acceleration error, the certificate and the
    velocity noise inside the zero-velocity band; the momentum form (the default: the
    simulated log has velocities) needs no acceleration and widens the Coulomb sign
    interval by ``velocity_error``, which must bound the velocity noise. Arrays (T, n)
    model order; ``resid_margin``, ``cert`` on the free samples."""
    jb = rm.joint_box
    ok = {"residual_inside_d": bool(np.all(resid_margin > 0)),
          "no_saturation": checks["saturated_samples"] == 0}
    if rm.config.detection.form == "per_sample":
        band_half = np.minimum(jb.band[:, 1], -jb.band[:, 0])
        return {"accel_error_settled": bool(not np.any(over_settled)), **ok,
                "certificate": bool(np.all(cert > 0)),
                "velocity_noise_inside_band": bool(np.all(vnoise < band_half))}
    eps = np.asarray(rm.config.terms.velocity_error_bound())[np.argsort(rm.perm)]
    checks["form"] = "momentum (accel_error_* and certificate: per-sample form, not checked)"
    return {**ok, "velocity_noise_inside_velocity_error": bool(np.all(vnoise <= eps))}


def _truth(cfg: Config, rm: RobotModel, tp: TrueParams, mode: str, seed: int,
           t_log: FloatArray, dt: float, unit: str, cs: ControllerSettings, ns: NoiseSettings,
           width: FloatArray, dist_info: dict[str, Any], collisions: Sequence[Collision],
           motion_info: dict[str, Any], checks: dict[str, Any], wall: float,
           recovery: float) -> dict[str, Any]:
    """The JSON-able ground truth of one simulated log."""
    perm, names = rm.perm, cfg.joints
    joints: dict[str, Any] = {}
    for k, j in enumerate(names):
        m = int(perm[k])
        joints[j] = {
            "rotor_inertia": tp.rotor_inertia[k], "viscous": tp.viscous[k],
            "coulomb": tp.coulomb[k], "coulomb_extra": tp.coulomb_extra[k],
            "torque_per_amp": None if tp.torque_per_amp is None else tp.torque_per_amp[k],
            "coulomb_smoothing_width": float(width[m]),
            "disturbance": {key: dist_info[key][m] for key in dist_info},
        }
    uncertain = {b.name for b in rm.bodies if b.uncertain}
    bodies = {b.name: {"mass": b.mass, "com": list(b.com),
                       "inertia": dict(zip(INERTIA_KEYS, b.inertia, strict=True)),
                       "uncertain": b.name in uncertain} for b in tp.bodies}
    colls = []
    for c in collisions:
        idx = np.flatnonzero((t_log >= c.t_start) & (t_log <= c.t_end))
        colls.append({"kind": c.kind, "t_start": c.t_start, "t_end": c.t_end,
                      "ramp": c.ramp if c.kind == "push" else None,
                      "peak_torque": {j: float(c.torque[k]) for k, j in enumerate(names)},
                      "first_sample": int(idx[0]) if idx.size else None,
                      "last_sample": int(idx[-1]) if idx.size else None})
    return {
        "format": "iacli-simulation/1",
        "config": str(cfg.path), "urdf": cfg.urdf_info.name, "joints": list(names),
        "unit": unit, "seed": seed, "t0": float(t_log[0]), "duration": round(len(t_log) * dt, 9),
        "dt": dt, "samples": len(t_log),
        "true_params": {"mode": mode, "bodies": bodies, "joints": joints,
                        "friction_model": "F_v qd + F_c1 s(qd / w) + F_c2, s(x) = 1.5 x - "
                                          "0.5 x^3 clipped to [-1, 1]"},
        "controller": {**asdict(cs), "kp": cs.omega**2, "kd": 2 * cs.zeta * cs.omega,
                       "law": "tau = RNEA_nom(q_m, qd_m, qdd_d + kp (q_d - q_m) + kd (qd_d - "
                              "qd_m)) + friction_nom(qd_d) - r, r the momentum observer's "
                              "estimate; cmd = tau / torque_per_amp_nom, saturated at the "
                              "limits; held for dt"},
        "noise": {**asdict(ns), "position_error_bound": 0.5 * ns.position_resolution,
                  "kind": "bounded: positions rounded to the resolution; uniform velocity "
                          "and effort noise"},
        "signals": {
            "position": "true position rounded to noise.position_resolution",
            "velocity": "true velocity + uniform noise in +-noise.velocity",
            "effort": f"command ({unit}) held during [t_k, t_k + dt) + uniform noise in "
                      f"+-noise.effort",
            "desired_*": "the controller's reference at t_k"},
        "motion": motion_info,
        "collisions": colls,
        "recovery_excluded_s": recovery,
        "checks": checks,
        "wall_time_s": round(wall, 3),
    }


# --------------------------------------------------------------------------- collisions


def default_collisions(cfg: Config, duration: float, t0: float = 0.0,
                       torque: float = 25.0) -> list[Collision]:
    """A short hit at 20 % of the log (70 ms half-sine) and a slow push over 60-80 % (0.25
    ramps), on the middle two joints (joint 1 for a 1-DoF robot) with peak ``torque`` N·m
    and opposite signs on the second joint (the paper's Fig. 8/9 set-up)."""
    n = cfg.n
    joints = [max(0, n // 2 - 1), n // 2] if n > 1 else [0]
    hit = np.zeros(n)
    push = np.zeros(n)
    for k, j in enumerate(joints):
        hit[j] = torque * (1.0 if k == 0 else 0.8)
        push[j] = torque * (-1.0 if k == 0 else 0.8)
    return [Collision("hit", t0 + 0.2 * duration, t0 + 0.2 * duration + 0.07,
                      tuple(hit.tolist())),
            Collision("push", t0 + 0.6 * duration, t0 + 0.8 * duration, tuple(push.tolist()),
                      ramp=0.25)]
