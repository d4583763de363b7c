"""One exception root for everything iacli reports to a user.

The CLI maps :class:`IacliError` (and only it) to a one-line message on stderr and
exit code 2. Library code raises the most specific subclass; each message names the
file, the key path or the column that is wrong, and what is wrong with it.
"""

from __future__ import annotations


class IacliError(Exception):
    """Root of all errors caused by user input (config, URDF, trajectory, log)."""


class ConfigError(IacliError):
    """A configuration YAML file is invalid; the message names file and key path."""


class ModelError(IacliError):
    """A URDF cannot be used (unsupported joints, loops, unreadable file)."""


class TrajectoryError(IacliError):
    """A trajectory or sample CSV is malformed (missing columns, NaN, bad time)."""


class InputShapeError(IacliError):
    """Arrays passed to the library have inconsistent shapes or non-finite values."""


class LogError(IacliError):
    """A log file cannot be used (unknown format, no matching topic or columns, garbage)."""
