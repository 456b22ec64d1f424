"""The tests' stack: :class:`service.stack.launch.LocalStack` (real processes on loopback), on
the simulated clock paced to real time unless a test asks for the wall clock.

Paced lockstep keeps the wall-clock sleeps of these tests meaningful ("0.15 s into the
move" is at most 0.15 s of simulated time), while a slow or frozen host only slows
simulated time down: no drive brakes for lack of setpoints. A test that only waits for
events may run faster than real time (``pace=3``: at most 3 simulated seconds per wall
second). Tests that need exact simulated instants use :mod:`service.testing` instead.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from service.stack.launch import LocalStack, free_port

#: Wall seconds without a sign of the peer before it counts as dead, in these tests.
SIM_TIMEOUT = "2"


class Stack(LocalStack):
    def __init__(
        self,
        tmp: Path,
        *,
        clock: str = "sim",
        pace: float = 1.0,
        sim_args: tuple[str, ...] = (),
        serve_args: tuple[str, ...] = (),
        **kwargs: Any,
    ) -> None:
        if clock == "sim":
            sim_args = ("--pace", f"{pace:g}", "--sim-timeout", SIM_TIMEOUT, *sim_args)
            serve_args = ("--sim-timeout", SIM_TIMEOUT, *serve_args)
        super().__init__(tmp, clock=clock, sim_args=sim_args, serve_args=serve_args, **kwargs)


__all__ = ["Stack", "free_port"]
