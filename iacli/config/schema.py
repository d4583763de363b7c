"""The configuration's frozen dataclasses (what :func:`iacli.config.load_config` returns).

Units and keys are documented in ``docs/config.md``; parsing and validation with key paths
live in :mod:`iacli.config.parse`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from iacli.dynamics.urdf import UrdfInfo
from iacli.errors import ConfigError

INERTIA_KEYS = ("ixx", "ixy", "iyy", "ixz", "iyz", "izz")
"""Order of inertia entries everywhere in iacli (pinocchio's dynamic-parameter order)."""


@dataclass(frozen=True)
class Interval:
    """A closed real interval ``[lo, hi]`` (``lo <= hi``); a point when ``lo == hi``."""

    lo: float
    hi: float

    @property
    def is_point(self) -> bool:
        return self.lo == self.hi

    @property
    def mid(self) -> float:
        return 0.5 * (self.lo + self.hi)

    def clip(self, x: float) -> float:
        return min(max(x, self.lo), self.hi)

    def __str__(self) -> str:
        return f"{self.lo:g}" if self.is_point else f"[{self.lo:g}, {self.hi:g}]"


@dataclass(frozen=True)
class RobotConfig:
    urdf: Path
    joints: tuple[str, ...]
    """Actuated joints, in the order used for every (T, n) array and CSV column."""
    locked: tuple[tuple[str, float], ...]
    """Movable URDF joints not actuated, with the position they are locked at (rad or m)."""
    gravity: tuple[float, float, float]
    """Gravity vector in the URDF root frame, m/s^2."""


@dataclass(frozen=True)
class Limits:
    """Limits per configured joint: actuator torque (N·m or N) and current (A), and the
    optional kinematic limits for scaling, velocity (rad/s or m/s) and acceleration
    (rad/s^2 or m/s^2)."""

    torque: tuple[Interval, ...] | None
    current: tuple[Interval, ...] | None
    velocity: tuple[Interval, ...] | None = None
    acceleration: tuple[Interval, ...] | None = None


@dataclass(frozen=True)
class JointTerms:
    """Per-joint terms of eq. (1) and (20)-(21), one entry per configured joint."""

    torque_per_amp: tuple[Interval, ...] | None
    """N·m/A (N/A prismatic) at the joint side, > 0; ``None`` when not configured."""
    rotor_inertia: tuple[Interval, ...]
    """K_r^2 I_m at the joint side, kg·m^2 (kg prismatic)."""
    viscous: tuple[Interval, ...]
    """F_v, N·m·s/rad."""
    coulomb: tuple[Interval, ...]
    """F_c1, N·m."""
    coulomb_extra: tuple[Interval, ...]
    """[F_c2] of eq. (21), N·m."""
    zero_velocity_band: tuple[Interval, ...]
    """[F_c3] of eq. (21), rad/s: sgn(qd - [F_c3])."""
    disturbance: tuple[Interval, ...]
    """[d], N·m."""
    acceleration_error: tuple[Interval, ...]
    """[delta_qdd] of eq. (20), rad/s^2 (the per-sample form only)."""
    velocity_error: tuple[Interval, ...] = ()
    """Measured velocity minus the true one, rad/s (the momentum form); empty: 0."""

    def velocity_error_bound(self) -> tuple[float, ...]:
        """``max(-lo, hi)`` per joint (rad/s), 0 where not configured."""
        if not self.velocity_error:
            return tuple(0.0 for _ in self.disturbance)
        return tuple(max(-iv.lo, iv.hi, 0.0) for iv in self.velocity_error)


@dataclass(frozen=True)
class LinkUncertainty:
    """Barycentric box of one URDF link (link frame).

    ``mass`` is absolute (kg); ``com_offset`` (x, y, z) is added to the URDF COM (m);
    the inertia about the COM is either ``inertia_scale`` times the URDF value or the
    absolute entries ``inertia_entries`` in :data:`INERTIA_KEYS` order (kg·m^2).
    """

    link: str
    mass: Interval
    com_offset: tuple[Interval, Interval, Interval]
    inertia_scale: Interval | None
    inertia_entries: tuple[Interval, ...] | None


@dataclass(frozen=True)
class Payload:
    """An extra rigid body fixed to ``link``: mass (kg), COM in the link frame (m),
    inertia about its COM in :data:`INERTIA_KEYS` order (kg·m^2, default 0: point mass)."""

    name: str
    link: str
    mass: Interval
    com: tuple[Interval, Interval, Interval]
    inertia: tuple[Interval, ...]


@dataclass(frozen=True)
class TrajectorySpec:
    """A polynomial trajectory from the config (``trajectory:``), configured joint order.

    ``waypoints`` (rad or m) with one ``durations`` entry (s) per segment; a quintic is two
    waypoints. Sampled with ``samples`` points in total or every ``dt`` seconds.
    """

    kind: str
    waypoints: tuple[tuple[float, ...], ...]
    durations: tuple[float, ...]
    samples: int | None
    dt: float | None


@dataclass(frozen=True)
class FilterSpec:
    """The causal low-pass applied to the signal and (soundly) to its bounds.

    ``kind``: ``"lowpass"`` (``order`` cascaded first-order sections, each with cutoff
    ``cutoff_hz``; impulse response >= 0), ``"butterworth"`` (order ``order``, cutoff
    ``cutoff_hz``; overshoots, handled by the h+/h- split), ``"moving_average"`` (window
    ``window_s`` s) or ``"none"``.
    """

    kind: str = "lowpass"
    order: int = 1
    cutoff_hz: float | None = 5.0
    window_s: float | None = None


@dataclass(frozen=True)
class DetectionSpec:
    """The ``detection:`` section (``iacli detect``).

    ``signal``: what the log's effort holds, ``"current"`` (A, converted with
    ``motors.torque_per_amp``) or ``"torque"`` (N·m). ``acceleration``: ``"desired"``
    (the controller's desired acceleration, eq. 20), ``"measured"`` (differentiated
    measured velocity) or ``"auto"`` (desired when the log has it). ``merge_gap`` s:
    events closer than this are merged. ``max_step``: a time step (s) above which the
    stream is treated as interrupted (the filter restarts); ``None``: ``gap_factor`` x
    the median step. ``max_joint_age`` s: with JointState messages carrying subsets of the
    joints, a joint's last value is used for at most this long. ``form`` and
    ``effort_timing``: see the fields.
    """

    signal: str = "torque"
    acceleration: str = "auto"
    filter: FilterSpec = field(default_factory=FilterSpec)
    form: str = "auto"
    """``"momentum"`` (acceleration-free, filtered generalised momentum), ``"per_sample"``
    (the paper's eq. 20 with an acceleration interval) or ``"auto"`` (momentum when the log
    has measured velocities)."""
    effort_timing: str = "sampled"
    """``"sampled"``: the effort is measured at its sample's time; ``"held"``: the effort
    logged at a sample is a command held until the next sample (momentum form)."""
    joint_states_topic: str | None = None
    controller_topic: str | None = None
    time_source: str = "header"
    merge_gap: float = 0.05
    gap_factor: float = 5.0
    max_step: float | None = None
    max_joint_age: float = 0.1


@dataclass(frozen=True)
class Config:
    """A parsed and validated iacli configuration."""

    path: Path
    robot: RobotConfig
    limits: Limits
    terms: JointTerms
    links: tuple[LinkUncertainty, ...]
    payloads: tuple[Payload, ...]
    urdf_info: UrdfInfo = field(repr=False, compare=False)
    trajectory: TrajectorySpec | None = None
    detection: DetectionSpec = field(default_factory=DetectionSpec)

    @property
    def joints(self) -> tuple[str, ...]:
        return self.robot.joints

    @property
    def n(self) -> int:
        return len(self.robot.joints)

    def require_limits(self, command: str) -> None:
        """Raise a :class:`ConfigError` if no actuator limits are configured."""
        if self.limits.torque is None and self.limits.current is None:
            raise ConfigError(f"{self.path}: limits: missing, needed by `iacli {command}`")

    def require_torque_per_amp(self, why: str) -> tuple[Interval, ...]:
        if self.terms.torque_per_amp is None:
            raise ConfigError(f"{self.path}: motors.torque_per_amp: missing, needed for {why}")
        return self.terms.torque_per_amp


# --------------------------------------------------------------------------- parsing


