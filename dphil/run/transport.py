"""Transports: how a message one node sends reaches the others.

The nodes are the same in every run; the transport is what differs.  :class:`DirectTransport`
hands messages from node to node inside one process (optionally through the codec's quantiser, so
that a receiver sees exactly what a CAN frame would carry); the bus transports (python-can virtual
or SocketCAN) encode frames with the codec and are in dphil.run.hil.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence

from dphil.protocol.messages import Message
from dphil.protocol.node import Node

Tap = Callable[[int, str, Message], None]


class Transport(ABC):
    """Carries messages between nodes."""

    @abstractmethod
    def publish(self, k: int, sender: Node, messages: Sequence[Message]) -> None:
        """Send ``messages`` from ``sender`` during step ``k``."""


class DirectTransport(Transport):
    """In-process broadcast: every other node's ``handle`` is called at once, in node order."""

    def __init__(self, nodes: Sequence[Node], quantize: Callable[[Message], Message] | None = None,
                 tap: Tap | None = None) -> None:
        self.nodes = list(nodes)
        self.quantize = quantize
        self.tap = tap
        self.sent = 0

    def publish(self, k: int, sender: Node, messages: Sequence[Message]) -> None:
        q = self.quantize
        for msg in messages:
            if q is not None:
                msg = q(msg)
            self.sent += 1
            if self.tap is not None:
                self.tap(k, sender.name, msg)
            for node in self.nodes:
                if node is not sender:
                    node.handle(msg)
