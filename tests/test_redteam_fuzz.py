"""Every parser a hostile link, file or servo bus reaches, fuzzed: nothing crashes, nothing corrupted
gets through a CRC or an HMAC (a few thousand cases each here; ``benchmarks/bench_fuzz.py`` runs 10^6)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "bench_fuzz", Path(__file__).resolve().parent.parent / "benchmarks" / "bench_fuzz.py")
bench_fuzz = importlib.util.module_from_spec(_SPEC)
sys.modules.setdefault("bench_fuzz", bench_fuzz)  # its dataclasses look their module up
_SPEC.loader.exec_module(bench_fuzz)

CASES = 2000


@pytest.mark.parametrize("target", sorted(bench_fuzz.TARGETS))
def test_fuzzed_inputs_never_crash_a_parser(target):
    counts = bench_fuzz.fuzz(target, CASES, seed=16)
    assert counts.crashes == 0, f"{counts.first_crash}; first input: {counts.crash_inputs[:1]!r}"
    assert counts.cases == CASES and counts.refused > CASES // 2
    if target in bench_fuzz.INTEGRITY_CHECKED:
        assert counts.accepted == 0, f"{counts.accepted} corrupted {target} inputs passed the integrity check"


def test_the_fuzzer_does_see_a_parser_that_crashes(monkeypatch):
    """The harness counts a crash when a parser raises something undocumented (so zero means zero)."""
    import shared.schema

    def broken(data, *args, **kwargs):
        raise RecursionError("as json.loads did on deep nesting")

    monkeypatch.setattr(shared.schema, "parse_design_json", broken)
    counts = bench_fuzz.fuzz("design", 50, seed=1)
    assert counts.crashes == 50 and "RecursionError" in counts.first_crash
