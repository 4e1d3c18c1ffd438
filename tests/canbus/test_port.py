"""A node's bus port: forged, replayed, out-of-range and flooded frames are rejected and
counted, never applied; error frames and ENOBUFS do not stop the node."""

import uuid

import can
import pytest

from dphil.canbus.codec import Codec
from dphil.canbus.e2e import protect
from dphil.canbus.faults import FaultyBus
from dphil.canbus.port import BusPort
from dphil.protocol.messages import Command
from dphil.run.roles import accepted_ids, make_node
from dphil.scenario import load_scenario

SC = load_scenario("paper")


@pytest.fixture
def pair():
    ch = f"t-{uuid.uuid4().hex[:6]}"
    codec = Codec.from_dbc()
    ecu = make_node("ecu1", SC)
    port = BusPort(ecu, can.Bus(interface="virtual", channel=ch), codec,
                   accepted_ids("ecu1", codec))
    rogue = can.Bus(interface="virtual", channel=ch)
    yield port, rogue, Codec.from_dbc()
    port.bus.shutdown()
    rogue.shutdown()


def test_forged_replayed_out_of_range_and_flood_are_never_applied(pair):
    port, rogue, sender = pair
    good = sender.encode(Command("p1", 0.5))
    rogue.send(good)
    port.drain()
    assert port.node.p_target == pytest.approx(0.5, abs=1e-4)
    # forged payload: our ID, a value of -1, the CRC left as it was
    forged = bytearray(good.data)
    forged[2:4] = (-32767).to_bytes(2, "little", signed=True)
    rogue.send(can.Message(arbitration_id=good.arbitration_id, data=forged,
                           is_extended_id=False))
    # replay of the good frame (same counter) and a flood of replays
    for _ in range(500):
        rogue.send(good)
    # out of range with a valid CRC and the next counter: raw -32768 is below -1
    oor = bytearray(sender.encode(Command("p1", 0.4)).data)
    oor[2:4] = (-32768).to_bytes(2, "little", signed=True)
    protect(sender._spec_for(Command("p1", 0.0)).data_id, oor, (oor[1] & 15))
    rogue.send(can.Message(arbitration_id=good.arbitration_id, data=oor, is_extended_id=False))
    # wrong length and an unknown ID
    rogue.send(can.Message(arbitration_id=good.arbitration_id, data=b"\x01", is_extended_id=False))
    port.drain()
    assert port.node.p_target == pytest.approx(0.5, abs=1e-4)  # nothing bad was applied
    counts = port.codec.stats.to_dict()["messages"]["Cmd_p1"]
    assert counts["CRC_ERROR"] == 1
    assert counts["REPEATED"] == 500
    assert counts["OUT_OF_RANGE"] == 1
    assert counts["BAD_LENGTH"] == 1
    assert port.codec.stats.rejected() == 503


def test_error_frames_are_counted_and_skipped(pair):
    port, rogue, sender = pair
    rogue.send(can.Message(is_error_frame=True, arbitration_id=0x20000004, dlc=8))
    rogue.send(sender.encode(Command("p1", -0.25)))
    port.drain()
    assert port.stats.error_frames == 1
    assert port.node.p_target == pytest.approx(-0.25, abs=1e-4)


def test_enobufs_is_retried_then_counted():
    ch = f"t-{uuid.uuid4().hex[:6]}"
    inner = can.Bus(interface="virtual", channel=ch)
    listener = can.Bus(interface="virtual", channel=ch)
    bus = FaultyBus(inner, "controller", ["enobufs:p1:1.0"], seed=1)
    codec = Codec.from_dbc()
    port = BusPort(make_node("controller", SC), bus, codec)
    port.send([Command("p1", 0.1), Command("p2", 0.2)], 0.0)  # p1 always refused, p2 fine
    assert port.stats.send_failed == 1 and port.stats.send_retries >= 10
    got = [codec.decode(f).message for f in iter(lambda: listener.recv(timeout=0.0), None)]
    assert got == [Command("p2", pytest.approx(0.2, abs=1e-4))]
    bus.shutdown()
    listener.shutdown()
