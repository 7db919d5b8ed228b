"""The robot runtime assembled: the control loop and the link service over one servo bus.

``Runtime`` builds a ``ControlLoop`` (``loop``: the fixed-rate loop, the shared controller, the
safety) and a ``RobotService`` (``service``: the link's request handlers and status) on top of it;
``rhex-robot run`` hands ``service`` to the link server and runs ``loop`` in the main thread.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from firmware_py.config import RobotConfig
from firmware_py.runtime.loop import ControlLoop
from firmware_py.runtime.service import RobotService
from firmware_py.runtime.servo_bus import ServoBusProtocol
from shared.controller import Mode
from shared.link.messages import Request
from shared.schema import Design


class Runtime:
    def __init__(self, config: RobotConfig, bus: ServoBusProtocol, design: Design, *, store: Any = None,
                 sampler: Any = None, warnings: list[str] | None = None,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep,
                 recorder: Any = None) -> None:
        self.loop = ControlLoop(config, bus, design, sampler=sampler, clock=clock, sleep=sleep, recorder=recorder)
        self.service = RobotService(self.loop, config, store=store, warnings=warnings)

    def attach_link(self, stats: Any) -> None:
        """The link server's stats (its authentication mode among them) feed the link watchdog and status."""
        self.loop.link_stats = stats
        self.service.link_stats = stats

    def run(self, start_mode: Mode | str | None = None, max_ticks: int | None = None) -> bool:
        return self.loop.run(start_mode, max_ticks)

    def request_shutdown(self) -> None:
        self.loop.request_shutdown()

    def handle(self, request: Request) -> dict[str, Any]:
        return self.service.handle(request)

    def status(self) -> dict[str, Any]:
        return self.service.status()
