"""``dphil busload LOG``: bus load per CAN ID and channel from a log, optionally against another."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from dphil.busload.meter import DEFAULT_BITRATE, DEFAULT_WINDOWS, BusLoadMeter, Names, analyse_log
from dphil.busload.report import compare, format_comparison, format_table, to_json, write_html
from dphil.canbus.framebits import Stuffing
from dphil.resources import dbc_path


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def register(subparsers: Any) -> None:
    """Add the ``busload`` subcommand."""
    p = subparsers.add_parser(
        "busload",
        help="bus load per CAN ID and channel from a candump/ASC/BLF log",
        description=(
            "Bit-exact bus load per CAN ID and logical channel from a log (candump -L .log with "
            "a fast parser; .asc, .blf and other formats through python-can). Loads are against "
            "a nominal bitrate; peak loads over sliding windows."
        ),
    )
    p.add_argument("log", type=Path, help="log file (.log candump -L, .asc, .blf, ...)")
    p.add_argument(
        "--dbc",
        nargs="?",
        const="",
        default=None,
        metavar="FILE",
        help="name IDs from this DBC (--dbc alone: the packaged dphil.dbc); without: raw IDs",
    )
    p.add_argument(
        "--bitrate",
        type=_positive,
        default=DEFAULT_BITRATE,
        help=f"nominal bitrate in bit/s (default {DEFAULT_BITRATE})",
    )
    p.add_argument(
        "--stuffing",
        choices=[s.value for s in Stuffing],
        default=Stuffing.EXACT.value,
        help="stuff-bit model (default exact)",
    )
    p.add_argument(
        "--window",
        type=_positive,
        action="append",
        metavar="S",
        help="sliding window for peak load in s; repeatable (default 0.1 and 1)",
    )
    p.add_argument("--json", type=Path, metavar="OUT", help="write the report as JSON")
    p.add_argument("--html", type=Path, metavar="OUT", help="write a self-contained HTML report")
    p.add_argument(
        "--against", type=Path, metavar="B.log", help="compare with a second run, per channel"
    )
    p.set_defaults(func=run)


def _analyse(path: Path, args: argparse.Namespace, names: Names | None) -> BusLoadMeter:
    meter = BusLoadMeter(
        bitrate=args.bitrate,
        stuffing=args.stuffing,
        windows=tuple(args.window or DEFAULT_WINDOWS),
        names=names,
    )
    return analyse_log(path, meter)


def _warn_bad(meter: BusLoadMeter) -> None:
    if meter.bad_lines:
        print(f"warning: {meter.bad_lines} bad log line(s) skipped:", file=sys.stderr)
        for line in meter.bad_line_examples[:10]:
            print(f"  {line}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Analyse, print the table, write JSON/HTML; 2 on bad input, 1 if no frame was usable."""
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
    print(format_table(data))
    comparison = None
    if other is not None:
        _warn_bad(other)
        other_data = other.report().data
        rows = compare(data, other_data)
        comparison = (rows, str(args.log), str(args.against))
        print()
        print(format_comparison(*comparison))
        data = dict(data, against=other_data, comparison=rows)
    try:
        if args.json:
            args.json.write_text(to_json(data), encoding="utf-8")
        if args.html:
            write_html(
                args.html, report, title=f"dphil bus load: {args.log.name}", comparison=comparison
            )
    except (OSError, ValueError) as exc:
        print(f"dphil busload: error: cannot write report: {exc}", file=sys.stderr)
        return 2
    if meter.frames == 0 and meter.error_frames == 0:
        print(f"dphil busload: error: no usable frame in {args.log}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run ``busload`` alone (for ``python -m dphil.cli.busload``)."""
    parser = argparse.ArgumentParser(prog="dphil")
    register(parser.add_subparsers())
    args = parser.parse_args(["busload", *(argv if argv is not None else sys.argv[1:])])
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
