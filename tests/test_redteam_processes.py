"""Processes that must not outlive their parent: a SIGKILLed ``optimize`` leaves no pool workers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")


def _proc_stat(pid: int) -> tuple[int, str, int] | None:
    """(parent pid, state, start time) of a live process, None if gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return int(fields[1]), fields[0], int(fields[19])


def _children(pid: int) -> dict[int, int]:
    """Live children of ``pid``: their start times (to tell a reused pid apart)."""
    out = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            stat = _proc_stat(int(entry))
            if stat is not None and stat[0] == pid and stat[1] != "Z":
                out[int(entry)] = stat[2]
    return out


def _alive(pid: int, started: int) -> bool:
    stat = _proc_stat(pid)
    return stat is not None and stat[2] == started and stat[1] != "Z"


@pytest.mark.timeout(120)
def test_a_sigkilled_optimize_leaves_no_pool_workers(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "offboard.cli", "optimize", "--evaluator", "offboard.opt.synthetic:paced_trial",
         "--method", "random", "--trials", "40", "--duration", "100", "--workers", "2", "--no-export", "--quiet",
         "--out", str(tmp_path / "run")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        workers: dict[int, int] = {}
        while time.monotonic() < deadline and len(workers) < 2:
            time.sleep(0.2)
            # The pool's workers are the children running Python's multiprocessing spawn entry point.
            workers = {pid: t for pid, t in _children(proc.pid).items()
                       if b"multiprocessing" in Path(f"/proc/{pid}/cmdline").read_bytes()}
        assert len(workers) >= 2, "the pool never started"
        everyone = _children(proc.pid)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(_alive(pid, t) for pid, t in everyone.items()):
            time.sleep(0.1)
        left = [pid for pid, t in everyone.items() if _alive(pid, t)]
        for pid in left:  # do not leak them into the rest of the test run
            os.kill(pid, signal.SIGKILL)
        assert left == [], f"still running 5 s after their parent was killed: {left}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


@pytest.mark.timeout(60)
def test_without_pdeathsig_a_worker_still_notices_its_parent_is_gone():
    grandchild = ("import os, sys, time\n"
                  "sys.platform = 'elsewhere'  # no PR_SET_PDEATHSIG: the watch thread alone\n"
                  "from offboard.opt.worker import die_with_parent\n"
                  "die_with_parent(os.getppid())\n"
                  "print('ready', flush=True)\n"
                  "time.sleep(60)\n")
    parent = ("import subprocess, sys, time\n"
              f"child = subprocess.Popen([sys.executable, '-c', {grandchild!r}], stdout=subprocess.PIPE)\n"
              "child.stdout.readline()\n"
              "print(child.pid, flush=True)\n"
              "time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", parent], stdout=subprocess.PIPE)
    try:
        pid = int(proc.stdout.readline())
        started = _proc_stat(pid)[2]
        proc.kill()
        proc.wait(10)
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline and _alive(pid, started):
            time.sleep(0.05)
        alive = _alive(pid, started)
        if alive:
            os.kill(pid, signal.SIGKILL)
        assert not alive
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        proc.stdout.close()
