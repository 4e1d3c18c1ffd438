"""Run a command inside a small QEMU guest that has real SocketCAN (``vcan0``).

The host kernel of our machines (and CI's) has no AF_CAN and no vcan module, so this
boots a stock Debian kernel under QEMU, mounts the host's root filesystem read-only over
9p, chroots into it (so the host's Python, virtualenv and checkout work unchanged), creates
``vcan0`` and runs the command there.  A second, writable 9p share carries the command's
stdout/stderr, exit code and artefacts back to the host.

Usage::

    python tools/vcan_guest.py [--workdir DIR] [--timeout S] [--memory MB] [--keep] -- CMD...

The host process exits with the command's exit code; failures of the tool itself exit with
125 (setup or boot failure) or 124 (timeout), after a message that says what to do.
See docs/vcan.md.
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from vcanguest.boot import BootResult, Console, Tail, _finish, _kvm_probe_file, boot, kvm_usable  # noqa: F401
from vcanguest.common import (  # noqa: F401
    APT_PACKAGES,
    CONSOLE_TAIL_LINES,
    EXIT_TIMEOUT,
    EXIT_TOOL,
    GUEST_MODULES,
    MARK_DONE,
    MARK_ERROR,
    MARK_INIT,
    MARK_READY,
    NINEP_OPTS,
    PASSED_ENV,
    SETUP_HINT,
    VcanGuestError,
    log,
    need_tool,
    run_tool,
)
from vcanguest.guest import (  # noqa: F401
    _ESCAPES,
    command_script,
    console_tail,
    guest_conf,
    guest_environment,
    init_script,
    is_static_elf,
    module_load_order,
    module_name,
    parse_builtin,
    parse_modules_dep,
    qemu_command,
    tmp_is_free,
)
from vcanguest.kernel import (  # noqa: F401
    Kernel,
    _download_kernel,
    build_initramfs,
    cache_root,
    decompress_module,
    find_busybox,
    locked,
    prepare_kernel,
    resolve_kernel_package,
)
from vcanguest.speed import (  # noqa: F401
    CALIBRATION,
    REFERENCE_SLOWDOWN,
    SPEED_FILE,
    Limits,
    Watch,
    host_calibration,
    run_deadline,
    too_slow_message,
)


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """Parse the command line; the command to run follows ``--``."""
    parser = argparse.ArgumentParser(
        prog="python tools/vcan_guest.py",
        description="Run COMMAND inside a QEMU guest that has a SocketCAN vcan0 interface.",
    )
    parser.add_argument("--workdir", type=Path, help="keep run files here (default: temp dir)")
    parser.add_argument(
        "--budget", type=float, default=300.0, metavar="S",
        help="how long the command may run on a guest of reference speed; the deadline is "
             "scaled by the slowdown measured at boot (default 300)")
    parser.add_argument("--timeout", type=float, default=None, metavar="S",
                        help="fixed deadline for the command, counted from the speed "
                             "measurement, instead of the scaled budget (before 2026-12 it "
                             "was the whole run's, boot included)")
    parser.add_argument(
        "--max-slowdown", type=float, default=4.0, metavar="X",
        help="give up at once if the guest is more than X times slower than the reference "
             "(default 4)")
    parser.add_argument("--boot-timeout", type=float, default=180.0, help="until vcan0 is up")
    parser.add_argument("--memory", type=int, default=1024, help="guest memory, MB")
    parser.add_argument("--smp", type=int, default=min(2, os.cpu_count() or 1), help="vCPUs")
    parser.add_argument("--accel", choices=("auto", "kvm", "tcg"), default="auto")
    parser.add_argument("--kvm-probe-timeout", type=float, default=15.0)
    parser.add_argument(
        "--host-cache",
        choices=("none", "loose", "mmap"),
        default="loose",
        help="9p cache mode of the read-only host root in the guest (loose: faster imports)",
    )
    parser.add_argument("--keep", action="store_true", help="keep the temp workdir")
    parser.add_argument("--out", type=Path, help="copy the guest's $DPHIL_VCAN_OUT here")
    parser.add_argument(
        "--env", action="append", default=[], metavar="NAME[=VALUE]", help="pass a variable"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND [ARGS...]")
    args = parser.parse_args(list(argv))
    if args.command and args.command[0] == "--":
        args.command = args.command[1:]
    if not args.command:
        parser.error("no command given: python tools/vcan_guest.py [options] -- COMMAND...")
    for flag, value in (("--budget", args.budget), ("--timeout", args.timeout),
                        ("--max-slowdown", args.max_slowdown),
                        ("--boot-timeout", args.boot_timeout)):
        if value is not None and not (math.isfinite(value) and value > 0.0):
            parser.error(f"{flag} {value!r}: must be a positive number")
    return args


def _prepare_workdir(args: argparse.Namespace) -> tuple[Path, bool]:
    """The run's workdir and whether it is a temporary one to delete afterwards."""
    if args.workdir is not None:
        workdir = args.workdir.resolve()
        workdir.mkdir(parents=True, exist_ok=True)
        return workdir, False
    return Path(tempfile.mkdtemp(prefix="dphil-vcan-")).resolve(), True


def run(args: argparse.Namespace) -> int:
    """Prepare kernel and initramfs, boot the guest, return the command's exit code."""
    qemu = need_tool("qemu-system-x86_64", "qemu-system-x86")
    cache = cache_root()
    t0 = time.monotonic()
    kernel = prepare_kernel(cache, args.quiet)
    initrd = build_initramfs(kernel, cache, args.quiet)
    t_prep = time.monotonic() - t0
    workdir, temporary = _prepare_workdir(args)
    share = workdir / "share"
    shutil.rmtree(share, ignore_errors=True)
    (share / "out").mkdir(parents=True)
    (share / "tmp").mkdir()
    share_path = str(share)
    cwd = os.getcwd()
    env = guest_environment(os.environ, share_path, args.env)
    protected = [cwd, share_path, sys.prefix, os.path.realpath(sys.executable)]
    protected += [env[k] for k in ("VIRTUAL_ENV",) if k in env]
    if os.path.isabs(args.command[0]):
        protected.append(os.path.realpath(args.command[0]))
    (share / "guest.conf").write_text(
        guest_conf(share_path, tmp_is_free(protected), args.host_cache)
    )
    host_s = host_calibration(sys.executable)
    env["DPHIL_VCAN_HOST_CALIB_S"] = f"{host_s:.4f}"
    (share / "cmd.sh").write_text(command_script(args.command, env, cwd, sys.executable,
                                                 share_path))
    console_log = workdir / "console.log"
    console_log.write_bytes(b"")

    accels = [args.accel]
    probe_file = _kvm_probe_file(cache)
    if args.accel == "auto":
        accels = ["kvm", "tcg"] if kvm_usable() and not probe_file.exists() else ["tcg"]
    failed = True
    try:
        for accel in accels:
            probing = args.accel == "auto" and accel == "kvm"
            cmd = qemu_command(
                qemu,
                kernel=kernel.vmlinuz,
                initrd=initrd,
                share=share,
                accel=accel,
                memory=args.memory,
                smp=args.smp,
            )
            log(f"booting {kernel.version} ({accel}, {args.smp} CPU, {args.memory} MB)", args.quiet)
            with open(console_log, "ab") as fh:
                fh.write(f"### {shlex.join(cmd)}\n".encode())
            result = boot(
                cmd,
                share=share,
                console_log=console_log,
                accel=accel,
                probe_timeout=args.kvm_probe_timeout if probing else None,
                limits=Limits(args.boot_timeout, args.budget, args.timeout,
                              args.max_slowdown),
                quiet=args.quiet,
            )
            if result.probe_failed:
                log(
                    f"KVM did not reach /init (in {args.kvm_probe_timeout:.0f} s); "
                    "falling back to TCG (remembered in the cache)",
                    args.quiet,
                )
                probe_file.write_text("KVM boot hung\n")
                continue
            t = result.timings
            log(
                f"{accel}: prepare {t_prep:.1f} s, boot {t.get('boot', 0):.1f} s, command "
                f"{t.get('command', 0):.1f} s, qemu total {t['total']:.1f} s, "
                f"slowdown {t.get('slowdown', 0):.1f}x, exit {result.returncode}",
                args.quiet,
            )
            failed = False
            assert result.returncode is not None
            return result.returncode
        raise VcanGuestError("no accelerator left to try")
    finally:
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            shutil.copytree(share / "out", args.out, dirs_exist_ok=True)
            shutil.copyfile(console_log, args.out / "console.log")
        if temporary and not args.keep and not failed:
            shutil.rmtree(workdir, ignore_errors=True)
        else:
            log(f"run files kept in {workdir}", args.quiet)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python tools/vcan_guest.py``."""
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return run(args)
    except VcanGuestError as err:
        print(f"vcan-guest: error: {err}", file=sys.stderr, flush=True)
        return err.code
    except KeyboardInterrupt:
        print("vcan-guest: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
