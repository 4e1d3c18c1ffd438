"""The thruster ECUs are CANopen NMT slaves, checked against an independent CANopen stack: the
`canopen` library as NMT master on the same python-can virtual bus stops, starts and resets each
ECU and reads its state from the heartbeats, as it would a real device."""

from __future__ import annotations

import threading
import time

import can
import canopen
import pytest

from dphil.canbus.codec import Codec
from dphil.canbus.port import BusPort
from dphil.protocol.messages import Command, ThrusterFeedback
from dphil.run.realtime import run_realtime
from dphil.run.roles import accepted_ids, make_node


@pytest.fixture
def ecu_on_bus(paper):
    """ECU 1 stepping on the wall clock (heartbeat every 0.1 s) on a private virtual bus."""
    from dataclasses import replace

    sc = replace(paper, protocol=replace(paper.protocol, heartbeat_period_s=0.1))
    channel = f"nmt-{id(sc)}"
    codec = Codec.from_dbc()
    node = make_node("ecu1", sc)
    bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    port = BusPort(node, bus, codec, accepted_ids("ecu1", codec))
    node.start(6000)
    stop = threading.Event()
    th = threading.Thread(target=run_realtime,
                          args=(port, 6000, 0.01, time.monotonic(), stop), daemon=True)
    th.start()
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.05  # its reader's recv timeout: the teardown waits for it (1 s)
    network.connect(interface="virtual", channel=channel)
    remote = canopen.RemoteNode(0x11, canopen.ObjectDictionary())
    network.add_node(remote)
    yield node, remote, network, channel
    stop.set()
    th.join(5)
    network.disconnect()
    bus.shutdown()


def test_canopen_master_stops_starts_and_resets_the_ecu(ecu_on_bus):
    node, remote, _, _ = ecu_on_bus
    assert remote.nmt.wait_for_heartbeat(timeout=2) == "OPERATIONAL"
    remote.nmt.state = "STOPPED"
    time.sleep(0.3)
    assert remote.nmt.wait_for_heartbeat(timeout=2) == "STOPPED"
    remote.nmt.state = "OPERATIONAL"
    time.sleep(0.3)
    assert remote.nmt.wait_for_heartbeat(timeout=2) == "OPERATIONAL"
    remote.nmt.send_command(0x81)  # reset node: boot-up, then PRE-OPERATIONAL
    remote.nmt.wait_for_bootup(timeout=2)
    assert remote.nmt.wait_for_heartbeat(timeout=2) == "PRE-OPERATIONAL"
    events = [text for _, text in node.events]
    assert any("NMT STOP" in e for e in events) and any("NMT RESET_NODE" in e for e in events)


def test_a_stopped_ecu_applies_no_command_and_sends_no_feedback(ecu_on_bus):
    node, remote, _, channel = ecu_on_bus
    tx = can.Bus(interface="virtual", channel=channel)
    codec = Codec.from_dbc()
    try:
        remote.nmt.state = "STOPPED"
        assert remote.nmt.wait_for_heartbeat(timeout=2) == "STOPPED"
        seen = can.Bus(interface="virtual", channel=channel)
        tx.send(codec.encode(Command("p1", 0.8)))
        time.sleep(0.5)
        assert node.p_target == 0.0 and node.u == 0.0  # not applied; pitch at neutral
        frames = []
        while (f := seen.recv(timeout=0.0)) is not None:
            frames.append(codec.decode(f).message)
        seen.shutdown()
        assert not any(isinstance(m, ThrusterFeedback) for m in frames)  # no PDO when STOPPED
        remote.nmt.state = "OPERATIONAL"
        time.sleep(0.3)
        tx.send(codec.encode(Command("p1", 0.8)))
        time.sleep(0.3)
        assert node.p_target == pytest.approx(0.8, abs=1e-3)  # started again: commands apply
    finally:
        tx.shutdown()
