"""The three programs against malformed input: exit 2 and one line ``PROG: error: ...``, never a traceback
or "internal error" (issue 16 red-team pass)."""

from __future__ import annotations

import pytest

from firmware_py.cli import main as robot_main
from hil.cli import main as hil_main
from offboard.cli import main as codesign_main

SYNTHETIC = "offboard.opt.synthetic:hartmann_trial"


def _one_line_error(capsys, prog):
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"{prog}: error: "), err
    assert "internal error" not in err and "Traceback" not in err
    return lines[0]


@pytest.fixture
def a_file(tmp_path):
    path = tmp_path / "taken"
    path.write_text("not a folder\n")
    return path


def test_optimize_out_naming_an_existing_file_is_exit_2(a_file, capsys):
    assert codesign_main(["optimize", "--evaluator", SYNTHETIC, "--method", "random", "--trials", "2",
                          "--no-export", "--quiet", "--out", str(a_file)]) == 2
    assert "--out" in _one_line_error(capsys, "rhex-codesign") and a_file.read_text() == "not a folder\n"


def test_campaign_out_naming_an_existing_file_is_exit_2(a_file, capsys):
    assert codesign_main(["campaign", "--evaluator", "offboard.campaign.synthetic:terrain_trial", "--method",
                          "random", "--trials", "2", "--terrains", "flat", "--no-export", "--quiet",
                          "--out", str(a_file)]) == 2
    assert "--out" in _one_line_error(capsys, "rhex-codesign")


def test_export_out_naming_an_existing_file_is_exit_2(a_file, capsys):
    assert codesign_main(["export", "examples/nominal.json", "--out", str(a_file)]) == 2
    assert "--out" in _one_line_error(capsys, "rhex-codesign")


def test_resume_of_a_file_is_exit_2(a_file, capsys):
    assert codesign_main(["optimize", "--resume", str(a_file)]) == 2
    _one_line_error(capsys, "rhex-codesign")
    assert codesign_main(["campaign", "--resume", str(a_file)]) == 2
    _one_line_error(capsys, "rhex-codesign")


# Every subcommand that reads a design file, against hostile design files.

HOSTILE_DESIGNS = {
    "nested": '{"schema": "rhex-design/1", "meta": ' + "[" * 100_000 + "]" * 100_000 + "}",
    "huge_int": '{"schema": "rhex-design/1", "gait": {"period_s": ' + "9" * 400 + ', "duty_factor": 0.4, '
                '"slow_start_deg": 0, "slow_end_deg": 30}}',
    "nan": '{"schema": "rhex-design/1", "gait": {"period_s": NaN, "duty_factor": 0.4, "slow_start_deg": 0, '
           '"slow_end_deg": 30}, "morphology": {"front_wheg_length_mm": 58, "back_wheg_length_mm": 58, '
           '"wheg_thickness_mm": Infinity}}',
    "not_json": "{not json",
    "binary": "\x00\xff\xfe",
    "empty": "",
    "array": "[]",
    "huge_meta": '{"schema": "rhex-design/1", "gait": {"period_s": 2, "duty_factor": 0.4, "slow_start_deg": 0, '
                 '"slow_end_deg": 30}, "meta": {"x": "' + "m" * 7000 + '"}}',
}


def _design_file(tmp_path, kind):
    if kind == "folder":
        (tmp_path / "folder.json").mkdir()
    elif kind == "oversized":
        (tmp_path / "oversized.json").write_bytes(b" " * (2 << 20))
    elif kind != "missing":
        (tmp_path / f"{kind}.json").write_bytes(HOSTILE_DESIGNS[kind].encode("latin-1"))
    return str(tmp_path / f"{kind}.json")


DESIGN_COMMANDS = {
    "validate": (codesign_main, "rhex-codesign", lambda f, d: ["validate", f]),
    "push": (codesign_main, "rhex-codesign", lambda f, d: ["push", f, "--link", "/dev/no-such-link"]),
    "whegs": (codesign_main, "rhex-codesign", lambda f, d: ["whegs", f, "--link", "/dev/no-such-link"]),
    "export": (codesign_main, "rhex-codesign", lambda f, d: ["export", f, "--out", str(d / "out")]),
    "evaluate": (codesign_main, "rhex-codesign", lambda f, d: ["evaluate", f]),
    "view": (codesign_main, "rhex-codesign", lambda f, d: ["view", f]),
    "render": (codesign_main, "rhex-codesign", lambda f, d: ["render", f, "--out", str(d / "x.gif")]),
    "preview": (robot_main, "rhex-robot", lambda f, d: ["preview", f]),
    "twin-check": (hil_main, "rhex-hil", lambda f, d: ["twin-check", f]),
    "bus --twin": (hil_main, "rhex-hil", lambda f, d: ["bus", "--pty", "--twin", "--design", f]),
}


@pytest.mark.timeout(60)
@pytest.mark.parametrize("command", list(DESIGN_COMMANDS))
def test_every_design_reading_command_refuses_hostile_design_files_in_one_line(tmp_path, capsys, command):
    main, prog, argv = DESIGN_COMMANDS[command]
    for kind in [*HOSTILE_DESIGNS, "folder", "oversized", "missing"]:
        path = _design_file(tmp_path, kind)
        assert main(argv(path, tmp_path)) == 2, kind
        err = capsys.readouterr().err
        assert "internal error" not in err and "Traceback" not in err, (kind, err)
        if command == "validate":  # lists every problem, one per line, under the file's name
            assert err.startswith(path), err
        else:
            lines = err.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), (kind, err)


# Robot configs, key files, port URLs and baud rates.

HOSTILE_CONFIGS = {
    "nested": "[robot]\nname = " + "[" * 100_000 + "]" * 100_000 + "\n",
    "huge_int": "[loop]\nrate_hz = " + "9" * 400 + "\n",
    "nan": "[loop]\nrate_hz = nan\n",
    "not_toml": "[robot\n",
    "binary": "\x00\xff",
    "long_name": '[robot]\nname = "' + "n" * 10_000 + '"\n',
}


@pytest.mark.timeout(60)
def test_hostile_robot_configs_are_one_line_errors(tmp_path, capsys):
    for kind, text in HOSTILE_CONFIGS.items():
        path = tmp_path / f"{kind}.toml"
        path.write_bytes(text.encode("latin-1"))
        for main, prog, argv in (
                (robot_main, "rhex-robot", ["run", "--bus", "rhexsim://", "--link", "pty", "--insecure",
                                            "--state-dir", str(tmp_path / "state"), "--config", str(path)]),
                (hil_main, "rhex-hil", ["bus", "--pty", "--twin", "--design", "examples/nominal.json",
                                        "--robot-config", str(path)])):
            assert main(argv) == 2, (kind, argv[0])
            _one_line_error(capsys, prog)


def _key_files(tmp_path):
    from shared.link.auth import write_new_key

    out = {}
    for kind, text, mode in (("short", "abcd\n", 0o600), ("not_hex", "zz\n", 0o600), ("binary", "\xff\x00", 0o600),
                             ("oversized", "ab" * 100_000, 0o600), ("readable_by_others", None, 0o644)):
        path = tmp_path / f"{kind}.key"
        if text is None:
            write_new_key(path)
        else:
            path.write_bytes(text.encode("latin-1"))
        path.chmod(mode)
        out[kind] = str(path)
    (tmp_path / "folder.key").mkdir()
    out["folder"] = str(tmp_path / "folder.key")
    out["missing"] = str(tmp_path / "missing.key")
    return out


@pytest.mark.timeout(60)
def test_hostile_key_files_are_one_line_errors_on_both_ends(tmp_path, capsys):
    from shared.link.transport import PtyTransport

    silent = PtyTransport()
    try:
        for kind, key in _key_files(tmp_path).items():
            for argv in (["status"], ["mode", "stop"], ["push", "examples/nominal.json"], ["trial", "--seconds", "1"],
                         ["whegs", "examples/nominal.json"]):
                assert codesign_main([*argv, "--link", silent.path, "--key", key, "--timeout", "0.2"]) == 2, kind
                _one_line_error(capsys, "rhex-codesign")
            assert robot_main(["run", "--bus", "rhexsim://", "--link", "pty", "--key", key,
                               "--state-dir", str(tmp_path / "state")]) == 2, kind
            line = _one_line_error(capsys, "rhex-robot")
            if kind == "readable_by_others":
                assert f"chmod 600 {key}" in line
    finally:
        silent.close()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("url", ["", "garbage://x", "can://", "can://nope/x", "socket://", "socket://256.1.1.1:99999",
                                 "loop://?logging=x", "rhexsim://?ids=x", "/"])
def test_hostile_port_urls_are_one_line_errors(tmp_path, capsys, url):
    state = str(tmp_path / "state")
    for main, prog, argv in (
            (codesign_main, "rhex-codesign", ["status", "--link", url, "--timeout", "0.2"]),
            (robot_main, "rhex-robot", ["scan", "--bus", url]),
            (robot_main, "rhex-robot", ["run", "--bus", url, "--link", "pty", "--insecure", "--state-dir", state]),
            (robot_main, "rhex-robot", ["run", "--bus", "rhexsim://", "--link", url, "--insecure", "--state-dir", state])):
        assert main(argv) == 2, argv
        _one_line_error(capsys, prog)


NON_FINITE = ["nan", "inf", "1e999", "-5"]
OPTION_CASES = [
    (codesign_main, ["status", "--link", "/dev/null", "--baud"], NON_FINITE + ["9" * 30, "0"]),
    (robot_main, ["run", "--bus", "rhexsim://", "--link", "pty", "--insecure", "--link-baud"], NON_FINITE + ["9" * 30, "0"]),
    (codesign_main, ["evaluate", "examples/nominal.json", "--indent"], NON_FINITE + ["9" * 30]),
    (codesign_main, ["evaluate", "examples/nominal.json", "--duration"], NON_FINITE),
    (codesign_main, ["trial", "--link", "/dev/null", "--seconds"], NON_FINITE),
    (robot_main, ["preview", "examples/nominal.json", "--seconds"], NON_FINITE),
    (robot_main, ["preview", "examples/nominal.json", "--rate"], NON_FINITE),
    (codesign_main, ["export", "examples/nominal.json", "--out", "/tmp/x", "--width-mm"], NON_FINITE),
    (codesign_main, ["optimize", "--trials"], ["-5", "x", "0"]),
    (codesign_main, ["optimize", "--seed"], ["-5", "x"]),
]


@pytest.mark.parametrize("main, argv, values", OPTION_CASES, ids=[" ".join(c[1][:1] + c[1][-1:]) for c in OPTION_CASES])
def test_absurd_numbers_in_options_are_refused_at_parse_time(capsys, main, argv, values):
    for value in values:
        with pytest.raises(SystemExit) as info:
            main([*argv, value])
        err = capsys.readouterr().err
        assert info.value.code == 2 and "error:" in err.splitlines()[-1] and "Traceback" not in err, (argv, value)


def test_push_of_a_design_too_large_for_a_frame_is_exit_2_naming_meta(tmp_path, capsys):
    path = _design_file(tmp_path, "huge_meta")
    assert codesign_main(["push", path, "--link", "/dev/no-such-link"]) == 2
    line = _one_line_error(capsys, "rhex-codesign")
    assert "meta" in line and "bytes" in line


def test_push_of_a_design_with_nan_lists_that_field_and_the_others(tmp_path, capsys):
    path = _design_file(tmp_path, "nan")
    assert codesign_main(["push", path, "--link", "/dev/no-such-link"]) == 2
    line = _one_line_error(capsys, "rhex-codesign")
    assert "gait.period_s: must be a finite number" in line and "morphology.wheg_thickness_mm" in line


def test_run_files_tampered_with_hostile_json_are_refused_on_resume_in_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    assert codesign_main(["optimize", "--evaluator", SYNTHETIC, "--method", "random", "--trials", "2", "--no-export",
                          "--quiet", "--workers", "1", "--out", str(out)]) == 0
    capsys.readouterr()
    good = (out / "trials.jsonl").read_bytes()
    for hostile in (b'{"index": ' + b"9" * 400 + b"}\n", b'{"x": ' + b"[" * 100_000 + b"]" * 100_000 + b"}\n"):
        (out / "trials.jsonl").write_bytes(good + hostile)
        assert codesign_main(["optimize", "--resume", str(out), "--trials", "3", "--quiet"]) == 2
        _one_line_error(capsys, "rhex-codesign")
    (out / "trials.jsonl").write_bytes(good)
    (out / "run.json").write_text('{"schema": ' + "[" * 100_000 + "]" * 100_000 + "}")
    assert codesign_main(["optimize", "--resume", str(out), "--quiet"]) == 2
    _one_line_error(capsys, "rhex-codesign")


def test_campaign_file_tampered_with_hostile_json_is_refused_on_resume_in_one_line(tmp_path, capsys):
    out = tmp_path / "c"
    out.mkdir()
    (out / "campaign.json").write_text('{"trials": ' + "9" * 400 + "}")
    assert codesign_main(["campaign", "--resume", str(out), "--quiet"]) == 2
    _one_line_error(capsys, "rhex-codesign")


@pytest.mark.parametrize("command", ["optimize", "campaign", "evaluate"])
def test_a_seed_past_what_a_run_can_read_back_is_refused(capsys, command):
    with pytest.raises(SystemExit) as info:
        codesign_main([command, *(["examples/nominal.json"] if command == "evaluate" else []), "--seed", "9" * 30])
    assert info.value.code == 2 and "too large" in capsys.readouterr().err


@pytest.mark.timeout(60)
def test_an_endless_design_on_standard_input_is_refused(tmp_path):
    import subprocess
    import sys

    with open("/dev/zero", "rb") as endless:
        result = subprocess.run([sys.executable, "-m", "offboard.cli", "validate", "-"], stdin=endless,
                                capture_output=True, text=True, timeout=50)
    assert result.returncode == 2 and "larger than" in result.stderr and "internal error" not in result.stderr
