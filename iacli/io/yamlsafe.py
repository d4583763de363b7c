"""Strict YAML for configuration files: one-line errors, no silent surprises.

``yaml.safe_load`` refuses ``!!python`` tags, but it lets the last of two equal keys win
silently (a second ``disturbance:`` replaced the first), expands aliases without limit (a
"billion laughs" document exhausts memory) and recurses without limit on deep nesting. The
loader here refuses duplicate keys, aliases and nesting deeper than :data:`MAX_DEPTH`;
every problem becomes a :class:`~iacli.errors.ConfigError` naming the file and line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import yaml

from iacli.errors import ConfigError

MAX_DEPTH = 64
"""Deepest nesting of mappings and lists accepted (a config needs fewer than 10)."""

MAX_BYTES = 1 << 20
"""Largest file read (a config is a few kB; a 50 MB file took minutes to refuse)."""

MAX_QUOTE = 60
"""Longest piece of the offending text quoted in an error message."""


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader without aliases, duplicate keys or unbounded nesting."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = cast(Any, self).peek_event()
            raise yaml.composer.ComposerError(
                None, None, "YAML aliases (*name) are not accepted in iacli configs: write "
                "the value out", event.start_mark)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise yaml.composer.ComposerError(
                    None, None, f"nested deeper than {MAX_DEPTH} levels",
                    cast(Any, self).peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if not isinstance(node, yaml.MappingNode):     # e.g. !!map on a list: its own error
            return super().construct_mapping(node, deep=deep)
        seen: dict[Any, Any] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:          # an unhashable key: SafeLoader's own error follows
                break
            if first is not None:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {_quote(key)} (first at line "
                    f"{first.line + 1})", key_node.start_mark)
            seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep=deep)


def _quote(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= MAX_QUOTE else text[:MAX_QUOTE] + "..."


def load_yaml(text: str, path: Path) -> Any:
    """The document in ``text`` (the contents of ``path``), or a one-line
    :class:`~iacli.errors.ConfigError` ``PATH: line N: problem``."""
    try:
        return yaml.load(text, Loader=_StrictLoader)
    except yaml.reader.ReaderError as exc:
        line = text[: exc.position].count("\n") + 1
        raise ConfigError(f"{path}: line {line}: invalid YAML: {exc.reason} "
                          f"(character {exc.character!r})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{path}: {where}{_short(str(problem))}") from None
    except RecursionError:
        raise ConfigError(f"{path}: nested too deeply") from None
    except (ValueError, KeyError, IndexError, TypeError, OverflowError) as exc:
        # a scalar its tag cannot construct (2019-13-01, !!int zz, ...)
        raise ConfigError(f"{path}: invalid YAML value ({_short(str(exc))})") from None


def _short(text: str) -> str:
    text = " ".join(text.split())
    return text if len(text) <= 200 else text[:200] + "..."


def read_yaml_file(path: Path, what: str) -> Any:
    """The document of the YAML file ``path`` (a ``what``, e.g. "config"), never empty;
    a missing, unreadable, too big (> :data:`MAX_BYTES`) or empty file, or invalid YAML, is
    a one-line :class:`~iacli.errors.ConfigError`."""
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise ConfigError(f"{path}: {size} bytes: not a {what} (at most 1 MB)")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: {what} file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc})") from None
    data = load_yaml(text, path)
    if data is None:
        raise ConfigError(f"{path}: the file is empty")
    return data
