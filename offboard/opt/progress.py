"""Progress of a run: trials done, failures, best so far and time left.

On a terminal it is a ``tqdm`` bar on stderr; otherwise (a log file, CI) an INFO line of this
module's logger every tenth of the budget or every ``every_s`` seconds, whichever comes first, and
one at the end. Below INFO (``-q``) neither is shown. A ``stream`` given explicitly takes both.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterable
from typing import IO

from .objectives import Objective, hypervolume_2d, pareto_indices
from .runlog import TrialRecord

log = logging.getLogger(__name__)


def format_duration(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    if seconds >= 3600:
        return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"
    if seconds >= 60:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds}s"


class BestSoFar:
    """The best value (one objective) or the front's hypervolume (pareto) over finished trials."""

    def __init__(self, objective: Objective) -> None:
        self.objective = objective
        self.best: tuple[float, ...] | None = None
        self.best_index: int | None = None
        self._points: list[tuple[float, ...]] = []

    def add(self, record: TrialRecord) -> None:
        if not record.ok or record.objective is None:
            return
        if self.objective.is_multi:
            self._points.append(tuple(record.objective))
        elif self.best is None or record.objective[0] > self.best[0]:
            self.best, self.best_index = tuple(record.objective), record.index

    @property
    def hypervolume(self) -> float:
        return hypervolume_2d(self._points, self.objective.ref_point)

    def describe(self) -> str:
        if self.objective.is_multi:
            if not self._points:
                return "front: none yet"
            return f"front {len(pareto_indices(self._points))} design(s), hypervolume {self.hypervolume:.4g}"
        if self.best is None:
            return "best: none yet"
        return f"best {self.objective.describe(self.best)} (trial {self.best_index})"


class Progress:
    """Reports a run of ``total`` trials of which ``done`` (already logged) count as finished."""

    def __init__(self, objective: Objective, total: int, done: Iterable[TrialRecord] = (),
                 stream: IO[str] | None = None, tty: bool | None = None, every_s: float = 30.0,
                 label: str = "optimize") -> None:
        self.stream = stream
        out = stream if stream is not None else sys.stderr
        self.tty = out.isatty() if tty is None else tty
        self.total = total
        self.label = label
        self.every_s = every_s
        self.best = BestSoFar(objective)
        self.failed = 0
        self.done = 0
        for record in done:
            self._count(record)
        self._initial = self.done
        self._start = time.monotonic()
        self._last_line = self._start
        self._last_decile = self.done * 10 // max(1, total)
        self._bar = None
        if self.tty and (stream is not None or log.isEnabledFor(logging.INFO)):
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=self.done, file=out, unit="trial", desc=label,
                             dynamic_ncols=True, leave=True)
            self._bar.set_postfix_str(self._postfix(), refresh=True)

    def _count(self, record: TrialRecord) -> None:
        self.done += 1
        self.failed += 0 if record.ok else 1
        self.best.add(record)

    def _postfix(self) -> str:
        failed = f", {self.failed} failed" if self.failed else ""
        return f"{self.best.describe()}{failed}"

    def time_left_s(self) -> float | None:
        new = self.done - self._initial
        if new <= 0:
            return None
        return (time.monotonic() - self._start) / new * (self.total - self.done)

    def line(self) -> str:
        left = self.time_left_s()
        eta = f", {format_duration(left)} left" if left is not None and self.done < self.total else ""
        return f"[{self.label}] {self.done}/{self.total} trials, {self._postfix()}{eta}"

    def trial_done(self, record: TrialRecord) -> None:
        self._count(record)
        if self._bar is not None:
            self._bar.update(1)
            self._bar.set_postfix_str(self._postfix(), refresh=True)
            return
        decile = self.done * 10 // max(1, self.total)
        now = time.monotonic()
        if decile != self._last_decile or now - self._last_line >= self.every_s or self.done == self.total:
            self._last_decile, self._last_line = decile, now
            if self.stream is not None:
                print(self.line(), file=self.stream, flush=True)
            else:
                log.info("%s", self.line())

    def tick(self) -> None:
        if self._bar is not None:
            self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
