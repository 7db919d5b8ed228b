"""Disk faults under a running, keyed robot: its state directory gone unwritable, or a disk full
from the start. The robot answers every request, ``mode stop`` still stops the legs, a push is
refused (never applied), and status says why (``link.counter_store``).

"Full" is a file-size limit of 0 on the robot's process (``RLIMIT_FSIZE``: every write to a file
fails with EFBIG, for root too); "unwritable" is the state directory replaced by a file under the
running robot (ENOTDIR), since a read-only mode does not stop root.
"""

from __future__ import annotations

import json
import resource
import shutil
import signal
import subprocess
import sys
import time

import pytest

from hil.rig import read_ready_line
from shared.link import messages
from shared.link.auth import ClientAuth, load_key, write_new_key
from shared.link.client import LinkClient
from shared.link.errors import RefusedError
from shared.link.transport import open_transport

FAST = {"period_s": 0.8, "duty_factor": 0.5, "slow_start_deg": -10.0, "slow_end_deg": 40.0}


def _full_disk():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))


def _start(tmp_path, state, full_disk=False):
    key_file = tmp_path / "link.key"
    if not key_file.exists():
        write_new_key(key_file)
    log = tmp_path / "robot.log"
    proc = subprocess.Popen(
        [sys.executable, "-m", "firmware_py.cli", "run", "--bus", "rhexsim://?ids=1-6", "--link", "pty",
         "--key", str(key_file), "--state-dir", str(state), "--start-mode", "walk"],
        stdout=subprocess.PIPE,
        # A full disk fails the log file too: the log goes to /dev/null (not a file the limit counts).
        stderr=subprocess.DEVNULL if full_disk else log.open("ab"),
        preexec_fn=_full_disk if full_disk else None)
    link = read_ready_line(proc, "LINK", 20.0, log)
    return proc, link, load_key(key_file)


def _stop(proc):
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)
    proc.stdout.close()


def _walking(client):
    deadline = time.monotonic() + 20
    while True:
        status = client.status()
        if status["mode"] == "walk":
            return status
        assert time.monotonic() < deadline, status
        time.sleep(0.1)


def _check_stop_works_and_push_is_refused(client):
    status = client.status()
    assert status["mode"] == "walk"
    with pytest.raises(RefusedError) as info:
        client.request("push", {"design": {"schema": "rhex-design/1", "gait": FAST}, "force": False})
    assert info.value.reason == messages.INTERNAL
    assert client.status()["gait"] != FAST
    assert client.set_mode("stop")["mode"] == "stop"
    after = client.status()
    assert after["mode"] == "stop" and after["torque_on"] is False
    assert after["link"]["counter_store"] != "ok"
    with pytest.raises(RefusedError, match="counter could not be stored"):
        client.set_mode("walk")
    return after


@pytest.mark.timeout(90)
def test_state_directory_gone_unwritable_under_a_running_robot(tmp_path):
    state = tmp_path / "state"
    proc, link, key = _start(tmp_path, state)
    try:
        with LinkClient(open_transport(link), key, timeout_s=3.0) as client:
            _walking(client)
            reserved = json.loads((state / "link_counter.json").read_text())["reserved"]
            shutil.rmtree(state)
            state.write_text("not a directory any more\n")
            # Counters past the reserved block: the robot must store a new mark, and cannot.
            client.auth = ClientAuth(key, clock_us=lambda: reserved + 1 + time.monotonic_ns() // 1000)
            after = _check_stop_works_and_push_is_refused(client)
            assert "NotADirectory" in after["link"]["counter_store"] or "Not a directory" in after["link"]["counter_store"]
            state.unlink()
            state.mkdir()
            assert client.set_mode("stand")["mode"] == "stand"  # writable again: back to normal
            assert client.status()["link"]["counter_store"] == "ok"
    finally:
        _stop(proc)
    assert proc.returncode == 0


@pytest.mark.timeout(90)
def test_disk_full_from_the_start(tmp_path):
    state = tmp_path / "state"
    state.mkdir()
    proc, link, key = _start(tmp_path, state, full_disk=True)
    try:
        with LinkClient(open_transport(link), key, timeout_s=3.0) as client:
            _walking(client)
            after = _check_stop_works_and_push_is_refused(client)
            assert "File too large" in after["link"]["counter_store"] or "EFBIG" in after["link"]["counter_store"]
            ping = client.ping()
            assert ping["mode"] == "stop"
    finally:
        _stop(proc)
    # Nothing stored, nor half-written.
    assert [p.name for p in state.iterdir() if p.is_file() and p.stat().st_size] == []
