"""``iacli calibrate``: set-membership identification and disturbance fit.

Two kinds of evidence:

* exact synthetic logs: torques from pinocchio's ``rnea`` for a robot at a corner of the
  declared box plus friction and a bounded disturbance, with the exact acceleration: the
  calibrated box must contain the truth;
* simulated logs (:mod:`iacli.simulation`: controller, noise, acceleration error): the box
  contains the true robot, the calibrated detector raises no false alarm on held-out free
  motion and still detects collisions, a collision inside a calibration log is flagged
  (not swallowed into ``[d]``).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from iacli.calibration import CalibrationError, CalibrationOptions, calibrate
from iacli.calibration.calibrate import inertia_about_com
from iacli.calibration.lp import DenseRows, Problem, solve
from iacli.config import Interval, load_config
from iacli.config_write import dump_config, fnum
from iacli.detection.detector import Detector, log_spec
from iacli.dynamics.model import build_model
from iacli.errors import LogError
from iacli.logs import open_log
from iacli.logs.base import LogChunk
from iacli.logs.write import write_log
from iacli.simulation import (
    TrueParams,
    _pin_model_with,
    default_collisions,
    draw_true_params,
    outside_box,
    simulate,
)

ROOT = Path(__file__).resolve().parents[1]
GUESS = ROOT / "configs" / "lwa4p_guess.yaml"


def _events(cfg_path: Path, log: Path) -> list[object]:
    cfg = load_config(cfg_path)
    res = Detector(build_model(cfg)).run(open_log(log, log_spec(cfg)))
    return list(res.events)


def _truth_inside(res: object, tp: TrueParams, cfg_path: Path) -> list[str]:
    """Values of the true robot outside the calibrated config's box (``coulomb_extra``
    left out: level 1 sizes ``coulomb_extra + disturbance`` as one per-sample term, checked
    on the data by the detector, not part by part)."""
    return [m for m in outside_box(build_model(res.config), tp)  # type: ignore[attr-defined]
            if not m.startswith("true params: coulomb_extra.")]


# --------------------------------------------------------------------------- exact data


def _exact_log(tmp: Path, cfg_path: Path, mode: str, seed: int, dist_frac: float = 0.9,
               duration: float = 6.0, t: np.ndarray | None = None,
               name: str | None = None) -> tuple[Path, TrueParams]:
    """Torque log of a robot of the box (``mode``), exact accelerations."""
    import pinocchio as pin

    cfg = load_config(cfg_path)
    rm = build_model(cfg)
    rng = np.random.default_rng(seed)
    tp = draw_true_params(rm, mode, rng=rng)  # type: ignore[arg-type]
    inv = np.argsort(rm.perm)
    pm = _pin_model_with(rm, tp.bodies, np.asarray(tp.rotor_inertia)[inv])
    data = pm.createData()
    n = cfg.n
    if t is None:
        t = np.arange(round(duration / 0.002)) * 0.002
    amp = rng.uniform(0.3, 0.9, n)
    w = rng.uniform(0.6, 2.2, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    q = amp * np.sin(w * t[:, None] + ph)
    qd = amp * w * np.cos(w * t[:, None] + ph)
    qdd = -amp * w * w * np.sin(w * t[:, None] + ph)
    tau = np.empty_like(q)
    for k in range(t.size):
        qm = rm.to_pin_q(q[k, inv])
        tau[k, inv] = pin.rnea(pm, data, qm, qd[k, inv], qdd[k, inv])
    dl = np.array([iv.lo for iv in cfg.terms.disturbance])
    dh = np.array([iv.hi for iv in cfg.terms.disturbance])
    mid, half = 0.5 * (dl + dh), 0.5 * (dh - dl) * dist_frac
    dist = mid + half * rng.uniform(-1, 1, (t.size, n))
    tau += (np.asarray(tp.viscous) * qd + np.asarray(tp.coulomb) * np.sign(qd)
            + np.asarray(tp.coulomb_extra) + dist)
    chunk = LogChunk(t=t, position=q, velocity=qd, effort=tau, desired_acceleration=qdd)
    path = tmp / (name or f"exact_{mode}_{seed}.csv")
    write_log(path, chunk, cfg.joints, "csv")
    return path, tp


@pytest.fixture(scope="module")
def torque_cfg(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The loose LWA-4P box with a torque signal and no acceleration error."""
    tmp = tmp_path_factory.mktemp("cal_exact")
    text = GUESS.read_text().replace("signal: current", "signal: torque").replace(
        "acceleration_error: {all: [-0.2, 0.2]}", "acceleration_error: {all: 0}").replace(
        "../samples/lwa4p/lwa4p.urdf", str(ROOT / "samples" / "lwa4p" / "lwa4p.urdf"))
    p = tmp / "torque.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("mode,seed", [("vertex", 1), ("vertex", 2), ("random", 3)])
def test_exact_logs_truth_inside(tmp_path: Path, torque_cfg: Path, mode: str, seed: int
                                 ) -> None:
    log, tp = _exact_log(tmp_path, torque_cfg, mode, seed)
    res = calibrate(load_config(torque_cfg), [log])
    assert res.level2 is not None
    assert _truth_inside(res, tp, torque_cfg) == []
    # the data identify something: the box shrank
    assert any(q.identified for q in res.quantities if not q.key.startswith("disturb"))
    out = tmp_path / "cal.yaml"
    out.write_text(dump_config(res.config, out))
    assert _events(out, log) == []


def test_exact_logs_level1_only(tmp_path: Path, torque_cfg: Path) -> None:
    log, _ = _exact_log(tmp_path, torque_cfg, "random", 5)
    cfg = load_config(torque_cfg)
    res = calibrate(cfg, [log], CalibrationOptions(level=1, margin=0.0))
    assert res.level2 is None
    assert res.config.links == cfg.links        # the body box is not touched
    d = res.config.terms.disturbance
    assert all(iv.hi - iv.lo < 6.0 for iv in d)
    out = tmp_path / "cal.yaml"
    out.write_text(dump_config(res.config, out))
    assert _events(out, log) == []               # margin 0: still contains every sample


def test_declared_disturbance_too_small_is_an_error(tmp_path: Path, torque_cfg: Path) -> None:
    log, _ = _exact_log(tmp_path, torque_cfg, "random", 6)
    cfg = load_config(torque_cfg)
    small = replace(cfg, terms=replace(cfg.terms, disturbance=tuple(
        Interval(-0.01, 0.01) for _ in cfg.joints), coulomb_extra=tuple(
        Interval(-0.01, 0.01) for _ in cfg.joints)))
    with pytest.raises(CalibrationError, match="no robot in the declared box"):
        calibrate(small, [log])


# --------------------------------------------------------------------------- simulated


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """One robot of the loose box: three free-motion logs and one with collisions."""
    tmp = tmp_path_factory.mktemp("cal_sim")
    cfg = load_config(GUESS)
    rm = build_model(cfg)
    tp = draw_true_params(rm, "random", rng=np.random.default_rng(7))
    out: dict[str, object] = {"tp": tp, "cfg": cfg}
    dur = 8.0
    for name, seed, coll in (("free1", 11, False), ("free2", 12, False), ("hold", 13, False),
                             ("coll", 14, True)):
        res = simulate(cfg, duration=dur, seed=seed, true_params=tp, model=rm,
                       collisions=default_collisions(cfg, dur) if coll else ())
        p = tmp / f"{name}.csv"
        write_log(p, res.log, cfg.joints, "csv")
        out[name] = p
    out["collisions"] = default_collisions(cfg, dur)
    out["tmp"] = tmp
    return out


@pytest.fixture(scope="module")
def calibrated(sim: dict[str, object]) -> tuple[object, Path]:
    cfg = sim["cfg"]
    res = calibrate(cfg, [sim["free1"], sim["free2"]])  # type: ignore[arg-type, list-item]
    out = sim["tmp"] / "calibrated.yaml"  # type: ignore[operator]
    out.write_text(dump_config(res.config, out))
    return res, out


def test_simulated_truth_inside_and_no_false_alarm(sim: dict[str, object],
                                                   calibrated: tuple[object, Path]) -> None:
    res, out = calibrated
    assert _truth_inside(res, sim["tp"], GUESS) == []  # type: ignore[arg-type]
    assert res.excluded == 0 and res.outliers == []  # type: ignore[attr-defined]
    for key in ("free1", "free2", "hold"):
        assert _events(out, sim[key]) == [], key  # type: ignore[arg-type]


def test_simulated_envelope_narrower(sim: dict[str, object],
                                     calibrated: tuple[object, Path]) -> None:
    _, out = calibrated
    before = load_config(GUESS)
    after = load_config(out)
    for cfg_w in ((before, after),):
        rb = Detector(build_model(cfg_w[0])).run(open_log(sim["hold"], log_spec(before)))
        ra = Detector(build_model(cfg_w[1])).run(open_log(sim["hold"], log_spec(after)))
        ratio = np.array(ra.width_mean) / np.array(rb.width_mean)
        assert np.all(ratio < 0.95), ratio


def test_simulated_collisions_still_detected(sim: dict[str, object],
                                             calibrated: tuple[object, Path]) -> None:
    _, out = calibrated
    events = _events(out, sim["coll"])  # type: ignore[arg-type]
    for c in sim["collisions"]:  # type: ignore[attr-defined]
        assert any(e.t_start <= c.t_end and e.t_end >= c.t_start  # type: ignore[attr-defined]
                   for e in events), c.kind


def test_collision_in_calibration_log_is_flagged(sim: dict[str, object],
                                                 calibrated: tuple[object, Path]) -> None:
    cfg = sim["cfg"]
    res = calibrate(cfg, [sim["free1"], sim["coll"]])  # type: ignore[arg-type, list-item]
    assert res.outliers, "the collisions were not flagged"
    for c in sim["collisions"]:  # type: ignore[attr-defined]
        assert any(s.t_start <= c.t_end and s.t_end >= c.t_start for s in res.outliers), c
    # not swallowed: the calibrated detector still sees both collisions
    out = sim["tmp"] / "with_coll.yaml"  # type: ignore[operator]
    out.write_text(dump_config(res.config, out))
    events = _events(out, sim["coll"])  # type: ignore[arg-type]
    for c in sim["collisions"]:  # type: ignore[attr-defined]
        assert any(e.t_start <= c.t_end and e.t_end >= c.t_start for e in events)
    # (d) the spans of the collisions are the ones reported as flagged by that detector
    from iacli.calibration.evaluate import compare, flagged_spans

    comps = compare(cfg, load_config(out), [(sim["coll"], "calibration")])  # type: ignore[arg-type, list-item]
    flags = flagged_spans(res.outliers, comps)
    for c in sim["collisions"]:  # type: ignore[attr-defined]
        assert any(f and s.t_start <= c.t_end and s.t_end >= c.t_start
                   for s, f in zip(res.outliers, flags, strict=True)), c
    # keeping them: the declared box does not explain them (exit 2) ...
    with pytest.raises(CalibrationError, match="declared box does not explain the logs"):
        calibrate(cfg, [sim["free1"], sim["coll"]],  # type: ignore[arg-type, list-item]
                  CalibrationOptions(level=1, outliers="keep"))
    # ... and with --noise fit [d] widens far beyond the clean calibration's
    kept = calibrate(cfg, [sim["free1"], sim["coll"]],  # type: ignore[arg-type, list-item]
                     CalibrationOptions(level=1, outliers="keep", noise="fit"))
    assert any("outside the declared interval" in w for w in kept.warnings)
    clean_w = max(iv.hi - iv.lo for iv in calibrated[0].config.terms.disturbance)  # type: ignore[attr-defined]
    kept_w = max(iv.hi - iv.lo for iv in kept.config.terms.disturbance)
    assert kept_w > 3 * clean_w


# --------------------------------------------------------------------------- pieces


def test_constraint_generation_matches_full_lp() -> None:
    from scipy.optimize import linprog

    rng = np.random.default_rng(0)
    for trial in range(20):
        k = int(rng.integers(2, 6))
        a = rng.normal(size=(3000, k))
        b = rng.uniform(0.5, 2.0, 3000)      # 0 is feasible: a bounded polytope
        c = rng.normal(size=k)
        lb, ub = np.full(k, -10.0), np.full(k, 10.0)
        full = linprog(c, A_ub=a, b_ub=b, bounds=list(zip(lb, ub, strict=True)),
                       method="highs")
        sol = solve(Problem(c, DenseRows(a, b), lb, ub), f"trial {trial}")
        assert sol.status == "optimal"
        assert abs(sol.value - full.fun) <= 1e-7 * (1 + abs(full.fun))
        assert np.all(a @ sol.z - b <= 1e-8)


def test_charnes_cooper_ratio() -> None:
    """min x0 / x1 over a polytope with x1 > 0, against a dense grid."""
    rng = np.random.default_rng(1)
    a = rng.normal(size=(40, 2))
    b = np.abs(rng.normal(size=40)) + a @ np.array([0.3, 2.0])   # (0.3, 2) strictly inside
    lb, ub = np.array([-5.0, 0.5]), np.array([5.0, 5.0])
    sol = solve(Problem(np.array([1.0, 0.0]), DenseRows(a, b), lb, ub, homogeneous_norm=1),
                "ratio")
    g0, g1 = np.meshgrid(np.linspace(-5, 5, 801), np.linspace(0.5, 5, 801))
    pts = np.stack([g0.ravel(), g1.ravel()], 1)
    ok = (pts @ a.T <= b).all(axis=1)
    best = (pts[ok, 0] / pts[ok, 1]).min()
    assert sol.value <= best + 1e-9
    assert sol.value >= best - 0.02


def test_inertia_about_com_encloses() -> None:
    from iacli.dynamics.spatial import barycentric_to_pi

    rng = np.random.default_rng(2)
    for _ in range(200):
        m = rng.uniform(0.5, 3)
        c = rng.uniform(-0.1, 0.1, 3)
        ic = np.array([0.01, 0.001, 0.02, -0.002, 0.0005, 0.015]) * rng.uniform(0.5, 2)
        pi = barycentric_to_pi(m, c, ic)
        io = np.stack([pi[4:] - 1e-4, pi[4:] + 1e-4], 1)
        encl = inertia_about_com(io, (m * 0.99, m * 1.01),
                                 np.stack([c - 0.01, c + 0.01], 1))
        assert np.all(encl[:, 0] <= ic) and np.all(ic <= encl[:, 1])


@pytest.mark.parametrize("name", ["lwa4p_detect_paper.yaml", "lwa4p_payload.yaml",
                                  "lwa4p_guess.yaml"])
def test_dump_config_round_trip(tmp_path: Path, name: str) -> None:
    cfg = load_config(ROOT / "configs" / name)
    out = tmp_path / "sub" / "out.yaml"
    out.parent.mkdir()
    out.write_text(dump_config(cfg, out, header=["a header"],
                               notes={"disturbance." + cfg.joints[0]: "a note"}))
    back = load_config(out)
    for f in ("robot", "limits", "terms", "links", "payloads", "trajectory", "detection"):
        assert getattr(back, f) == getattr(cfg, f), f
    assert "# a note" in out.read_text()


def test_fnum_yaml_floats() -> None:
    import yaml

    for x in (1e-5, 1.5e20, -0.0, 3.0, 0.1, 2.5e-300, 123456789.125):
        assert yaml.safe_load(fnum(x)) == x


@pytest.mark.parametrize("fmt", ["ros1", "ros2-mcap"])
def test_bag_formats_give_the_csv_result(sim: dict[str, object], fmt: str) -> None:
    """The same log as a ROS 1 bag or a rosbag2 MCAP calibrates to the same box."""
    cfg = sim["cfg"]
    csv = sim["free1"]
    reader = open_log(csv, log_spec(cfg))  # type: ignore[arg-type]
    chunks = list(reader.chunks(1 << 20))
    assert len(chunks) == 1
    bag = sim["tmp"] / f"free1_{fmt}"  # type: ignore[operator]
    if fmt == "ros1":
        bag = bag.with_suffix(".bag")
    write_log(bag, chunks[0], cfg.joints, fmt)  # type: ignore[attr-defined]
    opt = CalibrationOptions(level=1)
    a = calibrate(cfg, [csv], opt)  # type: ignore[arg-type, list-item]
    b = calibrate(cfg, [bag], opt)  # type: ignore[arg-type]
    da = np.array([[iv.lo, iv.hi] for iv in a.config.terms.disturbance])
    db = np.array([[iv.lo, iv.hi] for iv in b.config.terms.disturbance])
    assert np.allclose(da, db, rtol=1e-6, atol=1e-6)


# --------------------------------------------------------------------------- review fixes


def _variant(tmp: Path, base: Path, old: str, new: str) -> Path:
    text = base.read_text()
    assert old in text
    p = tmp / f"variant_{abs(hash(new)) % 10**8}.yaml"
    p.write_text(text.replace(old, new))
    return p


def test_rate_change_uses_the_detectors_filter_rate(tmp_path: Path, torque_cfg: Path) -> None:
    """500 Hz then 1 kHz: calibrate must build the filter the detector builds."""
    t = np.concatenate([np.arange(2250) * 0.002, 4.5 + np.arange(6000) * 0.001])
    log, _ = _exact_log(tmp_path, torque_cfg, "vertex", 3, t=t)
    res = calibrate(load_config(torque_cfg), [log])
    out = tmp_path / "cal.yaml"
    out.write_text(dump_config(res.config, out))
    cfg = load_config(out)
    r = Detector(build_model(cfg)).run(open_log(log, log_spec(cfg)))
    assert res.data.logs[0].fs == r.filter["sample_rate_hz"]
    assert r.events == []


def test_non_finite_rows_dropped_as_detect_does(tmp_path: Path, torque_cfg: Path) -> None:
    log, _ = _exact_log(tmp_path, torque_cfg, "random", 4, duration=4.0)
    lines = log.read_text().splitlines()
    head = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    col = lines[head].split(",").index("arm_1_joint/velocity")
    for row in (head + 1001, head + 1501):
        parts = lines[row].split(",")
        parts[col] = "1e300"
        lines[row] = ",".join(parts)
    bad = tmp_path / "glitch.csv"
    bad.write_text("\n".join(lines) + "\n")
    res = calibrate(load_config(torque_cfg), [bad])
    assert res.dropped == 2
    assert any("non-finite momentum row dropped" in w
               for w in res.warnings), res.warnings
    out = tmp_path / "cal.yaml"
    out.write_text(dump_config(res.config, out))
    assert _events(out, bad) == []


def test_segment_starts_are_not_outliers(tmp_path: Path, torque_cfg: Path) -> None:
    """Butterworth, an interruption: the restarted filter's noisier first samples are
    scored with the filter's noise gain, not flagged."""
    cfgp = _variant(tmp_path, torque_cfg, "filter: {type: lowpass, order: 1, cutoff_hz: 10}",
                    "filter: {type: butterworth, order: 2, cutoff_hz: 10}")
    t = np.concatenate([np.arange(900) * 0.002, 2.0 + np.arange(3) * 0.002,
                        3.0 + np.arange(700) * 0.002])
    log, tp = _exact_log(tmp_path, cfgp, "vertex", 9, t=t)
    res = calibrate(load_config(cfgp), [log])
    assert [s for s in res.outliers if s.declared_exceeded] == []
    assert _truth_inside(res, tp, cfgp) == []
    out = tmp_path / "cal.yaml"
    out.write_text(dump_config(res.config, out))
    assert _events(out, log) == []


def test_friction_fit_needs_level_1(torque_cfg: Path) -> None:
    with pytest.raises(CalibrationError, match="use --level 1 --friction"):
        calibrate(load_config(torque_cfg), [], CalibrationOptions(friction=True))


def test_dump_config_quotes_names_yaml_would_retype() -> None:
    import yaml

    from iacli.config_write import _q

    for s in ("0x1A", "0b101", "2001-01-01", "a\\b", "yes", "1e3", "~", "null", "j:1",
              "ä_joint", 'qu"ote', "plain_name", "1_0"):
        assert yaml.safe_load(f"k: {_q(s)}")["k"] == s, s


def test_contact_inside_the_declared_box_is_not_swallowed(tmp_path: Path,
                                                          torque_cfg: Path) -> None:
    """A 4 N·m push, inside the declared envelope: still flagged and excluded from the
    fit (not absorbed), and the box still contains the truth."""
    log, tp = _exact_log(tmp_path, torque_cfg, "random", 21, dist_frac=0.1, duration=8.0)
    lines = log.read_text().splitlines()
    head = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    col = lines[head].split(",").index("arm_1_joint/effort")
    for row in range(head + 1 + 1500, head + 1 + 1600):       # 3.0-3.2 s
        parts = lines[row].split(",")
        parts[col] = repr(float(parts[col]) + 4.0)
        lines[row] = ",".join(parts)
    pushed = tmp_path / "pushed.csv"
    pushed.write_text("\n".join(lines) + "\n")
    res = calibrate(load_config(torque_cfg), [pushed])
    assert any(s.t_start <= 3.2 and s.t_end >= 3.0 and not s.declared_exceeded
               for s in res.outliers)
    assert _truth_inside(res, tp, torque_cfg) == []
    assert res.excluded >= 100


def test_a_log_without_finite_envelope_is_an_error(tmp_path: Path, torque_cfg: Path) -> None:
    from iacli.errors import LogError

    good, _ = _exact_log(tmp_path, torque_cfg, "random", 22, duration=2.0)
    lines = good.read_text().splitlines()
    head = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    col = lines[head].split(",").index("arm_1_joint/velocity")
    for row in range(head + 1, len(lines)):
        parts = lines[row].split(",")
        parts[col] = "1e300"
        lines[row] = ",".join(parts)
    bad = tmp_path / "allbad.csv"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"allbad\.csv: no usable samples"):
        calibrate(load_config(torque_cfg), [good, bad])


# --------------------------------------------------------------------------- guarantees


class _Bands:
    """Block sink: every checked sample's (index, upper - lower)."""

    def __init__(self) -> None:
        self.idx: list[np.ndarray] = []
        self.width: list[np.ndarray] = []

    def push(self, block: object) -> None:
        b = block  # DetectedBlock
        chk = b.checked if b.checked is not None else np.ones(b.t.size, bool)  # type: ignore[attr-defined]
        self.idx.append(b.index[chk])  # type: ignore[attr-defined]
        self.width.append((b.upper - b.lower)[chk])  # type: ignore[attr-defined]

    def by_index(self) -> dict[int, np.ndarray]:
        idx = np.concatenate(self.idx)
        w = np.concatenate(self.width)
        return {int(i): w[k] for k, i in enumerate(idx)}


def _widths(cfg_path: Path, log: Path, form: str) -> dict[int, np.ndarray]:
    cfg = load_config(cfg_path)
    sink = _Bands()
    Detector(build_model(cfg), form=form).run(open_log(log, log_spec(cfg)), (sink,))
    return sink.by_index()


def _inside(q: object) -> bool:
    lo, hi = q.declared  # type: ignore[attr-defined]
    c_lo, c_hi = q.calibrated  # type: ignore[attr-defined]
    return bool(lo <= c_lo <= c_hi <= hi)


@pytest.mark.parametrize("form", ["momentum", "per_sample"])
@pytest.mark.parametrize("mode,seed", [("vertex", 31), ("random", 32)])
def test_guarantees_on_exact_logs(tmp_path: Path, torque_cfg: Path, form: str, mode: str,
                                  seed: int) -> None:
    """(a) never wider than declared at any sample of the calibration log, (b) every
    calibrated quantity inside its declared interval, (c) the per-sample term inside the
    declared one; the truth inside; no false alarm."""
    log, tp = _exact_log(tmp_path, torque_cfg, mode, seed, duration=5.0)
    res = calibrate(load_config(torque_cfg), [log], CalibrationOptions(form=form))
    assert res.form == form
    assert _truth_inside(res, tp, torque_cfg) == []
    outside = [q.key for q in res.quantities if not _inside(q)]
    assert outside == []
    keys = {q.key.split(".")[0] for q in res.quantities}
    assert {"disturbance", "friction"} <= keys
    out = tmp_path / "cal.yaml"
    out.write_text(dump_config(res.config, out))
    assert _events(out, log) == []
    before, after = _widths(torque_cfg, log, form), _widths(out, log, form)
    assert before.keys() == after.keys() and len(before) > 2000
    worst = max(float(np.max(after[i] - before[i] * (1 + 1e-9) - 1e-12)) for i in before)
    assert worst <= 0.0, worst
    ratio = (np.mean([after[i] for i in before], axis=0)
             / np.mean([before[i] for i in before], axis=0))
    assert np.all(ratio < 1.0), ratio


def test_momentum_rows_are_the_default_and_need_no_acceleration(tmp_path: Path,
                                                                 torque_cfg: Path) -> None:
    """The momentum rows use positions, velocities and effort only: zeroing the log's
    desired accelerations (the per-sample rows' acceleration source) changes nothing."""
    log, tp = _exact_log(tmp_path, torque_cfg, "random", 33, duration=4.0)
    text = log.read_text()
    head = next(i for i, ln in enumerate(text.splitlines()) if not ln.startswith("#"))
    lines = text.splitlines()
    cols = lines[head].split(",")
    acc = [k for k, c in enumerate(cols) if c.endswith("/desired_acceleration")]
    assert acc
    for r in range(head + 1, len(lines)):
        parts = lines[r].split(",")
        for k in acc:
            parts[k] = "0"
        lines[r] = ",".join(parts)
    zero = tmp_path / "zero_acc.csv"
    zero.write_text("\n".join(lines) + "\n")
    res = calibrate(load_config(torque_cfg), [zero])
    assert res.form == "momentum"
    assert _truth_inside(res, tp, torque_cfg) == []
    ref = calibrate(load_config(torque_cfg), [log])
    assert [(q.key, q.calibrated) for q in res.quantities] == [
        (q.key, q.calibrated) for q in ref.quantities]
    per = calibrate(load_config(torque_cfg), [log], CalibrationOptions(form="per_sample"))
    assert [(q.key, q.calibrated) for q in per.quantities] != [
        (q.key, q.calibrated) for q in ref.quantities]


def test_level1_too_small_a_declared_term_is_an_error(tmp_path: Path, torque_cfg: Path
                                                      ) -> None:
    log, _ = _exact_log(tmp_path, torque_cfg, "random", 34, duration=4.0)
    cfg = load_config(torque_cfg)
    small = replace(cfg, terms=replace(cfg.terms, disturbance=tuple(
        Interval(-0.01, 0.01) for _ in cfg.joints), coulomb_extra=tuple(
        Interval(-0.01, 0.01) for _ in cfg.joints)))
    with pytest.raises(CalibrationError, match=r"declared box does not explain the logs: "
                       r"arm_\d_joint needs coulomb_extra \+ disturbance \[.*declared "
                       r"\[-0.02, 0.02\]"):
        calibrate(small, [log], CalibrationOptions(level=1))
    fit = calibrate(small, [log], CalibrationOptions(level=1, noise="fit"))
    assert any("outside the declared interval (--noise fit)" in w for w in fit.warnings)


def test_level1_friction_stays_in_the_declared_box(tmp_path: Path, torque_cfg: Path) -> None:
    log, _ = _exact_log(tmp_path, torque_cfg, "random", 35, duration=4.0)
    cfg = load_config(torque_cfg)
    with pytest.raises(CalibrationError, match="--form per_sample"):
        calibrate(cfg, [log], CalibrationOptions(level=1, friction=True))
    res = calibrate(cfg, [log], CalibrationOptions(level=1, friction=True,
                                                   form="per_sample"))
    fr = [q for q in res.quantities if q.key.startswith(("friction.viscous",
                                                         "friction.coulomb."))]
    assert len(fr) == 2 * cfg.n
    assert [q.key for q in fr if not _inside(q)] == []


def test_outlier_messages_say_what_the_calibrated_detector_does() -> None:
    from iacli.calibration.calibrate import outlier_messages
    from iacli.calibration.evaluate import flagged_spans
    from iacli.calibration.identify import OutlierSpan

    spans = [OutlierSpan("a.csv", 1.0, 1.2, 50, ("j1",), 20.0, True),
             OutlierSpan("a.csv", 3.0, 3.1, 20, ("j2",), 9.0, False)]

    from types import SimpleNamespace

    event = SimpleNamespace(t_start=1.15, t_end=1.4)
    comp = SimpleNamespace(path="a.csv", role="calibration",
                           after=SimpleNamespace(events=[event]))
    flags = flagged_spans(spans, [comp])  # type: ignore[list-item]
    assert flags == [True, False]
    msgs = outlier_messages(spans, "exclude", flags)
    assert "the calibrated detector flags it" in msgs[0]
    assert "does not flag it" in msgs[1] and "flags it (a contact" not in msgs[1]
    assert all("flags" not in m for m in outlier_messages(spans, "exclude"))


def test_excitation_rank_and_unexcited() -> None:
    """Three columns: one moves joint 0 by up to 20 N·m over its interval, one never moves
    anything, one is the first's copy: rank 1 of 3, the empty column weakly excited, the
    copy a weak combination."""
    from iacli.calibration.excitation import excitation
    from iacli.calibration.regression import Column, FilteredModel

    rng = np.random.default_rng(1)
    t, n = 400, 2
    x = rng.uniform(-1, 1, t)
    fric = np.stack([10 * x, np.zeros(t), 10 * x], axis=1)
    cols = [Column(f"c{k}", "viscous", -1, 0, 0.0, 2.0) for k in range(3)]
    fm = FilteredModel(cols, (), 0, np.zeros((t, n, 0)), fric, np.array([0, 0, 0]),
                       np.zeros((t, n)), np.zeros((t, n)), np.zeros((t, n)),
                       np.ones(t, bool))
    exc = excitation(fm, np.ones(t, bool), np.array([1.0, 1.0]), ("j0", "j1"))
    assert exc.rank == 1 and exc.columns == 3
    assert exc.weakly_excited() == ["c1"]
    assert exc.swing["c0"] == pytest.approx(20 * np.abs(x).max())     # the whole [0, 2]
    assert exc.ratio["c0"] == pytest.approx(10 * np.abs(x).max())     # band 2 x noise 1
    assert exc.joint["c0"] == "j0"
    assert any({"c0", "c2"} <= set(w) for w in exc.weak)


def test_level1_uses_the_declared_term_when_it_explains_the_logs(tmp_path: Path,
                                                                  torque_cfg: Path) -> None:
    """A box whose declared detector has no false alarm on the log: level 1 must not stop
    with "does not explain" because the narrowest term happens to lie outside the declared
    one (a lopsided envelope: the term is searched inside the declared one)."""
    small = tmp_path / "small.yaml"
    small.write_text(torque_cfg.read_text().replace("disturbance: {all: [-3.0, 3.0]}",
                                                    "disturbance: {all: [-1.0, 1.0]}"))
    cfg = load_config(small)
    for seed in (40, 42, 44):
        log, _ = _exact_log(tmp_path, torque_cfg, "vertex", seed, duration=4.0,
                            dist_frac=0.3, name=f"lop{seed}.csv")
        assert _events(small, log) == []
        res = calibrate(cfg, [log], CalibrationOptions(level=1))
        assert [q.key for q in res.quantities if not _inside(q)] == []


def test_logs_are_read_as_the_detector_reads_them(tmp_path: Path, torque_cfg: Path) -> None:
    """Momentum rows: no first sample dropped for a missing derivative (no desired
    acceleration logged); a log without velocities resolves to the per-sample form, as in
    detect, and --form momentum on it says why it cannot."""
    log, _ = _exact_log(tmp_path, torque_cfg, "random", 36, duration=3.0)
    text = log.read_text().splitlines()
    head = next(i for i, ln in enumerate(text) if not ln.startswith("#"))
    cols = text[head].split(",")

    def without(suffix: str, fill: str | None, name: str) -> Path:
        keep = [k for k, c in enumerate(cols) if fill is not None or not c.endswith(suffix)]
        out = []
        for ln in text[head:]:
            parts = ln.split(",")
            if fill is not None:
                parts = [fill if cols[k].endswith(suffix) and ln is not text[head] else v
                         for k, v in enumerate(parts)]
            out.append(",".join(parts[k] for k in keep))
        p = tmp_path / name
        p.write_text("\n".join(out) + "\n")
        return p

    no_acc = without("/desired_acceleration", None, "no_acc.csv")
    cfg = load_config(torque_cfg)
    res = calibrate(cfg, [no_acc])
    rows = len(text) - head - 1
    assert res.form == "momentum" and res.data.size == rows
    no_vel = without("/velocity", "", "no_vel.csv")
    assert calibrate(cfg, [no_vel]).form == "per_sample"
    with pytest.raises(LogError, match="momentum rows need measured velocities"):
        calibrate(cfg, [no_vel], CalibrationOptions(form="momentum"))


def test_outliers_keep_a_bump_inside_the_declared_box(tmp_path: Path, torque_cfg: Path
                                                      ) -> None:
    """An 8 N·m bump while the joint moves, inside the declared envelope (the declared
    detector raises nothing, its band taking the worst case at every sample), but no one
    robot of the box explains it with the rest: --outliers keep says so (it does not call
    the declared box wrong); --noise fit contains it."""
    from dataclasses import replace as dc_replace

    from iacli.logs.write import write_csv

    cfg = load_config(torque_cfg)
    base, _ = _exact_log(tmp_path, torque_cfg, "vertex", 1, duration=8.0, dist_frac=0.3,
                         name="base.csv")
    ch = next(iter(open_log(base, log_spec(cfg)).chunks(10**7)))
    j = 0
    pos = np.flatnonzero(ch.velocity[:, j] > 0.05)
    k0 = pos[len(pos) // 2]
    assert (ch.velocity[k0:k0 + 100, j] > 0.02).all()
    eff = ch.effort.copy()
    eff[k0:k0 + 100, j] += 8.0
    bumped = tmp_path / "bumped.csv"
    write_csv(bumped, dc_replace(ch, effort=eff), cfg.joints)
    assert _events(torque_cfg, bumped) == []
    with pytest.raises(CalibrationError, match=r"kept outlier spans \(--outliers keep\) are "
                       r"not explained by the box level 2 fitted on the other samples: "
                       r"arm_1_joint needs"):
        calibrate(cfg, [bumped], CalibrationOptions(outliers="keep"))
    res = calibrate(cfg, [bumped], CalibrationOptions(outliers="keep", noise="fit"))
    out = tmp_path / "cal.yaml"
    out.write_text(dump_config(res.config, out))
    assert _events(out, bumped) == []
