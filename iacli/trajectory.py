"""Trajectories: the sample CSV layout shared by every command, and polynomial motions.

CSV layout (documented in docs/trajectory-csv.md): a column ``time`` (s), then for each
configured joint ``<joint>/position`` (rad or m), ``<joint>/velocity`` (rad/s or m/s) and
``<joint>/acceleration`` (rad/s^2 or m/s^2). Extra columns are ignored; missing ones are
an error naming them.
"""

from __future__ import annotations

import csv
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iacli.errors import TrajectoryError

FloatArray = NDArray[np.float64]
QUANTITIES = ("position", "velocity", "acceleration")


@dataclass(frozen=True)
class Trajectory:
    """A sampled motion: ``time`` (T,) s; ``q``, ``qd``, ``qdd`` (T, n) in ``joints`` order."""

    time: FloatArray
    q: FloatArray
    qd: FloatArray
    qdd: FloatArray
    joints: tuple[str, ...]

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0]) if len(self.time) else 0.0


def columns(joints: Sequence[str]) -> list[str]:
    """Column names of the layout, in order."""
    return ["time"] + [f"{j}/{k}" for j in joints for k in QUANTITIES]


def read_trajectory_csv(path: str | Path, joints: Sequence[str]) -> Trajectory:
    """Read a trajectory CSV; raise :class:`TrajectoryError` naming the file and column."""
    import pandas as pd

    p = Path(path)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", pd.errors.ParserWarning)
            # index_col=False: rows longer than the header must not become an index
            df = pd.read_csv(p, index_col=False)
        if any(issubclass(w.category, pd.errors.ParserWarning) for w in caught):
            raise TrajectoryError(f"{p}: {_not_a_trajectory(p) or _ragged_row(p)}")
    except FileNotFoundError:
        raise TrajectoryError(f"{p}: trajectory file not found") from None
    except pd.errors.EmptyDataError:
        raise TrajectoryError(f"{p}: the file is empty") from None
    except (pd.errors.ParserError, UnicodeDecodeError, OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise TrajectoryError(f"{p}: not a readable CSV file ({first})") from None
    need = columns(joints)
    header = _header(p)
    dup = sorted({c for c in header if header.count(c) > 1 and c in need})
    if dup:
        raise TrajectoryError(f"{p}: column(s) {', '.join(dup)} appear more than once")
    missing = [c for c in need if c not in df.columns]
    if missing:
        shown = ", ".join(missing[:4]) + (f" and {len(missing) - 4} more" if len(missing) > 4
                                          else "")
        raise TrajectoryError(f"{p}: {_not_a_trajectory(p) or 'missing column(s) ' + shown}")
    if len(df) == 0:
        raise TrajectoryError(f"{p}: no samples (only a header)")
    data = {}
    for c in need:
        col = pd.to_numeric(df[c], errors="coerce")
        bad = col.isna() & df[c].notna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise TrajectoryError(f"{p}: column {c!r}, row {row + 2}: not a number "
                                  f"({df[c].iloc[row]!r})")
        arr = col.to_numpy(dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            row = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise TrajectoryError(f"{p}: column {c!r}, row {row + 2}: missing or non-finite")
        data[c] = arr
    t = data["time"]
    dt = np.diff(t)
    if np.any(dt <= 0):
        row = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise TrajectoryError(f"{p}: column 'time', row {row + 2}: time must increase "
                              f"strictly ({t[row - 1]:g} then {t[row]:g})")

    def block(kind: str) -> FloatArray:
        return np.stack([data[f"{j}/{kind}"] for j in joints], axis=1)

    return Trajectory(t, block("position"), block("velocity"), block("acceleration"),
                      tuple(joints))


def trajectory_frame(traj: Trajectory) -> object:
    """The trajectory as a pandas DataFrame in the CSV layout."""
    import pandas as pd

    cols: dict[str, FloatArray] = {"time": traj.time}
    for k, j in enumerate(traj.joints):
        cols[f"{j}/position"] = traj.q[:, k]
        cols[f"{j}/velocity"] = traj.qd[:, k]
        cols[f"{j}/acceleration"] = traj.qdd[:, k]
    return pd.DataFrame(cols)


def quintic(
    q0: ArrayLike, qf: ArrayLike, duration: float, samples: int, joints: Sequence[str]
) -> Trajectory:
    """Rest-to-rest quintic from ``q0`` to ``qf`` (n,) in ``duration`` s, ``samples`` points.

    ``q(t) = q0 + (qf - q0) (10 s^3 - 15 s^4 + 6 s^5)``, ``s = t / duration``: zero
    velocity and acceleration at both ends.
    """
    a0 = np.asarray(q0, dtype=np.float64)
    af = np.asarray(qf, dtype=np.float64)
    if a0.shape != (len(joints),) or af.shape != (len(joints),):
        raise TrajectoryError(f"quintic: q0 and qf need {len(joints)} values")
    if not duration > 0 or samples < 2:
        raise TrajectoryError("quintic: duration must be > 0 and samples >= 2")
    t = np.linspace(0.0, duration, samples)
    s = t / duration
    d = af - a0
    pos = 10 * s**3 - 15 * s**4 + 6 * s**5
    vel = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    acc = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    return Trajectory(t, a0 + np.outer(pos, d), np.outer(vel, d), np.outer(acc, d),
                      tuple(joints))


def _header(p: Path) -> list[str]:
    with p.open(newline="", encoding="utf-8", errors="replace") as fh:
        return next(csv.reader(fh), [])


def _not_a_trajectory(p: Path) -> str | None:
    """What the file is when it is one of iacli's other CSVs (a robot log, detect's
    envelope.csv), from its first header line; None otherwise."""
    with p.open(newline="", encoding="utf-8", errors="replace") as fh:
        for row in csv.reader(fh):
            if row and not row[0].startswith("#"):
                break
        else:
            return None
    if any(c.endswith("/signal") for c in row) and any(c.endswith("/upper") for c in row):
        return ("iacli detect's envelope.csv (signal / lower / upper columns), not a "
                "trajectory (time, <joint>/position, /velocity, /acceleration)")
    if any(c.endswith("/effort") for c in row) and any(c.endswith("/position") for c in row):
        return ("a robot log (position / velocity / effort columns: iacli detect reads it), "
                "not a trajectory (time, <joint>/position, /velocity, /acceleration)")
    return None


def _ragged_row(p: Path) -> str:
    """Describe the first data row whose field count differs from the header's."""
    with p.open(newline="", encoding="utf-8", errors="replace") as fh:
        reader = csv.reader(fh)
        header = next(reader, [])
        for k, row in enumerate(reader):
            if row and len(row) != len(header):
                return (f"row {k + 2}: {len(row)} fields, the header has {len(header)} "
                        "(trailing comma or missing column name?)")
    return "rows and header have different numbers of fields"


def _segment_coefficients(p0: FloatArray, p1: FloatArray, v0: FloatArray, v1: FloatArray,
                          duration: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Coefficients ``c3, c4, c5`` of the quintic ``p0 + v0 s + c3 s^3 + c4 s^4 + c5 s^5``
    from (p0, v0, 0 acc) to (p1, v1, 0 acc) in ``duration`` s."""
    tt = duration
    d = p1 - p0
    c3 = (20 * d - (8 * v1 + 12 * v0) * tt) / (2 * tt**3)
    c4 = (-30 * d + (14 * v1 + 16 * v0) * tt) / (2 * tt**4)
    c5 = (12 * d - 6 * (v1 + v0) * tt) / (2 * tt**5)
    return c3, c4, c5


def _waypoint_velocities(wp: FloatArray, durs: FloatArray) -> FloatArray:
    """Velocities (K, n) at the waypoints: 0 at the ends; inside, the mean of the adjacent
    segments' average velocities where they have the same sign, else 0."""
    slopes = np.diff(wp, axis=0) / durs[:, None]
    vel = np.zeros_like(wp)
    for k in range(1, len(wp) - 1):
        a, b = slopes[k - 1], slopes[k]
        vel[k] = np.where(np.sign(a) == np.sign(b), 0.5 * (a + b), 0.0)
    return vel


def _quintic_segment(p0: FloatArray, p1: FloatArray, v0: FloatArray, v1: FloatArray,
                     duration: float, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Quintic from (p0, v0, 0 acc) to (p1, v1, 0 acc) in ``duration``; t (m,) in [0, T]."""
    c3, c4, c5 = _segment_coefficients(p0, p1, v0, v1, duration)
    s = t[:, None]
    pos = p0 + v0 * s + c3 * s**3 + c4 * s**4 + c5 * s**5
    vel = v0 + 3 * c3 * s**2 + 4 * c4 * s**3 + 5 * c5 * s**4
    acc = 6 * c3 * s + 12 * c4 * s**2 + 20 * c5 * s**3
    return pos, vel, acc


def waypoint_trajectory(waypoints: ArrayLike, durations: Sequence[float], joints: Sequence[str],
                        *, samples: int | None = None, dt: float | None = None) -> Trajectory:
    """Quintic segments through ``waypoints`` (K, n), one duration (s) per segment.

    At rest at both ends; at interior waypoints the acceleration is 0 and the velocity is
    the mean of the adjacent segments' average velocities where they have the same sign
    (else 0), per joint: velocity and acceleration are continuous. Sampled with ``samples``
    points in total or every ``dt`` s (the end point always included).
    """
    wp = np.asarray(waypoints, dtype=np.float64)
    durs = np.asarray(durations, dtype=np.float64)
    if wp.ndim != 2 or wp.shape[1] != len(joints) or len(durs) != len(wp) - 1:
        raise TrajectoryError("waypoints: need (K, n) positions and K - 1 durations")
    if np.any(durs <= 0):
        raise TrajectoryError("waypoints: durations must be > 0")
    vel = _waypoint_velocities(wp, durs)
    starts = np.concatenate([[0.0], np.cumsum(durs)])
    total = float(starts[-1])
    if samples is not None:
        t = np.linspace(0.0, total, samples)
    elif dt is not None:
        t = np.arange(0.0, total, dt)
        if total - t[-1] > 1e-9 * total:
            t = np.append(t, total)
        else:
            t[-1] = total
    else:
        raise TrajectoryError("waypoints: give samples or dt")
    seg = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(durs) - 1)
    q = np.empty((len(t), len(joints)))
    qd = np.empty_like(q)
    qdd = np.empty_like(q)
    for k in range(len(durs)):
        sel = seg == k
        p, v, a = _quintic_segment(wp[k], wp[k + 1], vel[k], vel[k + 1], float(durs[k]),
                                   t[sel] - starts[k])
        q[sel], qd[sel], qdd[sel] = p, v, a
    # samples at the waypoints get their exact values (a rest is exactly at rest)
    for k, tk in enumerate(starts):
        at = np.flatnonzero(np.abs(t - tk) <= 1e-12 * max(total, 1.0))
        q[at], qd[at], qdd[at] = wp[k], vel[k], 0.0
    return Trajectory(t, q, qd, qdd, tuple(joints))


def waypoint_slabs(waypoints: ArrayLike, durations: Sequence[float], times: FloatArray
                   ) -> tuple[object, object, object]:
    """Interval boxes of position, velocity and acceleration over each time slab
    ``[times[k], times[k+1]]`` of :func:`waypoint_trajectory` (same waypoints/durations).

    Returns three :class:`~iacli.dynamics.interval.IArray` of shape (n, T - 1): every state
    of the motion during slab ``k`` lies in the boxes of column ``k``. Each segment
    polynomial is re-expanded around the slab start and evaluated in Horner form over
    ``h in [0, dt]`` with outward-rounded interval arithmetic; a slab that spans a waypoint
    gets the hull of both pieces.
    """
    from iacli.dynamics.interval import IArray

    wp = np.asarray(waypoints, dtype=np.float64)
    durs = np.asarray(durations, dtype=np.float64)
    n = wp.shape[1]
    vel = _waypoint_velocities(wp, durs)
    starts = np.concatenate([[0.0], np.cumsum(durs)])
    t0, t1 = times[:-1], times[1:]
    n_slab = len(t0)
    box = [[np.full((n, n_slab), np.inf), np.full((n, n_slab), -np.inf)] for _ in range(3)]
    for s in range(len(durs)):
        a_lo = np.maximum(t0, starts[s])
        a_hi = np.minimum(t1, starts[s + 1])
        sel = np.flatnonzero(a_hi >= a_lo)
        if sel.size == 0:
            continue
        p0, v0 = wp[s], vel[s]
        c3, c4, c5 = _segment_coefficients(p0, wp[s + 1], v0, vel[s + 1], float(durs[s]))
        zero = np.zeros(n)
        pos = [p0, v0, zero, c3, c4, c5]
        coef = [pos, [v0, zero, 3 * c3, 4 * c4, 5 * c5], [zero, 6 * c3, 12 * c4, 20 * c5]]
        s0 = IArray.point(a_lo[sel] - starts[s])             # local start of each piece
        width = IArray(np.zeros(sel.size), a_hi[sel] - a_lo[sel])  # h in [0, dt]
        for kind, cs in enumerate(coef):
            deg = len(cs) - 1
            # Taylor coefficients at s0: b_m = sum_j C(j, m) a_j s0^(j - m)
            acc = None
            for m in range(deg, -1, -1):
                bm = None
                for j in range(m, deg + 1):
                    term = IArray.point(cs[j][:, None] * math.comb(j, m))
                    for _ in range(j - m):
                        term = term * s0[None]
                    bm = term if bm is None else bm + term
                assert bm is not None
                acc = bm if acc is None else acc * width[None] + bm
            assert acc is not None
            box[kind][0][:, sel] = np.minimum(box[kind][0][:, sel], acc.lo)
            box[kind][1][:, sel] = np.maximum(box[kind][1][:, sel], acc.hi)
    return (IArray(box[0][0], box[0][1]), IArray(box[1][0], box[1][1]),
            IArray(box[2][0], box[2][1]))
