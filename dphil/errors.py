"""The one root of dphil's errors (as cantools' ``errors.py``): every failure dphil raises on
purpose is a :class:`DphilError`, so a caller can catch dphil's errors apart from bugs, and the
CLI maps them to exit codes: :class:`UsageError` (what the user gave is wrong) to 2, every other
:class:`DphilError` (the run failed) to 1.  The built-in bases (``ValueError``,
``RuntimeError``) are kept so that code catching those still works."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


class DphilError(Exception):
    """Root of every error dphil raises on purpose."""


class UsageError(DphilError, ValueError):
    """Bad input: a file, key, flag or value the user gave; the message names it."""


class ConfigError(UsageError):
    """A scenario or mapping value or key is wrong; the message names the file and the key."""


class DbcError(UsageError):
    """A DBC file that cannot be read or does not carry what dphil needs."""


class FaultSpecError(UsageError):
    """A fault string that cannot be parsed; the message names the string and what is wrong."""


class LogFormatError(UsageError):
    """A CAN log that cannot be read at all (a bad line is counted and skipped instead)."""


class ReportInputError(UsageError):
    """A run directory's files are not what dphil wrote (``dphil report DIR``)."""


class EncodeError(DphilError, ValueError):
    """A message that cannot be put on the wire (unknown channel/node, value out of range)."""


class BusError(DphilError):
    """A CAN bus could not be opened or failed while in use."""


class SafetyError(DphilError):
    """Refused because it could move a real thruster (unarmed, not alive, hardware bus)."""


class RunError(DphilError, RuntimeError):
    """A run failed: a node died or timed out, a lockstep partner fell silent."""


class NonFiniteState(RunError):
    """A node's state or output became NaN or infinite: the run stops, naming which and when."""


@contextlib.contextmanager
def naming(path: object) -> Iterator[None]:
    """An OSError inside that names no file (a full disk under a file's buffer, say) gets
    ``path`` as its file name (the same exception, type and errno kept): the CLI's one line
    then says which output could not be written."""
    try:
        yield
    except OSError as exc:
        if exc.filename is None:
            exc.filename = str(path)
        raise
