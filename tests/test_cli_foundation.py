"""The console scripts: help, nominal, validate, preview, and errors a user can act on."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys

import pytest

from firmware_py.cli import main as robot_main
from offboard.cli import main as codesign_main
from shared.buehler import clock_for
from shared.schema import nominal_design

SCRIPTS = {"rhex-robot": "firmware_py.cli", "rhex-codesign": "offboard.cli", "rhex-hil": "hil.cli"}


def run_script(name, *args, stdin=None):
    return subprocess.run([sys.executable, "-m", SCRIPTS[name], *args], input=stdin, capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_every_script_has_help_with_subcommands(name):
    r = run_script(name, "--help")
    assert r.returncode == 0
    assert "COMMAND" in r.stdout


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_unknown_subcommand_is_a_usage_error_without_traceback(name):
    r = run_script(name, "frobnicate")
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "invalid choice" in r.stderr


def test_nominal_prints_a_valid_design(capsys):
    assert codesign_main(["nominal"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == nominal_design().to_dict()


def test_validate_accepts_a_valid_file(tmp_path, capsys):
    f = tmp_path / "d.json"
    f.write_text(nominal_design().to_json())
    assert codesign_main(["validate", str(f)]) == 0


def test_validate_prints_every_problem_and_exits_2(tmp_path, capsys):
    obj = nominal_design().to_dict()
    obj["gait"]["period_s"] = 9
    obj["morphology"]["wheg_thickness_mm"] = "thick"
    f = tmp_path / "d.json"
    f.write_text(json.dumps(obj))
    assert codesign_main(["validate", str(f)]) == 2
    err = capsys.readouterr().err
    assert "gait.period_s" in err and "0.3 .. 3" in err
    assert "morphology.wheg_thickness_mm" in err


def test_validate_of_a_missing_file_is_a_clear_error():
    r = run_script("rhex-codesign", "validate", "/no/such/design.json")
    assert r.returncode == 2
    assert "/no/such/design.json" in r.stderr and "Traceback" not in r.stderr


def test_preview_prints_the_trajectory_as_csv(tmp_path, capsys):
    f = tmp_path / "d.json"
    f.write_text(nominal_design().to_json())
    assert robot_main(["preview", str(f), "--seconds", "2", "--rate", "50"]) == 0
    rows = list(csv.reader(io.StringIO(capsys.readouterr().out)))
    assert rows[0] == ["t_s"] + [f"leg{i}_deg" for i in range(1, 7)]
    assert len(rows) == 1 + 101
    clock = clock_for(nominal_design().gait)
    for row in rows[1:]:
        t = float(row[0])
        for (a, _), cell in zip(clock.targets(t), row[1:]):
            assert float(cell) == pytest.approx(math.degrees(a), abs=1e-3)
    # unwrapped: the last row is one full turn past the first
    assert float(rows[-1][1]) - float(rows[1][1]) == pytest.approx(360.0, abs=1e-3)


def test_preview_reads_a_gait_only_file_from_stdin():
    gait_only = nominal_design().to_dict()
    del gait_only["morphology"]
    r = run_script("rhex-robot", "preview", "-", "--seconds", "0.1", "--rate", "10", stdin=json.dumps(gait_only))
    assert r.returncode == 0, r.stderr
    assert len(r.stdout.strip().splitlines()) == 3


@pytest.mark.parametrize("args", [["--rate", "0"], ["--seconds", "-1"], ["--rate", "nan"]])
def test_preview_rejects_bad_numbers(tmp_path, args):
    f = tmp_path / "d.json"
    f.write_text(nominal_design().to_json())
    r = run_script("rhex-robot", "preview", str(f), *args)
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_preview_of_an_invalid_design_names_the_problem(tmp_path):
    obj = nominal_design().to_dict()
    obj["gait"]["duty_factor"] = 1.5
    f = tmp_path / "d.json"
    f.write_text(json.dumps(obj))
    r = run_script("rhex-robot", "preview", str(f))
    assert r.returncode == 2
    assert "gait.duty_factor" in r.stderr and "Traceback" not in r.stderr
