"""The messages the nodes exchange, in engineering units, independent of the wire format.

These are the semantic protocol: the controller, the thruster ECUs and the plant talk in these
objects.  The wire format (CAN IDs, bit layout, scaling, E2E counter and CRC) lives in
``dbc/dphil.dbc`` and ``dphil.canbus.codec``; a transport either carries these objects directly or
encodes them to CAN frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, IntFlag

#: The seven self-triggered command channels of the paper's Table 3, in order.
CHANNELS: tuple[str, ...] = ("p1", "p2", "p3", "p4", "p5", "p6", "beta6")
#: Thruster numbers 1..6.
THRUSTERS: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
#: The nodes of a run, in lockstep order (plant first: it is the time master).
ROLES: tuple[str, ...] = ("plant", "controller", "ecu1", "ecu2", "ecu3", "ecu4", "ecu5", "ecu6")


class NodeId(IntEnum):
    """CANopen-style node IDs (heartbeat ID = 0x700 + node ID)."""

    CONTROLLER = 0x01
    PLANT = 0x02
    ECU1 = 0x11
    ECU2 = 0x12
    ECU3 = 0x13
    ECU4 = 0x14
    ECU5 = 0x15
    ECU6 = 0x16

    @staticmethod
    def ecu(thruster: int) -> NodeId:
        """Node ID of thruster ``thruster``'s ECU (1..6)."""
        return NodeId(0x10 + thruster)


class NmtState(IntEnum):
    """CANopen NMT states carried by a heartbeat."""

    BOOTUP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


class ThrusterStatus(IntFlag):
    """Status bits in thruster feedback."""

    READY = 0x01  # ECU running and applying commands
    FAILSAFE = 0x02  # controller lost: holding, then ramping pitch to zero
    SATURATED = 0x04  # commanded thrust beyond the thruster's limit
    FAULT = 0x08  # thruster not able to produce thrust


@dataclass(frozen=True, slots=True)
class Command:
    """A self-triggered command on one channel: pitch ratio in [-1, 1], or bearing in degrees.

    ``channel`` is one of :data:`CHANNELS`; for ``beta6`` the value is the azimuth bearing in
    degrees in (-180, 180], for ``p1``..``p6`` the pitch ratio p_s.
    """

    channel: str
    value: float


@dataclass(frozen=True, slots=True)
class ThrusterFeedback:
    """What a thruster ECU reports: actual pitch ratio p_h, thrust, bearing and status."""

    thruster: int
    pitch_ratio: float
    thrust_n: float
    bearing_deg: float
    status: int


@dataclass(frozen=True, slots=True)
class PositionMeasurement:
    """Measured position (north, east, in a local DP frame) and heading; only eta is measured."""

    x_m: float
    y_m: float
    psi_deg: float


@dataclass(frozen=True, slots=True)
class SimSync:
    """Lockstep time master: step ``step`` (sim time = step * dt) has begun."""

    step: int


@dataclass(frozen=True, slots=True)
class SimAck:
    """Lockstep: node ``node`` has finished its work for step ``step``."""

    node: int
    step: int


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """CANopen heartbeat of node ``node``."""

    node: int
    state: int


class NmtCommandSpecifier(IntEnum):
    """CANopen NMT module control commands (CiA 301)."""

    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


@dataclass(frozen=True, slots=True)
class NmtCommand:
    """CANopen NMT command ``command`` (a :class:`NmtCommandSpecifier`) to node ``node``
    (0: every node), sent by the NMT master on COB-ID 0x000."""

    command: int
    node: int


Message = (Command | ThrusterFeedback | PositionMeasurement | SimSync | SimAck | Heartbeat
           | NmtCommand)
