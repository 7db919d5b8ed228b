"""Progress on stderr: trials done, best so far and time left; plain lines when not a terminal."""

from __future__ import annotations

import io

from offboard.opt.objectives import get_objective
from offboard.opt.progress import Progress, format_duration
from offboard.opt.report import metric_rows
from offboard.opt.runlog import STATUS_FAILED, STATUS_OK, TrialRecord


def _rec(i, value=None):
    ok = value is not None
    return TrialRecord(index=i, status=STATUS_OK if ok else STATUS_FAILED, x=(0.5,) * 7, design={},
                       metrics={"efficiency_m_per_j": value} if ok else None, objective=(value,) if ok else None,
                       error=None if ok else "boom", seed=0, terrain="flat", wall_s=0.1, cpu_s=0.1, worker="w")


def test_plain_progress_prints_a_line_per_tenth_with_best_failures_and_time_left():
    stream = io.StringIO()
    progress = Progress(get_objective("efficiency"), 20, done=[_rec(0, 0.01), _rec(1, 0.03)], stream=stream,
                        tty=False, every_s=1e9)
    for i in range(2, 20):
        progress.trial_done(_rec(i, None if i == 5 else 0.02 + i / 1000))
    progress.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 9
    assert lines[0].startswith("[optimize] 4/20 trials, best efficiency 0.03 m/J (trial 1)")
    assert "left" in lines[0] and "1 failed" in lines[-1]
    assert lines[-1].startswith("[optimize] 20/20 trials, best efficiency 0.039 m/J (trial 19)")
    assert "left" not in lines[-1]


def test_terminal_progress_is_a_bar_with_the_best_so_far():
    stream = io.StringIO()
    progress = Progress(get_objective("pareto"), 3, stream=stream, tty=True)
    rec = _rec(0, 0.1)
    progress.trial_done(TrialRecord(**{**rec.__dict__, "objective": (0.2, 0.1)}))
    progress.close()
    text = stream.getvalue()
    assert "1/3" in text and "hypervolume 0.02" in text


def test_durations_read_naturally():
    assert [format_duration(s) for s in (5, 75, 3725)] == ["5s", "1m15s", "1h02m"]


def test_report_rows_give_ratios_against_nominal():
    rows = metric_rows({"efficiency_m_per_j": 0.1, "fell": False, "seed": 0, "distance_m": 1.0},
                       {"efficiency_m_per_j": 0.05, "fell": True, "distance_m": 0.0})
    assert rows == [("distance_m", "0", "1", "-"), ("efficiency_m_per_j", "0.05", "0.1", "2"),
                    ("fell", "yes", "no", "-")]
