"""What an executor runs for one trial: the evaluator call, timed, with its failure caught.

``run_trial`` is a top-level function of picklable arguments, so process pools and Dask workers
can run it. It never raises for the evaluator's sake: an exception becomes an ``error`` string (with
a short traceback), so that one bad design is logged as a failure instead of ending the run.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from typing import Any

from shared.schema import Design

TRACEBACK_CHARS = 2000
#: The simulator's trial, the evaluator every run uses unless told otherwise (``MODULE:FUNCTION``).
DEFAULT_EVALUATOR = "offboard.sim.trial:evaluate"


def worker_name() -> str:
    name = f"{socket.gethostname()}:{os.getpid()}"
    thread = threading.current_thread()
    if thread is not threading.main_thread():
        name += f":{thread.name}"
    return name


def run_trial(evaluator: Callable[..., Mapping[str, Any]], design: Design,
              trial_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """Evaluate one design; returns ``{"metrics", "error", "traceback", "wall_s", "cpu_s", "worker"}``.

    ``cpu_s`` is this thread's CPU time (the simulator steps on the calling thread).
    """
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    metrics: dict[str, Any] | None = None
    error: str | None = None
    tb: str | None = None
    try:
        result = evaluator(design, **dict(trial_kwargs))
        if not isinstance(result, Mapping):
            raise TypeError(f"the evaluator returned {type(result).__name__}, not a dict of metrics")
        metrics = dict(result)
    except Exception as exc:  # noqa: BLE001 - any evaluator failure is a logged, failed trial
        error = f"{type(exc).__name__}: {exc}"
        tb = traceback.format_exc()[-TRACEBACK_CHARS:]
    return {
        "metrics": metrics,
        "error": error,
        "traceback": tb,
        "wall_s": time.perf_counter() - wall0,
        "cpu_s": time.thread_time() - cpu0,
        "worker": worker_name(),
    }


def init_worker(parent_pid: int | None = None) -> None:
    """Process-pool initializer: one thread per worker (the pool already uses every core), Ctrl-C
    left to the parent, which shuts the pool down cleanly, and death with the parent
    (``die_with_parent``) however it ends."""
    import signal

    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None:
        die_with_parent(parent_pid)


#: How often a worker checks that its parent is still there (the fallback to PR_SET_PDEATHSIG).
PARENT_POLL_S = 0.5
_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """End this process when ``parent_pid`` (its parent) ends, SIGKILL included, which no cleanup
    of the parent can handle: on Linux the kernel sends SIGKILL (``PR_SET_PDEATHSIG``; it fires
    when the parent *thread* that started the worker ends, and pools are used from the main
    thread); everywhere a daemon thread sees the parent pid change (re-parented) and exits."""
    import signal

    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:  # the parent died before the line above
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()
