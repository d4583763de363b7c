"""Bad configuration input: one test per validation rule.

Every test writes a small bad YAML (or URDF) into ``tmp_path``, runs ``iacli check CONFIG``
through typer's CliRunner and asserts the contract of the README: exit code 2, exactly one
line on stderr starting with ``iacli: error: `` that names the file, the key path and the
reason, nothing on stdout and no traceback. The same message must come out of the library
as :class:`iacli.errors.ConfigError` from :func:`iacli.config.load_config`.

The bad configs are mutations of ``configs/lwa4p_payload.yaml`` (same semantics, but
``robot.urdf`` is an absolute path to the sample URDF, computed from this file's location,
so the YAML can live in ``tmp_path``).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from typer.testing import CliRunner

from iacli.cli.main import app
from iacli.config import load_config
from iacli.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "samples" / "lwa4p" / "lwa4p.urdf"
SAMPLE_CSV = ROOT / "samples" / "lwa4p" / "paper_quintic.csv"
PREFIX = "iacli: error: "
JOINTS = tuple(f"arm_{i}_joint" for i in range(1, 7))

runner = CliRunner()


# --------------------------------------------------------------------------- helpers


def base_config() -> dict[str, Any]:
    """configs/lwa4p_payload.yaml, with robot.urdf made absolute."""
    return {
        "robot": {"urdf": str(URDF), "gravity": [0, 0, -9.81]},
        "limits": {"current": {"all": [-8, 8], "arm_5_joint": [-2, 2],
                               "arm_6_joint": [-2, 2]}},
        "motors": {
            "torque_per_amp": {"all": 6.864, "arm_5_joint": 10.0, "arm_6_joint": 10.0},
            "rotor_inertia": {"all": 0.691, "arm_5_joint": 0.210, "arm_6_joint": 0.210},
        },
        "friction": {
            "viscous": dict(zip(JOINTS, (14.79, 15.70, 18.44, 16.64, 4.09, 2.96), strict=True)),
            "coulomb": dict(zip(JOINTS, (7.95, 7.70, 7.45, 6.01, 1.95, 3.30), strict=True)),
        },
        "uncertainty": {
            "links": {
                "arm_6_link": {
                    "mass": [1.5, 3.0],
                    "com": {"z": [0.0, 0.042]},
                    "inertia": {"scale": [1.0, 2.0]},
                },
            },
        },
    }


def write_yaml(tmp_path: Path, data: Any, name: str = "config.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def write_text(tmp_path: Path, text: str | bytes, name: str = "config.yaml") -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def at(data: dict[str, Any], dotted: str) -> dict[str, Any]:
    """The mapping at ``dotted`` (created if absent)."""
    node = data
    for part in dotted.split("."):
        node = node.setdefault(part, {})
    return node


def set_in(data: dict[str, Any], dotted: str, value: Any) -> None:
    parent, _, last = dotted.rpartition(".")
    (at(data, parent) if parent else data)[last] = value


def del_in(data: dict[str, Any], dotted: str) -> None:
    parent, _, last = dotted.rpartition(".")
    del (at(data, parent) if parent else data)[last]


def error_line(result: Any) -> str:
    """Assert the bad-input contract on a CliRunner result; return the stderr line."""
    assert "Traceback" not in result.output, result.output
    assert "Traceback" not in result.stderr, result.stderr
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.stdout == "", result.stdout
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(PREFIX), lines[0]
    return lines[0]


Expected = str | re.Pattern[str]


def assert_message(message: str, expected: Expected) -> None:
    if isinstance(expected, str):
        assert message == expected
    else:
        assert expected.fullmatch(message), (message, expected.pattern)


def check_config_error(path: Path, expected: Expected) -> str:
    """``iacli check path`` and ``load_config(path)`` both report ``expected``."""
    result = runner.invoke(app, ["check", str(path)])
    line = error_line(result)
    message = line[len(PREFIX):]
    assert_message(message, expected)
    with pytest.raises(ConfigError) as exc_info:
        load_config(path)
    assert str(exc_info.value) == message
    return message


def check_mutation(tmp_path: Path, mutate: Callable[[dict[str, Any]], None], key: str,
                   reason: str) -> None:
    data = base_config()
    mutate(data)
    path = write_yaml(tmp_path, data)
    check_config_error(path, f"{path}: {key}: {reason}")


# --------------------------------------------------------------------------- sanity


def test_base_config_is_valid(tmp_path: Path) -> None:
    """The config every bad one is derived from passes `iacli check` (else the tests lie)."""
    path = write_yaml(tmp_path, base_config())
    result = runner.invoke(app, ["check", str(path)])
    assert result.exit_code == 0, result.output
    assert result.stderr == ""
    cfg = load_config(path)
    assert cfg.joints == JOINTS


# --------------------------------------------------------------------------- key rules


def _lock_joint_6(d: dict[str, Any]) -> None:
    d["robot"]["joints"] = list(JOINTS[:5])
    d["robot"]["locked"] = {"arm_6_joint": 0.0}


def _payload(**kw: Any) -> Callable[[dict[str, Any]], None]:
    return lambda d: set_in(d, "uncertainty.payload", dict(kw))


MUTATIONS = [
    # unknown keys, at every level
    pytest.param(
        lambda d: set_in(d, "colour", "red"), "colour",
        "unknown key (allowed: robot, limits, motors, friction, disturbance, "
        "acceleration_error, velocity_error, uncertainty, trajectory, detection)",
        id="unknown-top-level-key"),
    pytest.param(
        lambda d: set_in(d, "detection.signal", "voltage"), "detection.signal",
        "expected one of torque, current, got 'voltage'", id="detection-signal"),
    pytest.param(
        lambda d: set_in(d, "detection.filter", {"type": "kalman"}), "detection.filter.type",
        "expected one of lowpass, butterworth, moving_average, none, got 'kalman'",
        id="detection-filter-type"),
    pytest.param(
        lambda d: set_in(d, "detection.filter", {"type": "lowpass", "cutoff_hz": 0}),
        "detection.filter.cutoff_hz", "must be > 0, got 0", id="detection-cutoff"),
    pytest.param(
        lambda d: set_in(d, "detection.filter", {"type": "butterworth", "order": 9}),
        "detection.filter.order", "expected an integer 1..8, got 9", id="detection-order"),
    pytest.param(
        lambda d: set_in(d, "detection.filter", {"type": "moving_average"}),
        "detection.filter.window_s", "missing (needed by type moving_average)",
        id="detection-window"),
    pytest.param(
        lambda d: set_in(d, "detection.merge_gap", -1), "detection.merge_gap",
        "must be >= 0 s, got -1", id="detection-merge-gap"),
    pytest.param(
        lambda d: set_in(d, "detection.topics", {"joint_states": 3}),
        "detection.topics.joint_states", "expected a topic name, got 3",
        id="detection-topic"),
    pytest.param(
        lambda d: set_in(d, "detection.max_joint_age", 0), "detection.max_joint_age",
        "must be > 0, got 0", id="detection-max-joint-age"),
    pytest.param(
        lambda d: set_in(d, "detection.time_source", "wall"), "detection.time_source",
        "expected one of header, log, got 'wall'", id="detection-time-source"),
    pytest.param(
        lambda d: set_in(d, "robot.foo", 1), "robot.foo",
        "unknown key (allowed: urdf, joints, locked, gravity)",
        id="unknown-key-robot"),
    pytest.param(
        lambda d: set_in(d, "friction.static", {"all": 1.0}), "friction.static",
        "unknown key (allowed: viscous, coulomb, coulomb_extra, zero_velocity_band)",
        id="unknown-key-friction"),
    pytest.param(
        lambda d: set_in(d, "uncertainty.links.arm_6_link.colour", "red"),
        "uncertainty.links.arm_6_link.colour",
        "unknown key (allowed: mass, com, inertia)",
        id="unknown-key-link-uncertainty"),
    pytest.param(
        lambda d: set_in(d, "uncertainty.links.arm_6_link.com.w", 0.1),
        "uncertainty.links.arm_6_link.com.w",
        "unknown key (allowed: x, y, z)",
        id="unknown-key-com"),
    pytest.param(
        _payload(link="arm_6_link", mass=1.0, colour="red"), "uncertainty.payload.colour",
        "unknown key (allowed: name, link, mass, com, inertia)",
        id="unknown-key-payload"),
    pytest.param(
        lambda d: set_in(d, "uncertainty.payload", [
            {"name": "tool", "link": "arm_6_link", "mass": 1.0},
            {"name": "tool", "link": "arm_4_link", "mass": 1.0}]),
        "uncertainty.payload[1].name", "payload name 'tool' is used twice",
        id="payload-name-twice"),
    pytest.param(
        _payload(name="arm_3_link", link="arm_6_link", mass=1.0), "uncertainty.payload.name",
        "payload name 'arm_3_link' is a link of lwa4p.urdf: choose another name",
        id="payload-named-like-a-link"),
    pytest.param(
        lambda d: set_in(d, "limits.voltage", {"all": [-48, 48]}), "limits.voltage",
        "unknown key (allowed: torque, current, velocity, acceleration)",
        id="unknown-key-limits"),
    # joints in per-joint maps
    pytest.param(
        lambda d: set_in(d, "friction.viscous.arm_7_joint", 1.0),
        "friction.viscous.arm_7_joint",
        "unknown joint 'arm_7_joint' (not in lwa4p.urdf)",
        id="per-joint-map-unknown-joint"),
    pytest.param(
        _lock_joint_6, "limits.current.arm_6_joint",
        "joint 'arm_6_joint' is not actuated (not in robot.joints)",
        id="per-joint-map-locked-joint"),
    pytest.param(
        lambda d: set_in(d, "friction.coulomb.arm_tool0_joint", 1.0),
        "friction.coulomb.arm_tool0_joint",
        "joint 'arm_tool0_joint' is not actuated (not in robot.joints)",
        id="per-joint-map-fixed-joint"),
    pytest.param(
        lambda d: set_in(d, "limits.current", {"arm_1_joint": [-8, 8]}), "limits.current",
        "no value for joint(s) arm_2_joint, arm_3_joint, arm_4_joint, arm_5_joint, "
        "arm_6_joint (add them or `all:`)",
        id="per-joint-map-missing-joints"),
    pytest.param(
        lambda d: set_in(d, "friction.viscous", 3.0), "friction.viscous",
        "expected a mapping, got float",
        id="per-joint-map-not-a-mapping"),
    # links and payloads
    pytest.param(
        lambda d: set_in(d, "uncertainty.links.arm_7_link", {"mass": [1, 2]}),
        "uncertainty.links.arm_7_link",
        "unknown link 'arm_7_link' (not in lwa4p.urdf)",
        id="unknown-uncertainty-link"),
    pytest.param(
        _payload(link="gripper", mass=1.0), "uncertainty.payload.link",
        "unknown link 'gripper' (not in lwa4p.urdf)",
        id="payload-unknown-link"),
    pytest.param(
        _payload(mass=1.0), "uncertainty.payload.link",
        "missing (the URDF link the payload is fixed to)",
        id="payload-without-link"),
    pytest.param(
        _payload(link="arm_6_link"), "uncertainty.payload.mass", "missing",
        id="payload-without-mass"),
    pytest.param(
        lambda d: set_in(d, "uncertainty.payload",
                         [{"link": "arm_6_link", "mass": 1.0}, {"link": "arm_6_link"}]),
        "uncertainty.payload[1].mass", "missing",
        id="payload-list-without-mass"),
    # intervals
    pytest.param(
        lambda d: set_in(d, "uncertainty.links.arm_6_link.mass", [3.0, 1.5]),
        "uncertainty.links.arm_6_link.mass", "lo > hi (3 > 1.5)",
        id="interval-lo-greater-than-hi"),
    pytest.param(
        lambda d: set_in(d, "uncertainty.links.arm_6_link.mass", [1.0, 2.0, 3.0]),
        "uncertainty.links.arm_6_link.mass", "expected a number or [lo, hi], got a list of 3",
        id="interval-list-of-3"),
    pytest.param(
        lambda d: set_in(d, "motors.rotor_inertia.all", "heavy"), "motors.rotor_inertia.all",
        "expected a number or [lo, hi], got 'heavy'",
        id="string-instead-of-number"),
    pytest.param(
        lambda d: set_in(d, "uncertainty.links.arm_6_link.mass", [1.5, "3 kg"]),
        "uncertainty.links.arm_6_link.mass", "expected a number, got '3 kg'",
        id="string-inside-interval"),
    pytest.param(
        lambda d: set_in(d, "friction.coulomb.arm_1_joint", True), "friction.coulomb.arm_1_joint",
        "expected a number or [lo, hi], got True",
        id="bool-instead-of-number"),
    pytest.param(
        lambda d: set_in(d, "robot.gravity", [0, 0, "down"]), "robot.gravity",
        "expected a number, got 'down'",
        id="string-in-gravity"),
    pytest.param(
        lambda d: set_in(d, "robot.gravity", [0, -9.81]), "robot.gravity",
        "expected [gx, gy, gz] in m/s^2",
        id="gravity-not-3-numbers"),
    # signs and finiteness
    pytest.param(
        lambda d: set_in(d, "uncertainty.links.arm_6_link.mass", [-1.0, 3.0]),
        "uncertainty.links.arm_6_link.mass", "negative mass, got [-1, 3]",
        id="negative-link-mass"),
    pytest.param(
        lambda d: set_in(d, "uncertainty.links.arm_6_link.mass", {"scale": [-1.0, 2.0]}),
        "uncertainty.links.arm_6_link.mass.scale", "scale must be >= 0, got [-1, 2]",
        id="negative-link-mass-scale"),
    pytest.param(
        _payload(link="arm_6_link", mass=-0.5), "uncertainty.payload.mass",
        "negative mass, got -0.5",
        id="negative-payload-mass"),
    pytest.param(
        lambda d: set_in(d, "friction.coulomb.arm_2_joint", -7.7), "friction.coulomb.arm_2_joint",
        "must be >= 0, got -7.7",
        id="negative-coulomb-friction"),
    pytest.param(
        lambda d: set_in(d, "friction.viscous.arm_4_joint", [-1.0, 16.64]),
        "friction.viscous.arm_4_joint", "must be >= 0, got [-1, 16.64]",
        id="negative-viscous-friction"),
    pytest.param(
        lambda d: set_in(d, "motors.rotor_inertia.all", -0.1), "motors.rotor_inertia.arm_1_joint",
        "must be >= 0, got -0.1",
        id="negative-rotor-inertia"),
    pytest.param(
        lambda d: set_in(d, "friction.viscous.arm_1_joint", float("inf")),
        "friction.viscous.arm_1_joint", "must be finite, got inf",
        id="non-finite-inf"),
    pytest.param(
        lambda d: set_in(d, "disturbance", {"all": [float("-inf"), 0.0]}), "disturbance.all",
        "must be finite, got -inf",
        id="non-finite-minus-inf-in-interval"),
    pytest.param(
        lambda d: set_in(d, "uncertainty.links.arm_6_link.com.z", float("nan")),
        "uncertainty.links.arm_6_link.com.z", "must be finite, got nan",
        id="non-finite-nan"),
    pytest.param(
        lambda d: set_in(d, "robot.gravity", [0, 0, float("inf")]), "robot.gravity",
        "must be finite, got inf",
        id="non-finite-gravity"),
    # inertia
    pytest.param(
        lambda d: set_in(d, "uncertainty.links.arm_6_link.inertia",
                         {"scale": [1.0, 2.0], "ixx": 0.002}),
        "uncertainty.links.arm_6_link.inertia",
        "give either scale or absolute entries, not both",
        id="inertia-scale-and-entries"),
    pytest.param(
        lambda d: set_in(d, "uncertainty.links.arm_6_link.inertia", {"scale": [-1.0, 2.0]}),
        "uncertainty.links.arm_6_link.inertia.scale", "scale must be >= 0, got [-1, 2]",
        id="inertia-negative-scale"),
    pytest.param(
        lambda d: set_in(d, "uncertainty.links.arm_6_link.inertia", {"ixy": 0.1, "jxx": 0.1}),
        "uncertainty.links.arm_6_link.inertia.jxx",
        "unknown key (allowed: scale, ixx, ixy, iyy, ixz, iyz, izz)",
        id="inertia-unknown-entry"),
    # motors and limits
    pytest.param(
        lambda d: del_in(d, "motors.torque_per_amp"), "motors.torque_per_amp",
        "missing, needed by limits.current",
        id="current-limits-without-torque-per-amp"),
    pytest.param(
        lambda d: set_in(d, "motors.torque_per_amp.arm_5_joint", 0),
        "motors.torque_per_amp.arm_5_joint",
        "must be > 0, got 0",
        id="torque-per-amp-zero"),
    pytest.param(
        lambda d: set_in(d, "motors.torque_per_amp.all", [-1.0, 6.864]),
        "motors.torque_per_amp.arm_1_joint", "must be > 0, got [-1, 6.864]",
        id="torque-per-amp-negative"),
    pytest.param(
        lambda d: set_in(d, "limits.current.arm_5_joint", [2, 2]), "limits.current.arm_5_joint",
        "expected [lower, upper] with lower < upper, got 2",
        id="limit-lower-equals-upper"),
    pytest.param(
        lambda d: set_in(d, "limits.torque", {"all": 64}), "limits.torque.arm_1_joint",
        "expected [lower, upper] with lower < upper, got 64",
        id="limit-single-number"),
    # robot.joints and robot.locked
    pytest.param(
        lambda d: set_in(d, "robot.joints", ["arm_1_joint", "arm_9_joint"]), "robot.joints[1]",
        "unknown joint 'arm_9_joint' (not in lwa4p.urdf)",
        id="robot-joints-unknown-joint"),
    pytest.param(
        lambda d: set_in(d, "robot.joints", ["arm_tool0_joint"]), "robot.joints[0]",
        "joint 'arm_tool0_joint' is fixed, not movable",
        id="robot-joints-fixed-joint"),
    pytest.param(
        lambda d: set_in(d, "robot.joints", [*JOINTS, "arm_1_joint"]), "robot.joints",
        "a joint is listed twice",
        id="robot-joints-duplicate"),
    pytest.param(
        lambda d: set_in(d, "robot.joints", []), "robot.joints",
        "expected a non-empty list of joint names",
        id="robot-joints-empty"),
    pytest.param(
        lambda d: set_in(d, "robot.locked", {"arm_1_joint": 0.0}), "robot.locked.arm_1_joint",
        "joint is actuated (listed in robot.joints)",
        id="robot-locked-actuated-joint"),
    pytest.param(
        lambda d: set_in(d, "robot.locked", {"arm_9_joint": 0.0}), "robot.locked.arm_9_joint",
        "unknown joint 'arm_9_joint'",
        id="robot-locked-unknown-joint"),
    pytest.param(
        lambda d: (_lock_joint_6(d), set_in(d, "robot.locked.arm_6_joint", "up")),
        "robot.locked.arm_6_joint", "expected a number, got 'up'",
        id="robot-locked-position-not-a-number"),
    # robot.urdf
    pytest.param(
        lambda d: del_in(d, "robot.urdf"), "robot.urdf",
        "missing (path to the URDF, relative to this file)",
        id="missing-robot-urdf"),
    pytest.param(
        lambda d: set_in(d, "robot", "lwa4p.urdf"), "robot", "expected a mapping, got str",
        id="robot-not-a-mapping"),
]


@pytest.mark.parametrize(("mutate", "key", "reason"), MUTATIONS)
def test_bad_config_value(tmp_path: Path, mutate: Callable[[dict[str, Any]], None], key: str,
                          reason: str) -> None:
    check_mutation(tmp_path, mutate, key, reason)


# --------------------------------------------------------------------------- file-level rules


def test_config_file_not_found(tmp_path: Path) -> None:
    path = tmp_path / "nothere.yaml"
    check_config_error(path, f"{path}: config file not found")


def test_empty_yaml_file(tmp_path: Path) -> None:
    path = write_text(tmp_path, "")
    check_config_error(path, f"{path}: the file is empty")


def test_yaml_file_with_only_comments(tmp_path: Path) -> None:
    path = write_text(tmp_path, "# nothing here yet\n\n")
    check_config_error(path, f"{path}: the file is empty")


def test_yaml_top_level_not_a_mapping(tmp_path: Path) -> None:
    path = write_text(tmp_path, "- robot\n- limits\n")
    check_config_error(path, f"{path}: expected a mapping, got list")


def test_invalid_yaml_syntax_names_the_line(tmp_path: Path) -> None:
    text = f"robot:\n  urdf: {URDF}\n limits: {{current: {{all: [-8, 8]}}}}\n"
    path = write_text(tmp_path, text)
    check_config_error(path, re.compile(re.escape(f"{path}: line 3: ") + r"\S.*"))


def test_invalid_yaml_unclosed_bracket_names_the_line(tmp_path: Path) -> None:
    text = f"robot:\n  urdf: {URDF}\nlimits:\n  current: {{all: [-8, 8}}\nmotors: {{}}\n"
    path = write_text(tmp_path, text)
    check_config_error(path, re.compile(re.escape(f"{path}: line 4: ") + r"\S.*"))


def test_duplicate_key_is_an_error(tmp_path: Path) -> None:
    """The last of two equal keys used to win silently (a second disturbance widened the
    envelope 50x)."""
    text = (f"robot:\n  urdf: {URDF}\ndisturbance: {{all: [-1, 1]}}\n"
            "disturbance: {all: [-50, 50]}\n")
    path = write_text(tmp_path, text)
    check_config_error(path, f"{path}: line 4: duplicate key 'disturbance' (first at line 3)")


def test_nested_duplicate_key_is_an_error(tmp_path: Path) -> None:
    text = (f"robot:\n  urdf: {URDF}\nfriction:\n  viscous: {{all: 1}}\n  coulomb: {{all: 1}}\n"
            "  viscous: {all: 2}\n")
    path = write_text(tmp_path, text)
    check_config_error(path, f"{path}: line 6: duplicate key 'viscous' (first at line 4)")


@pytest.mark.parametrize("text,expect", [
    ("a: &x [1, 2]\nb: *x\n", "line 2: YAML aliases"),
    # a billion-laughs document: refused at the first alias, no expansion at all
    ("a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
     "c: [*b, *b, *b, *b, *b, *b, *b, *b, *b]\n", "line 2: YAML aliases"),
    ("a: " + "[" * 5000 + "]" * 5000 + "\n", "line 1: nested deeper than 64 levels"),
])
def test_aliases_and_deep_nesting_refused(tmp_path: Path, text: str, expect: str) -> None:
    path = write_text(tmp_path, text)
    check_config_error(path, re.compile(re.escape(f"{path}: {expect}") + r".*"))


@pytest.mark.parametrize("text,expect", [
    ("a: !!map [1]\n", "line 1: expected a mapping node"),
    ("robot: 2019-13-01\n", "invalid YAML value (month must be in 1..12)"),
    ("a: !!int zz\n", "invalid YAML value (invalid literal for int()"),
    ("a: " + "x" * 1_100_000 + "\n", "1100004 bytes: not a config (at most 1 MB)"),
])
def test_values_no_tag_can_build_and_huge_files(tmp_path: Path, text: str, expect: str
                                                ) -> None:
    """Scalars their tag cannot construct and files far too big for a config: one line,
    exit 2 (they were exit 3, or minutes of parsing)."""
    path = write_text(tmp_path, text)
    check_config_error(path, re.compile(re.escape(f"{path}: {expect}") + r".*"))


def test_config_not_utf8(tmp_path: Path) -> None:
    path = write_text(tmp_path, b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    check_config_error(path, re.compile(re.escape(f"{path}: cannot read config (") + r".+\)"))


# --------------------------------------------------------------------------- URDF rules


def _config_with_urdf(tmp_path: Path, urdf_text: str | None) -> tuple[Path, Path]:
    """A valid config whose robot.urdf is ``robot.urdf`` next to it (relative path)."""
    urdf = tmp_path / "robot.urdf"
    if urdf_text is not None:
        urdf.write_text(urdf_text, encoding="utf-8")
    data = base_config()
    data["robot"]["urdf"] = "robot.urdf"
    return write_yaml(tmp_path, data), urdf.resolve()


def _sample_urdf(old: str, new: str) -> str:
    text = URDF.read_text(encoding="utf-8")
    assert text.count(old) == 1, old
    return text.replace(old, new)


def test_urdf_file_not_found(tmp_path: Path) -> None:
    cfg, urdf = _config_with_urdf(tmp_path, None)
    check_config_error(cfg, f"{cfg}: robot.urdf: {urdf}: URDF file not found")


def test_urdf_floating_joint(tmp_path: Path) -> None:
    cfg, urdf = _config_with_urdf(tmp_path, _sample_urdf(
        '<joint name="arm_1_joint" type="revolute">', '<joint name="arm_1_joint" type="floating">'))
    check_config_error(cfg, f"{cfg}: robot.urdf: {urdf}: joint 'arm_1_joint' is floating: iacli "
                       "supports fixed-base chains only (revolute, continuous, prismatic and "
                       "fixed joints)")


def test_urdf_planar_joint(tmp_path: Path) -> None:
    cfg, urdf = _config_with_urdf(tmp_path, _sample_urdf(
        '<joint name="arm_3_joint" type="revolute">', '<joint name="arm_3_joint" type="planar">'))
    check_config_error(cfg, f"{cfg}: robot.urdf: {urdf}: joint 'arm_3_joint' is planar: iacli "
                       "supports fixed-base chains only (revolute, continuous, prismatic and "
                       "fixed joints)")


def _mimic_config(tmp_path: Path, mimic: str, robot: dict[str, Any]) -> Path:
    urdf = tmp_path / "robot.urdf"
    urdf.write_text(_sample_urdf('<joint name="arm_6_joint" type="revolute">',
                                 '<joint name="arm_6_joint" type="revolute">\n    ' + mimic))
    data = base_config()
    data["robot"] = {"urdf": "robot.urdf", **robot}
    data.pop("friction")
    data["motors"] = {"torque_per_amp": {"all": 6.864}, "rotor_inertia": {"all": 0.691}}
    data["limits"] = {"current": {"all": [-8, 8]}}
    data.pop("uncertainty")
    return write_yaml(tmp_path, data)


def test_urdf_mimic_joint_follows_its_leader(tmp_path: Path) -> None:
    """A mimic joint is locked where its leader's lock puts it (multiplier x leader +
    offset)."""
    cfg = load_config(_mimic_config(
        tmp_path, '<mimic joint="arm_5_joint" multiplier="-2" offset="0.1"/>',
        {"joints": list(JOINTS[:4]), "locked": {"arm_5_joint": 0.3}}))
    assert dict(cfg.robot.locked) == pytest.approx({"arm_5_joint": 0.3, "arm_6_joint": -0.5})
    # the default joints leave out the mimic joint and its leader (a gripper's fingers)
    cfg2 = load_config(_mimic_config(tmp_path, '<mimic joint="arm_5_joint"/>', {}))
    assert cfg2.joints == JOINTS[:4]
    assert dict(cfg2.robot.locked) == {"arm_5_joint": 0.0, "arm_6_joint": 0.0}


@pytest.mark.parametrize("robot,expect", [
    ({"joints": list(JOINTS)}, "robot: joint 'arm_6_joint' mimics 'arm_5_joint': a mimic "
     "joint follows its leader and cannot be actuated (actuate 'arm_5_joint', leave "
     "'arm_6_joint' out)"),
    ({"joints": list(JOINTS[:5])}, "robot: joint 'arm_6_joint' mimics the actuated joint "
     "'arm_5_joint': one actuator driving two joints is not supported; lock 'arm_5_joint' "
     "too"),
    ({"joints": list(JOINTS[:4]), "locked": {"arm_6_joint": 0.2}}, "robot: joint "
     "'arm_6_joint' follows 'arm_5_joint' (mimic): lock 'arm_5_joint' instead"),
])
def test_urdf_mimic_joint_misuse(tmp_path: Path, robot: dict[str, Any], expect: str) -> None:
    cfg = _mimic_config(tmp_path, '<mimic joint="arm_5_joint"/>', robot)
    check_config_error(cfg, f"{cfg}: {expect}")


def test_urdf_mimic_of_a_fixed_joint(tmp_path: Path) -> None:
    cfg, urdf = _config_with_urdf(tmp_path, _sample_urdf(
        '<joint name="arm_6_joint" type="revolute">',
        '<joint name="arm_6_joint" type="revolute">\n    <mimic joint="nope"/>'))
    check_config_error(cfg, f"{cfg}: robot.urdf: {urdf}: joint 'arm_6_joint' mimics 'nope', "
                       "which is not a movable joint of its own")


def test_urdf_link_with_two_parents(tmp_path: Path) -> None:
    loop = ('  <joint name="loop_joint" type="revolute">\n'
            '    <parent link="arm_1_link"/>\n    <child link="arm_3_link"/>\n'
            '    <axis xyz="0 0 1"/>\n'
            '    <limit lower="-1" upper="1" velocity="1" effort="1"/>\n  </joint>\n</robot>')
    cfg, urdf = _config_with_urdf(tmp_path, _sample_urdf("</robot>", loop))
    check_config_error(cfg, f"{cfg}: robot.urdf: {urdf}: link 'arm_3_link' has two parent "
                       "joints ('arm_3_joint', 'loop_joint'): kinematic loops are not supported")


def test_urdf_invalid_xml(tmp_path: Path) -> None:
    cfg, urdf = _config_with_urdf(tmp_path, '<robot name="broken">\n  <link name="a">\n</robot>\n')
    check_config_error(cfg, re.compile(
        re.escape(f"{cfg}: robot.urdf: {urdf}: not a valid XML/URDF file (")
        + r"[^()]*line 3, column \d+\)"))


def test_urdf_not_a_robot(tmp_path: Path) -> None:
    cfg, urdf = _config_with_urdf(tmp_path, "<html><body/></html>\n")
    check_config_error(cfg, f"{cfg}: robot.urdf: {urdf}: root element is <html>, "
                       "expected <robot>")


# --------------------------------------------------------------------------- bounds --unit current


def test_bounds_unit_current_without_torque_per_amp(tmp_path: Path) -> None:
    data = base_config()
    del data["limits"]
    del data["motors"]["torque_per_amp"]
    path = write_yaml(tmp_path, data)
    expected = f"{path}: motors.torque_per_amp: missing, needed for --unit current"
    result = runner.invoke(app, ["bounds", str(path), "--trajectory", str(SAMPLE_CSV),
                                 "--unit", "current"])
    line = error_line(result)
    assert line == PREFIX + expected
    assert "motors.torque_per_amp" in line
    cfg = load_config(path)  # the config itself is valid; only --unit current needs it
    with pytest.raises(ConfigError) as exc_info:
        cfg.require_torque_per_amp("--unit current")
    assert str(exc_info.value) == expected


# --------------------------------------------------------------------------- known gaps


def test_robot_joints_entry_not_a_string(tmp_path: Path) -> None:
    data = base_config()
    data["robot"]["joints"] = [["arm_1_joint", "arm_2_joint"]]
    path = write_yaml(tmp_path, data)
    result = runner.invoke(app, ["check", str(path)])
    line = error_line(result)
    assert line.startswith(f"{PREFIX}{path}: robot.joints[0]: ")


def test_integer_too_large_for_a_float(tmp_path: Path) -> None:
    data = base_config()
    data["friction"]["viscous"]["arm_1_joint"] = 10**400
    path = write_yaml(tmp_path, data)
    result = runner.invoke(app, ["check", str(path)])
    line = error_line(result)
    assert line.startswith(f"{PREFIX}{path}: friction.viscous.arm_1_joint: ")


def test_yaml_non_printable_character_names_the_line(tmp_path: Path) -> None:
    path = write_text(tmp_path, f"robot:\n  urdf: {URDF}\n  gravity: [0, 0, \x07-9.81]\n")
    check_config_error(path, re.compile(re.escape(f"{path}: line 3: ") + r"\S.*"))


def test_exponent_without_dot_is_a_number(tmp_path: Path) -> None:
    """YAML 1.1 loads 1e-3 as a string; iacli reads it as the number users meant."""
    from iacli.config import load_config

    data = base_config()
    data["friction"]["viscous"]["arm_1_joint"] = "1e-3"
    cfg = load_config(write_yaml(tmp_path, data))
    assert cfg.terms.viscous[0].lo == 1e-3


def test_urdf_not_a_string(tmp_path: Path) -> None:
    data = base_config()
    data["robot"]["urdf"] = 42
    path = write_yaml(tmp_path, data)
    check_config_error(path, f"{path}: robot.urdf: expected a file path, got 42")


def test_locking_a_fixed_joint(tmp_path: Path) -> None:
    data = base_config()
    data["robot"]["locked"] = {"arm_tool0_joint": 0.0}
    path = write_yaml(tmp_path, data)
    check_config_error(path, f"{path}: robot.locked.arm_tool0_joint: joint 'arm_tool0_joint' "
                             "is fixed, not movable: nothing to lock")
