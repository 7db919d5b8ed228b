"""shared.durable: atomic replacement and the append-only line log both sides' files are built on."""

from __future__ import annotations

import json
import os

import pytest

from offboard.campaign.sessions import SESSIONS_FILE, log_session, read_sessions
from shared.durable import AppendLog, atomic_write, read_lines, write_json_atomic


def test_atomic_write_replaces_the_whole_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "state.json"
    atomic_write(path, b"old, longer content")
    write_json_atomic(path, {"a": 1})
    assert json.loads(path.read_text()) == {"a": 1} and path.read_text().endswith("\n")
    assert os.listdir(tmp_path) == ["state.json"]


def test_atomic_write_into_a_missing_folder_raises_and_leaves_nothing(tmp_path):
    with pytest.raises(OSError):
        atomic_write(tmp_path / "missing" / "x.json", b"{}")
    assert os.listdir(tmp_path) == []


def test_write_json_atomic_refuses_nan_and_keeps_the_old_file(tmp_path):
    path = tmp_path / "x.json"
    write_json_atomic(path, {"v": 1})
    with pytest.raises(ValueError):
        write_json_atomic(path, {"v": float("nan")})
    assert json.loads(path.read_text()) == {"v": 1}


def test_read_lines_numbers_complete_lines_and_returns_the_torn_tail(tmp_path):
    path = tmp_path / "log.jsonl"
    path.write_bytes(b'{"a":1}\n\n{"b":2}\n{"c":')
    lines = read_lines(path)
    assert lines.numbered == ((1, b'{"a":1}'), (3, b'{"b":2}'))
    assert lines.good_bytes == len(b'{"a":1}\n\n{"b":2}\n') and lines.torn_tail == b'{"c":'
    assert read_lines(tmp_path / "absent").numbered == ()


def test_append_log_sets_a_torn_tail_aside_so_the_next_line_starts_clean(tmp_path):
    path = tmp_path / "log.jsonl"
    path.write_bytes(b"one\ntw")
    with AppendLog(path) as log:
        assert log.torn_bytes == 2
        log.append("three")
    assert path.read_bytes() == b"one\nthree\n"
    assert (tmp_path / "log.jsonl.torn").read_bytes() == b"tw\n"


def test_append_log_refuses_a_line_with_a_newline_and_writes_after_close(tmp_path):
    log = AppendLog(tmp_path / "log")
    with pytest.raises(ValueError, match="newline"):
        log.append("a\nb")
    log.close()
    with pytest.raises(ValueError, match="closed"):
        log.append("c")
    assert (tmp_path / "log").read_bytes() == b""


def test_a_campaign_session_after_a_torn_one_is_read_back(tmp_path):
    (tmp_path / SESSIONS_FILE).write_bytes(b'{"session": 1}\n{"sess')
    log_session(tmp_path, {"session": 2})
    assert read_sessions(tmp_path) == [{"session": 1}, {"session": 2}]


def test_a_crash_while_the_outputs_are_rewritten_keeps_the_previous_best_design_whole(tmp_path, monkeypatch):
    from pathlib import Path

    from offboard.cli import main as codesign_main
    from offboard.opt import study
    from offboard.opt.runlog import read_log
    from shared import durable
    from shared.schema import load_design

    out = tmp_path / "run"
    assert codesign_main(["optimize", "--evaluator", "offboard.opt.synthetic:hartmann_trial", "--method", "random",
                          "--trials", "3", "--workers", "1", "--no-export", "--quiet", "--out", str(out)]) == 0
    before = (out / "best.json").read_bytes()

    class Crash(Exception):
        pass

    def torn_write_text(self, data, *args, **kwargs):  # what a plain write does when the power goes
        with open(self, "w") as f:
            f.write(data[: len(data) // 3])
        raise Crash(self)

    def crash_before_rename(fd, data):
        raise Crash(fd)

    monkeypatch.setattr(Path, "write_text", torn_write_text)
    monkeypatch.setattr(durable, "_write_all", crash_before_rename)
    config = study.read_config(out)
    records = read_log(out / study.LOG_FILE).records
    with pytest.raises(Crash):
        study.write_outputs(out, config, records, None, None, export=False)
    assert (out / "best.json").read_bytes() == before
    load_design(out / "best.json", require_morphology=True)
