"""Put one dphil node on your own python-can bus: here thruster ECU 1 (the simulated firmware
with the paper's hysteresis) on a virtual bus, with your code as the controller sending it a
pitch command and reading its feedback.  On real hardware use interface="socketcan" (or pcan,
vector, ...) and read docs/safety.md first: `dphil ecu --arm` is the command-line way.

    python examples/node_on_your_bus.py
"""

import threading
import time

import can

from dphil import load_scenario
from dphil.canbus.codec import Codec
from dphil.canbus.port import BusPort
from dphil.protocol.messages import Command, ThrusterFeedback
from dphil.run.realtime import run_realtime
from dphil.run.roles import accepted_ids, make_node

sc = load_scenario("paper")
codec = Codec.from_dbc()
ecu = make_node("ecu1", sc)  # the node: messages in, messages out, no bus, no clock
ecu_bus = can.Bus(interface="virtual", channel="your-bus")
port = BusPort(ecu, ecu_bus, codec, accepted_ids("ecu1", codec))  # the node on the bus
steps = 100  # 1 s of 10-ms steps
ecu.start(steps)
runner = threading.Thread(target=run_realtime, args=(port, steps, sc.run.dt_s, time.monotonic()))
runner.start()

yours = can.Bus(interface="virtual", channel="your-bus")  # your controller's side
mine = Codec.from_dbc()  # its own E2E counters
yours.send(mine.encode(Command("p1", 0.6)))
deadline = time.monotonic() + 3.0
while time.monotonic() < deadline:
    frame = yours.recv(timeout=0.5)
    if frame is None:
        continue
    msg = mine.decode(frame).message
    if isinstance(msg, ThrusterFeedback) and msg.thrust_n > 0:
        print(f"ECU 1 reports pitch {msg.pitch_ratio:.3f}, thrust {msg.thrust_n / 1e3:.1f} kN")
        break
runner.join()
ecu_bus.shutdown()
yours.shutdown()
