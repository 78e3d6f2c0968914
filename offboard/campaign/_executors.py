"""Who flies a campaign's specs: a local process pool or a Dask cluster; records come back in spec order.

:func:`executor` makes the one function a campaign runs its specs through (:data:`Execute`), with a
progress bar per batch; :func:`check_scheduler` fails fast on a Dask scheduler that is not there.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Sequence
from typing import Any
from urllib.parse import urlsplit

from ..transports._transport import LinkError
from ._flights import run_flight

__all__ = ["DASK_CONNECT_TIMEOUT_S", "Execute", "Progress", "check_scheduler", "default_workers", "executor",
           "missing_dask_hint", "run_dask", "run_local"]

#: How long the Dask scheduler of ``--dask`` gets to accept a connection (and Dask's client to connect), s.
DASK_CONNECT_TIMEOUT_S = 5.0
#: Dask's default scheduler port, for an address that gives none.
_DASK_PORT = 8786


Progress = Callable[[Any], None]


def run_local(specs: Sequence[Any], *, workers: int, progress: Progress | None = None,
              task: Callable[[Any], Any] = run_flight) -> list[Any]:
    """Fly the specs on a local process pool of ``workers`` processes; records in spec order.

    ``task`` is :func:`run_flight` (``FlightSpec`` -> ``FlightRecord``) or :func:`run_excite`.
    """
    import concurrent.futures as cf
    import multiprocessing

    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    out: dict[int, Any] = {}
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [pool.submit(task, s) for s in specs]
        for fut in cf.as_completed(futures):
            rec = fut.result()
            out[rec.index] = rec
            if progress is not None:
                progress(rec)
    return [out[s.index] for s in specs]


def missing_dask_hint() -> str:
    """The one-line install hint for the ``cluster`` extra."""
    return "Dask needs the 'cluster' extra: pip install 'rrlqr[cluster]'"


def run_dask(specs: Sequence[Any], *, address: str, progress: Progress | None = None, timeout_s: float = 30.0,
             task: Callable[[Any], Any] = run_flight) -> list[Any]:
    """Fly the specs on the Dask cluster whose scheduler is at ``address`` (``tcp://HOST:PORT``).

    ``task`` as for :func:`run_local`; records in spec order.

    Raises
    ------
    rrlqr.validation.MissingExtraError
        ``distributed`` is not installed.
    OSError
        No scheduler at ``address`` within ``timeout_s``.
    """
    try:
        from distributed import Client, as_completed
    except ImportError:
        from rrlqr.validation import MissingExtraError

        raise MissingExtraError(missing_dask_hint()) from None
    out: dict[int, Any] = {}
    kind = getattr(task, "__name__", "task")
    with Client(address, timeout=timeout_s) as client:
        futures = client.map(task, list(specs), key=[f"{kind}-{s.index}-{getattr(s, 'controller', '')}"
                                                     for s in specs], pure=False)
        for fut in as_completed(futures):
            rec = fut.result()
            out[rec.index] = rec
            if progress is not None:
                progress(rec)
        client.cancel(futures)
    return [out[s.index] for s in specs]


def default_workers() -> int:
    """The number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def check_scheduler(address: str, timeout_s: float = DASK_CONNECT_TIMEOUT_S) -> None:
    """Fail fast on ``--dask``: the scheduler at ``address`` must accept a TCP connection in ``timeout_s``.

    ``tcp://HOST:PORT``, ``tls://HOST:PORT`` or ``HOST:PORT`` (port 8786 when left out) are tried; other
    Dask transports are left to Dask's own connect, bounded by the same timeout (s).

    Raises
    ------
    ValueError
        An address without a host or with a bad port (exit 2).
    LinkError
        Nothing accepts the connection in time (exit 4; the line says why).
    """
    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    if parts.scheme not in ("tcp", "tls"):
        return
    try:
        host, port = parts.hostname, parts.port or _DASK_PORT
    except ValueError as exc:
        raise ValueError(f"bad --dask address {address!r}: {exc}") from None
    if not host:
        raise ValueError(f"bad --dask address {address!r}: no host (e.g. tcp://SCHEDULER:{_DASK_PORT})")
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        why = exc.strerror or str(exc) or type(exc).__name__
        raise LinkError(f"no Dask scheduler at {address}: {why} (connecting for at most {timeout_s:g} s)"
                        ) from None


#: Fly a batch of specs with a task (:func:`run_flight` or :func:`~offboard.campaign.run_excite`), named for
#: the progress bar; the records in spec order.
Execute = Callable[[list[Any], Callable[[Any], Any], str], list[Any]]


def executor(*, workers: int, dask: str | None = None, progress_bar: Callable[[int, str], Any] | None = None,
             timeout_s: float = DASK_CONNECT_TIMEOUT_S) -> Execute:
    """The :data:`Execute` of a local pool of ``workers`` processes, or of the Dask scheduler at ``dask``.

    ``progress_bar(total, what)`` (``None``: no bar) makes a bar with ``update(1)`` and ``close()`` per
    batch. A Dask scheduler that cannot be reached is a :class:`offboard.LinkError`.
    """
    def execute(specs: list[Any], task: Callable[[Any], Any], what: str) -> list[Any]:
        bar = None if progress_bar is None else progress_bar(len(specs), what)

        def progress(rec: Any) -> None:
            if bar is not None:
                bar.update(1)

        try:
            if dask is not None:
                try:
                    return run_dask(specs, address=dask, progress=progress, task=task, timeout_s=timeout_s)
                except OSError as exc:
                    raise LinkError(f"no Dask scheduler at {dask}: {exc}") from None
            return run_local(specs, workers=workers, progress=progress, task=task)
        finally:
            if bar is not None:
                bar.close()

    return execute
