"""``dphil plant``: the simulated ship (and environment) against a bus."""

from __future__ import annotations

import argparse

from dphil.cli.role import add_role_args, run_role


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``plant`` subcommand."""
    p = sub.add_parser(
        "plant",
        help="run the simulated ship against a bus (time master in lockstep runs)",
        description="Integrates the ship under the thrust reported by the thruster ECUs plus "
                    "wind and waves, and sends the measured position and heading. In lockstep "
                    "mode it is the time master (sync frames).",
    )
    add_role_args(p)
    p.set_defaults(func=lambda args: run_role("plant", args))
