"""``dphil busload LOG``: bus load per CAN ID and channel from a log, optionally against another."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from dphil.busload.comparison import compare
from dphil.busload.meter import (
    DEFAULT_BITRATE,
    DEFAULT_WINDOWS,
    HISTOGRAM_SAMPLES,
    BusLoadMeter,
    BusLoadReport,
    ComparisonRow,
    Names,
    analyse_log,
)
from dphil.busload.report import format_comparison, format_table, write_html
from dphil.canbus.framebits import Stuffing
from dphil.cli.busload_output import warn_late, write_json_report
from dphil.resources import dbc_path

#: accepted ``--bitrate`` (bit/s) and ``--window`` (s): outside, the figures mean nothing
BITRATE_RANGE = (1_000.0, 20_000_000.0)
WINDOW_RANGE = (0.0001, 1_000_000.0)
#: exit status when a log holds less than its header declares (the report is still written)
EXIT_INCOMPLETE = 3

Comparison = tuple[list[ComparisonRow], str, str]

EPILOG = (
    "exit status: 0 analysed (bad lines are counted, warned and skipped); 1 no usable frame in "
    "LOG; 2 bad input (missing file, directory, unknown format, bad flag value); "
    f"{EXIT_INCOMPLETE} a log is truncated or corrupt (fewer frames than its file header "
    "declares: the report is written and covers what could be read)"
)


def _plain(x: float) -> str:
    """A number as written by hand: 1000, 20000000, 0.0001 (no exponent)."""
    return format(x, "f").rstrip("0").rstrip(".")


def _number_in(text: str, lo: float, hi: float, unit: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and lo <= value <= hi):
        raise argparse.ArgumentTypeError(
            f"must be a number of {unit} from {_plain(lo)} to {_plain(hi)}, got {text!r}"
        )
    return value


def _bitrate(text: str) -> float:
    return _number_in(text, *BITRATE_RANGE, "bit/s")


def _window(text: str) -> float:
    return _number_in(text, *WINDOW_RANGE, "seconds")


def register(subparsers: Any) -> None:
    """Add the ``busload`` subcommand."""
    p = subparsers.add_parser(
        "busload",
        help="bus load per CAN ID and channel from a candump/ASC/BLF log",
        description=(
            "Bit-exact bus load per CAN ID and logical channel from a log (candump -L .log with "
            "a vectorised parser; .asc, .blf and other formats through python-can) or a live bus "
            "(-i/-c). Loads are against a nominal bitrate; peak loads over sliding windows."
        ),
        epilog=EPILOG,
    )
    p.add_argument("log", type=Path, nargs="?",
                   help="log file (.log candump -L, .asc, .blf, ...); without it, -i/-c measure "
                        "a live bus")
    p.add_argument("-i", "--interface", default=None,
                   help="live: python-can interface (socketcan, pcan, vector, virtual, ...)")
    p.add_argument("-c", "--channel", default=None, help="live: channel, e.g. can0 or vcan0")
    p.add_argument("--duration", type=_window, default=None, metavar="S",
                   help="live: stop after S seconds (default: at Ctrl-C)")
    p.add_argument("--fd", action="store_true",
                   help="live: open the interface in CAN FD mode (python-can's fd=True)")
    p.add_argument("--listen-only", action="store_true",
                   help="live: open the CAN controller listen-only, taking no part in the bus "
                        "(no acknowledge, no error frame; CANoe's silent mode), as an unarmed "
                        "role does; refused where dphil knows no way (docs/safety.md, H2)")
    p.add_argument("--log", dest="record", type=Path, default=None, metavar="FILE",
                   help="live: also record every frame to FILE (format from the suffix, as "
                        "python-can's logger: .log, .asc, .blf, ...)")
    p.add_argument("-q", "--quiet", action="store_true", help="no table on stdout (warnings only)")
    _add_accounting_args(p)
    p.add_argument("--json", nargs="?", const="-", default=None, metavar="OUT",
                   help="the report as JSON: written to OUT, or, with no OUT, on stdout instead "
                        "of the table (as --json of simulate, hil and compare)")
    p.add_argument("--json-out", dest="json", metavar="FILE",
                   help="write the report as JSON to FILE (the same as --json FILE)")
    p.add_argument("--html", type=Path, metavar="OUT", help="write a self-contained HTML report")
    p.add_argument(
        "--against", type=Path, metavar="B.log", help="compare with a second run, per channel"
    )
    p.set_defaults(func=run)


def _add_accounting_args(p: argparse.ArgumentParser) -> None:
    """How frames are named and counted: --dbc, -b, --data-bitrate, --stuffing, --window."""
    p.add_argument(
        "--dbc",
        nargs="?",
        const="",
        default=None,
        metavar="FILE",
        help="name IDs from this DBC (--dbc alone: the packaged dphil.dbc); without: raw IDs",
    )
    p.add_argument(
        "-b",
        "--bitrate",
        type=_bitrate,
        default=DEFAULT_BITRATE,
        help=f"nominal bitrate in bit/s, {_plain(BITRATE_RANGE[0])} to {_plain(BITRATE_RANGE[1])} "
        f"(default {DEFAULT_BITRATE})",
    )
    p.add_argument(
        "--data-bitrate",
        type=_bitrate,
        default=None,
        metavar="B",
        help="CAN FD data-phase bitrate in bit/s: frames with BRS count their data phase at this "
        "bit time (default: every bit at the nominal bitrate, an upper bound)",
    )
    p.add_argument(
        "--stuffing",
        choices=[s.value for s in Stuffing],
        default=Stuffing.EXACT.value,
        help="stuff-bit model (default exact)",
    )
    p.add_argument(
        "--window",
        type=_window,
        action="append",
        metavar="S",
        help=f"sliding window for peak load in s, {_plain(WINDOW_RANGE[0])} to "
        f"{_plain(WINDOW_RANGE[1])}; repeatable (default 0.1 and 1)",
    )


def _analyse(path: Path, args: argparse.Namespace, names: Names | None) -> BusLoadMeter:
    return analyse_log(
        path,
        bitrate=args.bitrate,
        stuffing=args.stuffing,
        windows=tuple(args.window or DEFAULT_WINDOWS),
        names=names,
        data_bitrate=args.data_bitrate,
        interval_samples=HISTOGRAM_SAMPLES if args.html else 0,  # for its histograms
    )


def _warn_bad(meter: BusLoadMeter) -> None:
    if meter.bad_lines:
        print(f"warning: {meter.bad_lines} bad log line(s) skipped:", file=sys.stderr)
        for line in meter.bad_line_examples[:10]:
            print(f"  {line}", file=sys.stderr)
    for source in meter.incomplete_sources:
        print(
            f"warning: {source} is truncated or corrupt: the figures cover only the frames read "
            f"(exit status {EXIT_INCOMPLETE})",
            file=sys.stderr,
        )


def _comparison(
    other: BusLoadMeter, args: argparse.Namespace, data: dict[str, Any]
) -> tuple[Comparison, dict[str, Any]]:
    """The A/B comparison and the JSON with ``against`` and ``comparison``."""
    _warn_bad(other)
    if other.frames == 0 and other.error_frames == 0:
        print(
            f"warning: comparison log {args.against} has no usable frame; its side (B) of the "
            "comparison is all zero",
            file=sys.stderr,
        )
    other_data = other.report().data
    rows = compare(data, other_data)
    comparison = (rows, str(args.log), str(args.against))
    return comparison, dict(data, against=other_data, comparison=rows)


def _stdout_json(args: argparse.Namespace) -> bool:
    """``--json`` alone: the JSON goes to stdout, so nothing else may."""
    return bool(args.json == "-")


def _write(
    args: argparse.Namespace,
    report: BusLoadReport,
    data: dict[str, Any],
    comparison: Comparison | None,
) -> int:
    try:
        write_json_report(args.json, data)
        if args.html:
            write_html(
                args.html, report, title=f"dphil bus load: {args.log.name}", comparison=comparison
            )
    except (OSError, ValueError) as exc:
        print(f"dphil busload: error: cannot write report: {exc}", file=sys.stderr)
        return 2
    return 0


def run(args: argparse.Namespace) -> int:
    """Analyse, print the table, write JSON/HTML; exit status as in :data:`EPILOG`."""
    if args.log is None:
        if args.interface is None and args.channel is None:
            print("dphil busload: error: give a LOG file, or -i/--interface and -c/--channel "
                  "to measure a live bus", file=sys.stderr)
            return 2
        from dphil.cli.busload_live import run_live

        return run_live(args)
    if args.against is not None and args.record is not None:
        print("dphil busload: error: --log records a live bus; with a LOG file it does nothing",
              file=sys.stderr)
        return 2
    try:
        names = None
        if args.dbc is not None:
            names = Names.from_dbc(args.dbc or dbc_path())
        meter = _analyse(args.log, args, names)
        other = _analyse(args.against, args, names) if args.against else None
    except (OSError, ValueError) as exc:
        print(f"dphil busload: error: {exc}", file=sys.stderr)
        return 2
    _warn_bad(meter)
    report = meter.report()
    data = report.data
    warn_late(data, meter.reorder_margin)
    comparison: Comparison | None = None
    table = data
    if other is not None:
        comparison, data = _comparison(other, args, data)
    if _write(args, report, data, comparison):  # the files first: a closed pipe loses none
        return 2
    if not (args.quiet or _stdout_json(args)):
        print(format_table(table))
        if comparison is not None:
            print()
            print(format_comparison(*comparison))
    if meter.frames == 0 and meter.error_frames == 0:
        print(f"dphil busload: error: no usable frame in {args.log}", file=sys.stderr)
        return 1
    if meter.incomplete_sources or (other is not None and other.incomplete_sources):
        return EXIT_INCOMPLETE
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run ``busload`` alone (for ``python -m dphil.cli.busload``)."""
    parser = argparse.ArgumentParser(prog="dphil")
    register(parser.add_subparsers())
    args = parser.parse_args(["busload", *(argv if argv is not None else sys.argv[1:])])
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
