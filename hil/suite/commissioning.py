"""Helpers of the commissioning tests: a factory-fresh simulated bus whose servos the test plugs in,
and ``rhex-robot setup`` answered the way a person at the bench answers it.

``FactoryBus`` runs ``rhex-hil bus --pty --factory N`` with its standard input and output as the
control channel (``plug`` -> ``PLUGGED n``); ``run_setup`` runs ``rhex-robot setup`` and, at each
"Plug in the servo for leg ..." prompt, plugs the servos the test asks for and presses Enter.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from hil.rig import module_cmd

START_TIMEOUT_S = 20.0


def _readline(proc: subprocess.Popen, timeout_s: float) -> str:
    """One line of ``proc``'s stdout ('' at its end); ``TimeoutError`` if none comes in time."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    deadline = time.monotonic() + timeout_s
    buf = getattr(proc, "_line_buf", b"")
    while b"\n" not in buf:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            proc._line_buf = buf  # type: ignore[attr-defined]
            raise TimeoutError(f"{' '.join(map(str, proc.args))}: no line within {timeout_s:g} s")
        ready, _, _ = select.select([fd], [], [], remaining)
        if not ready:
            continue
        chunk = os.read(fd, 4096)
        if not chunk:
            proc._line_buf = b""  # type: ignore[attr-defined]
            return buf.decode(errors="replace")
        buf += chunk
    line, rest = buf.split(b"\n", 1)
    proc._line_buf = rest  # type: ignore[attr-defined]
    return line.decode(errors="replace") + "\n"


@dataclass
class FactoryBus:
    """``rhex-hil bus --pty --factory N``: N servos as they leave the factory, none plugged in."""

    proc: subprocess.Popen
    path: str
    log: Path

    power: str | None = None

    @classmethod
    def start(cls, workdir: Path, count: int = 6, *extra: str) -> FactoryBus:
        return cls.from_command(workdir, module_cmd("hil.cli", "bus", "--pty", "--factory", str(count), *extra))

    @classmethod
    def from_command(cls, workdir: Path, argv: Sequence[str]) -> FactoryBus:
        """The bus ``argv`` starts (an ``rhex-hil bus --factory`` command line), run in ``workdir``."""
        workdir.mkdir(parents=True, exist_ok=True)
        log = workdir / "factory-bus.log"
        with log.open("ab") as err:
            proc = subprocess.Popen(list(argv), stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err,
                                    cwd=workdir)
        lines = [_readline(proc, START_TIMEOUT_S)]
        if "--power-socket" in argv and lines[0].startswith("BUS "):
            lines.append(_readline(proc, START_TIMEOUT_S))
        if not lines[0].startswith("BUS ") or not all(line.startswith(("BUS ", "POWER ")) for line in lines):
            proc.kill()
            raise RuntimeError(f"rhex-hil bus --factory printed {lines!r}: {log.read_text()[-1500:]}")
        power = lines[1].split()[1] if len(lines) > 1 else None
        return cls(proc, lines[0].split()[1], log, power)

    def command(self, line: str) -> str:
        assert self.proc.stdin is not None
        self.proc.stdin.write(line.encode() + b"\n")
        self.proc.stdin.flush()
        return _readline(self.proc, 5.0).strip()

    def plug(self, servo: int | None = None) -> int:
        answer = self.command("plug" if servo is None else f"plug {servo}")
        assert answer.startswith("PLUGGED "), answer
        return int(answer.split()[1])

    def unplug(self, servo: int | None = None) -> int:
        answer = self.command("unplug" if servo is None else f"unplug {servo}")
        assert answer.startswith("UNPLUGGED "), answer
        return int(answer.split()[1])

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        for stream in (self.proc.stdin, self.proc.stdout):
            if stream is not None:
                stream.close()


@dataclass
class SetupRun:
    returncode: int
    lines: list[str] = field(default_factory=list)
    prompts: int = 0
    stderr: str = ""


def run_setup(bus: FactoryBus, args: Sequence[str], at_prompt: Callable[[int, str], object] | None = None,
              timeout_s: float = 60.0, cwd: Path | None = None) -> SetupRun:
    """``rhex-robot setup --bus BUS ARGS``; at the k-th prompt ``at_prompt(k, prompt)`` (default: plug
    the next servo) runs, then Enter is pressed; if it returns False, standard input ends instead."""
    at_prompt = at_prompt or (lambda k, prompt: bus.plug())
    proc = subprocess.Popen(module_cmd("firmware_py.cli", "setup", "--bus", bus.path, *args), stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=cwd)
    run = SetupRun(-1)
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            line = _readline(proc, max(0.1, deadline - time.monotonic()))
            if not line:
                break
            run.lines.append(line.rstrip("\n"))
            if line.startswith("Plug in the servo for leg"):
                run.prompts += 1
                assert proc.stdin is not None
                if at_prompt(run.prompts, line) is False:
                    proc.stdin.close()
                    continue
                proc.stdin.write(b"\n")
                proc.stdin.flush()
        run.returncode = proc.wait(max(1.0, deadline - time.monotonic()))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        assert proc.stderr is not None
        run.stderr = proc.stderr.read().decode(errors="replace")
        for stream in (proc.stdin, proc.stdout, proc.stderr):
            if stream is not None and not stream.closed:
                stream.close()
    return run


def robot(*args: str, timeout_s: float = 60.0, cwd: Path | None = None,
          input_text: str | None = None) -> subprocess.CompletedProcess:
    """``rhex-robot ARGS`` to completion."""
    return subprocess.run(module_cmd("firmware_py.cli", *args), capture_output=True, text=True, timeout=timeout_s,
                          cwd=cwd, input=input_text)
