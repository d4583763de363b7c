"""Generate docs/cli.md from the commands' ``--help`` (``python -m iacli.cli.docs``).

``tests/test_docs.py`` regenerates it and fails when the checked-in file is stale.
"""

from __future__ import annotations

import sys

import typer
from typer.testing import CliRunner

from iacli.cli.main import app


def command_names() -> tuple[str, ...]:
    """The commands of the real app, in ``iacli --help`` order (no list to keep in sync)."""
    group = typer.main.get_command(app)
    assert isinstance(group, typer.core.TyperGroup)
    return tuple(group.list_commands(typer.Context(group)))


def render() -> str:
    runner = CliRunner()
    parts = ["# iacli command line", "",
             "Generated from `--help` by `python -m iacli.cli.docs > docs/cli.md`; "
             "do not edit by hand.", "",
             "Exit codes: 0 success, 1 infeasible at any speed (`scale`) or collision "
             "detected (`detect`), 2 bad input (one line on stderr: "
             "`iacli: error: FILE: key or column: what is wrong`).", ""]
    for args, title in [((), "iacli"), *(((c,), f"iacli {c}") for c in command_names())]:
        result = runner.invoke(app, [*args, "--help"], prog_name="iacli",
                               env={"COLUMNS": "100", "TERM": "dumb"})
        parts += [f"## {title}", "", "```text", result.stdout.rstrip(), "```", ""]
    return "\n".join(parts)


def main() -> None:
    sys.stdout.write(render())


if __name__ == "__main__":
    main()
