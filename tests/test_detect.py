"""The detector on synthetic logs whose truth is known exactly: a fixed 'true robot'
drawn from the box (vertices included), a true acceleration within the acceleration error
of the desired one; no event in free motion, every injected collision larger than the
envelope width found, with its delay."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from test_engine import sample_params

from iacli import load_config
from iacli.config import Config, FilterSpec
from iacli.detection.detector import Detector
from iacli.dynamics.model import RobotModel, build_model
from iacli.logs.base import LogChunk, MemoryLog

ROOT = Path(__file__).resolve().parents[1]
DT = 0.002


def _cfg(filter_spec: FilterSpec | None = None, **det: Any) -> Config:
    cfg = load_config(ROOT / "configs" / "lwa4p_detect_paper.yaml")
    d = dataclasses.replace(cfg.detection, **det)
    if filter_spec is not None:
        d = dataclasses.replace(d, filter=filter_spec)
    return dataclasses.replace(cfg, detection=d)


def _motion(t: np.ndarray, n: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    amp = rng.uniform(0.2, 0.8, n)
    f = rng.uniform(0.1, 0.4, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    w = 2 * np.pi * f
    q = amp * np.sin(w * t[:, None] + ph)
    qd = amp * w * np.cos(w * t[:, None] + ph)
    qdd = -amp * w**2 * np.sin(w * t[:, None] + ph)
    return q, qd, qdd


def _true_log(model: RobotModel, seed: int, t_len: int = 3000, vertex: bool = True,
              hits: tuple[tuple[int, int, int, float], ...] = ()) -> tuple[LogChunk, dict]:
    """Effort (current, A) of one true robot from the box; ``hits``: (joint, first, last,
    external torque N·m) added to the motor torque."""
    rng = np.random.default_rng(seed)
    n = model.n
    t = np.arange(t_len) * DT
    q, qd, qdd_d = _motion(t, n, seed)
    # the true acceleration: within the acceleration error of the desired one
    err = model.joint_box.accel_error[:, 1]
    e = 0.9 * err * np.sin(2 * np.pi * rng.uniform(0.5, 3, n) * t[:, None])
    p = sample_params(model, rng, 64)
    k = int(np.argmax(np.all(np.isin(p["coulomb"], model.joint_box.coulomb), axis=1))) \
        if vertex else 0
    one = {key: v[k] for key, v in p.items()}
    inv = np.argsort(model.perm)
    pm = model.pin_model
    data = pm.createData()
    tau = np.empty((t_len, n))
    qdd_true = qdd_d + e
    for s in range(t_len):
        qm, qdm, qam = q[s, inv], qd[s, inv], qdd_true[s, inv]
        y = pin.computeJointTorqueRegressor(pm, data, model.to_pin_q(qm), qdm, qam)
        rigid = one["pi"].reshape(-1) @ np.asarray(y).T
        terms = (one["rotor"] * qam + one["viscous"] * qdm
                 + one["coulomb"] * np.sign(qdm - one["band"]) + one["coulomb_extra"]
                 + one["disturbance"] * np.sin(3.0 * t[s]))
        tau[s] = (rigid + terms)[model.perm]
    for j, a, b, ext in hits:
        tau[a:b + 1, j] += ext
    tpa = np.array([iv.mid for iv in model.config.terms.torque_per_amp or ()])
    effort = tau / tpa
    return LogChunk(t, q, qd, effort, q, qd, qdd_d), {"qdd_true": qdd_true}


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("filt", ["lowpass1", "butterworth2"])
def test_free_motion_no_false_alarm(seed: int, filt: str) -> None:
    spec = (FilterSpec("lowpass", 1, 5.0, None) if filt == "lowpass1"
            else FilterSpec("butterworth", 2, 8.0, None))
    cfg = _cfg(spec, signal="current")
    model = build_model(cfg)
    chunk, _ = _true_log(model, seed, vertex=seed != 2)
    res = Detector(model, "exact", chunk=1000).run(MemoryLog(chunk))
    assert res.samples == len(chunk)
    assert res.events == []
    assert res.acceleration_source == "desired_acceleration"
    assert all(w > 0 for w in res.width_mean)


def test_ianea_no_false_alarm_and_wider() -> None:
    cfg = _cfg(signal="current")
    model = build_model(cfg)
    chunk, _ = _true_log(model, 4, t_len=1500)
    ex = Detector(model, "exact").run(MemoryLog(chunk))
    ia = Detector(model, "ianea").run(MemoryLog(chunk))
    assert ex.events == [] and ia.events == []
    assert all(a >= b - 1e-9 for a, b in zip(ia.width_mean, ex.width_mean, strict=True))


def test_collisions_detected_with_delay() -> None:
    """A short hit and a slow push larger than the envelope width: both found, starting
    within a few filter time constants of the true start."""
    cfg = _cfg(FilterSpec("lowpass", 1, 10.0, None), signal="current")
    model = build_model(cfg)
    hits = ((2, 500, 525, 25.0), (3, 1500, 2200, -20.0))
    chunk, _ = _true_log(model, 5, hits=hits)
    res = Detector(model, "exact", chunk=700).run(MemoryLog(chunk))
    assert len(res.events) == 2
    for ev, (j, a, b, _) in zip(res.events, hits, strict=True):
        assert model.config.joints[j] in ev.joints
        delay = ev.t_start - a * DT
        assert 0 <= delay < 0.05, delay
        assert ev.t_end <= b * DT + 0.2
        assert ev.max_relative > 0.1 and ev.peak.relative > 0


def test_measured_acceleration_source_and_noise_estimate() -> None:
    """Without desired values the detector differentiates the measured velocity, says so,
    and estimates the noise that differentiation adds."""
    cfg = _cfg(signal="current")
    model = build_model(cfg)
    chunk, _ = _true_log(model, 6, t_len=1200)
    rng = np.random.default_rng(0)
    noisy = dataclasses.replace(chunk, velocity=chunk.velocity
                                + rng.uniform(-2e-3, 2e-3, chunk.velocity.shape),
                                desired_position=None, desired_velocity=None,
                                desired_acceleration=None)
    res = Detector(model, "exact").run(MemoryLog(noisy))
    assert res.acceleration_source == "measured_velocity"
    assert res.accel_noise is not None and min(res.accel_noise) > 0.1
    assert res.warnings  # 2 mrad/s of velocity noise is ~0.6 rad/s^2 after differencing
    assert res.skipped.get("no derivative (first sample of a segment)") == 1


def test_interruptions_restart_the_filter() -> None:
    cfg = _cfg(signal="current")
    model = build_model(cfg)
    chunk, _ = _true_log(model, 7, t_len=1000)
    t = chunk.t.copy()
    t[600:] += 5.0                      # a 5 s hole in the log
    res = Detector(model, "exact").run(MemoryLog(dataclasses.replace(chunk, t=t)))
    assert len(res.interruptions) == 1
    assert res.interruptions[0][1] == pytest.approx(t[600])
    assert res.events == []


def test_jobs_give_identical_results() -> None:
    cfg = _cfg(signal="current")
    model = build_model(cfg)
    chunk, _ = _true_log(model, 8, t_len=1200, hits=((1, 700, 720, 30.0),))
    one = Detector(model, "exact", jobs=1, chunk=300).run(MemoryLog(chunk))
    two = Detector(model, "exact", jobs=2, chunk=300).run(MemoryLog(chunk))
    assert [e.as_dict() for e in one.events] == [e.as_dict() for e in two.events]
    assert one.width_mean == two.width_mean


class _Collect:
    """A block sink keeping everything (for comparing runs)."""

    def __init__(self) -> None:
        self.blocks: list[Any] = []

    def push(self, b: Any) -> None:
        self.blocks.append(b)

    def array(self, name: str) -> np.ndarray:
        return np.concatenate([getattr(b, name) for b in self.blocks])


def _close(a: Any, b: Any) -> bool:
    """Equal structure; floats equal to 1e-8 (relative and absolute)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_close, a, b))
    if isinstance(a, float):
        return bool(np.isclose(a, b, rtol=1e-8, atol=1e-8))
    return bool(a == b)


def _run(model: RobotModel, chunk: LogChunk, size: int) -> tuple[Any, _Collect]:
    sink = _Collect()
    res = Detector(model, "exact", chunk=size).run(MemoryLog(chunk), (sink,))
    return res, sink


@pytest.mark.parametrize("case", ["desired_late", "effort_nan_at_chunk_end", "merge_gap_0"])
def test_streaming_does_not_depend_on_chunking(case: str) -> None:
    """Review findings: the acceleration source, restarts after a skipped sample and event
    merging must not depend on where the stream is cut."""
    cfg = _cfg(signal="current", merge_gap=0.0 if case == "merge_gap_0" else 0.05)
    model = build_model(cfg)
    chunk, _ = _true_log(model, 12, t_len=1400, hits=((2, 500, 700, 30.0),))
    if case == "desired_late":
        acc = chunk.desired_acceleration.copy()
        acc[:300] = np.nan
        chunk = dataclasses.replace(chunk, desired_acceleration=acc)
    elif case == "effort_nan_at_chunk_end":
        eff = chunk.effort.copy()
        eff[299, 1] = np.nan
        chunk = dataclasses.replace(chunk, effort=eff)
    one, s1 = _run(model, chunk, 5000)
    many, s2 = _run(model, chunk, 300)
    assert one.acceleration_source == many.acceleration_source == "desired_acceleration"
    assert one.skipped == many.skipped
    # identical events up to the block-dependent rounding margin (1e-9 relative)
    assert _close([e.as_dict() for e in one.events], [e.as_dict() for e in many.events])
    assert len(one.events) == 1
    np.testing.assert_allclose(s1.array("signal"), s2.array("signal"), rtol=0, atol=1e-12)
    np.testing.assert_allclose(s1.array("upper"), s2.array("upper"), rtol=0, atol=1e-8)


def test_glitch_sample_is_dropped_and_does_not_blind_the_detector() -> None:
    """An absurd velocity (non-finite envelope) is skipped and reported; the collision
    before it is still found."""
    cfg = _cfg(signal="current")
    model = build_model(cfg)
    chunk, _ = _true_log(model, 13, t_len=1500, hits=((2, 400, 430, 30.0),))
    vel = chunk.velocity.copy()
    vel[1000, 0] = 1e200
    res = Detector(model, "exact").run(MemoryLog(dataclasses.replace(chunk, velocity=vel)))
    assert res.skipped.get("non-finite envelope") == 1
    assert len(res.events) == 1 and res.events[0].first < 440


def test_non_increasing_time_is_dropped() -> None:
    cfg = _cfg(signal="current")
    model = build_model(cfg)
    chunk, _ = _true_log(model, 14, t_len=600)
    t = chunk.t.copy()
    t[300] = t[299]          # duplicate
    t[400] = t[100]          # backwards
    res = Detector(model, "exact").run(MemoryLog(dataclasses.replace(chunk, t=t)))
    assert res.skipped.get("non-increasing time") == 2
    assert res.events == []


def test_filter_design_is_checked() -> None:
    """High orders at low cutoffs are designed as second-order sections (stable, DC gain
    1); a response that cannot decay in the tap budget is refused (exit 2 at the CLI)."""
    from iacli.detection.filters import impulse_response
    from iacli.errors import IacliError

    for spec in (FilterSpec("butterworth", 8, 1.0, None), FilterSpec("lowpass", 8, 0.5, None)):
        h = impulse_response(spec, 500.0)
        assert np.all(np.isfinite(h)) and abs(h.sum() - 1) < 1e-9
    with pytest.raises(IacliError, match="does not decay"):
        impulse_response(FilterSpec("lowpass", 1, 0.01, None), 500.0)
    with pytest.raises(IacliError, match="Nyquist"):
        impulse_response(FilterSpec("lowpass", 1, 300.0, None), 500.0)
