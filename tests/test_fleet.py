"""Many logs at once (issue 14): each log isolated, the aggregate exit code, summary.json /
summary.md, and the same through a Dask LocalCluster (processes), a dying worker included."""

from __future__ import annotations

import importlib.util
import json
import os
import sys
from pathlib import Path
from typing import Any

import pytest
from test_detect import _true_log
from typer.testing import CliRunner

from iacli import load_config
from iacli.cli.main import app
from iacli.dynamics.model import build_model
from iacli.errors import LogError
from iacli.fleet.detect import detect_logs, fleet_exit_code
from iacli.fleet.runner import TaskOutcome, run_tasks
from iacli.logs.write import write_log

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "lwa4p_detect_paper.yaml"
runner = CliRunner()
GOOD = ("free_a.csv", "hit_a.csv", "free_b.csv", "hit_b_mcap", "free_c.csv", "hit_c.csv")


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """8 small logs: free motions and contacts (CSV and a rosbag2 MCAP), a CSV cut in the
    middle of a line and a garbage file."""
    tmp = tmp_path_factory.mktemp("fleet")
    model = build_model(load_config(CONFIG))
    joints = model.config.joints
    paths = []
    for k, name in enumerate(GOOD):
        hits = ((2, 500, 525, 30.0),) if name.startswith("hit") else ()
        chunk, _ = _true_log(model, 20 + k, t_len=900, hits=hits)
        p = tmp / name
        write_log(p, chunk, joints, "ros2-mcap" if name.endswith("_mcap") else "csv")
        paths.append(p)
    cut = tmp / "cut.csv"
    text = paths[0].read_bytes()
    cut.write_bytes(text[: len(text) // 2 + 7])
    garbage = tmp / "garbage.csv"
    garbage.write_bytes(b"\x00\xffnot a log" * 100)
    return [*paths, cut, garbage]


def _cli(logs: list[Path], out: Path, *extra: str) -> tuple[int, dict[str, Any], str]:
    res = runner.invoke(app, ["detect", str(CONFIG), *map(str, logs), "--out", str(out),
                              "--quiet", "--jobs", "1", *extra])
    summary = json.loads((out / "summary.json").read_text())
    return res.exit_code, summary, res.stderr


def _events(out: Path, summary: dict[str, Any]) -> dict[str, Any]:
    return {Path(r["log"]).name: json.loads((out / r["report"] / "report.json").read_text())
            ["events"] for r in summary["logs"] if r["status"] == "ok"}


@pytest.fixture(scope="module")
def local_run(fleet: list[Path], tmp_path_factory: pytest.TempPathFactory
              ) -> tuple[int, dict[str, Any], str, Path]:
    out = tmp_path_factory.mktemp("local") / "rep"
    code, summary, err = _cli(fleet, out)
    return code, summary, err, out


def test_a_bad_log_does_not_stop_the_others(local_run: tuple[int, dict[str, Any], str, Path]
                                            ) -> None:
    code, summary, err, out = local_run
    assert code == 1                         # a collision wins over the bad input
    by = {Path(r["log"]).name: r for r in summary["logs"]}
    assert [Path(r["log"]).name for r in summary["logs"]] == [*GOOD, "cut.csv",
                                                               "garbage.csv"]
    assert by["garbage.csv"]["status"] == "bad_input" and by["garbage.csv"]["exit_code"] == 2
    assert "garbage.csv" in by["garbage.csv"]["error"]
    assert by["cut.csv"]["status"] == "ok" and 0 < by["cut.csv"]["samples"] < 900
    for name in GOOD:
        assert by[name]["status"] == "ok" and by[name]["samples"] == 900
        assert by[name]["collision"] is name.startswith("hit"), name
        assert (by[name]["first_event_s"] is not None) is name.startswith("hit")
    assert summary["counts"] == {"ok": 7, "bad_input": 1, "failed": 0}
    assert summary["exit_code"] == 1 and summary["collisions"] == 3
    # one error line on stderr for the bad log, naming it
    lines = [ln for ln in err.splitlines() if ln.startswith("iacli: error:")]
    assert len(lines) == 1 and "garbage.csv" in lines[0]
    md = (out / "summary.md").read_text()
    assert md.count("\n| `") == 8 and "bad input" in md and "**yes**" in md


def test_exit_code_rule(fleet: list[Path], tmp_path: Path) -> None:
    free, garbage = fleet[0], fleet[-1]
    assert _cli([free, garbage], tmp_path / "a")[0] == 2     # no collision, a bad log
    assert _cli([free, fleet[2]], tmp_path / "b")[0] == 0

    def outcome(status: str, collision: bool | None = None) -> TaskOutcome[Any]:
        value = None if collision is None else {"collision": collision}
        return TaskOutcome(None, status, value=value)

    assert fleet_exit_code([outcome("ok", False), outcome("failed"),
                            outcome("bad_input")]) == 3
    assert fleet_exit_code([outcome("failed"), outcome("ok", True)]) == 1
    assert fleet_exit_code([]) == 0


def test_missing_and_all_bad_logs_are_summarized(fleet: list[Path], tmp_path: Path) -> None:
    out = tmp_path / "new" / "rep"                 # created for the summary
    code, summary, _ = _cli([tmp_path / "nope.csv", fleet[-1]], out)
    assert code == 2 and [r["status"] for r in summary["logs"]] == ["bad_input"] * 2
    assert "nope.csv" in summary["logs"][0]["error"] and (out / "summary.md").is_file()
    assert all(r["report"] == "" for r in summary["logs"])
    assert not any(p.is_dir() for p in out.iterdir())     # no empty report directories


def test_summary_markdown_keeps_one_row_per_log() -> None:
    from iacli.reports.fleet_summary import summary_dict, summary_markdown

    row = {"log": "a|b.csv", "report": "", "status": "failed", "exit_code": 3,
           "error": "internal error: boom\nsecond | line", "samples": None,
           "collision": None, "events": None, "first_event_s": None, "peak_excess": None,
           "unit": None, "elapsed_s": 0.0}
    md = summary_markdown(summary_dict([row], 3, 1.0, None))
    body = [ln for ln in md.splitlines() if ln.startswith("| `")]
    assert len(body) == 1 and body[0].count(" | ") == 7 and "\\|" in body[0]


def test_cached_detector_follows_the_urdf(tmp_path: Path) -> None:
    """A worker's cached model is rebuilt when the URDF changes (not only the config)."""
    import re
    import shutil

    from iacli.fleet.detect import detector_for

    urdf = load_config(CONFIG).robot.urdf
    shutil.copy(urdf, tmp_path / urdf.name)
    config = tmp_path / "c.yaml"
    config.write_text(re.sub(r"(?m)^(\s*urdf:\s*).*$", rf"\g<1>{tmp_path / urdf.name}",
                             CONFIG.read_text(), count=1))
    assert load_config(config).robot.urdf == tmp_path / urdf.name
    a = detector_for(config)
    assert detector_for(config) is a
    text = (tmp_path / urdf.name).read_text()
    (tmp_path / urdf.name).write_text(text.replace("<mass value=\"", "<mass value=\"1", 1))
    assert detector_for(config) is not a


def test_single_log_errors_unchanged(fleet: list[Path]) -> None:
    res = runner.invoke(app, ["detect", str(CONFIG), str(fleet[-1]), "--quiet"])
    assert res.exit_code == 2
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("iacli: error: ")


def test_library_api_is_isolated_too(fleet: list[Path]) -> None:
    outcomes = detect_logs(CONFIG, [fleet[-1], fleet[1]], jobs=1)
    assert [o.status for o in outcomes] == ["bad_input", "ok"]
    assert isinstance(outcomes[0].exception, LogError)
    assert outcomes[1].value["collision"] and outcomes[1].item.log == fleet[1]


needs_dask = pytest.mark.skipif(importlib.util.find_spec("distributed") is None,
                                reason="Dask is the optional iacli[dask] dependency "
                                "(installed by .[test])")


@pytest.fixture(scope="module")
def client() -> Any:
    from iacli.fleet.cluster import dask_client

    with dask_client("local:2") as c:
        yield c


@needs_dask
def test_cluster_gives_the_local_results(fleet: list[Path], client: Any,
                                         local_run: tuple[int, dict[str, Any], str, Path],
                                         tmp_path: Path) -> None:
    code, summary, _, out = local_run
    outs = [tmp_path / p.name for p in fleet]
    outcomes = detect_logs(CONFIG, fleet, outs, jobs=1, client=client)
    assert [o.status for o in outcomes] == [r["status"] for r in summary["logs"]]
    assert fleet_exit_code(outcomes) == code == 1
    local = _events(out, summary)
    for o, p in zip(outcomes, fleet, strict=True):
        if o.status == "ok":
            assert o.value["events"] == local[p.name], p.name
            assert json.loads((tmp_path / p.name / "report.json").read_text())["events"] \
                == local[p.name]
    assert "garbage.csv" in outcomes[-1].error and outcomes[-1].exit_code == 2


@needs_dask
def test_cli_scheduler_local(fleet: list[Path], tmp_path: Path) -> None:
    """A fresh process (Dask sets its loggers when first imported): the bad log's one
    line, no Dask chatter on stderr; relative paths work."""
    import subprocess

    rel = [Path(os.path.relpath(p, tmp_path)) for p in fleet[-2:]]
    res = subprocess.run([sys.executable, "-m", "iacli", "detect", str(CONFIG), *map(str, rel),
                          "--out", "rep", "--quiet", "--scheduler", "local:1", "--jobs", "2"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert res.returncode == 2, res.stderr
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert summary["scheduler"] == "local:1"
    assert [r["status"] for r in summary["logs"]] == ["ok", "bad_input"]
    err = res.stderr.strip().splitlines()
    assert "--jobs is 1 per log" in err[0], err
    assert all(ln.startswith("iacli: warning: ") for ln in err[:-1]), err   # cut.csv's
    assert err[-1].startswith("iacli: error: ") and "garbage.csv" in err[-1]


@needs_dask
def test_task_keys_are_unique_per_run(client: Any) -> None:
    """Two runs on one scheduler never share a task key (one would get the other's
    result)."""
    a = run_tasks(_task_key, ["x"], client=client)
    b = run_tasks(_task_key, ["x"], client=client)
    assert a[0].status == b[0].status == "ok" and a[0].value != b[0].value


def _task_key(_: str) -> str:
    from distributed import get_worker

    return str(get_worker().get_current_task())


def _die_once(marker: str) -> str:
    """Kill the worker process the first time (the marker file does not exist yet)."""
    if not os.path.exists(marker):
        Path(marker).write_text("died")
        os._exit(1)
    return f"ok on pid {os.getpid()}"


def _die_always(marker: str) -> str:
    os._exit(1)


@needs_dask
def test_dying_worker_is_retried_then_reported(client: Any, tmp_path: Path) -> None:
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    once = run_tasks(_die_once, [str(tmp_path / "m1")], client=client)
    assert once[0].status == "ok" and once[0].value.startswith("ok on pid")
    always = run_tasks(_die_always, [str(tmp_path / "m2")], client=client)
    assert always[0].status == "failed" and always[0].exit_code == 3
    assert "worker" in always[0].error and "died" in always[0].error


@pytest.mark.parametrize("fmt", ["csv", "ros2-mcap"])
def test_progress_knows_the_share_read(tmp_path: Path, fmt: str) -> None:
    """detect_log's progress gets the share of the input read (CSV: bytes; rosbag2:
    JointState messages of metadata.yaml): non-decreasing, ending at 1."""
    import numpy as np

    from iacli.app.detect import detect_log
    from iacli.fleet.detect import detector_for
    from iacli.logs.base import LogChunk

    joints = load_config(CONFIG).joints
    size = 70_000 if fmt == "csv" else 20_000     # CSV is parsed 32768 rows at a time
    t = np.arange(size) * 0.002
    q = 0.3 * np.sin(t[:, None] + np.arange(len(joints)))
    qd = 0.3 * np.cos(t[:, None] + np.arange(len(joints)))
    path = tmp_path / ("log.csv" if fmt == "csv" else "bag")
    write_log(path, LogChunk(t, q, qd, np.zeros_like(q), q, qd, -q), joints, fmt)
    seen: list[tuple[int, float | None]] = []
    detect_log(detector_for(CONFIG, "exact", 1), path, CONFIG,
               progress=lambda n, f: seen.append((n, f)))
    fractions = [f for _, f in seen]
    assert len(seen) >= 2 and all(f is not None for f in fractions)
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(1.0)
    assert seen[-1][0] == size
    if fmt == "csv":                # a bag this short is read in one chunk
        assert 0 < fractions[0] < 1



SCALE_CONFIG = ROOT / "configs" / "lwa4p_payload.yaml"
QUINTIC = ROOT / "samples" / "lwa4p" / "paper_quintic.csv"


@pytest.fixture(scope="module")
def trajectories(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """The paper's quintic twice (two directories, one file name) and a garbage CSV."""
    import shutil

    tmp = tmp_path_factory.mktemp("trajs")
    (tmp / "a").mkdir()
    (tmp / "b").mkdir()
    shutil.copy(QUINTIC, tmp / "a" / "q.csv")
    shutil.copy(QUINTIC, tmp / "b" / "q.csv")
    (tmp / "bad.csv").write_text("time,foo\n0,1\n")
    return [tmp / "a" / "q.csv", tmp / "b" / "q.csv", tmp / "bad.csv"]


def test_scale_several_trajectories(trajectories: list[Path], tmp_path: Path) -> None:
    single = json.loads(runner.invoke(app, ["scale", str(SCALE_CONFIG), "-t", str(QUINTIC),
                                            "--format", "json"]).stdout)
    out = tmp_path / "rep"
    glob_arg = str(trajectories[0].parent.parent / "*" / "q.csv")     # quoted glob: 2 files
    res = runner.invoke(app, ["scale", str(SCALE_CONFIG), "-t", glob_arg, "-t",
                              str(trajectories[2]), "--out", str(out), "--quiet"])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    summary = json.loads((out / "summary.json").read_text())
    rows = summary["trajectories"]
    assert [r["status"] for r in rows] == ["ok", "ok", "bad_input"]
    assert [r["report"] for r in rows] == ["q.csv", "q.csv.2", ""]
    for r in rows[:2]:
        assert r["c"] == single["c"] and r["feasible"] is True
        rep = json.loads((out / r["report"] / "report.json").read_text())
        assert rep["c"] == single["c"] and (out / r["report"] / "trajectory.csv").is_file()
    err = [ln for ln in res.stderr.splitlines() if ln.startswith("iacli: error:")]
    assert len(err) == 1 and "bad.csv" in err[0] and err[0].count("bad.csv") == 1
    assert (out / "summary.md").read_text().count("\n| `") == 3
    nomatch = runner.invoke(app, ["scale", str(SCALE_CONFIG), "-t", str(tmp_path / "*.csv")])
    assert nomatch.exit_code == 2 and "matches no file" in nomatch.stderr


def test_scale_exit_code_rule() -> None:
    from iacli.fleet.scale import scale_exit_code

    def outcome(status: str, feasible: bool | None = None) -> TaskOutcome[Any]:
        return TaskOutcome(None, status, value=None if feasible is None else
                           {"feasible": feasible})

    assert scale_exit_code([outcome("ok", True), outcome("bad_input"),
                            outcome("ok", False)]) == 1
    assert scale_exit_code([outcome("ok", True), outcome("failed"),
                            outcome("bad_input")]) == 3
    assert scale_exit_code([outcome("ok", True), outcome("bad_input")]) == 2
    assert scale_exit_code([outcome("ok", True)]) == 0


@needs_dask
def test_scale_on_the_cluster(trajectories: list[Path], client: Any, tmp_path: Path) -> None:
    from iacli.fleet.scale import scale_trajectories

    local = scale_trajectories(SCALE_CONFIG, trajectories[:1])
    far = scale_trajectories(SCALE_CONFIG, trajectories, [tmp_path / "a", None, None],
                             client=client)
    assert [o.status for o in far] == ["ok", "ok", "bad_input"]
    assert far[0].value["c"] == far[1].value["c"] == local[0].value["c"]
    assert json.loads((tmp_path / "a" / "report.json").read_text())["c"] == far[0].value["c"]


@needs_dask
def test_local_workers_keep_glibcs_adaptive_malloc(client: Any) -> None:
    """No MALLOC_TRIM_THRESHOLD_ in the workers (Dask's default made a log 35 % slower)."""
    env = client.run(lambda: (os.environ.get("MALLOC_TRIM_THRESHOLD_"),
                              os.environ.get("OMP_NUM_THREADS")))
    assert set(env.values()) == {(None, "1")}



def test_scale_infeasible_among_several(trajectories: list[Path], tmp_path: Path) -> None:
    """An infeasible trajectory is a finding (exit 1, its message on stdout, no report and
    an earlier run's report of it removed), not an error; the others are scaled."""
    import re

    text = SCALE_CONFIG.read_text()
    urdf = load_config(SCALE_CONFIG).robot.urdf
    text = re.sub(r"(?m)^(\s*urdf:\s*).*$", rf"\g<1>{urdf}", text, count=1)
    tiny = tmp_path / "tiny.yaml"
    tiny.write_text(re.sub(r"current: \{all: \[-8, 8\]", "current: {all: [-0.01, 0.01]",
                           text, count=1))
    out = tmp_path / "rep"
    args = ["-t", str(trajectories[0]), "-t", str(trajectories[1]), "--out", str(out),
            "--quiet"]
    assert runner.invoke(app, ["scale", str(SCALE_CONFIG), *args]).exit_code == 0
    assert (out / "q.csv" / "report.json").is_file()
    res = runner.invoke(app, ["scale", str(tiny), *args])
    assert res.exit_code == 1, (res.stdout, res.stderr)
    summary = json.loads((out / "summary.json").read_text())
    assert [r["feasible"] for r in summary["trajectories"]] == [False, False]
    assert summary["infeasible"] == 2 and summary["exit_code"] == 1
    assert "iacli: error" not in res.stderr and res.stdout.count("infeasible") == 2
    assert not (out / "q.csv").exists()       # the feasible run's report is gone


@needs_dask
def test_a_running_scheduler_by_address(fleet: list[Path], tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """``--scheduler tcp://...``: iacli connects to a scheduler it did not start (here one
    worker process of a cluster started by the test) and gives the local events; a
    scheduler that does not answer is a one-line usage error."""
    from distributed import LocalCluster

    from iacli.errors import UsageError
    from iacli.fleet import cluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, protocol="tcp",
                      dashboard_address=":0") as lc:
        assert lc.scheduler_address.startswith("tcp://")
        with cluster.dask_client(lc.scheduler_address) as client:
            outcomes = detect_logs(CONFIG, fleet[:2], jobs=1, client=client)
    here = detect_logs(CONFIG, fleet[:2], jobs=1)
    assert [o.value["events"] for o in outcomes] == [o.value["events"] for o in here]
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 1)
    with pytest.raises(UsageError, match="cannot connect"), \
            cluster.dask_client("tcp://127.0.0.1:9"):
        pass


def test_scheduler_spec(caplog: pytest.LogCaptureFixture) -> None:
    from iacli.errors import UsageError
    from iacli.fleet.cluster import MAX_LOCAL_WORKERS, local_workers

    assert local_workers("tcp://host:8786") is None
    assert local_workers("local:1") == 1 and local_workers("local") >= 1  # type: ignore[operator]
    for bad in ("local:0", "local:x", "local2", f"local:{MAX_LOCAL_WORKERS + 1}"):
        with pytest.raises(UsageError, match="--scheduler"):
            local_workers(bad)
    with caplog.at_level("WARNING", logger="iacli"):
        assert local_workers(f"local:{MAX_LOCAL_WORKERS}") == MAX_LOCAL_WORKERS
    assert "CPUs" in caplog.text


def _iacli_log_format() -> list[str]:
    import logging

    return [h.formatter._fmt for h in logging.getLogger("iacli").handlers  # type: ignore[union-attr]
            if h.formatter is not None]


@needs_dask
def test_workers_log_as_the_cli(client: Any) -> None:
    """A worker's iacli warnings (e.g. numba compiling) carry the CLI's prefix, not
    Python's bare last-resort line."""
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    fmts = client.run(_iacli_log_format)
    assert fmts and all(f == ["iacli: %(levelname)s: %(message)s"] for f in fmts.values())
