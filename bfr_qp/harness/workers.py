"""Worker processes of the harness that end at once on Ctrl-C or on a failure.

``concurrent.futures.ProcessPoolExecutor`` waits, on leaving its ``with`` block, for the
tasks that are running, which may take minutes: Ctrl-C seemed to hang. :func:`worker_pool`
gives the same executor (spawned workers) but ends its workers at once when the block
is left by an exception (``KeyboardInterrupt`` among them), and the workers ignore
SIGINT themselves (a Ctrl-C at a terminal reaches the whole process group): the main
process decides, ends them and exits with status 130 (docs/robustness.md, section 7).
"""

from __future__ import annotations

import multiprocessing
import signal
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any

__all__ = ["end_workers", "worker_pool"]


def _start_worker(initializer: Callable[..., None] | None, initargs: tuple) -> None:
    """Worker start: SIGINT ignored (the main process ends the workers), then ``initializer``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer(*initargs)


@contextmanager
def worker_pool(
    jobs: int, initializer: Callable[..., None] | None = None, initargs: tuple = ()
) -> Iterator[ProcessPoolExecutor]:
    """A spawn-based ``ProcessPoolExecutor`` whose workers end when the block raises.

    Args:
        jobs: Worker processes.
        initializer: Called in each worker at its start with ``initargs``.
        initargs: Arguments of ``initializer`` (passed at the worker's start, so a
            ``multiprocessing.Queue`` may be among them).

    Yields:
        The executor. On a normal exit of the block it is shut down waiting for its
        tasks; on an exception its workers are ended first (:func:`end_workers`).

    """
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=ctx,
        initializer=_start_worker,
        initargs=(initializer, initargs),
    )
    try:
        _spawn_ignoring_sigint(pool, jobs)
        yield pool
    except BaseException:
        end_workers(pool)
        raise
    pool.shutdown(wait=True)


def _spawn_ignoring_sigint(pool: ProcessPoolExecutor, jobs: int) -> None:
    """Start the ``jobs`` workers now, with SIGINT ignored from their first instruction.

    A worker inherits the ignored SIGINT across exec (Python keeps an inherited SIG_IGN),
    so a Ctrl-C at a terminal while it still imports cannot print its traceback. Each
    ``submit`` of a no-op starts one worker while none is idle.
    """
    main = threading.current_thread() is threading.main_thread()
    previous: Any = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        for _ in range(jobs):
            pool.submit(int)
    finally:
        if main and previous is not None:
            signal.signal(signal.SIGINT, previous)


def end_workers(pool: ProcessPoolExecutor, grace: float = 1.0) -> None:
    """Cancel the pending tasks and end the workers now (SIGTERM, then SIGKILL).

    A second Ctrl-C while this runs is ignored (in the main thread), so that no worker
    is left behind.

    Args:
        pool: The executor.
        grace: Seconds a worker has to exit after SIGTERM before it is killed.

    """
    main = threading.current_thread() is threading.main_thread()
    previous: Any = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        # The executor has no public way to end running tasks before Python 3.14
        # (terminate_workers); its process table and manager thread are read directly.
        processes = list((getattr(pool, "_processes", None) or {}).values())
        manager = getattr(pool, "_executor_manager_thread", None)
        for p in processes:
            if p.is_alive():
                p.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            p.join(grace)
            if p.is_alive():
                p.kill()
                p.join(grace)
        if manager is not None:  # let it close its pipes before the interpreter exits
            manager.join(grace)  # (else a BrokenPipeError may be printed at exit)
    finally:
        if main and previous is not None:
            signal.signal(signal.SIGINT, previous)
