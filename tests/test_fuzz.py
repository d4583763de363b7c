"""Property-based fuzz of the parsers (issue 17 item 8), bounded in time: byte-level edits
of a shipped config, CSV log and MCAP log go through the command line; whatever the edit,
the exit code is 0, 1 or 2, a bad input is one short ``iacli: error:`` line, no traceback,
and nothing is left in ``--out``."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from iacli.cli.main import app

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "lwa4p_detect.yaml"
SAMPLES = ROOT / "samples" / "lwa4p" / "detect"
runner = CliRunner()
# a byte edit: at a position, replace up to `cut` bytes by `ins`
EDITS = st.lists(st.tuples(st.floats(0.0, 1.0), st.binary(max_size=8), st.integers(0, 16)),
                 min_size=1, max_size=6)
FUZZ = settings(max_examples=8, deadline=None, derandomize=True,
                suppress_health_check=list(HealthCheck))


def _mutate(data: bytes, edits: list[tuple[float, bytes, int]]) -> bytes:
    buf = bytearray(data)
    for where, ins, cut in edits:
        pos = int(where * len(buf))
        buf[pos:pos + cut] = ins
    return bytes(buf)


def _check(args: list[str], out: Path | None) -> None:
    res = runner.invoke(app, args)
    assert res.exit_code in (0, 1, 2), (res.exit_code, res.stderr[-600:])
    assert "Traceback" not in res.stderr
    if res.exit_code == 2:
        err = [ln for ln in res.stderr.strip().splitlines() if ln.startswith("iacli: error")]
        assert len(err) == 1 and len(err[0]) <= 400, res.stderr[-600:]
        assert out is None or not out.exists() or not any(out.iterdir()), \
            sorted(p.name for p in out.iterdir())


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _detect_args(log: Path, out: Path) -> list[str]:
    return ["detect", str(CONFIG), str(log), "--quiet", "--out", str(out), "--report",
            "summary", "--event-pages", "0"]


@FUZZ
@given(edits=EDITS)
def test_mutated_csv_log(work: Path, edits: list[tuple[float, bytes, int]]) -> None:
    head = (SAMPLES / "lwa4p_free.csv").read_bytes()[:40_000]      # ~60 rows
    k = len(list(work.iterdir()))
    log, out = work / f"m{k}.csv", work / f"out{k}"
    log.write_bytes(_mutate(head, edits))
    _check(_detect_args(log, out), out)


@FUZZ
@given(edits=EDITS)
def test_mutated_mcap_log(work: Path, edits: list[tuple[float, bytes, int]]) -> None:
    data = (SAMPLES / "lwa4p_collision.mcap").read_bytes()
    k = len(list(work.iterdir()))
    log, out = work / f"m{k}.mcap", work / f"out{k}"
    log.write_bytes(_mutate(data, edits))
    _check(_detect_args(log, out), out)


@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
@given(edits=EDITS)
def test_mutated_config(work: Path, edits: list[tuple[float, bytes, int]]) -> None:
    text = CONFIG.read_bytes()
    k = len(list(work.iterdir()))
    cfg = work / f"c{k}.yaml"
    # the URDF path is relative to the config: keep the config next to the sample's
    cfg.write_bytes(_mutate(text, edits).replace(b"../samples/", str(ROOT / "samples")
                                                 .encode() + b"/"))
    _check(["check", str(cfg)], None)
