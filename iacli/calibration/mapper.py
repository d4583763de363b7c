"""How ``calibrate`` runs its independent pieces of work: a mapper.

``mapper(fn, items)`` returns ``[fn(item) for item in items]`` and ``mapper(fn, items,
shared)`` ``[fn(shared, item) for item in items]``, in the items' order, raising the first
item's exception. :func:`serial_map` is this process's; :func:`iacli.fleet.runner.cluster_map`
runs one task per item on a Dask cluster (``shared`` sent to every worker once). The pieces
(a log's rows, a bound's linear program) depend on their item alone, so a result does not
depend on the mapper.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol


class Mapper(Protocol):
    def __call__(self, fn: Callable[..., Any], items: Sequence[Any],
                 shared: Any = None) -> list[Any]: ...


def serial_map(fn: Callable[..., Any], items: Sequence[Any], shared: Any = None
               ) -> list[Any]:
    """The :class:`Mapper` of this process: one item after the other."""
    if shared is None:
        return [fn(item) for item in items]
    return [fn(shared, item) for item in items]
