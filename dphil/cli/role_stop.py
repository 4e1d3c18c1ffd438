"""A role's start check and stop, for :mod:`dphil.cli.role`: the alive check before an armed
controller transmits, zero pitch on every channel at the stop, the report and trace written,
and :func:`tell`, the stop sequence's line on stderr that is never an error."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path
from typing import Any

from dphil.jsonio import dumps, whole_or_none
from dphil.run.traces import save_trace


def tell(text: str) -> None:
    """A line on stderr, never an error: after a SIGHUP the terminal is gone (EIO), a `| tee`
    may have ended (EPIPE), and the stop sequence must go on all the same."""
    with contextlib.suppress(OSError, ValueError):
        print(text, file=sys.stderr, flush=True)


def zero_pitch(port: Any, gate: Any, args: argparse.Namespace, t_end_s: float,
                say: Any) -> None:
    """Zero pitch on every channel, three times (fresh counters): one lost frame must not
    leave a thruster at pitch.  A failing send is reported and the next one still tried."""
    zero = gate.zero()
    port.outgoing = None
    ok = 0
    for _ in range(3):
        try:
            port.send(zero, time.time() if args.mode == "realtime" else t_end_s)
            ok += 1
        except Exception as exc:  # the bus may be the reason we stop
            tell(f"dphil: zero pitch not sent: {exc}")
        time.sleep(0.02)
    say(f"commanded zero pitch on {len(zero)} channels ({ok} of 3 sends)")


def write_outputs(role: str, args: argparse.Namespace, node: Any, port: Any, bus: Any,
                   info: Any, gate: Any, signals: int) -> None:
    """The role's report (JSON) and trace (npz), if asked for."""
    from dphil.canbus.faults import FaultyBus
    from dphil.canbus.listen_only import ListenOnlyBus
    from dphil.run.realtime import lateness_stats

    report: dict[str, Any] = {"role": role, "bus": info.describe(), **port.report(),
                              "events": [[k, text] for k, text in node.events],
                              "signals": signals}
    for layer in (bus, getattr(bus, "inner", None)):  # faults over listen-only over the bus
        if isinstance(layer, ListenOnlyBus):
            report["listen_only"] = layer.report()
        elif isinstance(layer, FaultyBus):
            report["faults"] = layer.report()
    if gate is not None:
        report["safety"] = gate.report()
    if args.mode == "realtime":
        report["lateness"] = lateness_stats(port.stats.lateness_s)
    if args.report_out:
        with whole_or_none(Path(args.report_out)) as part:
            part.write_text(dumps(report, indent=1) + "\n")
    if args.trace_out:
        save_trace(node, Path(args.trace_out))


def alive_check(port: Any, codec: Any, timeout_s: float, say: Any) -> None:
    """Listen first: every expected ECU must send a heartbeat before we transmit."""
    from dphil.protocol.messages import Heartbeat, NmtState

    expected = {0x10 + i for i in range(1, 7)}
    seen: set[int] = set()
    node = port.node
    original = node.handle

    def spy(msg: Any) -> None:
        if isinstance(msg, Heartbeat):  # CANopen: only an OPERATIONAL node is alive
            if msg.state == NmtState.OPERATIONAL:
                seen.add(msg.node)
            else:
                seen.discard(msg.node)
        original(msg)

    node.handle = spy
    deadline = time.monotonic() + timeout_s
    try:
        while not expected <= seen and time.monotonic() < deadline:
            port.wait(0.1)
    finally:
        node.handle = original
    missing = sorted(expected - seen)
    if missing:
        raise RuntimeError("thruster ECUs not alive (no OPERATIONAL heartbeat within "
                           f"{timeout_s:g} s): " + ", ".join(f"node 0x{m:02X}" for m in missing)
                           + "; use --no-alive-check to override")
    say(f"all {len(expected)} thruster ECUs alive")
