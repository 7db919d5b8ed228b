"""trials.jsonl: appended and fsynced per trial; a torn last line is ignored; corruption is an error."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from offboard.opt.errors import RunLogError
from offboard.opt.runlog import STATUS_FAILED, STATUS_OK, RunLog, TrialRecord, read_log
from shared.schema import nominal_design


def _record(index: int, ok: bool = True, **metrics) -> TrialRecord:
    return TrialRecord(index=index, status=STATUS_OK if ok else STATUS_FAILED, x=(0.5,) * 7,
                       design=nominal_design().to_dict(), metrics=metrics or {"efficiency_m_per_j": 0.1},
                       objective=(0.1,) if ok else None, error=None if ok else "RuntimeError: boom",
                       seed=0, terrain="flat", wall_s=1.0, cpu_s=0.9, worker="host:1")


def test_records_round_trip_through_the_log(tmp_path):
    path = tmp_path / "trials.jsonl"
    with RunLog(path) as log:
        log.append(_record(0))
        log.append(_record(1, ok=False))
    records = read_log(path).records
    assert [r.index for r in records] == [0, 1]
    assert records[0] == _record(0).__class__.from_dict(json.loads(_record(0).to_json()))
    assert records[1].status == STATUS_FAILED and records[1].error == "RuntimeError: boom"
    assert records[1].objective is None


def test_each_append_is_flushed_to_disk(tmp_path, monkeypatch):
    synced = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real(fd)))
    path = tmp_path / "trials.jsonl"
    log = RunLog(path)
    log.append(_record(0))
    # Readable by another reader before the log is closed: nothing waits in a buffer.
    assert [r.index for r in read_log(path).records] == [0]
    assert len(synced) == 1
    log.close()


def test_a_torn_last_line_is_ignored_and_set_aside_on_reopen(tmp_path):
    path = tmp_path / "trials.jsonl"
    with RunLog(path) as log:
        log.append(_record(0))
        log.append(_record(1))
    torn = _record(2).to_json()[:57].encode()
    with open(path, "ab") as fh:
        fh.write(torn)
    contents = read_log(path)
    assert [r.index for r in contents.records] == [0, 1] and contents.torn_tail == torn
    with RunLog(path) as log:
        assert log.torn_bytes == len(torn)
        log.append(_record(2))
    assert [r.index for r in read_log(path).records] == [0, 1, 2]
    assert (tmp_path / "trials.jsonl.torn").read_bytes() == torn + b"\n"


def test_a_corrupt_line_in_the_middle_is_an_error_naming_it_and_the_file_is_untouched(tmp_path):
    path = tmp_path / "trials.jsonl"
    good = _record(0).to_json()
    path.write_text(good + "\n{not json\n" + _record(1).to_json() + "\n")
    before = path.read_bytes()
    with pytest.raises(RunLogError, match=r"trials.jsonl:2"):
        RunLog(path)
    assert path.read_bytes() == before


def test_a_record_missing_its_objective_or_repeated_is_refused(tmp_path):
    path = tmp_path / "trials.jsonl"
    bad = _record(0).to_dict()
    bad["objective"] = None
    path.write_text(json.dumps(bad) + "\n")
    with pytest.raises(RunLogError, match="objective"):
        read_log(path)
    path.write_text(_record(0).to_json() + "\n" + _record(0).to_json() + "\n")
    with pytest.raises(RunLogError, match="twice"):
        read_log(path)
    path.unlink()
    with RunLog(path) as log:
        log.append(_record(3))
        with pytest.raises(RunLogError, match="already logged"):
            log.append(_record(3))


def test_numpy_values_and_non_finite_metrics_become_plain_json(tmp_path):
    path = tmp_path / "trials.jsonl"
    rec = _record(0, efficiency_m_per_j=np.float64(0.25), fell=np.bool_(False),
                  cost_of_transport=math.inf, trace=np.array([1.0, 2.0]))
    with RunLog(path) as log:
        log.append(rec)
    line = json.loads(path.read_text())
    assert line["metrics"] == {"efficiency_m_per_j": 0.25, "fell": False, "cost_of_transport": None,
                               "trace": [1.0, 2.0]}
