"""``dphil controller``: dphil's DP controller alone against a bus (e.g. real thruster ECUs)."""

from __future__ import annotations

import argparse

from dphil.cli.role import add_role_args, run_role


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``controller`` subcommand."""
    p = sub.add_parser(
        "controller",
        help="run dphil's controller alone against a bus (arming needed on real buses)",
        description="Run the NN-observer backstepping controller with self-triggered channels "
                    "against a bus. On any bus that can reach hardware (not virtual, not vcan*) "
                    "nothing is transmitted until --arm; it prints which bus it opened, first "
                    "listens for the thruster ECUs' heartbeats, enforces pitch magnitude and "
                    "rate limits, and commands zero pitch on exit or Ctrl-C.",
    )
    add_role_args(p)
    p.add_argument("--trigger", default="self",
                   choices=["self", "periodic", "periodic-matched", "event"],
                   help="transmission policy (default self)")
    p.add_argument("--period", type=float, default=None, metavar="S",
                   help="period for periodic policies")
    p.add_argument("--max-pitch", type=float, default=1.0, metavar="P",
                   help="limit |pitch ratio| of every command (default 1.0)")
    p.add_argument("--max-pitch-rate", type=float, default=0.0, metavar="P_PER_S",
                   help="limit the change of pitch ratio between commands, per second "
                        "(default 0 = off)")
    p.add_argument("--alive-timeout", type=float, default=3.0, metavar="S",
                   help="armed: how long to listen for the ECUs' heartbeats first (default 3)")
    p.add_argument("--no-alive-check", action="store_true",
                   help="armed: do not wait for the ECUs' heartbeats")
    p.set_defaults(func=lambda args: run_role("controller", args))
