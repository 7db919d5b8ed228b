"""The atomic gait store: what was accepted comes back; damage falls back to nominal and loses nothing."""

from __future__ import annotations

import json
import os

import pytest

from firmware_py.state_store import StateStore, StateStoreError, atomic_write
from shared.schema import Design, Gait, nominal_design

FAST = Design(Gait(0.72, 0.5, -10.0, 50.0), None, {"name": "fast"})


def test_saved_design_is_resumed(tmp_path):
    StateStore(tmp_path).save_design(FAST)
    design, warning = StateStore(tmp_path).load_design()
    assert design == FAST and warning is None


def test_missing_store_is_nominal_without_warning(tmp_path):
    design, warning = StateStore(tmp_path / "new").load_design()
    assert design == nominal_design() and warning is None


@pytest.mark.parametrize("damage", [
    lambda raw: raw[: len(raw) // 2],                                 # torn write
    lambda raw: b"\x00" * len(raw),                                   # zeroed block
    lambda raw: raw.replace(b"0.72", b"0.73"),                        # parses, but checksum fails
    lambda raw: json.dumps({"store": "rhex-state/1", "design": [1]}).encode(),
])
def test_damaged_store_falls_back_to_nominal_with_a_warning_and_keeps_the_file(tmp_path, damage):
    store = StateStore(tmp_path)
    store.save_design(FAST)
    raw = store.design_path.read_bytes()
    store.design_path.write_bytes(damage(raw))
    design, warning = StateStore(tmp_path).load_design()
    assert design == nominal_design()
    assert "damaged" in warning and "running nominal" in warning
    assert (tmp_path / "design.json.damaged").read_bytes() == damage(raw)


def test_out_of_range_design_in_the_store_is_damage_not_a_crash(tmp_path):
    store = StateStore(tmp_path)
    store.save_design(FAST)
    record = json.loads(store.design_path.read_text())
    record["design"]["gait"]["period_s"] = 99.0
    from firmware_py import state_store
    record["sha256"] = state_store._digest(record["design"])
    store.design_path.write_text(json.dumps(record))
    design, warning = StateStore(tmp_path).load_design()
    assert design == nominal_design() and "period_s" in warning


def test_atomic_write_leaves_no_temporary_files_and_replaces_whole(tmp_path):
    path = tmp_path / "x.json"
    atomic_write(path, b"old")
    atomic_write(path, b"new content")
    assert path.read_bytes() == b"new content"
    assert sorted(os.listdir(tmp_path)) == ["x.json"]


def test_failed_write_keeps_the_old_content(tmp_path):
    store = StateStore(tmp_path)
    store.save_design(FAST)
    before = store.design_path.read_bytes()
    # A directory where the temporary file must go makes the write fail (even for root).
    (tmp_path / f".design.json.{os.getpid()}.tmp").mkdir()
    with pytest.raises(StateStoreError, match="cannot write"):
        store.save_design(nominal_design())
    assert store.design_path.read_bytes() == before
    assert StateStore(tmp_path).load_design() == (FAST, None)


def test_counter_round_trips_and_damage_is_reported(tmp_path):
    store = StateStore(tmp_path)
    assert store.load_counter() == 0
    store.save_counter(123456789)
    assert StateStore(tmp_path).load_counter() == 123456789
    store.counter_path.write_text("{not json")
    fresh = StateStore(tmp_path)
    assert fresh.load_counter() == 0 and "damaged" in fresh.counter_warning


def test_counter_record_is_the_reserved_mark_and_a_legacy_highest_is_read(tmp_path):
    store = StateStore(tmp_path)
    store.save_counter(42)
    assert json.loads(store.counter_path.read_text()) == {"reserved": 42}
    store.counter_path.write_text('{"highest": 77}\n')
    assert StateStore(tmp_path).load_counter() == 77


@pytest.mark.parametrize("text", ['{"reserved": ' + "9" * 400 + "}", '{"reserved": ' + "[" * 50_000 + "]" * 50_000 + "}",
                                  '{"reserved": 1e999}'], ids=["huge", "nested", "infinite"])
def test_hostile_counter_record_is_damage_not_a_crash(tmp_path, text):
    store = StateStore(tmp_path)
    store.counter_path.write_text(text)
    assert store.load_counter() == 0 and "damaged" in store.counter_warning


def test_deeply_nested_design_record_is_damage_not_a_crash(tmp_path):
    store = StateStore(tmp_path)
    store.design_path.write_text('{"store": "rhex-state/1", "design": ' + "[" * 100_000 + "]" * 100_000 + "}")
    design, warning = StateStore(tmp_path).load_design()
    assert design == nominal_design() and "damaged" in warning
