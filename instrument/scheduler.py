"""Where distributed work runs: the one ``--scheduler`` vocabulary of angvel's commands.

Every command that spreads work over processes (``angvel dataset`` today) takes
``--scheduler`` with one of:

``processes``
    local worker processes (a ``concurrent.futures.ProcessPoolExecutor``), the default;
    ``--workers 1`` runs everything in the calling process;
``local``
    a Dask ``LocalCluster`` on this machine, started and stopped by the command
    (the ``dist`` extra);
``tcp://host:port`` (or ``tls://host:port``)
    the Dask scheduler at that address (the ``dist`` extra); its workers do the work.

:func:`parse_scheduler` turns the string into a :class:`SchedulerSpec` (a clear
:class:`SchedulerError` naming anything else), and :func:`open_pool` is a context manager
that yields a :class:`WorkPool`: ``pool.map_unordered(fn, args)`` runs ``fn(*a)`` for every
``a`` and yields the results as they complete, whichever scheduler runs them. Dask is
imported only when a Dask scheduler is asked for.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import re
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator, Literal

from angvel.instrument.errors import ParameterError

#: The named schedulers (an address is the third form).
SCHEDULER_NAMES = ("processes", "local")

#: What ``--scheduler`` accepts, for help texts and error messages.
SCHEDULER_FORMS = "'processes' (local worker processes, the default), 'local' (a Dask LocalCluster) or a Dask scheduler address 'tcp://host:port'"

_ADDRESS = re.compile(r"^(?P<scheme>tcp|tls)://(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.\-]+):(?P<port>[0-9]+)$")


class SchedulerError(ParameterError):
    """A ``--scheduler`` value angvel does not know, or one it cannot use here (the ``dist``
    extra is missing, the scheduler at the address does not answer, ``--workers`` with an
    address)."""


@dataclass(frozen=True)
class SchedulerSpec:
    """A parsed ``--scheduler``. kind: ``"processes"``, ``"local"`` or ``"address"``;
    address: the Dask scheduler address for kind ``"address"`` (else None)."""

    kind: Literal["processes", "local", "address"] = "processes"
    address: str | None = None

    @property
    def uses_dask(self) -> bool:
        """True for ``local`` and an address (they need the ``dist`` extra)."""
        return self.kind != "processes"

    def __str__(self) -> str:
        return self.address if self.kind == "address" else self.kind


def parse_scheduler(text: str | None) -> SchedulerSpec:
    """Parse a ``--scheduler`` value (None: the default, ``processes``).

    Raises SchedulerError naming the value if it is neither ``processes``, ``local`` nor a
    ``tcp://host:port`` / ``tls://host:port`` address with a port in 1..65535.
    """
    if text is None:
        return SchedulerSpec()
    if not isinstance(text, str):
        raise SchedulerError(f"--scheduler must be a string, got {text!r}")
    value = text.strip()
    if value in SCHEDULER_NAMES:
        return SchedulerSpec(value)  # type: ignore[arg-type]
    m = _ADDRESS.match(value)
    if m is None:
        hint = ""
        if "://" not in value and ":" in value:
            hint = f" (did you mean 'tcp://{value}'?)"
        elif "://" in value:
            hint = " (an address is tcp://host:port or tls://host:port)"
        raise SchedulerError(f"--scheduler {text!r} is not one of {SCHEDULER_FORMS}{hint}")
    port = int(m.group("port"))
    if not 1 <= port <= 65535:
        raise SchedulerError(f"--scheduler {text!r}: port {port} is not in 1..65535")
    return SchedulerSpec("address", value)


def add_scheduler_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--scheduler`` and ``--workers`` to a command's parser, with the same help
    everywhere (the command then calls :func:`parse_scheduler` on ``args.scheduler``)."""
    parser.add_argument("--scheduler", default="processes", metavar="SCHEDULER",
                        help="where the work runs: processes (local worker processes, default) | "
                             "local (a Dask LocalCluster) | tcp://host:port (a Dask scheduler); "
                             "Dask needs the 'dist' extra")
    parser.add_argument("--workers", type=int, default=None,
                        help="worker processes for 'processes' and 'local' (default: all cores; "
                             "1 with 'processes': in this process)")


class WorkPool:
    """Runs calls on a scheduler's workers; made by :func:`open_pool`.

    executor: the object underneath (a ProcessPoolExecutor, a ``distributed.Client``, or
    None when the work runs in this process); n_workers: how many calls it runs at once
    (for a remote scheduler, the workers connected when it was opened, at least 1).
    """

    def __init__(self, spec: SchedulerSpec, executor: Any, n_workers: int) -> None:
        self.spec = spec
        self.executor = executor
        self.n_workers = max(1, n_workers)

    def map_unordered(self, fn: Callable[..., Any], arg_tuples: Iterable[tuple], in_flight: int | None = None) -> Iterator[Any]:
        """Yield ``fn(*args)`` for every tuple of ``arg_tuples`` in the order they complete,
        with at most ``in_flight`` calls submitted at once (default: twice the workers), so
        the caller can store each result as it arrives. An exception in a call is re-raised
        here."""
        queue = list(arg_tuples)
        if self.executor is None:
            for args in queue:
                yield fn(*args)
            return
        limit = max(1, in_flight or 2 * self.n_workers)
        queue.reverse()
        if isinstance(self.executor, ProcessPoolExecutor):
            pending: set = set()
            while queue or pending:
                while queue and len(pending) < limit:
                    pending.add(self.executor.submit(fn, *queue.pop()))
                ready, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in ready:
                    yield fut.result()
            return
        from distributed import as_completed

        first = [self.executor.submit(fn, *queue.pop(), pure=False) for _ in range(min(limit, len(queue)))]
        done = as_completed(first)
        for fut in done:
            result = fut.result()
            fut.release()
            if queue:
                done.add(self.executor.submit(fn, *queue.pop(), pure=False))
            yield result


def _import_distributed(spec: SchedulerSpec):
    try:
        import distributed
    except ImportError as exc:
        raise SchedulerError(
            f"--scheduler {str(spec)!r} needs Dask, which is not installed: pip install 'angvel[dist]' (the 'dist' extra)"
        ) from exc
    return distributed


@contextmanager
def open_pool(scheduler: str | SchedulerSpec | Any | None = None, workers: int | None = None) -> Iterator[WorkPool]:
    """Open the scheduler and yield a :class:`WorkPool` on it; close what it opened on exit.

    scheduler: a ``--scheduler`` string, a :class:`SchedulerSpec`, None (``processes``), or
    an open ``distributed.Client`` (used as is, not closed). workers: processes for
    ``processes`` (default: all cores; 1 runs in this process) and Dask workers for
    ``local``. Raises SchedulerError for an unknown scheduler, a missing ``dist`` extra,
    ``workers`` given with an address, a scheduler address that does not answer, or
    ``workers`` < 1.
    """
    if workers is not None and workers < 1:
        raise SchedulerError(f"--workers must be >= 1, got {workers}")
    if scheduler is not None and not isinstance(scheduler, (str, SchedulerSpec)):
        if not hasattr(scheduler, "submit"):
            raise SchedulerError(f"scheduler must be a --scheduler string or a distributed.Client, got {scheduler!r}")
        n = len(scheduler.scheduler_info().get("workers", {}))
        yield WorkPool(SchedulerSpec("address", scheduler.scheduler.address), scheduler, n)
        return
    spec = scheduler if isinstance(scheduler, SchedulerSpec) else parse_scheduler(scheduler)
    if spec.kind == "processes":
        n = workers or os.cpu_count() or 1
        if n == 1:
            yield WorkPool(spec, None, 1)
            return
        # Forking a process that runs other threads (a live session's DAQ and pool threads,
        # the GUI's) can hand a child a lock some thread held: such a process spawns its workers
        # (a second or so of imports each); a plain command-line process forks them.
        ctx = multiprocessing.get_context("spawn") if threading.active_count() > 1 else None
        with ProcessPoolExecutor(max_workers=n, mp_context=ctx) as pool:
            yield WorkPool(spec, pool, n)
        return
    distributed = _import_distributed(spec)
    if spec.kind == "local":
        n = workers or os.cpu_count() or 1
        with distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                      dashboard_address=None) as cluster, distributed.Client(cluster) as client:
            yield WorkPool(spec, client, n)
        return
    if workers is not None:
        raise SchedulerError(f"--workers {workers} does not apply to --scheduler {spec.address!r} (its workers are the cluster's)")
    try:
        client = distributed.Client(spec.address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise SchedulerError(f"--scheduler {spec.address!r}: no Dask scheduler answers there ({exc})") from exc
    with client:
        n = len(client.scheduler_info().get("workers", {}))
        yield WorkPool(spec, client, n)
