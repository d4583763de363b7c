"""A robot simulator that writes logs with known collisions, for testing the detector.

:func:`simulate` draws a *true* robot inside the configuration's parameter box, lets a
realistic joint controller track a smooth random motion at the log's sampling period and
records what a real set-up would log: quantised positions, noisy velocities, the effort
(motor current or torque) commanded during each period with measurement noise, and the
desired values. External torques of known start and end (:class:`Collision`, paper
Fig. 8/9) act on the joints; the detector sees them only through the controller's
reaction in the effort.

Physics
    True rigid-body model: a copy of the configured pinocchio model with the drawn
    inertias (rotor inertia as ``armature``). Friction per eq. (21) with the true
    ``F_c1``, ``F_c2`` and viscous ``F_v``, the sign smoothed (a C^1 cubic) only for
    ``|qd| < w`` where ``w`` lies inside the zero-velocity band minus the velocity noise,
    so the exact sign holds wherever the detector's model uses it. A smooth disturbance
    (sum of sinusoids) inside a fraction of ``[d]``. Integrated with RK4 substeps and a
    zero-order hold of the command.
Controller (at the log period ``dt``)
    Computed torque with the *nominal* model (pinocchio RNEA at the measured state),
    nominal friction feed-forward on the desired velocity, PD on position and velocity
    error, and a generalised-momentum disturbance observer (De Luca's residual) whose
    estimate is subtracted from the command. The command is saturated at the
    configured current (or torque) limits.
Measurement
    Bounded, deterministic-bound noise (never Gaussian, so the detector's guarantee can
    hold at every sample): position quantisation, uniform velocity and effort noise.

The model's assumptions are verified on the realised data (``truth["checks"]``): the
acceleration error ``qdd_true(t_k+) - qdd_desired(t_k)``, the torque residual that
``[d]`` must explain, and a per-sample certificate that the logged effort lies inside
the box (a witness: the true rigid-body parameters, the acceleration clipped into
``qdd_d + [delta_qdd]``, friction and disturbance inside their intervals).

Arrays in the public API use the configured joint order (``cfg.joints``); units are rad,
rad/s, rad/s^2 (m, m/s, m/s^2 for prismatic joints), N·m (N) and A.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from iacli.config import INERTIA_KEYS, Config
from iacli.dynamics.model import BodyBox, JointBox, RobotModel, build_model
from iacli.dynamics.spatial import barycentric_to_pi, sym_from6
from iacli.errors import IacliError
from iacli.logs.base import LogChunk
from iacli.trajectory import Trajectory, waypoint_trajectory

if TYPE_CHECKING:
    from iacli.dynamics.envelope import Method

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
Unit = Literal["torque", "current"]
ParamsMode = Literal["random", "vertex", "nominal"]

__all__ = [
    "BodyParams",
    "Collision",
    "ControllerSettings",
    "EnvelopeCheck",
    "MotionSettings",
    "NoiseSettings",
    "SimResult",
    "SimulationError",
    "TrueParams",
    "draw_true_params",
    "envelope_check",
    "random_motion",
    "simulate",
]


class SimulationError(IacliError):
    """Simulator settings that cannot satisfy the detector's model, or a failed self-check
    (only with ``strict=True``)."""


# --------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class Collision:
    """An external joint torque of known duration (paper Fig. 8/9).

    ``kind``: ``"hit"`` (a half-sine pulse over ``[t_start, t_end]``) or ``"push"``
    (raised-cosine ramp up over ``ramp`` x span, hold, ramp down over ``ramp`` x span).
    ``torque`` (n,): the peak external torque per joint, configured order, N·m (N), with
    the sign of pinocchio's joint torque (it adds to the motor torque). Times in s of the
    log's clock; the torque is exactly 0 outside ``[t_start, t_end]``.
    """

    kind: Literal["hit", "push"]
    t_start: float
    t_end: float
    torque: tuple[float, ...]
    ramp: float = 0.25

    def shape(self, t: FloatArray) -> FloatArray:
        """Profile in [0, 1] at times ``t`` (any shape), 0 outside the span."""
        span = self.t_end - self.t_start
        x = (np.asarray(t, dtype=np.float64) - self.t_start) / span
        inside = (x >= 0.0) & (x <= 1.0)
        if self.kind == "hit":
            out = np.sin(np.pi * np.clip(x, 0.0, 1.0))
        else:
            r = self.ramp
            up = 0.5 - 0.5 * np.cos(np.pi * np.clip(x / r, 0.0, 1.0))
            down = 0.5 - 0.5 * np.cos(np.pi * np.clip((1.0 - x) / r, 0.0, 1.0))
            out = np.minimum(up, down)
        return np.asarray(np.where(inside, out, 0.0))


@dataclass(frozen=True)
class ControllerSettings:
    """The joint controller, run once per log period.

    ``omega`` (rad/s) and ``zeta``: PD gains ``Kp = omega^2``, ``Kd = 2 zeta omega`` on the
    nominal computed-torque loop (acceleration units). ``observer_gain`` (1/s): bandwidth
    ``K_O`` of the momentum disturbance observer (0 disables it: plain computed torque +
    PD). ``friction_width`` (rad/s): smoothing of the nominal Coulomb feed-forward on the
    desired velocity. ``substeps``: RK4 steps per period. ``preroll`` (s): time the
    controller holds the start pose before the log starts (integrators settle).
    """

    omega: float = 25.0
    zeta: float = 1.0
    observer_gain: float = 150.0
    friction_width: float = 0.005
    substeps: int = 8
    preroll: float = 1.0


@dataclass(frozen=True)
class NoiseSettings:
    """Bounded measurement noise and the true disturbance.

    ``position_resolution`` (rad or m): encoder step; the logged position is the true one
    rounded to it (error <= half a step). ``velocity`` (rad/s): bound of the uniform
    velocity noise. ``effort``: bound of the uniform noise on the logged effort, in the
    log's unit (A or N·m). ``disturbance_fraction``: the true disturbance (a sum of
    sinusoids, 0.1-2 Hz) stays inside this fraction of ``[d]`` around its midpoint.
    """

    position_resolution: float = 2 * math.pi / 2**19
    velocity: float = 2e-4
    effort: float = 0.02
    disturbance_fraction: float = 0.3


@dataclass(frozen=True)
class MotionSettings:
    """The random desired motion: quintic segments through random waypoints.

    Waypoints lie in the middle ``span`` fraction of each joint's position range (URDF
    limits; +-pi for continuous joints, +-0.5 m for unlimited prismatic joints); segments
    last ``segment`` s; the peak joint speed is about ``speed`` (rad/s) and the joint
    moves at most ``max_step`` (rad) per segment; the log starts with ``rest`` s and ends
    with at least ``rest`` s at rest.
    """

    speed: float = 0.6
    max_step: float = 1.2
    segment: tuple[float, float] = (1.5, 3.0)
    span: float = 0.7
    rest: float = 0.5


@dataclass(frozen=True)
class BodyParams:
    """True barycentric parameters of one body of :attr:`RobotModel.bodies`.

    ``mass`` kg; ``com`` (3,) absolute COM in the body frame (m); ``inertia`` (6,) about
    the COM, :data:`~iacli.config.INERTIA_KEYS` order (kg·m^2).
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
        raise SimulationError(f"true params: no body {name!r}")

    def with_body(self, name: str, *, mass: float | None = None,
                  com: Sequence[float] | None = None,
                  inertia: Sequence[float] | None = None) -> TrueParams:
        """A copy with some values of body ``name`` replaced (units as in
        :class:`BodyParams`)."""
        old = self.body(name)
        new = replace(old, mass=old.mass if mass is None else float(mass),
                      com=old.com if com is None else _xyz_tuple(com),
                      inertia=old.inertia if inertia is None else tuple(map(float, inertia)))
        return replace(self, bodies=tuple(new if b.name == name else b for b in self.bodies))


def _xyz_tuple(v: Sequence[float] | FloatArray) -> tuple[float, float, float]:
    a = [float(x) for x in v]
    if len(a) != 3:
        raise SimulationError(f"expected 3 coordinates, got {len(a)}")
    return (a[0], a[1], a[2])


@dataclass(frozen=True)
class SimResult:
    """A simulated log and what produced it.

    ``log``: the measured samples (``effort`` in ``unit``: A or N·m). ``truth``: a
    JSON-able description (true parameters, controller, noise, collisions, self-checks).
    ``q_true``, ``qd_true`` (T, n): the true state at the sample instants; ``qdd_true``
    (T, n): the true acceleration just after each sample (t_k+); ``tau_ext`` (T, n): the
    external torque at the samples (N·m); ``disturbance`` (T, n): the true ``d`` (N·m).
    ``free`` (T,) bool: samples of free motion (no collision and not within the recovery
    time after one) — the ones the self-checks cover.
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
    free: NDArray[np.bool_]
    params: TrueParams = field(repr=False)


# --------------------------------------------------------------------------- true parameters


def _ic_valid(ic6: FloatArray) -> bool:
    """A physically consistent inertia about the COM: eigenvalues >= 0 satisfying the
    triangle inequality."""
    ev = np.linalg.eigvalsh(sym_from6(ic6))
    tol = 1e-12 * max(1.0, float(np.max(np.abs(ev))))
    return bool(ev[0] >= -tol and ev[0] + ev[1] >= ev[2] - tol)


def draw_true_params(cfg: Config | RobotModel, mode: ParamsMode = "random", *,
                     rng: np.random.Generator | None = None) -> TrueParams:
    """A robot of the box: ``"nominal"`` values, ``"random"`` (uniform in every interval)
    or ``"vertex"`` (every uncertain value at a random end of its interval).

    Inertias given as entry boxes are redrawn until physically consistent.
    """
    model = cfg if isinstance(cfg, RobotModel) else build_model(cfg)
    gen = rng if rng is not None else np.random.default_rng(0)
    if mode not in ("random", "vertex", "nominal"):
        raise SimulationError(f"true_params: expected random, vertex, nominal or a "
                              f"TrueParams, got {mode!r}")

    def pick(lo: float, hi: float, nom: float) -> float:
        if mode == "nominal" or lo == hi:
            return nom if lo <= nom <= hi else lo
        if mode == "vertex":
            return lo if gen.uniform() < 0.5 else hi
        return float(gen.uniform(lo, hi))

    bodies = []
    for b in model.bodies:
        if not b.uncertain:
            bodies.append(BodyParams(b.name, b.mass_nom, _xyz_tuple(b.com_nom),
                                     tuple(map(float, b.ic_nom))))
            continue
        mass = pick(b.mass.lo, b.mass.hi, b.mass_nom)
        com = _xyz_tuple([pick(b.com[k, 0], b.com[k, 1], b.com_nom[k]) for k in range(3)])
        if b.ic_box is None:
            assert b.inertia_scale is not None
            s_nom = b.inertia_scale.clip(1.0)
            ic = pick(b.inertia_scale.lo, b.inertia_scale.hi, s_nom) * b.ic_ref
        else:
            box = b.ic_box
            for _ in range(1000):
                ic = np.array([pick(box[k, 0], box[k, 1], b.ic_nom[k]) for k in range(6)])
                if _ic_valid(ic) or mode == "nominal":
                    break
            else:
                raise SimulationError(f"true params: no physically consistent inertia found "
                                      f"in the box of {b.name} ({mode})")
        bodies.append(BodyParams(b.name, mass, com, tuple(map(float, ic))))
    jb = model.joint_box
    perm = model.perm

    def terms(a: FloatArray) -> tuple[float, ...]:
        nom = JointBox.nominal(a)
        return tuple(pick(float(a[perm[k], 0]), float(a[perm[k], 1]), float(nom[perm[k]]))
                     for k in range(model.n))

    tpa = terms(jb.torque_per_amp) if jb.torque_per_amp is not None else None
    return TrueParams(tuple(bodies), terms(jb.rotor), terms(jb.viscous), terms(jb.coulomb),
                      terms(jb.coulomb_extra), tpa)


def _check_inside(model: RobotModel, p: TrueParams) -> None:
    """Raise :class:`SimulationError` if ``p`` is not a robot of the box."""
    names = [b.name for b in model.bodies]
    if sorted(names) != sorted(b.name for b in p.bodies):
        raise SimulationError(f"true params: bodies {[b.name for b in p.bodies]} do not "
                              f"match the model's {names}")
    for box in model.bodies:
        tb = p.body(box.name)
        where = f"true params: body {box.name}"
        if not box.mass.lo <= tb.mass <= box.mass.hi:
            raise SimulationError(f"{where}: mass {tb.mass:g} outside {box.mass}")
        for k in range(3):
            if not box.com[k, 0] <= tb.com[k] <= box.com[k, 1]:
                raise SimulationError(f"{where}: com[{k}] {tb.com[k]:g} outside "
                                      f"[{box.com[k, 0]:g}, {box.com[k, 1]:g}]")
        ic = np.array(tb.inertia)
        if box.ic_box is not None:
            bad = (ic < box.ic_box[:, 0]) | (ic > box.ic_box[:, 1])
            if np.any(bad):
                k = int(np.flatnonzero(bad)[0])
                raise SimulationError(f"{where}: inertia {INERTIA_KEYS[k]} {ic[k]:g} outside "
                                      f"the box")
        else:
            sc = box.inertia_scale
            assert sc is not None
            ref = box.ic_ref
            k = int(np.argmax(np.abs(ref)))
            s = ic[k] / ref[k] if ref[k] != 0 else 1.0
            ok = (sc.lo * (1 - 1e-12) <= s <= sc.hi * (1 + 1e-12)
                  and np.allclose(ic, s * ref, rtol=1e-9, atol=1e-15))
            if not ok:
                raise SimulationError(f"{where}: inertia is not scale x URDF inertia with "
                                      f"scale in {sc}")
        if not _ic_valid(ic):
            raise SimulationError(f"{where}: inertia is not physically consistent")
    jb = model.joint_box
    perm = model.perm
    named: list[tuple[str, tuple[float, ...] | None, FloatArray | None]] = [
        ("rotor_inertia", p.rotor_inertia, jb.rotor), ("viscous", p.viscous, jb.viscous),
        ("coulomb", p.coulomb, jb.coulomb), ("coulomb_extra", p.coulomb_extra,
                                             jb.coulomb_extra),
        ("torque_per_amp", p.torque_per_amp, jb.torque_per_amp)]
    for key, vals, box_a in named:
        if box_a is None or vals is None:
            if (box_a is None) != (vals is None):
                raise SimulationError(f"true params: {key} given for a config without it"
                                      if box_a is None else f"true params: {key} missing")
            continue
        if len(vals) != model.n:
            raise SimulationError(f"true params: {key} needs {model.n} values")
        for k, v in enumerate(vals):
            lo, hi = box_a[perm[k]]
            if not lo <= v <= hi:
                raise SimulationError(f"true params: {key}.{model.config.joints[k]} {v:g} "
                                      f"outside [{lo:g}, {hi:g}]")


def _pin_model_with(model: RobotModel, bodies: Sequence[BodyParams],
                    rotor_model: FloatArray) -> Any:
    """A copy of ``model.pin_model`` with the given body parameters and armature."""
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


def _position_range(cfg: Config, joint: str) -> tuple[float, float]:
    uj = cfg.urdf_info.joints[joint]
    if uj.type == "continuous" or uj.lower is None or uj.upper is None:
        return (-math.pi, math.pi) if uj.type != "prismatic" else (-0.5, 0.5)
    return float(uj.lower), float(uj.upper)


def random_motion(cfg: Config, rng: np.random.Generator, samples: int, dt: float,
                  settings: MotionSettings | None = None) -> Trajectory:
    """A smooth random motion of ``samples`` points every ``dt`` s, at rest at both ends.

    Quintic segments (:func:`~iacli.trajectory.waypoint_trajectory`) through random
    waypoints inside the joint limits; a draw whose velocity changes sign inside a
    segment (a fast reversal) is rejected, so reversals happen at waypoints, at zero
    acceleration. Arrays (T, n), configured joint order.
    """
    ms = settings or MotionSettings()
    total = (samples - 1) * dt
    n = cfg.n
    ranges = np.array([_position_range(cfg, j) for j in cfg.joints])
    mid = ranges.mean(axis=1)
    half = 0.5 * ms.span * (ranges[:, 1] - ranges[:, 0])
    moving = total - 2 * ms.rest
    if moving < ms.segment[0]:
        raise SimulationError(f"duration {total + dt:g} s too short for one segment of "
                              f"{ms.segment[0]:g} s and {ms.rest:g} s rests")
    for _ in range(200):
        durs: list[float] = []
        while sum(durs) + ms.segment[0] <= moving:
            durs.append(float(rng.uniform(*ms.segment)))
        durs[-1] = min(durs[-1], moving - sum(durs[:-1]))
        if durs[-1] < ms.segment[0] * 0.5:
            durs = durs[:-1]
        wps = [mid + rng.uniform(-1, 1, n) * half]
        for d in durs:
            # quintic peak speed is 1.875 x the mean speed
            reach = np.minimum(ms.speed * d / 1.875, ms.max_step)
            lo = np.maximum(mid - half, wps[-1] - reach)
            hi = np.minimum(mid + half, wps[-1] + reach)
            wps.append(rng.uniform(lo, hi))
        all_wps = [wps[0], *wps, wps[-1]]
        all_durs = [ms.rest, *durs, total - ms.rest - sum(durs)]
        traj = waypoint_trajectory(np.array(all_wps), all_durs, cfg.joints, samples=samples)
        if _no_inner_reversal(traj, np.cumsum([0.0, *all_durs]), dt):
            return traj
    raise SimulationError("could not draw a motion without fast reversals; change "
                          "MotionSettings")


def _no_inner_reversal(traj: Trajectory, knots: FloatArray, dt: float) -> bool:
    """True if every velocity sign change happens within a few samples of a waypoint."""
    v = traj.qd
    s = np.sign(np.where(np.abs(v) < 1e-9, 0.0, v))
    for j in range(v.shape[1]):
        nz = np.flatnonzero(s[:, j])
        flips = nz[1:][s[nz[1:], j] != s[nz[:-1], j]]
        for k in flips:
            if np.min(np.abs(knots - traj.time[k])) > 0.05 * (knots[1] - knots[0]) + 2 * dt:
                return False
    return True


# --------------------------------------------------------------------------- simulation


def _smooth_sign(v: FloatArray, width: FloatArray) -> FloatArray:
    """C^1 sign: ``1.5 x - 0.5 x^3`` with ``x = v / width`` inside, the exact sign outside."""
    x = np.clip(v / width, -1.0, 1.0)
    return np.asarray(x * (1.5 - 0.5 * x * x))


def _disturbance(rng: np.random.Generator, jb: JointBox, frac: float,
                 times: FloatArray) -> tuple[FloatArray, dict[str, Any]]:
    """True disturbance (len(times), n) model order, N·m: midpoint of ``[d]`` plus
    ``frac`` x half-width x a sum of 3 sinusoids normalised to [-1, 1]."""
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
    return mid + half * s, {"freq_hz": freq.T.tolist(), "phase": phase.T.tolist(),
                            "amp": (amp * half).T.tolist(), "offset": mid.tolist()}


def simulate(
    cfg: Config,
    *,
    duration: float = 10.0,
    dt: float = 0.002,
    seed: int = 0,
    true_params: ParamsMode | TrueParams = "random",
    collisions: Sequence[Collision] = (),
    controller: ControllerSettings | None = None,
    noise: NoiseSettings | None = None,
    motion: MotionSettings | Trajectory | None = None,
    unit: Unit | None = None,
    recovery: float = 0.5,
    friction_smoothing: float = 0.5,
    strict: bool = False,
    model: RobotModel | None = None,
) -> SimResult:
    """Simulate ``duration`` s of the configured robot, sampled (and controlled) every
    ``dt`` s: T = round(duration / dt) samples at ``t_k = k dt``.

    ``seed`` fixes everything drawn (true parameters, motion, disturbance, noise), each
    from its own stream: the same seed with and without ``collisions`` gives the same
    robot, motion and noise. ``true_params``: a mode of :func:`draw_true_params` or an
    explicit :class:`TrueParams` (checked to lie in the box). ``motion``: settings of
    :func:`random_motion` or a desired :class:`~iacli.trajectory.Trajectory` sampled at
    exactly ``t_k`` (configured order). ``unit``: of the logged effort; default
    ``"current"`` when ``motors.torque_per_amp`` is configured, else ``"torque"``.
    ``friction_smoothing``: the true Coulomb sign is smoothed over ``|qd| < w`` with ``w``
    this fraction of (zero-velocity band half-width - velocity noise bound).
    ``recovery`` (s): samples this long after a collision are excluded from the
    free-motion checks. ``strict``: raise :class:`SimulationError` when a self-check
    fails (otherwise it is logged as a warning and flagged in ``truth["checks"]``).

    Raises :class:`SimulationError` up front for settings that cannot satisfy the
    detector's model (velocity noise not inside the zero-velocity band, effort noise and
    disturbance not inside ``[d]``, bad collisions).
    """
    import pinocchio as pin

    t_wall = time.perf_counter()
    rm = model if model is not None else build_model(cfg)
    cs = controller or ControllerSettings()
    ns = noise or NoiseSettings()
    n = rm.n
    perm = rm.perm
    inv = np.argsort(perm)
    jb = rm.joint_box
    if unit is None:
        unit = "current" if cfg.terms.torque_per_amp is not None else "torque"
    if unit == "current":
        cfg.require_torque_per_amp("a simulated current log")
    elif unit != "torque":
        raise SimulationError(f"unit: expected torque or current, got {unit!r}")
    steps = int(round(duration / dt))
    if steps < 2 or abs(steps * dt - duration) > 1e-9 * max(1.0, duration):
        raise SimulationError(f"duration {duration:g} s is not a whole number (>= 2) of "
                              f"dt = {dt:g} s")
    ss = np.random.SeedSequence(seed).spawn(4)
    rng_par, rng_mot, rng_dist, rng_noise = (np.random.default_rng(s) for s in ss)

    # ---- true robot
    if isinstance(true_params, TrueParams):
        tp = true_params
        _check_inside(rm, tp)
        mode = "explicit"
    else:
        tp = draw_true_params(rm, true_params, rng=rng_par)
        mode = str(true_params)

    def mord(vals: Sequence[float]) -> FloatArray:
        return np.asarray(vals, dtype=np.float64)[inv]

    rotor_t, visc_t = mord(tp.rotor_inertia), mord(tp.viscous)
    fc1_t, fc2_t = mord(tp.coulomb), mord(tp.coulomb_extra)
    tpa_t = mord(tp.torque_per_amp) if tp.torque_per_amp is not None else np.ones(n)
    nom = draw_true_params(rm, "nominal")
    pm_true = _pin_model_with(rm, tp.bodies, rotor_t)
    pm_nom = _pin_model_with(rm, nom.bodies, JointBox.nominal(jb.rotor))
    d_true, d_nom = pm_true.createData(), pm_nom.createData()
    visc_n, fc1_n = JointBox.nominal(jb.viscous), JointBox.nominal(jb.coulomb)
    fc2_n = JointBox.nominal(jb.coulomb_extra)
    tpa_n = (JointBox.nominal(jb.torque_per_amp) if jb.torque_per_amp is not None
             else np.ones(n))
    if unit == "torque":
        tpa_t = tpa_n = np.ones(n)

    # ---- settings that the detector's model needs
    band = jb.band
    w_avail = np.minimum(band[:, 1] - ns.velocity, -(band[:, 0] + ns.velocity))
    if np.any(w_avail <= 0):
        j = cfg.joints[int(np.argmin(w_avail[perm]))]
        raise SimulationError(
            f"noise.velocity {ns.velocity:g} rad/s is not inside the zero-velocity band of "
            f"{j} (friction.zero_velocity_band): near zero velocity the measured and true "
            f"Coulomb signs could differ outside the band")
    if not 0 < friction_smoothing <= 1:
        raise SimulationError("friction_smoothing must be in (0, 1]")
    width = friction_smoothing * w_avail
    d_half = 0.5 * (jb.disturbance[:, 1] - jb.disturbance[:, 0])
    eff_noise_tq = ns.effort * (tpa_t if unit == "current" else np.ones(n))
    need = ns.disturbance_fraction * d_half + eff_noise_tq
    if np.any(need >= d_half) and (ns.effort > 0 or ns.disturbance_fraction > 0):
        j = cfg.joints[int(np.argmax((need - d_half)[perm]))]
        raise SimulationError(
            f"noise: effort noise ({ns.effort:g} {'A' if unit == 'current' else 'N·m'}) plus "
            f"{ns.disturbance_fraction:g} x the disturbance does not fit inside [d] of {j}")
    if not 0 <= ns.disturbance_fraction <= 1:
        raise SimulationError("noise.disturbance_fraction must be in [0, 1]")
    for c in collisions:
        if c.kind not in ("hit", "push"):
            raise SimulationError(f"collision kind {c.kind!r}: expected hit or push")
        if len(c.torque) != n:
            raise SimulationError(f"collision at {c.t_start:g} s: torque needs {n} values "
                                  f"(configured joint order)")
        if not 0 <= c.t_start < c.t_end <= duration:
            raise SimulationError(f"collision [{c.t_start:g}, {c.t_end:g}] s must lie in "
                                  f"[0, {duration:g}] s with start < end")
        if c.kind == "push" and not 0 < c.ramp <= 0.5:
            raise SimulationError("collision ramp must be in (0, 0.5]")

    # ---- desired motion (configured order -> model order)
    if isinstance(motion, Trajectory):
        traj = motion
        if traj.q.shape != (steps, n) or not np.allclose(traj.time, np.arange(steps) * dt,
                                                          atol=1e-9):
            raise SimulationError(f"motion: the trajectory must have {steps} samples at "
                                  f"t_k = k dt")
    else:
        traj = random_motion(cfg, rng_mot, steps, dt, motion)
    pre = int(round(cs.preroll / dt))
    total = pre + steps
    qd_des = np.zeros((total, n))
    q_des = np.empty((total, n))
    a_des = np.zeros((total, n))
    q_des[:pre] = traj.q[0, inv]
    q_des[pre:], qd_des[pre:], a_des[pre:] = traj.q[:, inv], traj.qd[:, inv], traj.qdd[:, inv]

    # ---- time grids: stage times of RK4 (half substeps) over every period
    sub = cs.substeps
    h = dt / sub
    grid_t = (np.arange(total * 2 * sub + 1) * (0.5 * h)) - pre * dt
    dist_grid, dist_info = _disturbance(rng_dist, jb, ns.disturbance_fraction, grid_t)
    ext_grid = np.zeros_like(dist_grid)
    for c in collisions:
        ext_grid += c.shape(grid_t)[:, None] * np.asarray(c.torque, dtype=np.float64)[inv]
    force_grid = dist_grid + ext_grid
    vnoise = rng_noise.uniform(-ns.velocity, ns.velocity, (total, n))
    enoise = rng_noise.uniform(-ns.effort, ns.effort, (total, n))
    res = ns.position_resolution

    # ---- limits of the command (model order, in the effort's unit)
    if unit == "current" and cfg.limits.current is not None:
        lim = cfg.limits.current
    elif unit == "torque" and cfg.limits.torque is not None:
        lim = cfg.limits.torque
    else:
        lim = None
    if lim is not None:
        cmd_lo = np.array([iv.lo for iv in lim])[inv]
        cmd_hi = np.array([iv.hi for iv in lim])[inv]
    else:
        cmd_lo, cmd_hi = np.full(n, -np.inf), np.full(n, np.inf)

    identity_q = (rm.pin_model.nq == n and not np.any(rm.q_unbounded)
                  and np.array_equal(rm.q_index, np.arange(n)))

    def pq(q: FloatArray) -> FloatArray:
        return q if identity_q else rm.to_pin_q(q)

    kp, kd = cs.omega**2, 2 * cs.zeta * cs.omega
    ko = cs.observer_gain
    fw = cs.friction_width

    def accel(q: FloatArray, v: FloatArray, tau: FloatArray, i: int) -> FloatArray:
        x = np.clip(v / width, -1.0, 1.0)
        fric = visc_t * v + fc1_t * (x * (1.5 - 0.5 * x * x)) + fc2_t
        return np.asarray(pin.aba(pm_true, d_true, pq(q), v, tau - fric + force_grid[i]))

    q = q_des[0].copy()
    v = np.zeros(n)
    obs_sum = np.zeros(n)
    p0: FloatArray | None = None
    r = np.zeros(n)
    out_q = np.empty((total, n))
    out_v = np.empty((total, n))
    out_qt = np.empty((total, n))
    out_vt = np.empty((total, n))
    out_at = np.empty((total, n))
    out_cmd = np.empty((total, n))
    out_sat = np.zeros((total, n), dtype=bool)
    out_r = np.empty((total, n))
    for k in range(total):
        qm = res * np.round(q / res) if res > 0 else q.copy()
        vm = v + vnoise[k]
        qmp = pq(qm)
        # momentum observer (nominal model): p_dot = tau - beta + delta
        mn = pin.crba(pm_nom, d_nom, qmp)
        mn = np.triu(mn) + np.triu(mn, 1).T
        p = mn @ vm
        cor = pin.computeCoriolisMatrix(pm_nom, d_nom, qmp, vm)
        grav = pin.computeGeneralizedGravity(pm_nom, d_nom, qmp)
        ff = visc_n * qd_des[k] + fc1_n * _smooth_sign(qd_des[k], np.full(n, fw)) + fc2_n
        beta = grav + ff - cor.T @ vm
        if p0 is None:
            p0 = p.copy()
        r = ko * (p - p0 - obs_sum) if ko > 0 else np.zeros(n)
        u = a_des[k] + kp * (q_des[k] - qm) + kd * (qd_des[k] - vm)
        tau_cmd = np.asarray(pin.rnea(pm_nom, d_nom, qmp, vm, u)) + ff - r
        cmd = tau_cmd / tpa_n
        sat = (cmd < cmd_lo) | (cmd > cmd_hi)
        cmd = np.clip(cmd, cmd_lo, cmd_hi)
        tau_app = tpa_t * cmd
        if ko > 0:
            obs_sum += dt * (tpa_n * cmd - beta + r)
        out_q[k], out_v[k], out_qt[k], out_vt[k] = qm, vm, q, v
        out_cmd[k], out_sat[k], out_r[k] = cmd, sat, r
        base = 2 * sub * k
        for s in range(sub):
            i0 = base + 2 * s
            a1 = accel(q, v, tau_app, i0)
            if s == 0:
                out_at[k] = a1
            v2 = v + 0.5 * h * a1
            a2 = accel(q + 0.5 * h * v, v2, tau_app, i0 + 1)
            v3 = v + 0.5 * h * a2
            a3 = accel(q + 0.5 * h * v2, v3, tau_app, i0 + 1)
            v4 = v + h * a3
            a4 = accel(q + h * v3, v4, tau_app, i0 + 2)
            q = q + (h / 6.0) * (v + 2 * v2 + 2 * v3 + v4)
            v = v + (h / 6.0) * (a1 + 2 * a2 + 2 * a3 + a4)
    wall = time.perf_counter() - t_wall

    # ---- logged part, model order
    sl = slice(pre, total)
    at_samples = np.arange(pre, total) * 2 * sub
    effort_m = out_cmd[sl] + enoise[sl]
    t_log = np.arange(steps) * dt
    ext_s = ext_grid[at_samples]
    dist_s = dist_grid[at_samples]
    free = np.ones(steps, dtype=bool)
    for c in collisions:
        free &= ~((t_log >= c.t_start - 1e-12) & (t_log <= c.t_end + recovery))
    checks = _self_checks(rm, pm_true, d_true, pq, unit, out_q[sl], out_v[sl], out_qt[sl],
                          out_vt[sl], out_at[sl], effort_m, a_des[sl], tpa_t, visc_t, fc1_t,
                          fc2_t, width, free, out_sat[sl], ns, dist_s)

    def cfg_order(a: FloatArray) -> FloatArray:
        return np.ascontiguousarray(a[:, perm])

    chunk = LogChunk(
        t=t_log, position=cfg_order(out_q[sl]), velocity=cfg_order(out_v[sl]),
        effort=cfg_order(effort_m), desired_position=cfg_order(q_des[sl]),
        desired_velocity=cfg_order(qd_des[sl]), desired_acceleration=cfg_order(a_des[sl]),
        index=np.arange(steps, dtype=np.int64))
    joints = cfg.joints
    truth = _truth(cfg, rm, tp, mode, seed, duration, dt, unit, cs, ns, width, dist_info,
                   collisions, traj, checks, wall, recovery)
    failed = [k for k, v in checks["ok"].items() if not v]
    if failed:
        msg = (f"simulation self-check failed: {', '.join(failed)} (truth['checks'] has the "
               f"figures)")
        if strict:
            raise SimulationError(msg)
        log.warning("%s", msg)
    log.info("simulated %d samples (+%d pre-roll) in %.2f s", steps, pre, wall)
    return SimResult(chunk, joints, unit, truth, cfg_order(out_qt[sl]), cfg_order(out_vt[sl]),
                     cfg_order(out_at[sl]), cfg_order(ext_s), cfg_order(dist_s), free, tp)


def _self_checks(rm: RobotModel, pm_true: Any, d_true: Any, pq: Any, unit: str,
                 qm: FloatArray, vm: FloatArray, qt: FloatArray, vt: FloatArray,
                 at: FloatArray, effort: FloatArray, a_des: FloatArray, tpa_t: FloatArray,
                 visc_t: FloatArray, fc1_t: FloatArray, fc2_t: FloatArray, width: FloatArray,
                 free: NDArray[np.bool_], sat: NDArray[np.bool_], ns: NoiseSettings,
                 dist: FloatArray) -> dict[str, Any]:
    """The realised model assumptions on the free-motion samples (arrays model order).

    * ``accel_error``: max |qdd_true(t_k+) - qdd_d(t_k)| per joint vs ``acceleration_error``;
    * ``residual``: the torque the box must explain by ``[d]``, i.e. logged effort (as
      torque) minus the true model at the *measured* state and the true acceleration
      (Coulomb at the true velocity): disturbance + effort noise + noise effects;
    * ``certificate``: per sample and joint, the distance of the logged effort from the
      set the box allows for the witness (true rigid-body parameters, acceleration
      clipped into ``qdd_d + [delta_qdd]``, any F_c1, F_c2, d in their intervals):
      ``> 0`` inside with that margin (N·m), ``< 0`` outside. A sufficient check of
      containment in the exact envelope.
    """
    import pinocchio as pin

    perm = rm.perm
    jb = rm.joint_box
    names = rm.config.joints
    t_n = qm.shape[0]
    err = at - a_des
    acc_lo, acc_hi = jb.accel_error[:, 0], jb.accel_error[:, 1]
    qdd_c = np.clip(at, a_des + acc_lo, a_des + acc_hi)
    tau_eff = effort * tpa_t
    rb_meas = np.empty_like(qm)
    rb_clip = np.empty_like(qm)
    for k in range(t_n):
        qp = pq(qm[k])
        rb_meas[k] = pin.rnea(pm_true, d_true, qp, vm[k], at[k])
        rb_clip[k] = pin.rnea(pm_true, d_true, qp, vm[k], qdd_c[k])
    fric_true = visc_t * vm + fc1_t * _smooth_sign(vt, width) + fc2_t
    resid = tau_eff - rb_meas - fric_true
    # allowed set for the witness
    need = tau_eff - rb_clip
    v_lo = np.minimum(jb.viscous[:, 0] * vm, jb.viscous[:, 1] * vm)
    v_hi = np.maximum(jb.viscous[:, 0] * vm, jb.viscous[:, 1] * vm)
    sg_lo = np.where(vm - jb.band[:, 1] > 0, 1.0, -1.0)
    sg_hi = np.where(vm - jb.band[:, 0] < 0, -1.0, 1.0)
    c_lo = np.where(sg_lo > 0, jb.coulomb[:, 0], -jb.coulomb[:, 1])
    c_hi = np.where(sg_hi < 0, -jb.coulomb[:, 0], jb.coulomb[:, 1])
    allow_lo = v_lo + c_lo + jb.coulomb_extra[:, 0] + jb.disturbance[:, 0]
    allow_hi = v_hi + c_hi + jb.coulomb_extra[:, 1] + jb.disturbance[:, 1]
    cert = np.minimum(need - allow_lo, allow_hi - need)
    d_lo, d_hi = jb.disturbance[:, 0], jb.disturbance[:, 1]
    resid_margin = np.minimum(resid - d_lo, d_hi - resid)
    band_ok = np.all(np.abs(vm - vt) < np.minimum(jb.band[:, 1], -jb.band[:, 0]))
    f = free if np.any(free) else np.ones(t_n, dtype=bool)

    def per_joint(a: FloatArray, fn: Any) -> dict[str, float]:
        vals = fn(a[f], axis=0)
        return {names[k]: float(vals[perm[k]]) for k in range(len(names))}

    abs_err = np.abs(err)
    over = abs_err > np.maximum(np.abs(acc_lo), np.abs(acc_hi))
    outside = np.abs(vm) > np.minimum(jb.band[:, 1], -jb.band[:, 0])
    err_out = np.where(outside, abs_err, 0.0)
    worst = int(np.argmin(np.where(f[:, None], cert, np.inf)).item() // rm.n)
    checks: dict[str, Any] = {
        "samples_checked": int(f.sum()),
        "accel_error_max": per_joint(abs_err, np.max),
        "accel_error_max_outside_band": per_joint(err_out, np.max),
        "accel_error_p99": per_joint(abs_err, lambda a, axis: np.quantile(a, 0.99, axis=axis)),
        "accel_error_allowed": {names[k]: [float(acc_lo[perm[k]]), float(acc_hi[perm[k]])]
                                for k in range(len(names))},
        "accel_error_exceeded_samples": int(np.sum(over[f])),
        "residual_max_abs": per_joint(np.abs(resid), np.max),
        "residual_margin_min": per_joint(resid_margin, np.min),
        "certificate_margin_min": per_joint(cert, np.min),
        "certificate_worst_t_index": worst,
        "velocity_noise_max": float(np.max(np.abs(vm - vt))),
        "position_error_max": float(np.max(np.abs(qm - qt))),
        "disturbance_max_abs": float(np.max(np.abs(dist))),
        "effort_noise_bound": ns.effort,
        "saturated_samples": int(np.sum(np.any(sat[f], axis=1))),
        "unit": unit,
    }
    checks["ok"] = {
        "accel_error": bool(not np.any(over[f])),
        "residual_inside_d": bool(np.all(resid_margin[f] > 0)),
        "certificate": bool(np.all(cert[f] > 0)),
        "velocity_noise_inside_band": bool(band_ok),
        "no_saturation": checks["saturated_samples"] == 0,
    }
    return checks


def _truth(cfg: Config, rm: RobotModel, tp: TrueParams, mode: str, seed: int,
           duration: float, dt: float, unit: str, cs: ControllerSettings, ns: NoiseSettings,
           width: FloatArray, dist_info: dict[str, Any], collisions: Sequence[Collision],
           traj: Trajectory, checks: dict[str, Any], wall: float,
           recovery: float) -> dict[str, Any]:
    perm = rm.perm
    names = cfg.joints
    joint_params: dict[str, Any] = {}
    for k, j in enumerate(names):
        m = perm[k]
        joint_params[j] = {
            "rotor_inertia": tp.rotor_inertia[k], "viscous": tp.viscous[k],
            "coulomb": tp.coulomb[k], "coulomb_extra": tp.coulomb_extra[k],
            "torque_per_amp": None if tp.torque_per_amp is None else tp.torque_per_amp[k],
            "friction_smoothing_width": float(width[m]),
            "disturbance": {"offset": dist_info["offset"][m], "freq_hz": dist_info["freq_hz"][m],
                            "amp": dist_info["amp"][m], "phase": dist_info["phase"][m]},
        }
    bodies = {}
    for b in tp.bodies:
        box: BodyBox = next(x for x in rm.bodies if x.name == b.name)
        bodies[b.name] = {"mass": b.mass, "com": list(b.com),
                          "inertia": dict(zip(INERTIA_KEYS, b.inertia, strict=True)),
                          "uncertain": box.uncertain}
    t_log = np.arange(int(round(duration / dt))) * dt
    colls = []
    for c in collisions:
        idx = np.flatnonzero((t_log >= c.t_start) & (t_log <= c.t_end))
        colls.append({"kind": c.kind, "t_start": c.t_start, "t_end": c.t_end,
                      "ramp": c.ramp if c.kind == "push" else None,
                      "peak_torque": {j: c.torque[k] for k, j in enumerate(names)},
                      "first_sample": int(idx[0]) if idx.size else None,
                      "last_sample": int(idx[-1]) if idx.size else None})
    return {
        "format": "iacli-simulation/1",
        "config": str(cfg.path), "urdf": cfg.urdf_info.name, "joints": list(names),
        "unit": unit, "seed": seed, "duration": duration, "dt": dt, "samples": len(t_log),
        "true_params": {"mode": mode, "bodies": bodies, "joints": joint_params},
        "controller": {**asdict(cs), "kp": cs.omega**2, "kd": 2 * cs.zeta * cs.omega,
                       "law": "tau = RNEA_nom(q_m, qd_m, qdd_d + kp e + kd e_dot) + "
                              "friction_nom(qd_d) - r (momentum observer); cmd = tau / "
                              "torque_per_amp_nom, saturated; zero-order hold over dt",
                       "integrator": f"RK4, {cs.substeps} substeps per period"},
        "noise": {**asdict(ns), "position_error_bound": 0.5 * ns.position_resolution,
                  "kind": "bounded: position rounded to the resolution; uniform velocity "
                          "and effort noise"},
        "motion": {"knots_t": [float(x) for x in _knots(traj)]},
        "collisions": colls,
        "recovery_excluded_s": recovery,
        "checks": checks,
        "wall_time_s": round(wall, 3),
    }


def _knots(traj: Trajectory) -> list[float]:
    """Times where every joint is at rest (approximately: the waypoints at rest)."""
    rest = np.all(np.abs(traj.qd) < 1e-12, axis=1)
    edges = np.flatnonzero(np.diff(rest.astype(np.int8)) != 0)
    return [float(traj.time[i]) for i in edges]


# --------------------------------------------------------------------------- envelope check


@dataclass(frozen=True)
class EnvelopeCheck:
    """The simulated log against the detector's envelope (no filtering).

    ``margin`` (T, n): ``min(effort - lower, upper - effort)`` in the log's unit (> 0
    inside). ``free_margin_min`` per joint over the free-motion samples. ``exits``: per
    collision, the first sample time at or after ``t_start`` where some joint is outside
    (``None`` if never before ``t_end + recovery``), and ``delay`` = exit - t_start (s).
    """

    margin: FloatArray
    free_margin_min: dict[str, float]
    false_alarms: int
    exits: list[dict[str, Any]]
    method: str


def envelope_check(cfg: Config | RobotModel, result: SimResult, method: Method = "exact",
                   *, recovery: float | None = None) -> EnvelopeCheck:
    """Compute the envelope of ``result.log`` as the detector does (measured q, qd; qdd in
    ``desired + acceleration_error``) and measure false alarms and detection delays."""
    from iacli.dynamics.envelope import torque_envelope

    lg = result.log
    assert lg.desired_acceleration is not None
    env = torque_envelope(cfg, lg.position, lg.velocity,
                          (lg.desired_acceleration, lg.desired_acceleration), method=method,
                          unit=result.unit)
    margin = np.minimum(lg.effort - env.lower, env.upper - lg.effort)
    free = result.free
    names = result.joints
    fm = margin[free].min(axis=0) if np.any(free) else np.full(len(names), np.nan)
    rec = result.truth["recovery_excluded_s"] if recovery is None else recovery
    exits = []
    for c in result.truth["collisions"]:
        sel = (lg.t >= c["t_start"] - 1e-12) & (lg.t <= c["t_end"] + rec)
        out = sel & np.any(margin < 0, axis=1)
        idx = np.flatnonzero(out)
        first = float(lg.t[idx[0]]) if idx.size else None
        joints_out = ([names[j] for j in np.flatnonzero(margin[idx[0]] < 0)]
                      if idx.size else [])
        exits.append({"kind": c["kind"], "t_start": c["t_start"], "t_end": c["t_end"],
                      "first_exit": first,
                      "delay": None if first is None else first - c["t_start"],
                      "joints": joints_out,
                      "samples_outside": int(idx.size)})
    return EnvelopeCheck(margin, {j: float(fm[k]) for k, j in enumerate(names)},
                         int(np.sum(np.any(margin[free] < 0, axis=1))), exits, method)
