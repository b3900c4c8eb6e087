"""The answer floor: a stand-in controller on drake-franka-driver's protocol
that does next to nothing (each status answered at once with a joint hold,
:class:`~.franka_controller.RestCommand`), so that the share of ticks a
machine answers in time with the simulated arm and the motion capture running
can be told from what the controller's own cost takes away
(``apps/lcm_measure.py --answer-floor-seconds``; docs/hardware.md, "The
answer floor")."""

from __future__ import annotations

import time
from typing import Callable, Optional

import numpy as np

from ..resolution import resolve
from .franka_controller import (FrankaControllerChannels, RestCommand, decode_franka_status, drive_limits,
                                franka_controller_scenario)
from .franka_driver import PERIOD
from .messages import MessageError, encode_command


class HoldingStandIn:
    """Answers every status on ``channels.status`` at once, in its callback,
    with ``RestCommand``'s hold of the joints where the first status found
    them (the drives' limits less the limiter's margin, rate-limited;
    gravity excluded, as the driver wants), its ``utime`` echoed.

    Args:
        scenario: the scenario of the arm (its model, drives, ``robot.sensor``).
        lcm: a ``DrakeLcm``.
        channels: the driver's channels.
        clock: stamps arrivals and sends (default ``time.monotonic``).
    """

    def __init__(self, scenario, lcm, channels: Optional[FrankaControllerChannels] = None,
                 clock: Callable[[], float] = time.monotonic):
        resolved = resolve(franka_controller_scenario(scenario, 1)[0], warn=False)
        limit, max_step = drive_limits(resolved)
        self.hold = RestCommand(resolved.robot, limit, max_step, PERIOD)
        self.lcm, self.channels, self.clock = lcm, channels or FrankaControllerChannels(), clock
        self.rows = []  # (utime, receive, send, CPU s) per answer
        self.undecodable = 0
        self.last_arrival = None
        lcm.Subscribe(self.channels.status, self._on_status)

    def _on_status(self, data) -> None:
        t_rx, cpu0 = self.clock(), time.thread_time()
        try:
            status = decode_franka_status(data)
        except MessageError:
            self.undecodable += 1
            return
        if self.last_arrival is None:
            self.hold.start(status.position, np.zeros(status.position.size))
        self.last_arrival = t_rx
        tau = self.hold.command(status.position, status.velocity)
        self.lcm.Publish(self.channels.command, encode_command(status.utime, tau))
        self.rows.append((status.utime, t_rx, self.clock(), time.thread_time() - cpu0))

    def spin(self, idle_exit: float, should_stop=lambda: False) -> bool:
        """Answers until ``idle_exit`` s pass without a status after the first
        (True: the arm's loop is over) or ``should_stop()`` (False)."""
        while not should_stop():
            self.lcm.HandleSubscriptions(20)
            if self.last_arrival is not None and self.clock() - self.last_arrival > idle_exit:
                return True
        return False

    def array(self) -> np.ndarray:
        return np.array(self.rows, dtype=float).reshape(-1, 4)

    def report(self) -> dict:
        rows = self.array()
        cpu = rows[:, 3] * 1e6
        return {"answers": int(len(rows)), "undecodable": self.undecodable,
                "cpu_per_answer_us": ({"p50": float(np.percentile(cpu, 50)), "p99": float(np.percentile(cpu, 99))}
                                      if len(rows) else None)}
