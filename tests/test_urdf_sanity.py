"""URDF sanity (issue 15): a body no rigid body can be, a zero joint axis, an uncertainty
that scales nothing. Where it breaks the box: exit 2, one line naming the file, the link
or joint and the value; where the URDF is merely odd (several published URDFs, none of
example-robot-data's arms): a warning, and the model is used as given."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from robots import write_config
from test_config_errors import PREFIX, URDF, base_config, runner

from iacli import load_config, torque_envelope
from iacli.cli.main import app
from iacli.dynamics.model import build_model
from iacli.dynamics.urdf import UrdfInertial, inertial_problem
from iacli.errors import ModelError

ARM6 = '<inertia ixx="0.00186" ixy="0" ixz="0" iyy="0.00176" iyz="0" izz="0.00063"/>'
ARM3 = '<inertia ixx="0.01531" ixy="0" ixz="0" iyy="0.00973" iyz="0.00576" izz="0.01158"/>'


def _setup(tmp: Path, old: str, new: str, cfg: dict[str, Any] | None = None) -> Path:
    text = URDF.read_text()
    assert old in text
    (tmp / "robot.urdf").write_text(text.replace(old, new))
    data = cfg or base_config()
    data["robot"]["urdf"] = str(tmp / "robot.urdf")
    return write_config(tmp, data)


def _exit2(path: Path, *needles: str) -> str:
    res = runner.invoke(app, ["check", str(path)])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(PREFIX), res.stderr
    assert "Traceback" not in res.output
    for s in ("robot.urdf", *needles):
        assert s in lines[0], (s, lines[0])
    return lines[0]


def test_inertial_problem_rules() -> None:
    def ine(ic: list[list[float]]) -> UrdfInertial:
        return UrdfInertial(1.0, np.zeros(3), np.array(ic, float))

    assert inertial_problem(ine([[1, 0, 0], [0, 1, 0], [0, 0, 1]])) is None
    assert inertial_problem(ine([[1, 0, 0], [0, 1, 0], [0, 0, 2]])) is None     # a thin disc
    assert inertial_problem(ine([[0, 0, 0], [0, 0, 0], [0, 0, 0]])) is None     # point mass
    assert inertial_problem(ine([[1e-30, 0, 0], [0, 0, 0], [0, 0, -1e-30]])) is None
    assert "positive semi-definite" in str(
        inertial_problem(ine([[-1, 0, 0], [0, 1, 0], [0, 0, 1]])))      # a negative ixx
    assert "positive semi-definite" in str(
        inertial_problem(ine([[1, 2, 0], [2, 1, 0], [0, 0, 1]])))
    assert "triangle" in str(inertial_problem(ine([[1, 0, 0], [0, 1, 0], [0, 0, 2.1]])))
    # rounding as printed in URDFs passes
    assert inertial_problem(ine([[1, 0, 0], [0, 1, 0], [0, 0, 2 + 1e-7]])) is None


@pytest.mark.parametrize("new, needle", [
    ('<inertia ixx="-0.00186" ixy="0" ixz="0" iyy="0.00176" iyz="0" izz="0.00063"/>',
     "not positive semi-definite"),
    ('<inertia ixx="0.00186" ixy="0.003" ixz="0" iyy="0.00176" iyz="0" izz="0.00063"/>',
     "not positive semi-definite"),
    ('<inertia ixx="0.00186" ixy="0" ixz="0" iyy="0.00176" iyz="0" izz="0.00463"/>',
     "triangle inequality"),
])
def test_impossible_inertia_scaled_by_the_box_is_exit_2(tmp_path: Path, new: str,
                                                         needle: str) -> None:
    """configs/lwa4p_payload.yaml scales arm_6_link's inertia: a box of impossible bodies."""
    line = _exit2(_setup(tmp_path, ARM6, new), "arm_6_link", needle,
                  "uncertainty.links.arm_6_link.inertia")
    with pytest.raises(ModelError, match="arm_6_link"):
        build_model(load_config(tmp_path / "cfg.yaml"))
    assert len(line) < 400


def test_impossible_inertia_of_a_certain_link_warns_and_is_used(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    bad = ('<inertia ixx="0.01531" ixy="0" ixz="0" iyy="0.00973" iyz="0" '
           'izz="0.03158"/>')
    cfg = load_config(_setup(tmp_path, ARM3, bad))
    with caplog.at_level(logging.WARNING):
        model = build_model(cfg)
    msgs = [r.getMessage() for r in caplog.records if "arm_3_link" in r.getMessage()]
    assert msgs and "triangle inequality" in msgs[0] and "used as given" in msgs[0]
    env = torque_envelope(model, np.zeros((1, 6)), np.zeros((1, 6)), np.ones((1, 6)))
    assert np.all(env.lower <= env.upper)


@pytest.mark.parametrize("axis", ["0 0 0", "0 0 1e-200"])
def test_zero_axis_is_exit_2(tmp_path: Path, axis: str) -> None:
    text = URDF.read_text()
    first = text.index('<axis xyz="0 0 1"/>')
    (tmp_path / "robot.urdf").write_text(text[:first] + f'<axis xyz="{axis}"/>'
                                         + text[first + len('<axis xyz="0 0 1"/>'):])
    data = base_config()
    data["robot"]["urdf"] = str(tmp_path / "robot.urdf")
    _exit2(write_config(tmp_path, data), "joint 'arm_1_joint'", "non-zero axis")


def test_impossible_inertia_not_scaled_by_the_box_warns(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """An uncertainty entry without an inertia scale (mass only: the inertia is the
    URDF's, a point scale of 1) keeps the URDF body: a warning, not an error."""
    bad = ('<inertia ixx="0.01531" ixy="0" ixz="0" iyy="0.00973" iyz="0" '
           'izz="0.03158"/>')
    data = base_config()
    data["uncertainty"]["links"]["arm_3_link"] = {"mass": [3.5, 4.0]}
    cfg = load_config(_setup(tmp_path, ARM3, bad, data))
    with caplog.at_level(logging.WARNING):
        build_model(cfg)
    assert any("arm_3_link" in r.getMessage() and "used as given" in r.getMessage()
               for r in caplog.records)


def test_mass_scale_of_a_link_without_inertial_is_exit_2(tmp_path: Path) -> None:
    text = URDF.read_text()
    a = text.index('<link name="arm_6_link">')
    b = text.index("</link>", a)
    (tmp_path / "robot.urdf").write_text(text[:a] + '<link name="arm_6_link">'
                                         + text[b:])
    data = base_config()
    data["robot"]["urdf"] = str(tmp_path / "robot.urdf")
    data["uncertainty"]["links"]["arm_6_link"] = {"mass": {"scale": [0.8, 1.2]},
                                                  "com": {"z": [0.0, 0.04]}}
    _exit2(write_config(tmp_path, data), "uncertainty.links.arm_6_link:", "0 kg")
    # an inertia scale of the missing inertial is a scale of 0
    data["uncertainty"]["links"]["arm_6_link"] = {"mass": [0.5, 1.0],
                                                  "inertia": {"scale": [0.8, 1.2]}}
    _exit2(write_config(tmp_path, data), "uncertainty.links.arm_6_link.inertia",
           "inertia of 0")
    # an absolute mass on the same link is a body of its own: accepted
    data["uncertainty"]["links"]["arm_6_link"] = {"mass": [0.5, 1.0],
                                                  "com": {"z": [0.0, 0.04]}}
    build_model(load_config(write_config(tmp_path, data)))


def test_inertia_scale_of_a_zero_inertia_is_exit_2(tmp_path: Path) -> None:
    zero = '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'
    _exit2(_setup(tmp_path, ARM6, zero), "uncertainty.links.arm_6_link.inertia",
           "inertia of 0")
