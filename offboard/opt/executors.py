"""Where trials run: a local process pool, a Dask cluster, or (tests) this process.

All three are ``concurrent.futures.Executor``s, so ``engine.run_trials`` is the same code for each:

- ``process``: ``ProcessPoolExecutor`` with ``workers`` processes (default: one per core), started
  with ``spawn`` (the parent holds torch's thread pools, which ``fork`` would copy half-locked);
  each worker dies with the parent process however it ends (``worker.die_with_parent``), so a
  SIGKILLed run leaves no workers behind;
- ``dask``: ``distributed.Client(address).get_executor()``; capacity is the cluster's total worker
  threads unless ``workers`` caps it. The workers need this package installed (``pip install .``);
- ``inline``: runs each trial inside ``submit`` (deterministic, no processes; for unit tests).
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from typing import Any

from .errors import SchedulerError
from .worker import init_worker

DASK_CONNECT_TIMEOUT_S = 10.0
DASK_WORKER_WAIT_S = 30.0


class InlineExecutor(Executor):
    """Runs each call at submission, in the caller's thread; returns a finished future."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - delivered through the future like any executor
            future.set_exception(exc)
        return future


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class ExecutorHandle:
    """An open executor, how many trials it runs at once, and how to replace a broken one."""

    def __init__(self, kind: str, workers: int | None = None, scheduler: str | None = None,
                 connect_timeout_s: float | None = None) -> None:
        if kind not in ("process", "dask", "inline"):
            raise ValueError(f"unknown executor kind {kind!r}")
        if workers is not None and workers < 1:
            raise ValueError("workers must be >= 1")
        self.kind = kind
        self.scheduler = scheduler
        self._client: Any = None
        if kind == "process":
            self.capacity = workers or default_workers()
            self.executor: Executor = self._new_pool()
            self.description = f"local process pool, {self.capacity} worker(s)"
        elif kind == "inline":
            self.capacity = workers or 1
            self.executor = InlineExecutor()
            self.description = "inline (this process)"
        else:
            self._open_dask(scheduler, workers,
                            DASK_CONNECT_TIMEOUT_S if connect_timeout_s is None else connect_timeout_s)

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=self.capacity, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=init_worker, initargs=(os.getpid(),))

    def _open_dask(self, address: str | None, workers: int | None, timeout_s: float) -> None:
        if not address:
            raise SchedulerError("a Dask executor needs a scheduler address (tcp://HOST:PORT)")
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - installed with the offboard extra
            raise SchedulerError("--scheduler needs dask[distributed] (pip install 'rhex-codesign[offboard]')") from exc
        try:
            self._client = Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise SchedulerError(f"cannot reach the Dask scheduler at {address}: {exc}") from exc
        try:
            if not self._client.nthreads():
                self._client.wait_for_workers(1, timeout=DASK_WORKER_WAIT_S)
        except (OSError, TimeoutError) as exc:
            self._client.close()
            raise SchedulerError(f"the Dask scheduler at {address} has no workers "
                                 f"(waited {DASK_WORKER_WAIT_S:g} s)") from exc
        threads = sum(self._client.nthreads().values())
        self.capacity = min(workers, threads) if workers else threads
        self.executor = self._client.get_executor(pure=False)
        self.description = f"Dask cluster at {address}, {self.capacity} slot(s) of {threads} thread(s)"

    @property
    def restartable(self) -> bool:
        return self.kind == "process"

    def restart(self) -> None:
        """Replace a process pool that a dying worker broke."""
        if not self.restartable:
            raise RuntimeError(f"a {self.kind} executor cannot be restarted")
        self.executor.shutdown(wait=False, cancel_futures=True)
        self.executor = self._new_pool()

    def close(self, cancel: bool = False) -> None:
        if self._client is not None:
            # Dask's executor cancels its futures when not waiting; nothing more to keep.
            self.executor.shutdown(wait=not cancel)
        else:
            # Waiting lets a running trial finish (about a second) instead of orphaning its process.
            self.executor.shutdown(wait=True, cancel_futures=cancel)
        if self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self) -> ExecutorHandle:
        return self

    def __exit__(self, exc_type: object, *rest: object) -> None:
        self.close(cancel=exc_type is not None)


def open_executor(workers: int | None = None, scheduler: str | None = None,
                  kind: str | None = None) -> ExecutorHandle:
    """The executor ``kind`` when given (tests: ``inline``); otherwise a Dask executor when
    ``scheduler`` names one, or a local process pool."""
    if kind:
        return ExecutorHandle(kind, workers=workers, scheduler=scheduler)
    if scheduler:
        return ExecutorHandle("dask", workers=workers, scheduler=scheduler)
    return ExecutorHandle("process", workers=workers)
