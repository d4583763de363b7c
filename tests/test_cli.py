"""The ``iacli`` command line: version/help, start-up cost, ``check`` and ``bounds``."""

from __future__ import annotations

import csv
import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import iacli
from iacli.cli.main import app

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "lwa4p_payload.yaml"
TRAJ = ROOT / "samples" / "lwa4p" / "paper_quintic.csv"
JOINTS = tuple(f"arm_{k}_joint" for k in range(1, 7))
TPA = np.array([6.864, 6.864, 6.864, 6.864, 10.0, 10.0])
N_SAMPLES = 1001

runner = CliRunner()


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"]
                                     if env.get("PYTHONPATH") else "")
    return env


def _run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    """Run ``python -m iacli.cli.main ARGS`` in a fresh process (real stdout/stderr)."""
    return subprocess.run([sys.executable, "-m", "iacli.cli.main", *args], cwd=ROOT,
                          env=_env(), capture_output=True, text=True, timeout=120)


def _parse(text: str) -> tuple[list[str], np.ndarray]:
    """Header and (T, cols) float array of a bounds CSV, parsed with ``float``."""
    rows = list(csv.reader(io.StringIO(text)))
    header, body = rows[0], [r for r in rows[1:] if r]
    data = np.array([[float(x) for x in r] for r in body], dtype=np.float64)
    return header, data


def _expected_header() -> list[str]:
    return ["time"] + [f"{j}/{k}" for j in JOINTS for k in ("lower", "upper", "nominal")]


def _split(data: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return data[:, 0], data[:, 1::3], data[:, 2::3], data[:, 3::3]


def _bounds(*extra: str) -> tuple[list[str], np.ndarray]:
    res = runner.invoke(app, ["bounds", str(CONFIG), "-t", str(TRAJ), *extra])
    assert res.exit_code == 0, (res.stdout, res.stderr)
    return _parse(res.stdout)


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def torque_run() -> tuple[str, list[str], np.ndarray]:
    res = runner.invoke(app, ["bounds", str(CONFIG), "-t", str(TRAJ)])
    assert res.exit_code == 0, (res.stdout, res.stderr)
    header, data = _parse(res.stdout)
    return res.stdout, header, data


@pytest.fixture(scope="module")
def current_run() -> tuple[list[str], np.ndarray]:
    return _bounds("--unit", "current")


@pytest.fixture(scope="module")
def ianea_run() -> tuple[list[str], np.ndarray]:
    return _bounds("--method", "ianea")


# --------------------------------------------------------------------------- basics


def test_version() -> None:
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0, res.stderr
    assert res.stdout.strip() == f"iacli {iacli.__version__}"


def test_help_lists_commands() -> None:
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0, res.stderr
    assert "check" in res.stdout and "bounds" in res.stdout
    assert "Usage" in res.stdout


def test_no_args_prints_usage() -> None:
    res = runner.invoke(app, [])
    # click's no_args_is_help exits 2 in recent versions (0 in old ones); the help is shown
    assert res.exit_code in (0, 2)
    out = res.stdout + res.stderr
    assert "Usage" in out and "bounds" in out and "check" in out
    assert "Traceback" not in out


def test_startup_is_light() -> None:
    """Importing the CLI module (what ``iacli --help`` does) pulls in no heavy module."""
    code = ("import iacli.cli.main, sys; "
            "print('pinocchio' in sys.modules, 'numpy' in sys.modules, "
            "'pandas' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(),
                         capture_output=True, text=True, timeout=60, check=True)
    pin_loaded, np_loaded, pd_loaded = out.stdout.split()
    assert pin_loaded == "False"
    assert pd_loaded == "False"
    assert np_loaded == "False"


def test_help_run_is_light() -> None:
    """Running ``--help`` through the app itself imports none of them either."""
    code = ("import sys\nfrom iacli.cli.main import app\n"
            "try:\n    app(['--help'])\nexcept SystemExit:\n    pass\n"
            "print('MODS', 'pinocchio' in sys.modules, 'numpy' in sys.modules, "
            "'pandas' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(),
                         capture_output=True, text=True, timeout=60, check=True)
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("MODS")][-1]
    assert line.split()[1:] == ["False", "False", "False"]


# --------------------------------------------------------------------------- check


def test_check_lwa4p_payload() -> None:
    res = runner.invoke(app, ["check", str(CONFIG)])
    assert res.exit_code == 0, (res.stdout, res.stderr)
    out = res.stdout
    for j in JOINTS:
        assert j in out
    assert "[-8, 8]" in out and "[-2, 2]" in out
    line = next(ln for ln in out.splitlines() if "arm_6_link" in ln)
    assert "mass [1.5, 3]" in line


# --------------------------------------------------------------------------- bounds


def test_bounds_header_rows_order(torque_run: tuple[str, list[str], np.ndarray]) -> None:
    text, header, data = torque_run
    assert text.splitlines()[0] == ",".join(_expected_header())
    assert header == _expected_header()
    assert data.shape == (N_SAMPLES, 1 + 3 * len(JOINTS))
    _, lo, hi, nom = _split(data)
    assert np.all(lo <= nom) and np.all(nom <= hi)
    assert np.all(np.isfinite(data))


def test_bounds_out_file_equals_stdout(tmp_path: Path,
                                       torque_run: tuple[str, list[str], np.ndarray]) -> None:
    out = tmp_path / "b.csv"
    res = runner.invoke(app, ["bounds", str(CONFIG), "-t", str(TRAJ), "--out", str(out)])
    assert res.exit_code == 0, (res.stdout, res.stderr)
    assert res.stdout == ""
    assert out.read_text(encoding="utf-8") == torque_run[0]
    assert not [p for p in tmp_path.iterdir() if p.name != "b.csv"]  # no temp file left


def test_bounds_round_trip_equals_library(torque_run: tuple[str, list[str], np.ndarray]
                                          ) -> None:
    from iacli import load_config, read_trajectory_csv, torque_envelope

    cfg = load_config(CONFIG)
    traj = read_trajectory_csv(TRAJ, cfg.joints)
    env = torque_envelope(cfg, traj.q, traj.qd, traj.qdd)
    t, lo, hi, nom = _split(torque_run[2])
    assert np.array_equal(t, traj.time)
    assert np.array_equal(lo, env.lower)
    assert np.array_equal(hi, env.upper)
    assert np.array_equal(nom, env.nominal)


def test_bounds_current_is_torque_over_tpa(
        torque_run: tuple[str, list[str], np.ndarray],
        current_run: tuple[list[str], np.ndarray]) -> None:
    header, cur = current_run
    assert header == _expected_header()
    assert cur.shape == torque_run[2].shape
    t_t, lo_t, hi_t, nom_t = _split(torque_run[2])
    t_c, lo_c, hi_c, nom_c = _split(cur)
    assert np.array_equal(t_t, t_c)
    for a_c, a_t in ((lo_c, lo_t), (hi_c, hi_t), (nom_c, nom_t)):
        np.testing.assert_allclose(a_c, a_t / TPA, rtol=1e-9, atol=1e-12)
    assert np.all(lo_c <= nom_c) and np.all(nom_c <= hi_c)
    assert np.all(lo_c <= hi_c)


def test_bounds_ianea_contains_exact(torque_run: tuple[str, list[str], np.ndarray],
                                     ianea_run: tuple[list[str], np.ndarray]) -> None:
    header, ia = ianea_run
    assert header == _expected_header()
    _, lo_e, hi_e, _ = _split(torque_run[2])
    _, lo_i, hi_i, nom_i = _split(ia)
    tol = 1e-9 * np.maximum(1.0, np.abs(lo_e))
    assert np.all(lo_i <= lo_e + tol), float(np.max(lo_i - lo_e))
    tol = 1e-9 * np.maximum(1.0, np.abs(hi_e))
    assert np.all(hi_i >= hi_e - tol), float(np.max(hi_e - hi_i))
    assert np.all(lo_i <= nom_i) and np.all(nom_i <= hi_i)


def test_rest_current_envelope_joint1_is_static_friction(
        current_run: tuple[list[str], np.ndarray]) -> None:
    """t = 0 (qd = qdd = 0): joint 1 (vertical axis) carries no gravity torque, so its
    envelope is the static friction band [-F_c, F_c] / torque_per_amp."""
    header, cur = current_run
    k = header.index("arm_1_joint/lower")
    lo, hi = cur[0, k], cur[0, k + 1]
    expected = 7.95 / 6.864
    assert cur[0, 0] == 0.0
    assert abs(lo + expected) <= 1e-9 * expected, (lo, -expected)
    assert abs(hi - expected) <= 1e-9 * expected, (hi, expected)
    assert abs(lo + hi) <= 1e-9


# --------------------------------------------------------------------------- errors, --out


def _one_error_line(res: object) -> str:
    stderr = res.stderr  # type: ignore[attr-defined]
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("iacli: error: "), stderr
    assert "Traceback" not in stderr
    return str(lines[0])


def test_out_into_missing_directory(tmp_path: Path) -> None:
    out = tmp_path / "no" / "such" / "dir" / "b.csv"
    res = runner.invoke(app, ["bounds", str(CONFIG), "-t", str(TRAJ), "--out", str(out)])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    line = _one_error_line(res)
    assert "does not exist" in line
    assert res.stdout == ""
    assert not out.parent.exists()


def test_out_is_atomic_on_bad_trajectory(tmp_path: Path) -> None:
    out = tmp_path / "b.csv"
    out.write_text("previous content\n", encoding="utf-8")
    bad = tmp_path / "bad.csv"
    bad.write_text("time,arm_1_joint/position\n0,1\n", encoding="utf-8")
    res = runner.invoke(app, ["bounds", str(CONFIG), "-t", str(bad), "--out", str(out)])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    line = _one_error_line(res)
    assert "bad.csv" in line and "missing column" in line
    assert out.read_text(encoding="utf-8") == "previous content\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.csv", "bad.csv"]


def test_out_is_atomic_on_failure_while_writing(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """A failure after part of the CSV was written leaves the old file and no temp file."""
    import iacli.reports.bounds_csv as bc
    from iacli.errors import IacliError

    def broken(fh, time, env):  # type: ignore[no-untyped-def]
        fh.write("time,partial\n0,1\n")
        raise IacliError("simulated failure while writing")

    monkeypatch.setattr(bc, "write_bounds_csv", broken)
    out = tmp_path / "b.csv"
    out.write_text("previous content\n", encoding="utf-8")
    res = runner.invoke(app, ["bounds", str(CONFIG), "-t", str(TRAJ), "--out", str(out)])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    _one_error_line(res)
    assert out.read_text(encoding="utf-8") == "previous content\n"
    assert [p.name for p in tmp_path.iterdir()] == ["b.csv"]


# --------------------------------------------------------------------------- verbose


def test_verbose_logs_to_stderr_only(torque_run: tuple[str, list[str], np.ndarray]) -> None:
    """In a real process: -v puts log lines on stderr; stdout is the same clean CSV."""
    res = _run_cli("-v", "bounds", str(CONFIG), "-t", str(TRAJ))
    assert res.returncode == 0, res.stderr
    assert res.stdout == torque_run[0]
    assert "iacli: INFO:" in res.stderr
    assert f"{N_SAMPLES} samples" in res.stderr
    quiet = _run_cli("bounds", str(CONFIG), "-t", str(TRAJ))
    assert quiet.returncode == 0, quiet.stderr
    assert quiet.stdout == torque_run[0]
    assert "INFO" not in quiet.stderr


def test_no_output_overwrites_or_enters_an_input(tmp_path: Path) -> None:
    """bounds / scale / detect / simulate refuse an output that is an input (config,
    trajectory, log) or lies inside an input directory (a rosbag2 bag): one line, exit 2,
    the input untouched."""
    import shutil

    root = Path(__file__).resolve().parents[1]
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text((root / "configs" / "lwa4p_payload.yaml").read_text().replace(
        "../samples/", str(root / "samples") + "/"))
    traj = tmp_path / "trajectory.csv"
    shutil.copy(root / "samples" / "lwa4p" / "paper_quintic.csv", traj)
    log = tmp_path / "log.csv"
    shutil.copy(root / "samples" / "lwa4p" / "detect" / "lwa4p_free.csv", log)
    bag = tmp_path / "bag"
    bag.mkdir()
    det_cfg = root / "configs" / "lwa4p_detect.yaml"
    cases = [
        (["bounds", str(cfg), "-t", str(traj), "-o", str(traj)], traj),
        (["bounds", str(cfg), "-t", str(traj), "-o", str(cfg)], cfg),
        (["scale", str(cfg), "-t", str(traj), "--out", str(cfg)], cfg),
        (["detect", str(det_cfg), str(log), "--out", str(log)], log),
        (["detect", str(det_cfg), str(bag), "--out", str(bag / "report")], bag),
        (["simulate", str(cfg), "--out", str(cfg)], cfg),
        # a file the command writes into --out is an input
        (["scale", str(cfg), "-t", str(traj), "--out", str(tmp_path)], traj),
    ]
    env_log = tmp_path / "sub" / "envelope.csv"
    env_log.parent.mkdir()
    shutil.copy(log, env_log)
    cases.append((["detect", str(det_cfg), str(env_log), "--out", str(env_log.parent)],
                  env_log))
    # several logs, --out their parent: each report would go inside a bag directory
    bag2 = tmp_path / "bag2"
    bag2.mkdir()
    cases.append((["detect", str(det_cfg), str(bag), str(bag2), "--out", str(tmp_path)], bag))
    for args, victim in cases:
        before = victim.read_bytes() if victim.is_file() else sorted(victim.iterdir())
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (args, res.stdout, res.stderr)
        assert len(res.stderr.strip().splitlines()) == 1 and "refusing" in res.stderr, args
        after = victim.read_bytes() if victim.is_file() else sorted(victim.iterdir())
        assert before == after, args


@pytest.mark.parametrize("args,needle", [
    (["detect"], "Missing argument 'CONFIG'"),
    (["detect", "--bogus", "a", "b"], "No such option: --bogus"),
    (["scale", "--method", "bogus", "c.yaml"], "'bogus' is not one of"),
    (["nosuchcommand"], "No such command"),
])
def test_usage_errors_are_one_line_exit_2(args: list[str], needle: str) -> None:
    """The console entry point prints click's usage errors as one line (click's default is
    three: usage, hint, error), exit 2 like any bad input."""
    res = subprocess.run([sys.executable, "-m", "iacli", *args], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 2, res
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("iacli: error: ") and needle in lines[0]
    assert "--help" in lines[0] and res.stdout == ""


def test_help_and_version_exit_0() -> None:
    for args in (["--help"], ["--version"], ["detect", "--help"]):
        res = subprocess.run([sys.executable, "-m", "iacli", *args], capture_output=True,
                             text=True, timeout=120)
        assert res.returncode == 0 and res.stdout and not res.stderr, (args, res)
