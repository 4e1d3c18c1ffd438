"""Starting a node as a forked copy of this process (``dphil hil --processes --launch fork``):
the parent has already imported dphil, numpy, python-can and cantools, so a forked node starts
in milliseconds where a fresh interpreter spends seconds importing (20 s under QEMU's TCG).

The child is made to look like a fresh ``python -m MODULE ARGS``: only fds 0-2 (and its gate)
stay open; stdin is /dev/null, stdout a pipe (the READY line), stderr a file; Python's own
signal defaults (SIGINT raises KeyboardInterrupt, SIGPIPE ignored); no logging handler or
atexit hook of the parent; ``sys.exit("text")`` prints the text; atexit hooks and non-daemon
threads of the child run and are waited for as at interpreter exit.  It dies with its parent
(PR_SET_PDEATHSIG).  Interpreter-start settings in the environment (PYTHONPATH, ...) cannot
apply to a fork: use ``--launch exec`` for those.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import logging
import os
import runpy
import signal
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import IO, Any, NoReturn, Protocol

_PR_SET_PDEATHSIG = 1
_PARENT_HANDLERS: list[logging.Handler] = []
_prctl: Any
try:  # resolved once, before any fork: no dynamic loading in a child
    _prctl = ctypes.CDLL("libc.so.6", use_errno=True).prctl
except (OSError, AttributeError):
    _prctl = None


def die_with_parent(parent_pid: int | None = None) -> None:
    """Ask the kernel for SIGTERM when the parent dies; if it already has, exit now."""
    if _prctl is not None:
        _prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(1)  # the parent died between fork and prctl


class ChildProcess(Protocol):
    """What the process group needs of a child: the part of ``subprocess.Popen`` it uses."""

    pid: int
    stdout: IO[str] | None

    def poll(self) -> int | None: ...
    def wait(self, timeout: float | None = None) -> int: ...
    def terminate(self) -> None: ...
    def kill(self) -> None: ...


class ForkedProcess:
    """A node forked from this process; with ``gated``, it waits for :meth:`release`."""

    def __init__(self, argv: list[str], stderr_path: Path, env: dict[str, str] | None = None,
                 gated: bool = False) -> None:
        if argv[1:2] != ["-m"] or len(argv) < 3:
            raise ValueError(f"fork launcher needs a 'python -m MODULE' command, not {argv}")
        module, args = argv[2], argv[3:]
        out_r, out_w = os.pipe()
        gate_r, gate_w = os.pipe() if gated else (-1, -1)
        err_fd = os.open(stderr_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        parent = os.getpid()
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the child never returns from here
            _child(module, args, env, out_w, err_fd, gate_r, parent)
        for fd in (out_w, err_fd, gate_r):
            if fd >= 0:
                os.close(fd)
        self.pid = pid
        self.stdout: IO[str] | None = os.fdopen(out_r, "r")
        self._gate = gate_w
        self.returncode: int | None = None

    def release(self) -> None:
        """Let a gated child run."""
        if self._gate >= 0:
            with contextlib.suppress(OSError):  # it may have died at the gate
                os.write(self._gate, b"g")
            self.close_gate()

    def close_gate(self) -> None:
        """Close the gate without releasing: a waiting child sees EOF and exits."""
        if self._gate >= 0:
            os.close(self._gate)
            self._gate = -1

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere (SIGCHLD ignored): as Popen does
                self.returncode = 0
                return 0
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while (rc := self.poll()) is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout or 0.0)
            time.sleep(0.01)
        return rc

    def _signal(self, sig: int) -> None:
        if self.poll() is None:  # never signal a pid that is no longer ours
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)

    def terminate(self) -> None:
        self._signal(signal.SIGTERM)

    def kill(self) -> None:
        self._signal(signal.SIGKILL)


def _fresh_process_state(env: dict[str, str] | None, out_fd: int, err_fd: int,
                         gate_fd: int) -> None:
    """Make the forked child look like a new interpreter (see the module docstring)."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
    signal.signal(signal.SIGPIPE, signal.SIG_IGN)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(out_fd, 1)
    os.dup2(err_fd, 2)
    keep = gate_fd if gate_fd >= 0 else 2
    os.closerange(3, keep)  # every other descriptor of the parent (pipes of earlier nodes,
    os.closerange(keep + 1, os.sysconf("SC_OPEN_MAX"))  # their gates, sockets) goes
    sys.stdin = open(0, closefd=False)  # noqa: SIM115 - the child's lifetime
    sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115
    sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
    root = logging.getLogger()
    for handler in list(root.handlers):
        _PARENT_HANDLERS.append(handler)  # kept alive: never flushed into a closed fd
        root.removeHandler(handler)
    root.setLevel(logging.WARNING)
    for logger in logging.Logger.manager.loggerDict.values():
        if isinstance(logger, logging.Logger):
            logger.setLevel(logging.NOTSET)
            _PARENT_HANDLERS.extend(logger.handlers)
            logger.handlers.clear()
    atexit._clear()  # the parent's hooks are not the child's
    if env is not None:
        os.environ.clear()
        os.environ.update(env)


def _exit_code(exc: SystemExit) -> int:
    """``sys.exit(x)`` as CPython ends: None 0, an int itself, anything else printed, 1."""
    if exc.code is None:
        return 0
    if isinstance(exc.code, int):
        return exc.code
    print(exc.code, file=sys.stderr)
    return 1


def _child(module: str, args: list[str], env: dict[str, str] | None, out_fd: int, err_fd: int,
           gate_fd: int, parent_pid: int) -> NoReturn:
    """The forked child: fresh state, wait at the gate, run ``python -m module args``."""
    code = 1
    try:
        die_with_parent(parent_pid)
        _fresh_process_state(env, out_fd, err_fd, gate_fd)
        if gate_fd >= 0:
            if os.read(gate_fd, 1) != b"g":
                os._exit(1)  # the orchestrator went away (or gave up) before releasing us
            os.close(gate_fd)
        sys.argv = [module, *args]
        try:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
            code = 0
        except SystemExit as exc:
            code = _exit_code(exc)
        except KeyboardInterrupt:
            signal.signal(signal.SIGINT, signal.SIG_DFL)  # die by SIGINT, as python does
            os.kill(os.getpid(), signal.SIGINT)
        except BaseException:
            traceback.print_exc()
            code = 1
        _interpreter_exit()
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)


def _interpreter_exit() -> None:
    """What a Python interpreter does at exit: wait for non-daemon threads, run atexit."""
    main = threading.main_thread()
    for th in threading.enumerate():
        if th is not main and not th.daemon:
            th.join()
    atexit._run_exitfuncs()
