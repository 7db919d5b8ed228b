"""HMAC-SHA256 link authentication: wrong keys, replays and altered frames are refused."""

from __future__ import annotations

import os

import pytest

from firmware_py.state_store import StateStore
from shared.link import messages
from shared.link.auth import (
    KIND_REPLY,
    ClientAuth,
    MemoryCounterStore,
    RobotAuth,
    load_key,
    seal,
    write_new_key,
)
from shared.link.errors import AuthError, KeyFileError

KEY = bytes(range(32))


def test_authenticated_request_opens_and_reply_verifies():
    client, robot = ClientAuth(KEY), RobotAuth(KEY)
    counter, payload = client.seal_request(b'{"x":1}')
    got_counter, message = robot.open_request(payload)
    assert (got_counter, message) == (counter, b'{"x":1}')
    text, authenticated = client.open_reply(robot.seal_reply(counter, b"ok"), counter)
    assert (text, authenticated) == (b"ok", True)


def test_wrong_key_is_bad_key():
    _, payload = ClientAuth(os.urandom(32)).seal_request(b"{}")
    with pytest.raises(AuthError) as info:
        RobotAuth(KEY).open_request(payload)
    assert info.value.reason == messages.BAD_KEY


def test_altered_message_is_bad_key():
    _, payload = ClientAuth(KEY).seal_request(b'{"period_s":2.0}')
    altered = payload.replace(b"2.0", b"0.3")
    with pytest.raises(AuthError) as info:
        RobotAuth(KEY).open_request(altered)
    assert info.value.reason == messages.BAD_KEY


def test_plain_request_to_a_keyed_robot_and_keyed_request_to_an_open_robot_are_bad_key():
    with pytest.raises(AuthError, match="requires authenticated") as info:
        RobotAuth(KEY).open_request(ClientAuth(None).seal_request(b"{}")[1])
    assert info.value.reason == messages.BAD_KEY
    with pytest.raises(AuthError, match="no link key") as info:
        RobotAuth(None, insecure=True).open_request(ClientAuth(KEY).seal_request(b"{}")[1])
    assert info.value.reason == messages.BAD_KEY


def test_replayed_frame_is_refused_even_after_a_restart(tmp_path):
    store = StateStore(tmp_path)
    _, payload = ClientAuth(KEY).seal_request(b"{}")
    RobotAuth(KEY, store).open_request(payload)
    with pytest.raises(AuthError) as info:
        RobotAuth(KEY, StateStore(tmp_path)).open_request(payload)
    assert info.value.reason == messages.REPLAY
    assert info.value.verified_counter is not None


def test_counter_must_rise_and_client_counters_do():
    client = ClientAuth(KEY, clock_us=lambda: 1000)
    counters = [client.seal_request(b"{}")[0] for _ in range(5)]
    assert counters == sorted(set(counters))
    robot = RobotAuth(KEY, MemoryCounterStore(2000))
    with pytest.raises(AuthError):
        robot.open_request(seal(KEY, 0x01, 1999, b"{}"))
    robot.open_request(client.seal_request(b"{}", at_least=2001)[1])
    assert robot.highest == 2001


def test_reply_for_another_counter_or_forged_is_rejected_by_the_client():
    client = ClientAuth(KEY)
    counter, _ = client.seal_request(b"{}")
    with pytest.raises(AuthError):
        client.open_reply(seal(KEY, KIND_REPLY, counter - 1, b"ok"), counter)
    with pytest.raises(AuthError):
        client.open_reply(seal(os.urandom(32), KIND_REPLY, counter, b"ok"), counter)
    assert client.open_reply(seal(None, 0, 0, b"refused"), counter) == (b"refused", False)


def test_request_reflected_as_reply_is_rejected():
    client = ClientAuth(KEY)
    counter, payload = client.seal_request(b"{}")
    with pytest.raises(AuthError):
        client.open_reply(payload, counter)


def test_key_file_errors_are_clear(tmp_path):
    with pytest.raises(KeyFileError, match="does not exist"):
        load_key(tmp_path / "missing.key")
    short = tmp_path / "short.key"
    short.write_text("abcd\n")
    short.chmod(0o600)
    with pytest.raises(KeyFileError, match="at least 16"):
        load_key(short)
    junk = tmp_path / "junk.key"
    junk.write_text("not hex at all, sorry\n")
    junk.chmod(0o600)
    with pytest.raises(KeyFileError, match="hexadecimal"):
        load_key(junk)
    good = tmp_path / "good.key"
    write_new_key(good)
    assert len(load_key(good)) == 32
    assert good.stat().st_mode & 0o077 == 0
    with pytest.raises(FileExistsError):
        write_new_key(good)


# Keyed by default, key files kept private, and a replay counter that does not wear the flash.

class CountingStore(MemoryCounterStore):
    def __init__(self, counter=0):
        super().__init__(counter)
        self.saves = 0

    def save_counter(self, counter):
        self.saves += 1
        super().save_counter(counter)


def test_a_robot_without_a_key_must_be_made_insecure_explicitly():
    with pytest.raises(KeyFileError, match="insecure"):
        RobotAuth(None)
    open_robot = RobotAuth(None, insecure=True)
    assert open_robot.auth_mode == "insecure" and open_robot.insecure
    assert RobotAuth(KEY).auth_mode == "hmac-sha256" and not RobotAuth(KEY).insecure


def test_key_file_readable_by_others_is_refused_with_the_chmod_that_fixes_it(tmp_path):
    path = tmp_path / "link.key"
    write_new_key(path)
    os.chmod(path, 0o644)
    with pytest.raises(KeyFileError) as info:
        load_key(path)
    assert f"chmod 600 {path}" in str(info.value)
    os.chmod(path, 0o600)
    assert len(load_key(path)) == 32


def test_the_counter_is_stored_once_per_reserved_block_not_per_request():
    store = CountingStore()
    now_us = [1_700_000_000_000_000]
    client, robot = ClientAuth(KEY, clock_us=lambda: now_us[0]), RobotAuth(KEY, store)
    for _ in range(6000):  # ten minutes of status polling at 10 Hz
        now_us[0] += 100_000
        robot.open_request(client.seal_request(b"{}")[1])
    span_us = 6000 * 100_000
    assert store.saves <= span_us // robot.reserve + 1
    assert robot.counter_writes == store.saves


def test_after_a_restart_nothing_accepted_before_is_accepted_again():
    store = CountingStore()
    client, robot = ClientAuth(KEY), RobotAuth(KEY, store)
    accepted = []
    for _ in range(50):
        _, payload = client.seal_request(b"{}")
        robot.open_request(payload)
        accepted.append(payload)
    restarted = RobotAuth(KEY, store)  # a power cut: only the store survives
    for payload in accepted:
        with pytest.raises(AuthError) as info:
            restarted.open_request(payload)
        assert info.value.reason == messages.REPLAY
    # The laptop's next counter is inside the reserved block: refused, then retried above it.
    counter, payload = client.seal_request(b"{}")
    with pytest.raises(AuthError) as info:
        restarted.open_request(payload)
    assert info.value.verified_counter == counter
    restarted.open_request(client.seal_request(b"{}", at_least=restarted.highest + 1)[1])


def test_an_unwritable_counter_store_spends_the_counter_in_memory_and_says_so():
    from shared.link.auth import CounterStoreError

    class FullDisk(MemoryCounterStore):
        def save_counter(self, counter):
            raise OSError(28, "No space left on device")

    client, robot = ClientAuth(KEY), RobotAuth(KEY, FullDisk())
    counter, payload = client.seal_request(b'{"x":1}')
    with pytest.raises(CounterStoreError) as info:
        robot.open_request(payload)
    assert (info.value.counter, info.value.message) == (counter, b'{"x":1}')
    assert "No space left" in robot.store_error
    with pytest.raises(AuthError) as replay:
        robot.open_request(payload)
    assert replay.value.reason == messages.REPLAY
