"""How ``calibrate`` runs its independent pieces of work: a mapper.

``mapper(fn, items)`` returns ``[fn(item) for item in items]`` and ``mapper(fn, items,
shared)`` ``[fn(shared, item) for item in items]``, in the items' order, raising the first
item's exception. :class:`SerialMap` (``serial_map``) is this process's;
:func:`iacli.fleet.runner.cluster_map` runs one task per item on a Dask cluster (``shared``
sent to every worker once; its ``remote`` attribute is true, so the callers make paths
absolute). Both call ``on_done(phase, done, total)`` after each item if given. The pieces
(a log's rows, a group of bound LPs) depend on their item alone, so a result does not
depend on the mapper.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

OnDone = Callable[[str, int, int], None]
"""``on_done(phase, done, total)`` after each item: ``phase`` the function's name, ``done``
items finished of ``total`` (for a progress line)."""


class Mapper(Protocol):
    def __call__(self, fn: Callable[..., Any], items: Sequence[Any],
                 shared: Any = None) -> list[Any]: ...


class SerialMap:
    """The :class:`Mapper` of this process: one item after the other (``on_done``: called
    after each)."""

    remote = False

    def __init__(self, on_done: OnDone | None = None) -> None:
        self.on_done = on_done

    def __call__(self, fn: Callable[..., Any], items: Sequence[Any], shared: Any = None
                 ) -> list[Any]:
        out = []
        for i, item in enumerate(items):
            out.append(fn(item) if shared is None else fn(shared, item))
            if self.on_done is not None:
                self.on_done(fn.__name__, i + 1, len(items))
        return out


serial_map = SerialMap()
"""This process's mapper, without progress."""
