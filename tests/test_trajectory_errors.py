"""Bad trajectory CSV input to ``iacli bounds``: one test per validation rule.

The config is valid (``configs/lwa4p_payload.yaml`` semantics, ``robot.urdf`` made
absolute); only the ``--trajectory`` CSV is bad. Layout (docs/trajectory-csv.md): ``time``,
then ``<joint>/position|velocity|acceleration`` per joint. Each test asserts exit code 2,
exactly one stderr line ``iacli: error: FILE: ...`` naming the column / row and the reason,
nothing on stdout, no traceback; and that :func:`iacli.trajectory.read_trajectory_csv`
raises :class:`iacli.errors.TrajectoryError` with the same message.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
import yaml
from typer.testing import CliRunner

from iacli.cli.main import app
from iacli.errors import TrajectoryError
from iacli.trajectory import read_trajectory_csv

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "samples" / "lwa4p" / "lwa4p.urdf"
PREFIX = "iacli: error: "
JOINTS = tuple(f"arm_{i}_joint" for i in range(1, 7))
COLUMNS = ["time"] + [f"{j}/{k}" for j in JOINTS for k in ("position", "velocity",
                                                             "acceleration")]
TIMES = (0.0, 0.01, 0.02)

runner = CliRunner()

Expected = str | re.Pattern[str]


# --------------------------------------------------------------------------- helpers


@pytest.fixture
def config(tmp_path: Path) -> Path:
    """A valid config: configs/lwa4p_payload.yaml with an absolute robot.urdf."""
    data = {
        "robot": {"urdf": str(URDF), "gravity": [0, 0, -9.81]},
        "limits": {"current": {"all": [-8, 8], "arm_5_joint": [-2, 2],
                               "arm_6_joint": [-2, 2]}},
        "motors": {
            "torque_per_amp": {"all": 6.864, "arm_5_joint": 10.0, "arm_6_joint": 10.0},
            "rotor_inertia": {"all": 0.691, "arm_5_joint": 0.210, "arm_6_joint": 0.210},
        },
        "friction": {
            "viscous": dict(zip(JOINTS, (14.79, 15.70, 18.44, 16.64, 4.09, 2.96),
                                strict=True)),
            "coulomb": dict(zip(JOINTS, (7.95, 7.70, 7.45, 6.01, 1.95, 3.30), strict=True)),
        },
        "uncertainty": {"links": {"arm_6_link": {
            "mass": [1.5, 3.0], "com": {"z": [0.0, 0.042]}, "inertia": {"scale": [1.0, 2.0]},
        }}},
    }
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def rows(times: tuple[float, ...] = TIMES) -> list[dict[str, str]]:
    """Valid samples as {column: cell text}: a small motion of every joint."""
    out = []
    for t in times:
        row = {"time": repr(t)}
        for k, j in enumerate(JOINTS):
            row[f"{j}/position"] = repr(0.1 * (k + 1) + t)
            row[f"{j}/velocity"] = "1.0"
            row[f"{j}/acceleration"] = "0.5"
        out.append(row)
    return out


def csv_text(data: list[dict[str, str]], columns: list[str] | None = None) -> str:
    cols = columns if columns is not None else list(data[0])
    lines = [",".join(cols)] + [",".join(r.get(c, "") for c in cols) for r in data]
    return "\n".join(lines) + "\n"


def write(tmp_path: Path, content: str | bytes, name: str = "traj.csv") -> Path:
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


def run_bounds(config: Path, traj: Path) -> Any:
    return runner.invoke(app, ["bounds", str(config), "--trajectory", str(traj)])


def error_line(result: Any) -> str:
    """Assert the bad-input contract on a CliRunner result; return the stderr line."""
    assert "Traceback" not in result.output, result.output
    assert "Traceback" not in result.stderr, result.stderr
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.stdout == "", result.stdout[:500]
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(PREFIX), lines[0]
    return lines[0]


def check_csv_error(config: Path, traj: Path, expected: Expected) -> str:
    """``iacli bounds config -t traj`` and ``read_trajectory_csv`` both report ``expected``."""
    line = error_line(run_bounds(config, traj))
    message = line[len(PREFIX):]
    if isinstance(expected, str):
        assert message == expected
    else:
        assert expected.fullmatch(message), (message, expected.pattern)
    with pytest.raises(TrajectoryError) as exc_info:
        read_trajectory_csv(traj, JOINTS)
    assert str(exc_info.value) == message
    return message


# --------------------------------------------------------------------------- positive


def test_valid_trajectory_is_accepted(config: Path, tmp_path: Path) -> None:
    traj = write(tmp_path, csv_text(rows()))
    result = run_bounds(config, traj)
    assert result.exit_code == 0, result.output
    assert result.stderr == ""
    lines = result.stdout.splitlines()
    assert lines[0].startswith("time,arm_1_joint/lower,arm_1_joint/upper,arm_1_joint/nominal")
    assert len(lines) == 1 + len(TIMES)


def test_extra_columns_are_ignored(config: Path, tmp_path: Path) -> None:
    data = rows()
    for r in data:
        r["comment"] = "hello"
        r["arm_7_joint/position"] = "not-a-number"
    cols = ["comment", *COLUMNS[:7], "arm_7_joint/position", *COLUMNS[7:]]
    traj = write(tmp_path, csv_text(data, cols))
    result = run_bounds(config, traj)
    assert result.exit_code == 0, result.output
    assert result.stderr == ""
    lines = result.stdout.splitlines()
    assert len(lines) == 1 + len(TIMES)
    assert "comment" not in lines[0]
    assert "arm_7_joint" not in lines[0]
    plain = run_bounds(config, write(tmp_path, csv_text(rows()), "plain.csv"))
    assert plain.exit_code == 0
    assert plain.stdout == result.stdout
    traj_lib = read_trajectory_csv(traj, JOINTS)
    assert traj_lib.q.shape == (len(TIMES), len(JOINTS))


# --------------------------------------------------------------------------- file-level rules


def test_file_not_found(config: Path, tmp_path: Path) -> None:
    traj = tmp_path / "nothere.csv"
    check_csv_error(config, traj, f"{traj}: trajectory file not found")


def test_empty_file(config: Path, tmp_path: Path) -> None:
    traj = write(tmp_path, "")
    check_csv_error(config, traj, f"{traj}: the file is empty")


def test_blank_lines_only(config: Path, tmp_path: Path) -> None:
    traj = write(tmp_path, "\n\n  \n")
    check_csv_error(config, traj, f"{traj}: the file is empty")


def test_header_only(config: Path, tmp_path: Path) -> None:
    traj = write(tmp_path, ",".join(COLUMNS) + "\n")
    check_csv_error(config, traj, f"{traj}: no samples (only a header)")


def test_binary_file(config: Path, tmp_path: Path) -> None:
    traj = write(tmp_path, b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x10\xff\xfe\x00")
    check_csv_error(config, traj,
                    re.compile(re.escape(f"{traj}: not a readable CSV file (") + r"[^\n]+\)"))


def test_garbage_text_file(config: Path, tmp_path: Path) -> None:
    """Valid UTF-8 but not our layout: reported as missing columns, not a crash."""
    traj = write(tmp_path, b"\x00\x01\x02\x03\n\x04\x05\x06\n")
    check_csv_error(config, traj, f"{traj}: missing column(s) time, arm_1_joint/position, "
                    "arm_1_joint/velocity, arm_1_joint/acceleration and 15 more")


def test_directory_instead_of_file(config: Path, tmp_path: Path) -> None:
    traj = tmp_path / "traj.csv"
    traj.mkdir()
    check_csv_error(config, traj,
                    re.compile(re.escape(f"{traj}: not a readable CSV file (") + r"[^\n]+\)"))


# --------------------------------------------------------------------------- column rules


def test_missing_columns_are_listed(config: Path, tmp_path: Path) -> None:
    cols = [c for c in COLUMNS if not c.startswith("arm_6_joint/")]
    traj = write(tmp_path, csv_text(rows(), cols))
    check_csv_error(config, traj, f"{traj}: missing column(s) arm_6_joint/position, "
                    "arm_6_joint/velocity, arm_6_joint/acceleration")


def test_missing_columns_long_list_is_shortened(config: Path, tmp_path: Path) -> None:
    gone = {"time", "arm_1_joint/position", "arm_1_joint/velocity", "arm_1_joint/acceleration",
            "arm_2_joint/position"}
    traj = write(tmp_path, csv_text(rows(), [c for c in COLUMNS if c not in gone]))
    check_csv_error(config, traj, f"{traj}: missing column(s) time, arm_1_joint/position, "
                    "arm_1_joint/velocity, arm_1_joint/acceleration and 1 more")


def test_wrong_separator(config: Path, tmp_path: Path) -> None:
    data = rows()
    text = "\n".join([";".join(COLUMNS)] + [";".join(r[c] for c in COLUMNS) for r in data])
    traj = write(tmp_path, text + "\n")
    check_csv_error(config, traj, f"{traj}: missing column(s) time, arm_1_joint/position, "
                    "arm_1_joint/velocity, arm_1_joint/acceleration and 15 more")


# --------------------------------------------------------------------------- cell rules


def test_non_numeric_cell_names_column_and_row(config: Path, tmp_path: Path) -> None:
    data = rows()
    data[1]["arm_2_joint/velocity"] = "abc"   # second sample = line 3 of the file
    traj = write(tmp_path, csv_text(data))
    check_csv_error(config, traj,
                    f"{traj}: column 'arm_2_joint/velocity', row 3: not a number ('abc')")


def test_empty_cell_names_column_and_row(config: Path, tmp_path: Path) -> None:
    data = rows()
    data[0]["arm_3_joint/acceleration"] = ""
    traj = write(tmp_path, csv_text(data))
    check_csv_error(config, traj,
                    f"{traj}: column 'arm_3_joint/acceleration', row 2: missing or non-finite")


def test_nan_cell_names_column_and_row(config: Path, tmp_path: Path) -> None:
    data = rows()
    data[2]["arm_5_joint/position"] = "NaN"
    traj = write(tmp_path, csv_text(data))
    check_csv_error(config, traj,
                    f"{traj}: column 'arm_5_joint/position', row 4: missing or non-finite")


def test_inf_cell_names_column_and_row(config: Path, tmp_path: Path) -> None:
    data = rows()
    data[1]["time"] = "inf"
    traj = write(tmp_path, csv_text(data))
    check_csv_error(config, traj, f"{traj}: column 'time', row 3: missing or non-finite")


def test_short_row_names_column_and_row(config: Path, tmp_path: Path) -> None:
    data = rows()
    lines = csv_text(data).splitlines()
    lines[2] = ",".join(lines[2].split(",")[:10])   # row 3 stops after arm_3_joint/acceleration
    traj = write(tmp_path, "\n".join(lines) + "\n")
    check_csv_error(config, traj,
                    f"{traj}: column 'arm_4_joint/position', row 3: missing or non-finite")


def test_long_row_is_rejected(config: Path, tmp_path: Path) -> None:
    lines = csv_text(rows()).splitlines()
    lines[2] += ",9.9"   # a 20th field on line 3 (not the first data line)
    traj = write(tmp_path, "\n".join(lines) + "\n")
    check_csv_error(config, traj, re.compile(
        re.escape(f"{traj}: not a readable CSV file (") + r".*line 3.*\)"))


# --------------------------------------------------------------------------- time rule


def test_time_repeated_names_row(config: Path, tmp_path: Path) -> None:
    traj = write(tmp_path, csv_text(rows((0.0, 0.01, 0.01))))
    check_csv_error(config, traj, f"{traj}: column 'time', row 4: time must increase "
                    "strictly (0.01 then 0.01)")


def test_time_decreasing_names_row(config: Path, tmp_path: Path) -> None:
    traj = write(tmp_path, csv_text(rows((0.0, 0.02, 0.01, 0.03))))
    check_csv_error(config, traj, f"{traj}: column 'time', row 4: time must increase "
                    "strictly (0.02 then 0.01)")


# --------------------------------------------------------------------------- known gaps


def test_every_row_one_field_longer_than_header(config: Path, tmp_path: Path) -> None:
    lines = csv_text(rows()).splitlines()
    lines[1:] = [ln + ",0.5" for ln in lines[1:]]
    traj = write(tmp_path, "\n".join(lines) + "\n")
    line = error_line(run_bounds(config, traj))
    assert line.startswith(f"{PREFIX}{traj}: ")
    assert re.search(r"\b(row|line) 2\b", line), line


def test_trailing_comma_on_data_rows(config: Path, tmp_path: Path) -> None:
    lines = csv_text(rows()).splitlines()
    lines[1:] = [ln + "," for ln in lines[1:]]
    traj = write(tmp_path, "\n".join(lines) + "\n")
    result = run_bounds(config, traj)
    if result.exit_code == 0:   # accepting it with the right numbers is fine too
        plain = run_bounds(config, write(tmp_path, csv_text(rows()), "plain.csv"))
        assert result.stdout == plain.stdout
        return
    line = error_line(result)
    assert "arm_6_joint/acceleration" not in line, line
    assert re.search(r"\b(row|line) 2\b", line), line


def test_duplicate_required_column(config: Path, tmp_path: Path) -> None:
    lines = csv_text(rows()).splitlines()
    head = lines[0].split(",")
    lines = [ln + "," + ln.split(",")[1] for ln in lines]
    lines[0] = ",".join(head) + "," + head[1]
    traj = write(tmp_path, "\n".join(lines) + "\n")
    check_csv_error(config, traj, f"{traj}: column(s) {head[1]} appear more than once")


def test_a_robot_log_or_an_envelope_given_as_trajectory_says_what_it_is(
        config: Path, tmp_path: Path) -> None:
    """A detect log (it said "row 2: 37 fields, the header has 1") and detect's own
    envelope.csv given to -t: one line naming what the file is."""
    log = ROOT / "samples" / "lwa4p" / "detect" / "lwa4p_free.csv"
    check_csv_error(config, log, f"{log}: a robot log (position / velocity / effort columns: "
                    "iacli detect reads it), not a trajectory (time, <joint>/position, "
                    "/velocity, /acceleration)")
    out = tmp_path / "rep"
    res = runner.invoke(app, ["detect", str(ROOT / "configs" / "lwa4p_detect.yaml"), str(log),
                              "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.stderr
    env = out / "envelope.csv"
    check_csv_error(config, env, f"{env}: iacli detect's envelope.csv (signal / lower / upper "
                    "columns), not a trajectory (time, <joint>/position, /velocity, "
                    "/acceleration)")
