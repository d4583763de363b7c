"""Every error class carries the exit code the command line uses for it (iacli.errors)."""

from __future__ import annotations

import inspect

import pytest
from typer.testing import CliRunner

from iacli import errors


def _classes() -> list[type[Exception]]:
    return [c for _, c in inspect.getmembers(errors, inspect.isclass)
            if issubclass(c, Exception) and c.__module__ == errors.__name__]


def test_every_error_class_has_an_exit_code() -> None:
    for cls in _classes():
        assert cls.exit_code in (errors.EXIT_BAD_INPUT, errors.EXIT_INTERNAL), cls


def test_user_errors_exit_2_and_internal_errors_exit_3() -> None:
    user = [c for c in _classes() if issubclass(c, errors.IacliError)]
    assert {c.exit_code for c in user} == {errors.EXIT_BAD_INPUT}
    assert errors.InternalError.exit_code == errors.EXIT_INTERNAL
    assert not issubclass(errors.InternalError, errors.IacliError)


def test_the_infeasible_finding_exits_1() -> None:
    from iacli.scaling.uniform import InfeasibleError

    assert InfeasibleError.exit_code == errors.EXIT_FOUND


@pytest.mark.parametrize(("exc", "code", "line"), [
    (errors.LogError("x.csv: log not found"), 2, "iacli: error: x.csv: log not found"),
    (errors.InternalError("broken"), 3, "iacli: internal error: InternalError: broken (a bug: "
     "please report it; -v shows the traceback)"),
    (ValueError("boom"), 3, "iacli: internal error: ValueError: boom (a bug: please report "
     "it; -v shows the traceback)"),
    (OSError(13, "Permission denied", "out.csv"), 2, "iacli: error: out.csv: Permission denied"),
    # a message quoting a huge value (4 MB) or spanning lines: one line, cut, saying so
    (errors.ConfigError("c.yaml: disturbance: not an interval: " + "9" * 4_000_000), 2,
     "iacli: error: c.yaml: disturbance: not an interval: " + "9" * 308
     + " ... (3999692 more characters)"),
    (errors.LogError("x.csv:\n  row 3\n  bad"), 2, "iacli: error: x.csv: row 3 bad"),
])
def test_handle_errors_takes_the_exit_code_from_the_class(exc: Exception, code: int,
                                                          line: str) -> None:
    import typer

    from iacli.cli.exits import handle_errors

    app = typer.Typer()

    @app.command()
    @handle_errors
    def fails() -> None:
        raise exc

    res = CliRunner().invoke(app, [])
    assert res.exit_code == code
    assert res.stderr.strip() == line
    assert res.stdout == ""
