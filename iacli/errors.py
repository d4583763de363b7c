"""Every error iacli reports, each carrying the exit code of the command line.

Two roots that do not share a base below :class:`Exception`:

- :class:`IacliError`: caused by the user's input (config, URDF, trajectory, log, an option
  or output path). The CLI prints one line on stderr (``iacli: error: message``) and exits
  with the class's :attr:`~IacliError.exit_code` (2, "bad input"). Library code raises the
  most specific subclass; each message names the file, the key path or the column that is
  wrong, and what is wrong with it.
- :class:`InternalError`: an invariant of iacli failed (a bug, not bad input): exit 3.

The mapping from exception to exit code is made in one place,
:func:`iacli.cli.exits.handle_errors`, from the ``exit_code`` class attributes below.
"""

from __future__ import annotations

from typing import ClassVar

EXIT_OK = 0
EXIT_FOUND = 1
"""A finding, not an error: infeasible at any speed (``scale``), a collision (``detect``)."""
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3


class IacliError(Exception):
    """Root of all errors caused by user input (config, URDF, trajectory, log)."""

    exit_code: ClassVar[int] = EXIT_BAD_INPUT


class ConfigError(IacliError):
    """A configuration YAML file is invalid; the message names file and key path."""


class ModelError(IacliError):
    """A URDF cannot be used (unsupported joints, loops, unreadable file)."""


class TrajectoryError(IacliError):
    """A trajectory or sample CSV is malformed (missing columns, NaN, bad time), or the
    motion it describes cannot be used (it does not move)."""


class InputShapeError(IacliError):
    """Arrays passed to the library have inconsistent shapes or non-finite values."""


class LogError(IacliError):
    """A log file cannot be used (missing, unknown format, no matching topic or columns,
    garbage)."""


class UsageError(IacliError):
    """A command-line option or library argument is invalid: a value outside its choices,
    an output path that cannot be written (missing directory, a file where a directory is
    expected)."""


class InternalError(Exception):
    """An invariant of iacli failed: a bug, never bad input (deliberately not an
    :class:`IacliError`, so ``except IacliError`` does not swallow it)."""

    exit_code: ClassVar[int] = EXIT_INTERNAL
