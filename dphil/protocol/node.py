"""The node interface: messages in through ``handle``, work and messages out in ``step``.

The contract (as python-can's ``Listener``): ``start(n_steps)`` once, then per step
``handle`` for each received message and ``step(k)``, then ``finish(n_steps)`` once.
A node never touches a bus or a clock.  A runner calls ``step(k)`` once per sim step (lockstep
or wall clock) and a transport delivers what other nodes sent to ``handle``; so the same node
runs in the in-process simulation, on the virtual bus, on vcan and against real hardware.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from dphil.protocol.messages import Message


class Node(ABC):
    """One participant of the loop."""

    #: short name used in logs and reports (``controller``, ``plant``, ``ecu1``..)
    name: str = "node"

    def __init__(self) -> None:
        self.trace: dict[str, np.ndarray] = {}
        self.events: list[tuple[int, str]] = []  # (step, what happened): the fault timeline

    def event(self, k: int, text: str) -> None:
        """Record a detection or reaction at step ``k`` for the report's timeline."""
        self.events.append((k, text))

    def start(self, n_steps: int) -> None:
        """Get ready for a run of ``n_steps`` steps (allocate traces); called once, first."""
        return None

    def finish(self, n_steps: int) -> None:
        """Complete the traces after the last step; called once, last."""
        return None

    @abstractmethod
    def handle(self, msg: Message) -> None:
        """Take one received message (already decoded and checked)."""

    @abstractmethod
    def step(self, k: int) -> list[Message]:
        """Do the work of step ``k`` (sim time k * dt) and return the messages to send."""

    def catch_up(self) -> None:
        """Do what is left of the last step that only later steps need.  A real-time driver
        calls it after the step's frames are sent, in the slack before the next instant;
        ``step`` and ``finish`` do it first if it was not called, so calling it changes no
        result, only when the work is done."""
        return None

    def allocate_trace(self, n_steps: int, columns: dict[str, int]) -> None:
        """Preallocate the per-step trace arrays (NaN until written)."""
        self.trace = {
            name: np.full((n_steps, width) if width > 1 else n_steps, np.nan)
            for name, width in columns.items()
        }
