"""``iacli calibrate`` end to end on the shipped LWA-4P samples: outputs, exit codes,
one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from iacli import load_config
from iacli.cli.main import app

ROOT = Path(__file__).resolve().parents[1]
GUESS = ROOT / "configs" / "lwa4p_guess.yaml"
FREE = ROOT / "samples" / "lwa4p" / "detect" / "lwa4p_free.csv"
COLLISION = ROOT / "samples" / "lwa4p" / "detect" / "lwa4p_collision.mcap"
runner = CliRunner()


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object], str]:
    tmp = tmp_path_factory.mktemp("calcli")
    out = tmp / "cal" / "lwa4p_calibrated.yaml"
    out.parent.mkdir()
    res = runner.invoke(app, ["calibrate", str(GUESS), str(FREE), "--out", str(out),
                              "--hold-out", str(COLLISION), "--format", "json"])
    assert res.exit_code == 0, (res.stdout, res.stderr)
    return out, json.loads(res.stdout), res.stderr


def test_outputs(run: tuple[Path, dict[str, object], str]) -> None:
    out, data, _ = run
    cfg = load_config(out)                     # loads, the URDF path made relative
    assert cfg.robot.urdf == load_config(GUESS).robot.urdf
    text = out.read_text()
    assert text.startswith("# Calibrated by iacli")
    assert str(FREE) in text and "sha256" in text
    assert "# calibrated" in text
    rep = out.parent / "lwa4p_calibrated_report"
    for f in ("report.json", "report.md", "width.png", "residuals_1_calibration.png",
              "residuals_2_hold-out.png"):
        assert (rep / f).is_file(), f
    assert json.loads((rep / "report.json").read_text())["command"] == "calibrate"
    assert data["false_alarms"]["calibration_logs"]["after"] == 0  # type: ignore[index]
    widths = data["envelope_width"]["calibration_logs"]  # type: ignore[index]
    assert all(v["after"] < v["before"] for v in widths.values())
    # the held-out log has the two collisions: still found with the calibrated box
    assert data["false_alarms"]["hold_out_logs"]["after"] == 2  # type: ignore[index]
    assert data["options"]["form"] == "momentum"  # type: ignore[index]
    ident = data["identifiability"]
    assert isinstance(ident, dict) and 0 <= ident["rank"] <= ident["free_unknowns"]
    assert set(ident["weakly_excited"]) <= set(ident["swing_Nm"])
    term = data["level1"]["per_sample_term_Nm"]  # type: ignore[index]
    for q in data["quantities"]:  # type: ignore[attr-defined]
        lo, hi = q["declared"]
        assert lo <= q["calibrated"][0] <= q["calibrated"][1] <= hi, q
    assert set(term) == set(load_config(GUESS).joints)
    md = (rep / "report.md").read_text()
    assert "## What the logs determine" in md


def test_table_output(tmp_path: Path) -> None:
    out = tmp_path / "c.yaml"
    res = runner.invoke(app, ["calibrate", str(GUESS), str(FREE), "--out", str(out),
                              "--level", "1", "--margin", "0.2", "--report",
                              str(tmp_path / "rep")])
    assert res.exit_code == 0, (res.stdout, res.stderr)
    assert "calibrated config" in res.stdout and "arm_1_joint" in res.stdout
    assert (tmp_path / "rep" / "report.md").is_file()
    # level 1 leaves the body box alone
    assert load_config(out).links == load_config(GUESS).links


@pytest.mark.parametrize("args,needle", [
    (["--margin", "10"], "--margin: '10' is ambiguous"),
    (["--margin", "ten"], "--margin: expected a percentage"),
    (["--noise", "maybe"], "noise must be declared or fit"),
    (["--outliers", "drop"], "outliers must be exclude or keep"),
])
def test_bad_options(tmp_path: Path, args: list[str], needle: str) -> None:
    res = runner.invoke(app, ["calibrate", str(GUESS), str(FREE), "--out",
                              str(tmp_path / "c.yaml"), *args])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_bad_paths(tmp_path: Path) -> None:
    cases = [
        ([str(tmp_path / "nope.csv"), "--out", str(tmp_path / "c.yaml")], "log not found"),
        ([str(FREE), "--out", str(tmp_path)], "must be a YAML file path"),
        ([str(FREE), "--out", str(GUESS)], "refusing to overwrite an input"),
        ([str(FREE), "--out", str(FREE)], "refusing to overwrite an input"),
        ([str(FREE), "--out", str(tmp_path / "c.txt")], "must end in .yaml or .yml"),
        ([str(FREE), "--out", str(tmp_path / "c.yaml"), "--report", str(tmp_path / "c.yaml")],
         "--report must differ from --out"),
        ([str(FREE), "--out", str(tmp_path / "c.yaml"), "--friction"],
         "use --level 1 --friction"),
        ([str(FREE), "--out", str(tmp_path / "no" / "c.yaml")], "does not exist"),
    ]
    garbage = tmp_path / "garbage.csv"
    garbage.write_bytes(b"\x00\x01not a log\n")
    cases.append(([str(garbage), "--out", str(tmp_path / "c.yaml")], "garbage.csv"))
    for args, needle in cases:
        res = runner.invoke(app, ["calibrate", str(GUESS), *args])
        assert res.exit_code == 2, (args, res.stdout, res.stderr)
        assert needle in res.stderr, (needle, res.stderr)
        assert len(res.stderr.strip().splitlines()) == 1
