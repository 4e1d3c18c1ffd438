"""``dphil`` entry point: collects the subcommands, one module each (as cantools' subparsers/)."""

from __future__ import annotations

import argparse
import contextlib
import errno
import importlib
import logging
import sys
from typing import Any

from dphil.errors import DphilError, UsageError, naming

#: Subcommand modules under dphil.cli; each defines ``register(subparsers)`` which adds its
#: parser and sets ``func`` to a callable taking the parsed args and returning an exit code.
SUBCOMMANDS: tuple[str, ...] = (
    "simulate", "compare", "hil", "busload", "controller", "ecu", "plant", "sweep", "study",
    "report",
)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("dphil")
    except PackageNotFoundError:  # run from a checkout that is not installed
        return "unknown (not installed)"


class _VersionAction(argparse.Action):
    """``--version``: argparse's version action, with the version looked up only when asked
    (importlib.metadata costs 20-30 ms of every command's start otherwise)."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0,
                         help=help or "show program's version number and exit")

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        _write_stdout(f"dphil {_version()}\n")  # to stdout, as argparse's own
        parser.exit()


class _Parser(argparse.ArgumentParser):
    """argparse's parser, but a help text that cannot be written is an error: argparse drops
    an OSError of that write (``dphil --help > /dev/full`` printed nothing and exited 0)."""

    def print_help(self, file: Any = None) -> None:
        _write_stdout(self.format_help(), file)


def _write_stdout(text: str, file: Any = None) -> None:
    """``text`` to ``file`` (default stdout), flushed: an OSError if it cannot be written
    (:func:`console_main` makes it one line), also when stdout is closed."""
    file = file or sys.stdout
    if file is None:  # started with stdout closed (`>&-`), outside the dphil command
        raise OSError(errno.EBADF, "it is closed", STDOUT)
    file.write(text)
    file.flush()


def _chosen(argv: list[str]) -> str | None:
    """The subcommand ``argv`` names (its first word, if it is one), else None (also for a
    help or version option before it: the top-level help lists every subcommand)."""
    for token in argv:
        if token in ("-h", "--help", "--version"):
            return None
        if not token.startswith("-"):
            return token if token in SUBCOMMANDS else None
    return None


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser with every available subcommand registered, or only subcommand
    ``only`` (then no other subcommand's module is imported: ``dphil busload`` on a small log
    starts without the simulation's modules)."""
    parser = _Parser(
        prog="dphil",
        description="HIL bridge over CAN for DP ships with self-triggered thruster channels.",
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS if only is None else (only,):
        try:
            module = importlib.import_module(f"dphil.cli.{name}")
        except ModuleNotFoundError as exc:  # a subcommand not yet built
            if exc.name == f"dphil.cli.{name}":
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen subcommand."""
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(_chosen(argv))
    for token in argv:  # argparse turns `--seed=--` into an empty list, not an error
        if token.startswith("-") and token.endswith("=--"):
            parser.error(f"argument {token[:-3]}: expected a value, got '--'")
    args = parser.parse_args(argv)
    # the library logs (never prints); the CLI shows its warnings as one line each on stderr,
    # and only warnings also of the libraries that set INFO on their own loggers (the Dask
    # scheduler of `study --dask-local` logged 30 INFO lines through this handler)
    handler = logging.StreamHandler()
    handler.setLevel(logging.WARNING)
    logging.basicConfig(level=logging.WARNING, format="dphil: %(message)s", handlers=[handler])
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from dphil.run.signals import StopSignals

    # SIGINT, SIGTERM, SIGHUP, SIGQUIT: the first stops the command (its clean-up runs, as
    # for Ctrl-C), every later one is only counted, so that the clean-up is not cut short
    # (commands that stop nodes, hil and the roles, install their own over these)
    signals = StopSignals()
    installed = signals.install()
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:  # what the user gave is wrong: one line, no traceback
        print(f"dphil {args.command}: {exc}", file=sys.stderr)
        return 2
    except DphilError as exc:  # the run failed
        print(f"dphil {args.command}: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        raise  # the reader of stdout left: console_main ends quietly
    except OSError as exc:  # a file could not be written (disk full, read-only): one line
        if exc.filename == STDOUT:  # what it holds would fail again at exit
            _drop_stdout()
        print(f"dphil {args.command}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # Ctrl-C (SIGTERM, SIGHUP, SIGQUIT) on any command
        signals.stop_begun = True  # (a statement: later signals only counted, this line
        signals.stopping()  # is written)
        code = signals.exit_code()
        how = {143: "terminated (SIGTERM)", 129: "hung up (SIGHUP)", 131: "quit (SIGQUIT)"}
        with contextlib.suppress(OSError):  # after a SIGHUP the terminal may be gone
            print(f"dphil {args.command}: {how.get(code, 'interrupted')}", file=sys.stderr)
        return code
    finally:
        if installed:  # the handlers from before; in the dphil command, which ends now,
            signals.restore()  # the stop signals ignored (process_ends_with_command)


def console_main() -> int:
    """The ``dphil`` command (and ``python -m dphil``): :func:`main`, then the process ends
    without reacting to late signals (a burst of Ctrl-C must not turn a clean exit into a
    traceback during interpreter shutdown)."""
    from dphil.run.signals import ignore_stop_signals, process_ends_with_command

    process_ends_with_command()
    sys.stdout = _Stdout(sys.stdout)
    try:
        try:
            rc = main()
        except SystemExit as exc:  # argparse: --help, --version, a usage error
            rc = exc.code if isinstance(exc.code, int) else 0 if exc.code is None else 2
        sys.stdout.flush()
    except BrokenPipeError:  # `dphil ... | head`: the reader left; the files are written
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no error at exit
        rc = 0
    except OSError as exc:  # `dphil --help > /dev/full`: what was asked for is not written
        _drop_stdout()
        print(f"dphil: cannot write to standard output: {exc.strerror or exc}", file=sys.stderr)
        rc = 1
    ignore_stop_signals()
    # the interpreter's last collection at exit would walk every object the command made
    # (0.1 s after a 300-s simulation).  Frozen, an object in a reference cycle is not
    # finalized at exit: nothing of dphil's relies on that (its outputs are closed, and its
    # temporary files and directories go by weakref.finalize or atexit, which still run;
    # tests/cli/test_conventions.py checks that a command leaves no open file in cyclic garbage)
    import gc

    gc.freeze()
    return rc


#: the name an OSError of standard output gets (its own names no file)
STDOUT = "<stdout>"


class _Stdout:
    """The ``dphil`` command's stdout: a write that fails names it (``dphil simulate --json >
    /dev/full``: "No space left on device: '<stdout>'"); closed (``>&-``), writing to it is
    that error instead of nothing (print() to a None stdout drops the text: a requested
    ``--json`` was lost with exit 0)."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        if self._stream is None:
            if not text:
                return 0
            raise OSError(errno.EBADF, "it is closed", STDOUT)
        with naming(STDOUT):
            return int(self._stream.write(text))

    def flush(self) -> None:
        if self._stream is not None:
            with naming(STDOUT):
                self._stream.flush()

    def __getattr__(self, name: str) -> Any:  # fileno, isatty, encoding, ...
        if self._stream is None:
            raise AttributeError(name)
        return getattr(self._stream, name)


def _drop_stdout() -> None:
    """Discard what stdout still holds (its flush at exit would fail again)."""
    import os

    with contextlib.suppress(OSError, ValueError, AttributeError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.stdout.flush()


if __name__ == "__main__":
    sys.exit(console_main())
