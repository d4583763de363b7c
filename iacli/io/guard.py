"""Outputs never overwrite inputs: one check for every command that writes files."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from iacli.errors import UsageError


def refuse_overwrite(option: str, out: Path, inputs: Iterable[Path | None],
                     names: Iterable[str] = ()) -> None:
    """Raise :class:`~iacli.errors.UsageError` (exit 2) when writing ``out`` (a file, or a
    directory the command writes into) would replace an input or write inside an input
    directory (a rosbag2 bag is a directory): ``option`` names the option in the message.
    ``names``: the files the command writes into the directory ``out`` (each must not be
    an input either: ``--out .`` next to a log named ``envelope.csv``)."""
    inputs = list(inputs)
    for name in names:
        _refuse(option, out / name, inputs)
    _refuse(option, out, inputs)


def _refuse(option: str, out: Path, inputs: list[Path | None]) -> None:
    try:
        o = out.resolve()
    except (RuntimeError, OSError) as exc:     # a symlink loop
        raise UsageError(f"{option} {out}: cannot resolve the path ({exc})") from None
    for p in inputs:
        if p is None:
            continue
        try:
            i = p.resolve()
        except (RuntimeError, OSError):
            continue
        if o == i:
            raise UsageError(f"{option} {out}: is the input {p}: refusing to overwrite an "
                             "input")
        if i.is_dir() and i in o.parents:
            raise UsageError(f"{option} {out}: is inside the input directory {p}: refusing "
                             "to write into an input")
