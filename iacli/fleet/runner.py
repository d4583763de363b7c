"""One task per item, each isolated, on this machine or on a Dask cluster.

:func:`run_tasks` calls ``fn(item)`` for every item, in this process one after the other
(``client=None``) or as one Dask task each (``client``: a :class:`distributed.Client`), and
returns one :class:`TaskOutcome` per item, in the items' order. An item's bad input (an
:class:`~iacli.errors.IacliError` or an ``OSError``) is its outcome (exit 2, the error's one
line), not a failure of the run; any other exception is a failure (exit 3). On Dask a task
that raised such an exception is retried ``retries`` times (default 0: iacli's errors are
deterministic), and a worker that died running it is replaced and the task rescheduled by
the scheduler (``distributed.scheduler.allowed-failures`` times); after that the item's
outcome is the failure. Task keys are unique to the run (a scheduler may be shared).
"""

from __future__ import annotations

import logging
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from iacli.errors import EXIT_BAD_INPUT, EXIT_FOUND, EXIT_INTERNAL, EXIT_OK, IacliError

if TYPE_CHECKING:
    from iacli.calibration.mapper import OnDone

log = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")

OK, BAD_INPUT, FAILED = "ok", "bad_input", "failed"


@dataclass
class TaskOutcome(Generic[T]):
    """What became of one item: ``status`` ``"ok"`` (``value`` is ``fn(item)``),
    ``"bad_input"`` or ``"failed"`` (``error``: one line; ``exit_code`` 2 or 3);
    ``elapsed_s`` the task's own time (s); ``exception``: the exception itself (local runs
    only, so a single-item command can raise it as it always has)."""

    item: T
    status: str
    value: Any = None
    error: str | None = None
    exit_code: int = 0
    elapsed_s: float = 0.0
    exception: BaseException | None = None
    index: int = -1
    """The item's position in the items given to :func:`run_tasks`."""


def isolated(fn: Callable[[T], R], item: T) -> tuple[str, Any, int, float]:
    """``fn(item)`` with its bad input caught: ``(status, value or message, exit code,
    elapsed s)``; other exceptions propagate (a failure: Dask may retry it)."""
    t0 = time.perf_counter()
    try:
        value = fn(item)
    except (IacliError, OSError) as exc:
        return BAD_INPUT, bad_input_text(exc), _code(exc), time.perf_counter() - t0
    return OK, value, 0, time.perf_counter() - t0


def bad_input_text(exc: BaseException) -> str:
    """The one-line message of a bad-input exception (an OSError names its file)."""
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror or exc}"
    return str(exc)


def _code(exc: BaseException) -> int:
    return exc.exit_code if isinstance(exc, IacliError) else EXIT_BAD_INPUT


def _outcome(item: T, result: tuple[str, Any, int, float]) -> TaskOutcome[T]:
    status, value, code, dt = result
    if status == OK:
        return TaskOutcome(item, OK, value=value, elapsed_s=dt)
    return TaskOutcome(item, status, error=value, exit_code=code, elapsed_s=dt)


def _failure(item: T, exc: BaseException, dt: float = 0.0) -> TaskOutcome[T]:
    name = type(exc).__name__
    if name == "KilledWorker":
        text = f"the worker running it died (the scheduler's retries are used up): {exc}"
    else:
        text = f"internal error: {name}: {exc}"
    return TaskOutcome(item, FAILED, error=text, exit_code=EXIT_INTERNAL, elapsed_s=dt,
                       exception=exc)


def run_tasks(fn: Callable[[T], R], items: Sequence[T], *, client: Any = None,
              retries: int = 0, on_done: Callable[[TaskOutcome[T], int], None] | None = None,
              key: Callable[[T], str] = str) -> list[TaskOutcome[T]]:
    """Run ``fn`` on every item (module doc); ``on_done(outcome, done)`` after each
    (``done``: items finished so far, in completion order); ``key(item)``: a name for the
    Dask task (made unique)."""
    outcomes: list[TaskOutcome[T] | None] = [None] * len(items)
    if client is None:
        for i, item in enumerate(items):
            t0 = time.perf_counter()
            try:
                value = fn(item)
                out = TaskOutcome(item, OK, value=value, elapsed_s=time.perf_counter() - t0)
            except (IacliError, OSError) as exc:
                out = TaskOutcome(item, BAD_INPUT, error=bad_input_text(exc),
                                  exit_code=_code(exc), elapsed_s=time.perf_counter() - t0,
                                  exception=exc)
            except Exception as exc:
                log.info("%s failed", key(item), exc_info=True)
                out = _failure(item, exc, time.perf_counter() - t0)
            out.index = i
            outcomes[i] = out
            if on_done is not None:
                on_done(out, i + 1)
        return [o for o in outcomes if o is not None]
    from distributed import as_completed

    run = uuid.uuid4().hex[:12]          # keys unique to this run on a shared scheduler
    futures = {client.submit(isolated, fn, item, retries=retries, pure=False,
                             key=f"iacli-{run}-{i}-{key(item)}"): i
               for i, item in enumerate(items)}
    for done, fut in enumerate(as_completed(list(futures)), 1):
        i = futures[fut]
        try:
            out = _outcome(items[i], fut.result())
        except Exception as exc:
            log.info("%s failed on the cluster", key(items[i]), exc_info=True)
            out = _failure(items[i], exc)
            out.exception = None          # a remote traceback: the message says it
        out.index = i
        outcomes[i] = out
        if on_done is not None:
            on_done(out, done)
        fut.release()
    return [o for o in outcomes if o is not None]


def run_exit_code(outcomes: Sequence[TaskOutcome[T]],
                  found: Callable[[TaskOutcome[T]], bool]) -> int:
    """A run's exit code: 1 if any outcome is a finding (``found``: a collision, an
    infeasible motion; or its exit code is 1); else 3 if any task failed; else 2 if any
    item was bad input; else 0."""
    if any(found(o) or o.exit_code == EXIT_FOUND for o in outcomes):
        return EXIT_FOUND
    if any(o.status == FAILED for o in outcomes):
        return EXIT_INTERNAL
    if any(o.status == BAD_INPUT for o in outcomes):
        return EXIT_BAD_INPUT
    return EXIT_OK


class ClusterMap:
    """A :class:`~iacli.calibration.mapper.Mapper` on a Dask cluster: ``fn`` on every item
    as one task each (the items scattered to the workers, ``shared`` broadcast to every
    worker once; keys unique to the run), the results in the items' order. Every task
    finishes before an error is raised, so the error is the one of the first failing item
    in the items' order, as in this process (an iacli error as itself; a worker that died
    twice as :class:`~iacli.errors.InternalError`). ``remote``: tasks run in other
    processes (paths are made absolute for them)."""

    remote = True

    def __init__(self, client: Any, name: str = "task", on_done: OnDone | None = None
                 ) -> None:
        self.client, self.name, self.on_done = client, name, on_done

    def __call__(self, fn: Callable[..., Any], items: Sequence[Any], shared: Any = None
                 ) -> list[Any]:
        from distributed import as_completed, wait

        from iacli.errors import InternalError

        if not items:
            return []
        tag = uuid.uuid4().hex[:12]
        held: list[Any] = []
        try:
            data = self.client.scatter(list(items), hash=False)
            held.extend(data)
            head = ([] if shared is None
                    else [self.client.scatter(shared, broadcast=True, hash=False)])
            held.extend(head)
            futures = [self.client.submit(fn, *head, d, pure=False,
                                          key=f"iacli-{tag}-{self.name}-{i}")
                       for i, d in enumerate(data)]
            held.extend(futures)
            if self.on_done is None:
                wait(futures)
            else:
                for k, _ in enumerate(as_completed(futures), 1):
                    self.on_done(fn.__name__, k, len(futures))
            out = []
            for f in futures:
                try:
                    out.append(f.result())
                except (IacliError, OSError):
                    raise
                except Exception as exc:
                    if type(exc).__name__ == "KilledWorker":
                        raise InternalError(f"{self.name}: the worker running it died (the "
                                            f"scheduler's retries are used up): {exc}") from exc
                    raise
            return out
        finally:
            for f in held:
                f.release()


def cluster_map(client: Any, name: str = "task", on_done: OnDone | None = None
                ) -> ClusterMap:
    """The :class:`ClusterMap` of ``client`` (tasks named ``name`` in their keys;
    ``on_done(phase, done, total)`` as each task finishes)."""
    return ClusterMap(client, name, on_done)
