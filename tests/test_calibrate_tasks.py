"""``calibrate``'s per-log tasks (issue 14): the rows built log by log and joined are the rows
of all logs at once, and a Dask LocalCluster gives the result of this process."""

from __future__ import annotations

import importlib.util
import io
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from iacli import load_config
from iacli.calibration import CalibrationOptions, calibrate
from iacli.calibration.forms import row_form
from iacli.calibration.tasks import level1_rows_logs, prepare_logs, read_logs
from iacli.cli.main import app
from iacli.dynamics.model import build_model
from iacli.errors import LogError

ROOT = Path(__file__).resolve().parents[1]
GUESS = ROOT / "configs" / "lwa4p_guess.yaml"
FREE = ROOT / "samples" / "lwa4p" / "detect" / "lwa4p_free.csv"
needs_dask = pytest.mark.skipif(importlib.util.find_spec("distributed") is None,
                                reason="Dask is the optional iacli[dask] dependency "
                                "(installed by .[test])")


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Four pieces of the free-motion sample (1200, 900, 1100 and 700 samples), the second
    with a row of absurd velocity (dropped, the filter restarting after it), the last at
    half the sample rate (its own filter taps)."""
    tmp = tmp_path_factory.mktemp("caltasks")
    lines = FREE.read_text().splitlines(keepends=True)
    head, body = lines[:2], lines[2:]
    out = []
    for k, (a, b) in enumerate(((0, 1200), (1300, 2200), (2400, 3500), (3600, 5000))):
        rows = body[a:b] if k < 3 else body[a:b:2]
        if k == 1:
            f = rows[300].split(",")
            f[8] = "1e200"                       # a velocity column
            rows[300] = ",".join(f)
        p = tmp / f"piece{k}.csv"
        p.write_text("".join(head + rows))
        out.append(p)
    return out


@pytest.mark.parametrize("form,threshold", [("momentum", None), ("per_sample", None),
                                            ("per_sample", 2000)])
def test_rows_log_by_log_are_the_rows_of_all_logs(logs: list[Path], form: str,
                                                  threshold: int | None,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """``threshold``: the exact envelope's compiled backend from this many samples on,
    more than any one log has and fewer than all: every log's rows from the kernel, as
    for all logs at once."""
    from iacli.calibration import forms
    from iacli.dynamics import envelope

    monkeypatch.setattr(forms, "COMPILED_FROM", threshold or 10**9)
    # all logs at once with auto: the same backend
    monkeypatch.setattr(envelope, "AUTO_MIN_SAMPLES", threshold or 10**9)
    backends: list[str] = []
    real = envelope.torque_envelope

    def spy(*args: Any, **kw: Any) -> Any:
        backends.append(kw.get("backend", "auto"))
        return real(*args, **kw)

    for mod in ("forms", "regression", "identify"):
        monkeypatch.setattr(f"iacli.calibration.{mod}.torque_envelope", spy)
    model = build_model(load_config(GUESS))
    whole = row_form(form).prepare(model, read_logs(model, logs, form))
    backends.clear()
    joined = prepare_logs(model, logs, form, "exact")
    assert joined.dropped == whole.dropped >= 1
    assert [(lg.start, lg.stop, lg.segments) for lg in joined.data.logs] == \
        [(lg.start, lg.stop, lg.segments) for lg in whole.data.logs]
    for name in ("phi", "fric", "y", "e_lo", "e_hi", "use"):
        np.testing.assert_array_equal(getattr(joined.fm, name), getattr(whole.fm, name), name)
    np.testing.assert_array_equal(joined.outside, whole.outside)
    for a, b in zip(joined.declared_noise, whole.declared_noise, strict=True):
        np.testing.assert_array_equal(a, b)
    use = whole.fm.use.copy()
    use[::7] = False
    l1a = level1_rows_logs(model, joined.data, use, False, "exact")
    tasks_used = set(backends)
    l1b = row_form(form).level1_rows(model, whole.data, use, False)
    for name in ("fa", "fb", "fl0", "fu0", "x_f", "use"):
        np.testing.assert_array_equal(getattr(l1a, name), getattr(l1b, name), name)
    assert {round(lg.fs) for lg in joined.data.logs} == {250, 500}     # two sample rates
    if form == "per_sample":
        want = "compiled" if threshold is not None else "numpy"
        assert tasks_used == {want}, backends                 # the tasks' calls


def test_log_names_as_given(logs: list[Path], tmp_path: Path) -> None:
    """A symlink keeps its name (its target may have no suffix); str paths work."""
    store = tmp_path / "store"
    store.mkdir()
    blob = store / "0a1b2c"
    blob.write_bytes(logs[0].read_bytes())
    link = tmp_path / "link.csv"
    link.symlink_to(blob)
    data = read_logs(build_model(load_config(GUESS)), [str(link), logs[2]])
    assert [lg.path for lg in data.logs] == [str(link), str(logs[2])]


@pytest.fixture(scope="module")
def client() -> Any:
    pytest.importorskip("distributed", reason="Dask is the optional iacli[dask] dependency")
    from iacli.fleet.cluster import dask_client

    with dask_client("local:2") as c:
        yield c


@pytest.fixture(scope="module")
def here(logs: list[Path]) -> Any:
    return calibrate(load_config(GUESS), logs[:2], CalibrationOptions())


@needs_dask
def test_calibrate_on_a_cluster_is_calibrate_here(logs: list[Path], client: Any, here: Any,
                                                   tmp_path: Path) -> None:
    from iacli.fleet.runner import cluster_map

    cfg = load_config(GUESS)
    done: list[tuple[str, int, int]] = []
    there = calibrate(cfg, logs[:2], CalibrationOptions(),
                      cluster_map(client, "calibrate", lambda *a: done.append(a)))
    assert ("read_log", 2, 2) in done and ("_bound_group", 4, 4) in done
    assert there.quantities == here.quantities
    assert there.config.terms == here.config.terms
    assert [lg.path for lg in there.data.logs] == [str(p) for p in logs[:2]]   # as given
    assert there.warnings == here.warnings
    np.testing.assert_allclose(there.sigma, here.sigma, rtol=1e-12)
    # a bad log is the run's one-line error, naming it
    bad = tmp_path / "garbage.csv"
    bad.write_bytes(b"\x00\xffnot a log" * 100)
    with pytest.raises(LogError, match=r"garbage\.csv"):
        calibrate(cfg, [logs[0], bad], CalibrationOptions(), cluster_map(client, "calibrate"))
    # a relative log is named as given in the error too (the worker opened it absolute)
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        with pytest.raises(LogError) as rel_err:
            calibrate(cfg, [Path("garbage.csv")], CalibrationOptions(),
                      cluster_map(client, "calibrate"))
    finally:
        os.chdir(cwd)
    assert str(rel_err.value).startswith("garbage.csv:"), rel_err.value
    # two bad logs: the first one's error, as here (not the first to fail on the cluster)
    worse = tmp_path / "worse.csv"
    worse.write_text("time,x\n1,2\n")
    for order in ([bad, worse], [worse, bad]):
        with pytest.raises(LogError) as here_err:
            calibrate(cfg, order, CalibrationOptions())
        with pytest.raises(LogError) as there_err:
            calibrate(cfg, order, CalibrationOptions(), cluster_map(client, "calibrate"))
        assert str(there_err.value) == str(here_err.value) and order[0].name in str(
            here_err.value)


@needs_dask
def test_cli_calibrate_scheduler(logs: list[Path], here: Any, tmp_path: Path) -> None:
    """Relative log paths on a LocalCluster (the workers open them by absolute path): the
    quantities of the local run."""
    cwd = os.getcwd()
    os.chdir(logs[0].parent)
    try:
        res = CliRunner().invoke(app, ["calibrate", str(GUESS), *[p.name for p in logs[:2]],
                                       "--out", str(tmp_path / "there.yaml"), "--format",
                                       "json", "--scheduler", "local:2"])
    finally:
        os.chdir(cwd)
    assert res.exit_code == 0, res.stderr
    got = {q["key"]: q["calibrated"] for q in json.loads(res.stdout)["quantities"]}
    assert got == {q.key: list(q.calibrated) for q in here.quantities}


def test_bad_hold_out_log_leaves_nothing(logs: list[Path], tmp_path: Path) -> None:
    bad = tmp_path / "garbage.csv"
    bad.write_bytes(b"\x00\xffnot a log" * 100)
    out = tmp_path / "cal.yaml"
    res = CliRunner().invoke(app, ["calibrate", str(GUESS), str(logs[0]), "--out", str(out),
                                   "--hold-out", str(bad), "--level", "1", "--jobs", "1",
                                   "--report", str(tmp_path / "new" / "deep")])
    assert res.exit_code == 2 and "garbage.csv" in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["garbage.csv"]   # nor new/


def test_calibrated_config_through_a_symlinked_out(tmp_path: Path) -> None:
    """The written file replaces the symlink: its URDF path is relative to the link's
    directory, not to the link target's."""
    from iacli.config_write import dump_config
    from iacli.io.atomic import atomic_open

    cfg = load_config(GUESS)
    (tmp_path / "far" / "away").mkdir(parents=True)
    target = tmp_path / "far" / "away" / "t.yaml"
    target.write_text("old")
    link = tmp_path / "cal.yaml"
    link.symlink_to(target)
    with atomic_open(link) as fh:
        fh.write(dump_config(cfg, link))
    assert not link.is_symlink() and load_config(link).robot.urdf == cfg.robot.urdf


def test_task_paths_for_a_remote_mapper() -> None:
    from iacli.calibration.mapper import serial_map
    from iacli.calibration.tasks import task_path

    class Remote:
        remote = True

    assert task_path("a/../b.csv", serial_map) == Path("a/../b.csv")
    got = task_path("lnk/../b.csv", Remote())       # type: ignore[arg-type]
    assert got.is_absolute() and str(got).endswith("lnk/../b.csv")   # the link followed



class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_calibrate_progress_names_each_phase(logs: list[Path],
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """The mapper reports every item of every phase; the CLI's line names the phase."""
    from iacli.calibration.mapper import SerialMap
    from iacli.cli.progress import PHASES, PhaseProgress

    seen: list[tuple[str, int, int]] = []
    calibrate(load_config(GUESS), logs[:2], CalibrationOptions(), SerialMap(
        lambda *a: seen.append(a)))
    phases = list(dict.fromkeys(p for p, _, _ in seen))
    assert phases == ["read_log", "prepare_log", "_noise_lp", "_bound_group", "level1_log"]
    assert set(phases) <= set(PHASES)
    for ph in phases:
        counts = [(d, t) for p, d, t in seen if p == ph]
        assert counts == [(k, counts[0][1]) for k in range(1, counts[0][1] + 1)], ph
    err = _Tty()
    monkeypatch.setattr(sys, "stderr", err)
    prog = PhaseProgress(True)
    prog("read_log", 1, 3)
    prog("read_log", 3, 3)
    prog("prepare_log", 1, 3)
    prog.close()
    text = err.getvalue()
    assert "[1/3 logs read, ETA" in text and "[3/3 logs read, ETA" in text
    assert "logs' rows built" in text and text.endswith("\r")
