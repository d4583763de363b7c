"""Exceptions to one line on stderr and the exit code: the one place the CLI decides it.

The exit code is the exception class's ``exit_code`` (:mod:`iacli.errors`); commands raise
(or let through) library errors and never choose a code themselves, except ``detect``'s
collision, a result rather than an exception (:data:`iacli.errors.EXIT_FOUND`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from functools import wraps
from typing import Any, TypeVar

import typer

from iacli.errors import EXIT_BAD_INPUT, EXIT_FOUND, IacliError, InternalError

F = TypeVar("F", bound=Callable[..., Any])

MAX_LINE = 400
"""Longest error line printed (a message quoting a huge offending value is cut)."""


def one_line(text: str) -> str:
    """``text`` on one line (whitespace runs collapsed), at most :data:`MAX_LINE`
    characters (the cut says how much was left out)."""
    one = " ".join(str(text).split())
    if len(one) <= MAX_LINE:
        return one
    return f"{one[:MAX_LINE - 40]} ... ({len(one) - MAX_LINE + 40} more characters)"


def handle_errors(func: F) -> F:
    """The one place where an exception becomes an exit code (its class's ``exit_code``,
    :mod:`iacli.errors`): an :class:`IacliError` one line on stderr (``iacli: error: ...``;
    a finding such as "infeasible" without ``error:``), an OS error (unwritable output, ...)
    one line and exit 2, any other exception (an :class:`InternalError` or an unexpected
    one) one line and exit 3 (never 1, which means "infeasible" or "collision"; ``-v``
    shows its traceback)."""

    @wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except IacliError as exc:
            label = "" if exc.exit_code == EXIT_FOUND else "error: "
            typer.echo(one_line(f"iacli: {label}{exc}"), err=True)
            raise typer.Exit(exc.exit_code) from None
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            typer.echo(one_line(f"iacli: error: {where}{exc.strerror or exc}"), err=True)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except (typer.Exit, typer.Abort, KeyboardInterrupt):
            raise
        except Exception as exc:
            if logging.getLogger().isEnabledFor(logging.INFO):
                logging.getLogger("iacli").exception("internal error")
            typer.echo(one_line(f"iacli: internal error: {type(exc).__name__}: {exc} (a bug: "
                             "please report it; -v shows the traceback)"), err=True)
            raise typer.Exit(InternalError.exit_code) from None

    return wrapper  # type: ignore[return-value]
