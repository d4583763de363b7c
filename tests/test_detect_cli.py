"""``iacli detect`` end to end: exit codes, reports, bad input, several logs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_detect import _true_log
from typer.testing import CliRunner

from iacli import load_config
from iacli.cli.main import app
from iacli.dynamics.model import build_model
from iacli.logs.write import write_log

ROOT = Path(__file__).resolve().parents[1]
# the synthetic logs of test_detect (acceleration within acceleration_error of the desired
# one, not the derivative of the logged velocity) are per-sample-form logs
CONFIG = ROOT / "configs" / "lwa4p_detect_paper.yaml"
runner = CliRunner()


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A free-motion and a collision log of one true robot (CSV and rosbag2 MCAP)."""
    tmp = tmp_path_factory.mktemp("detect")
    model = build_model(load_config(CONFIG))
    joints = model.config.joints
    free, _ = _true_log(model, 11, t_len=1500)
    hit, _ = _true_log(model, 11, t_len=1500, hits=((2, 600, 625, 30.0),))
    out = {"free": tmp / "free.csv", "hit": tmp / "hit.csv", "hit_mcap": tmp / "hit_mcap"}
    write_log(out["free"], free, joints, "csv")
    write_log(out["hit"], hit, joints, "csv")
    write_log(out["hit_mcap"], hit, joints, "ros2-mcap")
    return out


def test_free_motion_exit_0(logs: dict[str, Path]) -> None:
    res = runner.invoke(app, ["detect", str(CONFIG), str(logs["free"]), "--quiet"])
    assert res.exit_code == 0, (res.stdout, res.stderr)
    assert "no collision" in res.stdout


def test_collision_exit_1_with_reports(logs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "rep"
    res = runner.invoke(app, ["detect", str(CONFIG), str(logs["hit"]), "--out", str(out),
                              "--quiet"])
    assert res.exit_code == 1, (res.stdout, res.stderr)
    assert "COLLISION" in res.stdout and "arm_3_joint" in res.stdout
    rep = json.loads((out / "report.json").read_text())
    assert rep["collision"] and len(rep["events"]) == 1
    ev = rep["events"][0]
    assert 1.2 <= ev["t_start"] <= 1.25 and "arm_3_joint" in ev["joints"]
    assert rep["samples"]["processed"] == 1500
    assert rep["acceleration_source"] == "desired_acceleration"
    assert set(rep["inputs"]) == {"config", "urdf", "log"}
    assert all(len(v["sha256"]) == 64 for v in rep["inputs"].values())
    # envelope.csv: one row per sample, outside flags where the event is
    lines = (out / "envelope.csv").read_text().splitlines()
    header = lines[0].split(",")      # a plain CSV: pandas reads it as is
    import pandas as pd

    assert list(pd.read_csv(out / "envelope.csv").columns) == header
    assert header[:2] == ["sample", "t"] and "arm_3_joint/residual" in header
    body = np.loadtxt(lines[1:], delimiter=",")
    assert body.shape == (1500, 2 + 5 * 6)
    flag = body[:, header.index("arm_3_joint/outside")]
    assert 0 < flag.sum() <= ev["samples_outside"]
    sig, lo, hi = (body[:, header.index(f"arm_1_joint/{k}")] for k in ("signal", "lower", "upper"))
    assert np.all((lo <= sig) & (sig <= hi))
    # one figure per joint and one event page
    assert (out / "report.md").read_text().count(".png)") == 6 + 1
    # the residual view: report.json's rms / max of envelope.csv's residual column, the
    # residual table in report.md, and two panels (absolute, residual) per figure
    res_col = body[:, header.index("arm_3_joint/residual")]
    assert rep["residual"]["rms"]["arm_3_joint"] == pytest.approx(
        np.sqrt(np.mean(res_col**2)), rel=1e-9)
    assert rep["residual"]["max_abs"]["arm_3_joint"] == pytest.approx(
        np.abs(res_col).max(), rel=1e-9)
    assert "residual rms" in (out / "report.md").read_text()
    from PIL import Image

    with Image.open(out / "arm_3_joint.png") as im:
        assert im.size[1] >= 500           # 2 x 2.8 in at 100 dpi
    assert all((out / f"{j}.png").stat().st_size > 1000 for j in load_config(CONFIG).joints)
    # report.mcap: envelope messages per sample and the event as foxglove.Log
    from mcap.reader import make_reader

    with (out / "report.mcap").open("rb") as fh:
        reader = make_reader(fh)
        counts: dict[str, int] = {}
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/iacli/events":
                assert schema.name == "foxglove.Log"
                assert "collision" in json.loads(message.data)["message"]
    assert counts == {"/iacli/envelope": 1500, "/iacli/events": 1, "/joint_states": 150}


def test_same_result_from_mcap_and_json_format(logs: dict[str, Path]) -> None:
    res = runner.invoke(app, ["detect", str(CONFIG), str(logs["hit_mcap"]), "--format", "json",
                              "--quiet"])
    assert res.exit_code == 1, (res.stdout, res.stderr)
    rep = json.loads(res.stdout)
    assert len(rep["events"]) == 1 and rep["format"]
    csv_rep = json.loads(runner.invoke(app, ["detect", str(CONFIG), str(logs["hit"]),
                                             "--format", "json", "--quiet"]).stdout)
    assert rep["events"][0]["t_start"] == pytest.approx(csv_rep["events"][0]["t_start"])
    assert rep["events"][0]["peak_excess"] == pytest.approx(csv_rep["events"][0]["peak_excess"],
                                                            rel=1e-6)


def test_several_logs_summary(logs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "many"
    res = runner.invoke(app, ["detect", str(CONFIG), str(logs["free"]), str(logs["hit"]),
                              "--out", str(out), "--quiet"])
    assert res.exit_code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert [x["collision"] for x in summary["logs"]] == [False, True]
    assert (out / "free.csv" / "report.json").exists()
    assert (out / "hit.csv" / "report.json").exists()


@pytest.mark.parametrize("content, expect", [
    (b"\x00\x01garbage\xff" * 50, "garbage.csv"),
    (b"time,foo\n0,1\n", "arm_1_joint"),
])
def test_bad_logs_exit_2_one_line(tmp_path: Path, content: bytes, expect: str) -> None:
    p = tmp_path / "garbage.csv"
    p.write_bytes(content)
    res = runner.invoke(app, ["detect", str(CONFIG), str(p), "--quiet"])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("iacli: error: ") and expect in err[0]
    assert "Traceback" not in res.stderr


def test_missing_log_and_unknown_suffix(tmp_path: Path) -> None:
    res = runner.invoke(app, ["detect", str(CONFIG), str(tmp_path / "nope.bag")])
    assert res.exit_code == 2 and "not found" in res.stderr
    p = tmp_path / "log.txt"
    p.write_text("x")
    res = runner.invoke(app, ["detect", str(CONFIG), str(p)])
    assert res.exit_code == 2 and "unknown log format" in res.stderr


def test_real_process_exit_codes(logs: dict[str, Path]) -> None:
    """The installed entry point's behaviour in a fresh interpreter (stdout/stderr split)."""
    run = subprocess.run([sys.executable, "-m", "iacli", "detect", str(CONFIG),
                          str(logs["hit"]), "--format", "json"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 1, run.stderr
    assert json.loads(run.stdout)["collision"] is True


@pytest.mark.parametrize("config", [CONFIG, ROOT / "configs" / "lwa4p_detect.yaml"],
                         ids=["per_sample", "momentum"])
def test_simulate_then_detect(tmp_path: Path, config: Path) -> None:
    """`iacli simulate` writes a free and a collision log with ground truth; `iacli detect`
    finds no event in the first and both injected collisions in the second. With the
    momentum set-up (no acceleration_error) the self-checks are the momentum form's and
    the ground truth's envelope check is the detector's (it agrees with `detect`)."""
    out = tmp_path / "sim"
    res = runner.invoke(app, ["simulate", str(config), "--out", str(out), "--duration", "4",
                              "--seed", "5", "--formats", "csv,ros1"])
    assert res.exit_code == 0, (res.stdout, res.stderr)
    assert "inside the envelope" in res.stdout and "OUTSIDE" not in res.stdout
    truth = json.loads((out / "ground_truth.json").read_text())
    assert set(truth["logs"]) == {"free", "collision"}
    checks = truth["logs"]["free"]["checks"]
    assert all(checks["ok"].values())
    assert ("velocity_noise_inside_velocity_error" in checks["ok"]) == (config != CONFIG)
    spans = [(c["t_start"], c["t_end"]) for c in truth["logs"]["collision"]["collisions"]]
    assert len(spans) == 2
    exits = truth["logs"]["collision"]["envelope_check"]["exact"]["exits"]
    assert all(e["first_exit"] is not None for e in exits)
    free = runner.invoke(app, ["detect", str(config), str(out / "free.csv"), "--quiet"])
    assert free.exit_code == 0, free.stdout
    hit = runner.invoke(app, ["detect", str(config), str(out / "collision.bag"), "--format",
                              "json", "--quiet"])
    assert hit.exit_code == 1, hit.stdout
    events = json.loads(hit.stdout)["events"]
    for a, b in spans:
        assert any(a <= e["t_start"] <= b + 0.3 for e in events), (a, b, events)
    assert len(events) == 2
    if config != CONFIG:   # the detector's check: its first exits are detect's events
        assert sorted(round(e["t_start"], 6) for e in events) == sorted(
            round(e["first_exit"], 6) for e in exits)


def test_simulate_bad_params(tmp_path: Path) -> None:
    res = runner.invoke(app, ["simulate", str(CONFIG), "--out", str(tmp_path), "--params",
                              "corner"])
    assert res.exit_code == 2 and "--params" in res.stderr


@pytest.mark.parametrize("text, expect", [
    ("time," + ",".join(f"arm_{k}_joint/{f}" for k in range(1, 7)
                        for f in ("position", "velocity", "effort")) + "\n", "no usable samples"),
    ("time," + ",".join(f"arm_{k}_joint/{f}" for k in range(1, 7)
                        for f in ("position", "velocity", "effort")) + "\n"
     + "1.0," + ",".join(["0.1"] * 18) + "\n", "no derivative"),
])
def test_degenerate_logs_exit_2(tmp_path: Path, text: str, expect: str) -> None:
    p = tmp_path / "tiny.csv"
    p.write_text(text)
    res = runner.invoke(app, ["detect", str(CONFIG), str(p), "--quiet"])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    assert expect in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_unwritable_out_exit_2(logs: dict[str, Path], tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    res = runner.invoke(app, ["detect", str(CONFIG), str(logs["free"]), "--out",
                              str(f / "sub"), "--quiet"])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr


def test_failure_while_streaming_leaves_no_partial_report(logs: dict[str, Path],
                                                          tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """A failure after the report files were opened removes them (no envelope.csv,
    report.mcap or temporary file is left) and exits 3 (an internal error)."""
    from iacli.detection.detector import Detector

    def broken(self, reader, sinks=(), progress=None):  # type: ignore[no-untyped-def]
        assert len(sinks) == 6   # csv, mcap, counter, event windows, plots, residuals
        raise RuntimeError("simulated failure while streaming")

    monkeypatch.setattr(Detector, "run", broken)
    out = tmp_path / "rep"
    res = runner.invoke(app, ["detect", str(CONFIG), str(logs["hit"]), "--out", str(out)])
    assert res.exit_code == 3, (res.stdout, res.stderr)
    assert "simulated failure while streaming" in res.stderr
    assert not out.exists()          # this run made the directory: removed with the files


def test_momentum_report_says_form_and_shares(tmp_path: Path) -> None:
    """The shipped sample through the momentum set-up: report.json names the form, the
    width share of every term (N·m) and the velocity-noise estimate; report.md says no
    acceleration was used."""
    out = tmp_path / "rep"
    res = runner.invoke(app, ["detect", str(ROOT / "configs" / "lwa4p_detect.yaml"),
                              str(ROOT / "samples" / "lwa4p" / "detect" / "lwa4p_collision.csv"),
                              "--out", str(out), "--quiet"])
    assert res.exit_code == 1, (res.stdout, res.stderr)
    assert "momentum form, no acceleration" in res.stdout
    rep = json.loads((out / "report.json").read_text())
    joints = rep["signal"]["joints"]
    assert rep["form"] == "momentum"
    assert set(rep["width_share"]) == {"parameters", "disturbance", "friction_band",
                                       "velocity_error", "rounding"}
    assert all(set(v) == set(joints) and min(v.values()) >= 0
               for v in rep["width_share"].values())
    assert set(rep["velocity_noise"]) == set(joints)
    assert all(0 < rep["envelope_width"]["min"][j] <= rep["envelope_width"]["mean"][j]
               for j in joints)
    assert all(rep["residual"]["rms"][j] <= rep["residual"]["max_abs"][j] for j in joints)


def test_simulate_momentum_config_without_velocity_error(tmp_path: Path) -> None:
    """A momentum-form config that declares no velocity_error cannot explain simulated
    velocity noise: one line naming the key and the fix, exit 2, nothing written."""
    text = (ROOT / "configs" / "lwa4p_detect.yaml").read_text().replace(
        "../samples/", str(ROOT / "samples") + "/")
    cfg = tmp_path / "novel.yaml"
    cfg.write_text("\n".join(ln for ln in text.splitlines()
                             if not ln.startswith("velocity_error")) + "\n")
    out = tmp_path / "sim"
    res = runner.invoke(app, ["simulate", str(cfg), "--out", str(out), "--duration", "2"])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    assert len(res.stderr.strip().splitlines()) == 1
    assert "velocity_error.arm_1_joint" in res.stderr and "per_sample" in res.stderr
    assert not out.exists()


def test_a_future_time_stamp_does_not_hide_the_collisions_after_it(tmp_path: Path) -> None:
    """One row stamped 1e6 s before both collisions of the shipped log: it alone is skipped
    (counted, located), the rest is evaluated and both collisions are found (exit 1)."""
    src = ROOT / "samples" / "lwa4p" / "detect" / "lwa4p_collision.csv"
    lines = src.read_text().splitlines()
    head = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#"))
    row = head + 1 + 500                          # t ~ 2 s, before the hit at 3 s
    cols = lines[row].split(",")
    cols[0] = "1000000.0"
    lines[row] = ",".join(cols)
    log = tmp_path / "glitch.csv"
    log.write_text("\n".join(lines) + "\n")
    res = runner.invoke(app, ["detect", str(ROOT / "configs" / "lwa4p_detect.yaml"), str(log),
                              "--format", "json", "--quiet"])
    assert res.exit_code == 1, (res.stdout, res.stderr)
    rep = json.loads(res.stdout)
    assert len(rep["events"]) == 2
    skipped = rep["samples"]["skipped"]
    assert sum(skipped.values()) == 1 and any("glitch" in k for k in skipped), skipped


def test_times_in_nanoseconds_or_out_of_range(tmp_path: Path) -> None:
    """A time column in ns: one line naming the log and the likely unit mistake (exit 2);
    one row stamped 1.25e11 s (beyond 2^63 ns, crashed the MCAP report writer): that row
    skipped and named, the report written."""
    src = (ROOT / "samples" / "lwa4p" / "detect" / "lwa4p_free.csv").read_text().splitlines()
    head = next(i for i, ln in enumerate(src) if ln.startswith("time"))

    def with_times(f: Any) -> list[str]:
        out = list(src)
        for i in range(head + 1, len(out)):
            c = out[i].split(",")
            c[0] = f(i - head - 1, c[0])
            out[i] = ",".join(c)
        return out

    ns = tmp_path / "ns.csv"
    ns.write_text("\n".join(with_times(lambda k, v: str(round(float(v) * 1e9)))) + "\n")
    res = runner.invoke(app, ["detect", str(ROOT / "configs" / "lwa4p_detect.yaml"), str(ns),
                              "--quiet"])
    assert res.exit_code == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert str(ns) in res.stderr and "in ns or us" in res.stderr
    big = tmp_path / "big.csv"
    big.write_text("\n".join(with_times(lambda k, v: "1.25e11" if k == 100 else v)) + "\n")
    out = tmp_path / "rep"
    res = runner.invoke(app, ["detect", str(ROOT / "configs" / "lwa4p_detect.yaml"), str(big),
                              "--out", str(out), "--format", "json", "--quiet"])
    assert res.exit_code == 0, (res.stdout, res.stderr)
    skipped = json.loads(res.stdout)["samples"]["skipped"]
    assert list(skipped.values()) == [1] and "time out of range" in next(iter(skipped))
    assert (out / "report.mcap").stat().st_size > 0
