"""``dphil ecu``: one simulated thruster ECU (firmware_sim) against a bus."""

from __future__ import annotations

import argparse

from dphil.cli.role import add_role_args, run_role


def add_ecu_args(p: argparse.ArgumentParser) -> None:
    """The ECU's options (shared with ``python -m firmware_sim``)."""
    p.add_argument("--thruster", type=int, required=True, choices=range(1, 7), metavar="N",
                   help="thruster number 1..6 (6 is the azimuth)")
    add_role_args(p)
    p.set_defaults(func=lambda args: run_role(f"ecu{args.thruster}", args))


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``ecu`` subcommand."""
    p = sub.add_parser(
        "ecu",
        help="run one simulated thruster ECU against a bus",
        description="Simulated thruster ECU: holds the last pitch-ratio command, applies the "
                    "backlash-like hysteresis of eq. (5), reports actual pitch, thrust and "
                    "status, sends a CANopen heartbeat.",
    )
    add_ecu_args(p)
