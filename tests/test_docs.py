"""Docs that are generated or duplicated are checked here."""

from __future__ import annotations

import re
from pathlib import Path

from iacli.cli.docs import command_names, render

ROOT = Path(__file__).resolve().parents[1]


def test_cli_docs_are_current() -> None:
    """docs/cli.md is generated from --help (python -m iacli.cli.docs > docs/cli.md)."""
    assert (ROOT / "docs" / "cli.md").read_text(encoding="utf-8") == render()


def test_docs_cover_every_command_of_the_app() -> None:
    """The command list comes from the Typer app: README's table and docs/cli.md name each
    command once (a new command fails here until it is documented)."""
    names = command_names()
    assert "bounds" in names and len(set(names)) == len(names)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert sorted(re.findall(r"^\| `iacli (\w+)", readme, re.M)) == sorted(names)
    cli_md = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    assert re.findall(r"^## iacli (\w+)$", cli_md, re.M) == list(names)


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return re.findall(r"```sh\n(.+?)\n```", text)


def test_readme_starts_with_two_commands() -> None:
    cmds = _readme_commands()
    assert len(cmds) >= 2
    install_and_run, run_tests = cmds[0], cmds[1]
    assert "iacli bounds" in install_and_run or "iacli scale" in install_and_run
    assert "pytest" in run_tests


def test_ci_runs_the_readme_test_command() -> None:
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert _readme_commands()[1] in ci


def test_every_config_key_is_documented() -> None:
    from iacli import config

    doc = (ROOT / "docs" / "config.md").read_text(encoding="utf-8")
    keys = [*config.TOP_KEYS, "urdf", "joints", "locked", "gravity", "torque", "current",
            "torque_per_amp", "rotor_inertia", "viscous", "coulomb", "coulomb_extra",
            "zero_velocity_band", "links", "payload", "mass", "com", "inertia", "scale",
            "link", "name", "type", "q0", "qf", "duration", "waypoints", "durations",
            "samples", "dt", "velocity", "acceleration", *config.INERTIA_KEYS,
            "signal", "filter", "topics", "time_source", "merge_gap", "gap_factor", "max_step",
            "max_joint_age", "form", "effort_timing",
            "order", "cutoff_hz", "window_s", "joint_states", "controller"]
    spans = " ".join(re.findall(r"`([^`]+)`", doc))
    missing = [k for k in keys if not re.search(rf"(?<![\w]){k}(?![\w])", spans)]
    assert not missing, missing


def test_every_key_the_parser_accepts_is_documented(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """Keys from the code, not a list: every key the parser allows in a mapping it reads
    (recorded while it parses the shipped configs) appears in docs/config.md."""
    from iacli import config
    from iacli.config import parse

    seen: set[str] = set()
    mapping = parse._Ctx.mapping

    def recording(self, obj, key, allowed=None):  # type: ignore[no-untyped-def]
        seen.update(allowed or ())
        return mapping(self, obj, key, allowed)

    monkeypatch.setattr(parse._Ctx, "mapping", recording)
    for path in sorted((ROOT / "configs").glob("*.yaml")):
        config.load_config(path)
    assert {"robot", "urdf", "detection", "ixx"} <= seen
    doc = (ROOT / "docs" / "config.md").read_text(encoding="utf-8")
    spans = " ".join(re.findall(r"`([^`]+)`", doc))
    missing = sorted(k for k in seen if not re.search(rf"(?<![\w]){k}(?![\w])", spans))
    assert not missing, missing
