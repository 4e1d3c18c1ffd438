"""dphil's in-process bus (interface "inproc"): one read-only frame fanned out per send,
acceptance filters on delivery, SocketCAN-like own messages, blocking recv without polling."""

import copy
import pickle
import random
import threading
import time
import uuid

import can
import pytest

from dphil.canbus import inproc
from dphil.canbus.inproc import InprocBus, InprocFrame, compile_filters, open_channels
from dphil.canbus.port import BusPort, id_filters, open_bus
from dphil.nodes.safety import reaches_hardware


@pytest.fixture
def chan():
    return f"test-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def buses(chan):
    opened = []

    def make(**kw):
        bus = InprocBus(chan, **kw)
        opened.append(bus)
        return bus

    yield make
    for bus in opened:
        bus.shutdown()


def frame(arb=0x101, data=b"\x01\x02", ext=False, ts=1.5, **kw):
    return can.Message(arbitration_id=arb, data=bytearray(data), is_extended_id=ext,
                       timestamp=ts, **kw)


def test_every_other_bus_gets_the_same_frame_object(buses):
    a, b, c = buses(), buses(), buses()
    msg = frame()
    a.send(msg)
    fb, fc = b.recv(0), c.recv(0)
    assert fb is fc  # one frame for every receiver: nothing copied per receiver
    assert fb is not msg  # ... and not the sender's object, which stays as it was
    assert isinstance(fb, InprocFrame) and isinstance(fb, can.Message)
    assert (fb.arbitration_id, bytes(fb.data), fb.timestamp, fb.is_extended_id) == (
        0x101, b"\x01\x02", 1.5, False)
    assert fb.is_rx and fb.channel == a.channel
    assert msg.is_rx and msg.channel is None  # the sender's message untouched
    assert a.recv(0) is None  # no own message by default (SocketCAN's default)
    assert b.recv(0) is None and c.recv(0) is None
    msg.data[0] = 0xFF  # the sender may reuse its message: what was delivered stays
    assert bytes(fb.data) == b"\x01\x02"


def test_received_frames_are_read_only(buses):
    a, b = buses(), buses()
    a.send(frame())
    f = b.recv(0)
    with pytest.raises(AttributeError, match="read-only"):
        f.timestamp = 3.0
    with pytest.raises(AttributeError):
        del f.dlc
    with pytest.raises(TypeError):
        f.data[0] = 0  # bytes
    mutable = copy.copy(f)  # python-can's copy: an ordinary Message
    assert type(mutable) is can.Message and mutable.equals(f)
    mutable.timestamp = 3.0
    assert f.timestamp == 1.5
    again = pickle.loads(pickle.dumps(f))
    assert isinstance(again, InprocFrame) and again.equals(f)


def test_order_is_one_global_order(buses):
    a, b, c = buses(), buses(), buses()
    for i in range(5):
        (a if i % 2 else b).send(frame(arb=0x100 + i))
    got_c = [c.recv(0).arbitration_id for _ in range(5)]
    assert got_c == [0x100 + i for i in range(5)]
    assert [f.arbitration_id for f in iter(lambda: a.recv(0), None)] == [0x100, 0x102, 0x104]


def test_concurrent_senders_every_receiver_sees_the_same_order(buses):
    senders = [buses() for _ in range(3)]
    rx = [buses(), buses()]

    def blast(bus, base):
        for i in range(300):
            bus.send(frame(arb=base + (i % 16)))

    threads = [threading.Thread(target=blast, args=(s, 0x100 * (n + 1)))
               for n, s in enumerate(senders)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    seen = [[f for f in iter(lambda b=b: b.recv(0), None)] for b in rx]
    assert len(seen[0]) == 900 and all(x is y for x, y in zip(*seen, strict=True))


def test_filters_applied_on_delivery(buses):
    a = buses()
    b = buses(can_filters=id_filters({0x101, 0x103}))
    for arb in (0x100, 0x101, 0x102, 0x103):
        a.send(frame(arb=arb))
    a.send(frame(arb=0x101, ext=True))  # same number, 29-bit: not accepted
    assert b.pending == 2  # filtered when delivered, not in recv: nothing else queued
    assert [b.recv(0).arbitration_id for _ in range(2)] == [0x101, 0x103]
    assert b.recv(0) is None
    b.set_filters([{"can_id": 0x200, "can_mask": 0x700}])  # 0x200-0x2FF, either ID length
    for arb, ext in ((0x2AB, False), (0x1AB, False), (0x2AB, True)):
        a.send(frame(arb=arb, ext=ext))
    assert [(f.arbitration_id, f.is_extended_id) for f in iter(lambda: b.recv(0), None)] == [
        (0x2AB, False), (0x2AB, True)]
    b.set_filters(None)
    a.send(frame(arb=0x7FF))
    assert b.recv(0).arbitration_id == 0x7FF


def test_error_frames_pass_every_filter(buses):
    a, b = buses(), buses(can_filters=id_filters({0x101}))
    a.send(can.Message(arbitration_id=0x088, is_error_frame=True, is_extended_id=False,
                       dlc=8, data=bytes(8)))
    f = b.recv(0)
    assert f is not None and f.is_error_frame


def test_filter_semantics_are_python_cans():
    """compile_filters agrees with BusABC._matches_filters on random filters and frames."""
    rng = random.Random(7)
    ref = InprocBus(f"ref-{uuid.uuid4().hex[:6]}")
    try:
        for _ in range(300):
            filters = []
            for _ in range(rng.randint(1, 4)):
                f = {"can_id": rng.getrandbits(29), "can_mask": rng.choice(
                    [0x7FF, 0x1FFFFFFF, 0x700, 0x0, rng.getrandbits(29)])}
                if rng.random() < 0.6:
                    f["extended"] = rng.random() < 0.5
                filters.append(f)
            match = compile_filters(filters)
            ref._filters = filters
            for _ in range(20):
                ext = rng.random() < 0.5
                base = rng.choice([f["can_id"] for f in filters])
                arb = (base ^ (rng.getrandbits(3) if rng.random() < 0.5 else 0)) & (
                    0x1FFFFFFF if ext else 0x7FF)
                m = can.Message(arbitration_id=arb, is_extended_id=ext)
                assert match(m) == ref._matches_filters(m), (filters, hex(arb), ext)
    finally:
        ref.shutdown()
    assert compile_filters(None) is None and compile_filters([]) is None


def test_receive_own_messages(buses):
    a, b = buses(receive_own_messages=True, can_filters=id_filters({0x101})), buses()
    a.send(frame(arb=0x101))
    a.send(frame(arb=0x102))  # own frames pass the bus's own filters too
    own = a.recv(0)
    assert own.arbitration_id == 0x101 and not own.is_rx  # a TX echo, as on SocketCAN
    assert a.recv(0) is None
    other = b.recv(0)
    assert other.is_rx and other is not own
    assert b.recv(0).arbitration_id == 0x102


def test_timestamps(buses):
    a, b = buses(), buses()
    a.send(frame(ts=12.25))
    assert b.recv(0).timestamp == 12.25  # the sender's stamp (dphil: sim time in lockstep)
    c = buses(preserve_timestamps=False)
    before = time.time()
    c.send(frame(ts=12.25))
    assert before <= b.recv(0).timestamp <= time.time()


def test_recv_zero_timeout_returns_at_once_and_timeout_waits(buses):
    a, b = buses(), buses()
    t0 = time.perf_counter()
    for _ in range(1000):
        assert b.recv(0) is None
        assert b.recv(timeout=0.0) is None
    assert time.perf_counter() - t0 < 1.0  # no sleeping on an empty queue
    t0 = time.monotonic()
    assert b.recv(timeout=0.05) is None
    assert time.monotonic() - t0 >= 0.045  # it waited (on the condition) for the timeout
    got = []
    waiter = threading.Thread(target=lambda: got.append(b.recv(timeout=5.0)))
    waiter.start()
    time.sleep(0.05)
    a.send(frame(arb=0x123))
    waiter.join(timeout=5.0)
    assert not waiter.is_alive() and got[0].arbitration_id == 0x123


def test_shutdown(chan):
    a, b = InprocBus(chan), InprocBus(chan)
    assert open_channels()[chan] == 2
    got = []
    waiter = threading.Thread(target=lambda: got.append(b.recv(timeout=None)))
    waiter.start()
    time.sleep(0.05)
    b.shutdown()
    waiter.join(timeout=5.0)
    assert not waiter.is_alive() and got == [None]  # a waiting recv is woken
    with pytest.raises(can.CanOperationError):
        b.recv(0)
    with pytest.raises(can.CanOperationError):
        b.send(frame())
    b.shutdown()  # idempotent
    a.send(frame())  # nobody left to receive: fine
    assert open_channels()[chan] == 1
    a.shutdown()
    assert chan not in open_channels()  # the channel goes with its last bus


def test_shutdown_discards_queued_frames(chan):
    a, b = InprocBus(chan), InprocBus(chan)
    a.send(frame())
    assert b.pending == 1
    b.shutdown()
    assert b.pending == 0
    a.shutdown()


def test_python_can_knows_the_interface(chan):
    assert "inproc" in can.VALID_INTERFACES and "inproc" in can.interfaces.BACKENDS
    inproc.register()  # idempotent
    with can.Bus(interface="inproc", channel=chan) as a, \
            can.Bus(interface="inproc", channel=chan,
                    can_filters=id_filters({0x101})) as b:
        assert isinstance(a, InprocBus)
        a.send(frame(arb=0x100))
        a.send(frame(arb=0x101))
        assert b.recv(0.1).arbitration_id == 0x101 and b.recv(0) is None
    bus, info = open_bus("inproc", chan)
    try:
        assert isinstance(bus, InprocBus) and info.interface == "inproc"
        assert {"interface": "inproc", "channel": chan} in InprocBus._detect_available_configs()
    finally:
        bus.shutdown()
    assert not reaches_hardware("inproc", None) and not reaches_hardware("inproc", "can0")


def test_bus_port_over_inproc_decodes_and_never_mutates(chan):
    from dphil.canbus.codec import Codec
    from dphil.protocol.messages import PositionMeasurement

    class Sink:
        name = "sink"

        def __init__(self):
            self.got = []

        def handle(self, msg):
            self.got.append(msg)

    codec = Codec.from_dbc()
    ids = set(codec.ids_of(PositionMeasurement))
    tx = BusPort(Sink(), InprocBus(chan), Codec.from_dbc())
    rxs = [BusPort(Sink(), InprocBus(chan, can_filters=id_filters(ids)), Codec.from_dbc(), ids)
           for _ in range(2)]
    try:
        tx.send([PositionMeasurement(1.0, -2.0, 0.1)], 0.5)
        for p in rxs:
            assert p.drain() == 1  # an InprocFrame would raise if the codec or port wrote to it
            assert p.node.got and p.codec.stats.to_dict()["totals"] == {"OK": 1}
    finally:
        for p in (tx, *rxs):
            p.bus.shutdown()


def test_default_channel():
    with InprocBus() as a, can.Bus(interface="inproc") as b:
        assert a.channel == b.channel == inproc.DEFAULT_CHANNEL
        a.send(frame())
        assert b.recv(0) is not None
