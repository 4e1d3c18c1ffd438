"""``python -m firmware_sim --thruster N ...``: one simulated thruster ECU (as ``dphil ecu``)."""

import argparse
import sys

from dphil.cli.ecu import add_ecu_args


def main(argv: list[str] | None = None) -> int:
    """Parse the ECU options and run it."""
    p = argparse.ArgumentParser(prog="python -m firmware_sim",
                                description="Simulated thruster ECU on a CAN bus.")
    add_ecu_args(p)
    args = p.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    from dphil.run.signals import ignore_stop_signals, process_ends_with_command

    process_ends_with_command()  # a late signal after the stop sequence is ignored
    rc = main()
    ignore_stop_signals()
    sys.exit(rc)
