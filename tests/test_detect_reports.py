"""``iacli detect --out``: what each report level writes, the Foxglove MCAP and layout, the
event pages; the event-window selection against a brute-force reference."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from test_detect import _true_log
from typer.testing import CliRunner

from iacli import load_config
from iacli.cli.main import app
from iacli.detection.results import DetectedBlock
from iacli.dynamics.model import build_model
from iacli.logs.write import write_log
from iacli.reports.detect_figures import EventPages
from iacli.reports.detect_mcap import FIELDS, joint_keys
from iacli.reports.windows import EventWindows

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "lwa4p_detect_paper.yaml"
runner = CliRunner()


@pytest.fixture(scope="module")
def hit_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two contacts of one true robot: a short one and, 1.2 s later, a second."""
    tmp = tmp_path_factory.mktemp("reports")
    model = build_model(load_config(CONFIG))
    hit, _ = _true_log(model, 11, t_len=2000,
                       hits=((2, 500, 520, 30.0), (1, 1100, 1140, -40.0)))
    path = tmp / "hit.csv"
    write_log(path, hit, model.config.joints, "csv")
    return path


def _run(log: Path, out: Path, *extra: str) -> dict[str, Any]:
    res = runner.invoke(app, ["detect", str(CONFIG), str(log), "--out", str(out), "--quiet",
                              *extra])
    assert res.exit_code == 1, (res.stdout, res.stderr)
    return json.loads((out / "report.json").read_text())  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def full(hit_log: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("full") / "rep"
    return out, _run(hit_log, out)


def _windows(csv: pd.DataFrame, pad: float) -> np.ndarray:  # type: ignore[type-arg]
    """Brute force: the rows within ``pad`` s of a row flagged outside on some joint."""
    out = csv[[c for c in csv.columns if c.endswith("/outside")]].to_numpy().any(axis=1)
    t = csv["t"].to_numpy()
    t_out = t[out]
    return np.array([bool(np.any(np.abs(t_out - x) <= pad)) for x in t])


def test_levels_write_what_they_promise(full: tuple[Path, dict[str, Any]], hit_log: Path,
                                        tmp_path: Path) -> None:
    out_full, rep_full = full
    every = pd.read_csv(out_full / "envelope.csv")
    assert len(every) == rep_full["samples"]["processed"] == 2000
    assert rep_full["report"]["level"] == "full"
    assert rep_full["report"]["samples_written"] == 2000
    in_win = _windows(every, 0.5)
    assert rep_full["report"]["samples_in_event_windows"] == in_win.sum() > 0
    # --report events: exactly the rows within 0.5 s of an outside sample, identical values
    rep = _run(hit_log, tmp_path / "ev", "--report", "events")
    ev = pd.read_csv(tmp_path / "ev" / "envelope.csv")
    assert ev["sample"].tolist() == every["sample"][in_win].tolist()
    pd.testing.assert_frame_equal(ev, every[in_win].reset_index(drop=True))
    assert rep["report"]["samples_written"] == len(ev)
    assert rep["events"] == rep_full["events"]
    # --decimate 7: every 7th sample plus the windows, at full rate there
    rep = _run(hit_log, tmp_path / "dec", "--decimate", "7")
    dec = pd.read_csv(tmp_path / "dec" / "envelope.csv")
    want = in_win | (every["sample"].to_numpy() % 7 == 0)
    assert dec["sample"].tolist() == every["sample"][want].tolist()
    assert rep["report"]["samples_written"] == len(dec) < 2000
    # --report summary: no per-sample file (a stale one from an earlier run is removed)
    out = tmp_path / "ev"
    rep = _run(hit_log, out, "--report", "summary")
    assert not (out / "envelope.csv").exists() and not (out / "report.mcap").exists()
    assert not (out / "foxglove-layout.json").exists()
    assert rep["report"]["samples_written"] == 0
    assert rep["events"] == rep_full["events"]
    assert (out / "report.md").exists() and (out / "event-001.png").exists()


def _mcap(path: Path) -> tuple[dict[str, Any], dict[str, list[dict[str, Any]]]]:
    from mcap.reader import make_reader

    schemas: dict[str, Any] = {}
    msgs: dict[str, list[dict[str, Any]]] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            schemas[channel.topic] = (schema.name, json.loads(schema.data))
            msgs.setdefault(channel.topic, []).append(json.loads(message.data))
            assert message.log_time == round(msgs[channel.topic][-1].get("t", 0) * 1e9) or \
                channel.topic != "/iacli/envelope"
    return schemas, msgs


def _resolve(msg: Any, path: str) -> Any:
    for part in path.split("."):
        msg = msg[part]
    return msg


def test_mcap_is_foxglove_native_and_the_layout_opens_it(
        full: tuple[Path, dict[str, Any]]) -> None:
    out, rep = full
    joints = tuple(rep["signal"]["joints"])
    keys = joint_keys(joints)
    schemas, msgs = _mcap(out / "report.mcap")
    assert {k: v[0] for k, v in schemas.items()} == {
        "/iacli/envelope": "iacli.JointEnvelopes", "/iacli/events": "foxglove.Log",
        "/joint_states": "foxglove.JointStates"}
    env = msgs["/iacli/envelope"]
    assert len(env) == 2000
    props = schemas["/iacli/envelope"][1]["properties"]["joints"]["properties"]
    assert list(props) == list(keys)
    assert set(props[keys[0]]["properties"]) == {*FIELDS, "outside"}
    # the values are envelope.csv's (7 significant digits), the derived fields consistent
    csv = pd.read_csv(out / "envelope.csv")
    for key, name in zip(keys, joints, strict=True):
        got = np.array([[m["joints"][key][f] for f in ("signal", "lower", "upper",
                                                        "residual")] for m in env])
        ref = csv[[f"{name}/{f}" for f in ("signal", "lower", "upper", "residual")]]
        np.testing.assert_allclose(got, ref.to_numpy(), rtol=1e-6, atol=1e-9)
        band = np.array([[m["joints"][key]["band_lower"], m["joints"][key]["band_upper"],
                          m["joints"][key]["nominal"]] for m in env])
        np.testing.assert_allclose(band[:, 0] + band[:, 2], got[:, 1], rtol=1e-5, atol=1e-6)
        flags = [m["joints"][key]["outside"] for m in env]
        assert flags == csv[f"{name}/outside"].tolist()
    collision = [m["collision"] for m in env]
    assert sum(collision) == sum(e["samples_outside"] for e in rep["events"])
    assert len(msgs["/iacli/events"]) == len(rep["events"]) == 2
    js = msgs["/joint_states"]
    assert len(js) == 200               # 4 s of log, every 20 ms
    assert [j["name"] for j in js[0]["joints"]] == list(joints)
    # every Plot path of the shipped layout resolves in a message of its topic
    layout = json.loads((out / "foxglove-layout.json").read_text())
    paths = [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])]
    assert len(paths) == 7 * len(joints) + 1
    for p in paths:
        topic = next(t for t in msgs if p.startswith(t + "."))
        assert isinstance(_resolve(msgs[topic][0], p[len(topic) + 1:]), (int, float))
    assert layout["configById"]["RosOut!events"]["topicToRender"] == "/iacli/events"
    urdf = layout["configById"]["3D!robot"]["layers"]["urdf"]
    assert Path(urdf["filePath"]).is_file() and urdf["jointStateTopic"] == "/joint_states"
    panels = set(re.findall(r"[A-Za-z0-9]+![A-Za-z0-9]+", json.dumps(layout["layout"])))
    tabs = layout["configById"]["Tab!joints"]["tabs"]
    panels |= set(re.findall(r"[A-Za-z0-9]+![A-Za-z0-9]+", json.dumps(tabs)))
    assert panels == set(layout["configById"])


def test_event_pages_for_every_event(full: tuple[Path, dict[str, Any]]) -> None:
    out, rep = full
    md = (out / "report.md").read_text()
    assert rep["report"]["event_pages"] == {"1": "event-001.png", "2": "event-002.png"}
    for i, e in enumerate(rep["events"], 1):
        assert f"### Event {i}: {e['t_start']:.3f}" in md
        assert f"![event {i}](event-00{i}.png)" in md
        assert (out / f"event-00{i}.png").stat().st_size > 5000
    assert "| duration [ms] |" in md and "{" not in md.split("## Input")[1].split("##")[0]
    assert str(ROOT) not in md           # paths as the user typed them (relative here)


def _block(t: np.ndarray, out: np.ndarray, n: int = 2) -> DetectedBlock:  # type: ignore[type-arg]
    T = len(t)
    z = np.zeros((T, n))
    ex = np.zeros((T, n))
    ex[out, 1] = 1.0
    return DetectedBlock(t, np.arange(T, dtype=np.int64), z, z - 1, z + 1, z, ex,
                         None, z)


class _Collect:
    def __init__(self) -> None:
        self.index: list[int] = []

    def push(self, b: DetectedBlock) -> None:
        self.index += b.index.tolist()


@pytest.mark.parametrize("seed", range(6))
def test_event_windows_match_brute_force(seed: int) -> None:
    """Any split of the stream into blocks, gaps in time, pads, bridges and strides: the
    samples passed on are exactly those within pad of an outside sample, between two
    outside samples at most bridge apart, or on the stride."""
    rng = np.random.default_rng(seed)
    T = 3000
    t = np.cumsum(rng.choice([0.001, 0.001, 0.001, 0.3], size=T))
    out = rng.random(T) < 0.003
    pad = float(rng.choice([0.0, 0.01, 0.5]))
    every = int(rng.choice([0, 1, 5]))
    bridge = float(rng.choice([0.0, 0.3, 2.0]))
    blk = _block(t, out)
    sink = _Collect()
    win = EventWindows([sink], pad, every, bridge)
    cuts = np.sort(rng.choice(np.arange(1, T), size=12, replace=False))
    for a, b in zip([0, *cuts], [*cuts, T], strict=True):
        win.push(blk.take(slice(a, b)))
    win.close()
    t_out = t[out]
    near = np.array([bool(np.any(np.abs(t_out - x) <= pad))
                     or (np.any(t_out <= x) and np.any(t_out >= x)
                         and t_out[t_out >= x].min() - t_out[t_out <= x].max() <= bridge)
                     for x in t])
    want = near | ((np.arange(T) % every == 0) if every else False)
    assert sink.index == np.flatnonzero(want).tolist()
    assert win.kept == want.sum() and win.in_windows == near.sum() and win.seen == T


def test_event_pages_keep_the_largest_windows() -> None:
    pages = EventPages(2, pad=0.1, keep=3)
    t = np.arange(20000) * 0.001
    out = np.zeros(len(t), bool)
    starts = np.arange(1000, 19000, 1000)       # 18 windows, 1 s apart
    out[starts] = True
    blk = _block(t, out)
    ex = blk.excess.copy()
    ex[starts, 1] = np.arange(1, len(starts) + 1, dtype=float)   # growing peaks
    blk = DetectedBlock(blk.t, blk.index, blk.signal, blk.lower, blk.upper, blk.c0, ex)
    win = EventWindows([pages], 0.1, 0)
    for a in range(0, len(t), 777):
        win.push(blk.take(slice(a, a + 777)))
    win.close()
    kept = pages.windows()
    assert len(kept) == 3
    assert [w.t_first for w in kept] == pytest.approx([15.9, 16.9, 17.9], abs=1.5e-3)
    assert [w.peak for w in kept] == [8.0, 8.5, 9.0]       # excess / width (width 2)


def test_joint_keys() -> None:
    assert joint_keys(("a-b", "a_b", "1x", "ok_2")) == ("a_b", "a_b_2", "j_1x", "ok_2")


def test_docs_layout_is_current() -> None:
    """docs/foxglove-layout-lwa4p.json is foxglove_layout() for the shipped LWA-4P sample
    (URDF path left empty: Foxglove wants it absolute; each report's own layout has it)."""
    from iacli.reports.detect_mcap import foxglove_layout

    cfg = load_config(ROOT / "configs" / "lwa4p_detect.yaml")
    shipped = json.loads((ROOT / "docs" / "foxglove-layout-lwa4p.json").read_text())
    assert shipped == foxglove_layout(cfg.joints, "A")


def test_evicted_windows_give_no_rank() -> None:
    """An event whose window was not kept has no rank (and so no page); the kept ones are
    ranked by their window's largest excess / width."""
    pages = EventPages(2, pad=0.1, keep=1)
    t = np.arange(4000) * 0.001
    out = np.zeros(len(t), bool)
    out[[1000, 3000]] = True
    blk = _block(t, out)
    ex = blk.excess.copy()
    ex[3000, 1] = 3.0                       # the second window's peak is larger
    blk = DetectedBlock(blk.t, blk.index, blk.signal, blk.lower, blk.upper, blk.c0, ex)
    win = EventWindows([pages], 0.1, 0)
    win.push(blk)
    win.close()
    from iacli.detection.events import Event

    first, second = Event(1.0, 1.0, 1000, 1000), Event(3.0, 3.0, 3000, 3000)
    assert pages.rank(first) is None and pages.rank(second) == 1.5


def test_earlier_report_files(full: tuple[Path, dict[str, Any]], hit_log: Path,
                              tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A new report removes the earlier one's event pages only once it is complete, and
    never a file that is not an iacli page; a failed run leaves the earlier report whole."""
    import shutil

    out = tmp_path / "rep"
    shutil.copytree(full[0], out)
    (out / "event-2024-06-01.png").write_bytes(b"a user's photo")
    (out / "event-007.png").write_bytes(b"not listed in report.json")
    from iacli.detection.detector import Detector

    def broken(self, reader, sinks=(), progress=None):  # type: ignore[no-untyped-def]
        raise RuntimeError("simulated failure while streaming")

    with monkeypatch.context() as m:
        m.setattr(Detector, "run", broken)
        res = runner.invoke(app, ["detect", str(CONFIG), str(hit_log), "--out", str(out),
                                  "--quiet", "--report", "summary"])
        assert res.exit_code == 3
    for name in ("event-001.png", "event-002.png", "envelope.csv", "report.mcap"):
        assert (out / name).is_file(), name
    # a complete summary-level run: the old per-sample files go, the pages are redrawn
    rep = _run(hit_log, out, "--report", "summary")
    assert rep["report"]["event_pages"] == {"1": "event-001.png", "2": "event-002.png"}
    assert not (out / "envelope.csv").exists() and not (out / "report.mcap").exists()
    assert (out / "event-2024-06-01.png").read_bytes() == b"a user's photo"
    assert (out / "event-007.png").exists()
    assert rep["report"]["decimate"] is None


def test_docs_name_the_channels_and_fields() -> None:
    """docs/detect.md's report.mcap table names every topic, schema and field written."""
    from iacli.reports.detect_mcap import ENVELOPE_TOPIC, EVENTS_TOPIC, JOINT_STATES_TOPIC

    text = (ROOT / "docs" / "detect.md").read_text(encoding="utf-8")
    section = text.split("### report.mcap in Foxglove")[1].split("\n## ")[0]
    for name in (ENVELOPE_TOPIC, EVENTS_TOPIC, JOINT_STATES_TOPIC, "iacli.JointEnvelopes",
                 "foxglove.Log", "foxglove.JointStates", *FIELDS, "outside", "collision"):
        assert f"`{name}`" in section, name



def test_event_pages_option(hit_log: Path, tmp_path: Path) -> None:
    """--event-pages 1: one page (the larger window's event), report.md names the other;
    0: none."""
    rep = _run(hit_log, tmp_path / "one", "--event-pages", "1", "--report", "summary")
    assert len(rep["report"]["event_pages"]) == 1
    md = (tmp_path / "one" / "report.md").read_text()
    missing = ({"1", "2"} - set(rep["report"]["event_pages"])).pop()
    assert f"events without one: {missing}." in md
    rep = _run(hit_log, tmp_path / "none", "--event-pages", "0", "--report", "summary")
    assert rep["report"]["event_pages"] == {}
    assert not list((tmp_path / "none").glob("event-*.png"))
