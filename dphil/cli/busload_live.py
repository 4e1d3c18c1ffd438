"""``dphil busload -i IFACE -c CHANNEL``: the live mode of ``dphil busload`` (the table
refreshed about once a second on a terminal; JSON and HTML written at the end or on Ctrl-C)."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import can

from dphil.busload.live import measure_live
from dphil.busload.meter import DEFAULT_WINDOWS, HISTOGRAM_SAMPLES, BusLoadMeter, Names
from dphil.busload.report import format_table, write_html
from dphil.canbus.listen_only import NotSilent, Silence, silence
from dphil.canbus.port import BusInfo, open_bus, resolve_bus
from dphil.canbus.rxqueue import RxQueue
from dphil.cli.busload_output import warn_late, write_json_report
from dphil.errors import BusError
from dphil.resources import dbc_path
from dphil.run.signals import StopSignals


def run_live(args: argparse.Namespace) -> int:
    """Measure the bus until --duration or Ctrl-C; print the table, write --json/--html."""
    if args.against is not None:
        print("dphil busload: error: --against compares logs; record the live bus with --log "
              "and compare the files", file=sys.stderr)
        return 2
    try:
        names = Names.from_dbc(args.dbc or dbc_path()) if args.dbc is not None else None
        bitrate = None if args.interface in ("virtual", "socketcan") else int(args.bitrate)
        data = {"data_bitrate": int(args.data_bitrate)} if args.data_bitrate and bitrate else {}
        fd: dict[str, Any] = {"fd": True, **data} if args.fd else {}
        silent = _silence(args, bitrate) if args.listen_only else None
        args.controller = f"; {silent.how}" if silent else ""
        bus, info = open_bus(args.interface, args.channel, bitrate, **fd,
                             **(silent.kwargs if silent else {}))
    except NotSilent as exc:
        print(f"dphil busload: error: --listen-only: {exc}", file=sys.stderr)
        return 2
    except BusError as exc:
        print(f"dphil busload: error: {exc}", file=sys.stderr)
        return 1
    except (OSError, ValueError) as exc:
        print(f"dphil busload: error: {exc}", file=sys.stderr)
        return 2
    if info.channel in (None, "None", ""):
        bus.shutdown()
        print("dphil busload: error: no channel: give -c/--channel (or CAN_CHANNEL)",
              file=sys.stderr)
        return 2
    meter = BusLoadMeter(bitrate=args.bitrate, stuffing=args.stuffing,
                         windows=tuple(args.window or DEFAULT_WINDOWS), names=names,
                         data_bitrate=args.data_bitrate,
                         interval_samples=HISTOGRAM_SAMPLES if args.html else 0)
    return _measure(args, bus, info, meter)


def _silence(args: argparse.Namespace, bitrate: int | None) -> Silence:
    """How to open the bus with its controller listen-only (NotSilent: no known way)."""
    cfg, _ = resolve_bus(args.interface, args.channel, bitrate)
    return silence(str(cfg["interface"]), cfg.get("channel"))


def _measure(args: argparse.Namespace, bus: can.BusABC, info: BusInfo,
             meter: BusLoadMeter) -> int:
    """Measure, then report and write; the bus is shut down whatever happens."""
    # as candump -r / -d: a large queue, and its drops counted
    rx = RxQueue.attach(bus, name="bus-load", sees_all=True)
    live = sys.stdout.isatty() and not (args.quiet or args.json == "-")
    print(f"dphil busload: measuring {info.describe()} (listening only"
          f"{getattr(args, 'controller', '')}"
          f"{f', {args.duration:g} s' if args.duration else ', Ctrl-C to stop'})",
          file=sys.stderr)

    def refresh(elapsed_s: float) -> None:
        so_far = rx.dropped() if rx is not None else None
        if so_far is not None:  # the drops so far, in the table too
            meter.note_rx_dropped(so_far)
        if live:  # the table in place, about once a second
            sys.stdout.write("\x1b[H\x1b[2J" + format_table(meter.report().data) +
                             f"\n{elapsed_s:.0f} s\n")
            sys.stdout.flush()

    t0 = time.monotonic()
    interrupted = False
    try:
        measured = measure_live(bus, meter, args.duration, args.record, refresh, rx=rx)
    except KeyboardInterrupt:  # Ctrl-C: what was measured is reported and written, exit 130
        # (the stop begun: later signals only counted while the report is written)
        if StopSignals.active is not None:
            StopSignals.active.stop_begun = True
        measured, interrupted = time.monotonic() - t0, True
    finally:
        if rx is not None:
            meter.note_rx_dropped(rx.dropped())
        bus.shutdown()
    report = meter.report()
    warn_late(report.data, meter.reorder_margin)
    if rx is not None and meter.rx_dropped:
        print(f"warning: the kernel dropped {meter.rx_dropped} frames on this socket (its "
              f"receive queue of {rx.rcvbuf_bytes // 2048} kB was full): they are in no figure"
              + (f" and not in {args.record}" if args.record else ""), file=sys.stderr)
    if not (args.quiet or args.json == "-"):
        print(format_table(report.data))
    print(f"dphil busload: {meter.frames} frames in {measured:.1f} s on {info.describe()}"
          + (f"; recorded to {args.record}" if args.record else ""), file=sys.stderr)
    try:
        write_json_report(args.json, report.data)
        if args.html:
            write_html(args.html, report, title=f"dphil bus load: {info.describe()}")
    except (OSError, ValueError) as exc:
        print(f"dphil busload: error: cannot write report: {exc}", file=sys.stderr)
        return 2
    return _stopped_code() if interrupted else 0


def _stopped_code() -> int:
    """128 + the signal that stopped the measurement (130 for Ctrl-C, 143 SIGTERM, 129
    SIGHUP), as every command exits."""
    active = StopSignals.active
    return active.exit_code() if active is not None else 130
