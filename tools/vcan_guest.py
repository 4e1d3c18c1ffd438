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
import contextlib
import dataclasses
import fcntl
import gzip
import hashlib
import lzma
import math
import os
import re
import shlex
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path

#: Modules the guest needs, in the order found to work; the real order is taken from the
#: kernel's modules.dep so that renamed or new dependencies are handled.
GUEST_MODULES: tuple[str, ...] = (
    "virtio_ring",
    "virtio",
    "virtio_pci_legacy_dev",
    "virtio_pci_modern_dev",
    "virtio_pci",
    "9pnet",
    "9pnet_virtio",
    "netfs",
    "fscache",
    "9p",
    "can",
    "can-raw",
    "can-dev",
    "vcan",
)

#: Host environment variables handed to the command in the guest (if set on the host).
PASSED_ENV: tuple[str, ...] = (
    "PATH",
    "VIRTUAL_ENV",
    "HOME",
    "PYTHONPATH",
    "LANG",
    "LC_ALL",
    "LC_CTYPE",
    "TZ",
    "TERM",
    "CI",
    "PYTHONHASHSEED",
    "PYTEST_ADDOPTS",
)

APT_PACKAGES = "qemu-system-x86 busybox-static cpio kmod"
SETUP_HINT = f"install with: apt-get install -y {APT_PACKAGES} (or run .ci/vcan-setup)"
EXIT_TOOL = 125
EXIT_TIMEOUT = 124
MARK_INIT = "DPHIL-VCAN-INIT"
MARK_READY = "DPHIL-VCAN-READY"
MARK_DONE = "DPHIL-VCAN-DONE"
MARK_ERROR = "DPHIL-VCAN-ERROR:"
NINEP_OPTS = "trans=virtio,version=9p2000.L,msize=262144"
CONSOLE_TAIL_LINES = 40

#: A little of what the vcan tests spend their time on (pure-Python work and imports of
#: modules read over 9p), timed by the same interpreter on the host and in the guest.  It
#: prints its own seconds and, given the host's in $DPHIL_VCAN_HOST_CALIB_S, the ratio.
CALIBRATION = """
import os, sys, time
t = time.perf_counter()
s = 0
for i in range(300000):
    s += i * i % 7
import email.mime.multipart, xml.dom.minidom, http.client, unittest, argparse, decimal
g = time.perf_counter() - t
h = float(os.environ.get("DPHIL_VCAN_HOST_CALIB_S") or g)
print(f"{g:.4f} {g / h:.2f}")
"""
#: Guest-to-host slowdown of CALIBRATION measured under TCG on an idle 2-core machine of
#: the reference kind (docs/vcan.md): the budget (--budget) is stated at this speed.
REFERENCE_SLOWDOWN = 28.0
SPEED_FILE = "speed"


class VcanGuestError(Exception):
    """A failure of the tool itself (not of the command); carries the exit code to use."""

    def __init__(self, message: str, code: int = EXIT_TOOL) -> None:
        super().__init__(message)
        self.code = code


# --------------------------------------------------------------------------- pure helpers


def module_name(path: str) -> str:
    """Canonical module name of a ``.ko[.xz|.zst|.gz]`` path (``can-raw`` -> ``can_raw``)."""
    base = path.rsplit("/", 1)[-1]
    base = re.sub(r"\.ko(\.(xz|zst|gz))?$", "", base)
    return base.replace("-", "_")


def parse_modules_dep(text: str) -> dict[str, tuple[str, list[str]]]:
    """Parse modules.dep into ``{name: (path, [dependency names])}``."""
    table: dict[str, tuple[str, list[str]]] = {}
    for line in text.splitlines():
        if ":" not in line:
            continue
        path, _, deps = line.partition(":")
        path = path.strip()
        table[module_name(path)] = (path, [module_name(d) for d in deps.split()])
    return table


def parse_builtin(text: str) -> set[str]:
    """Names of modules compiled into the kernel (modules.builtin)."""
    return {module_name(line.strip()) for line in text.splitlines() if line.strip()}


def module_load_order(
    dep_text: str, wanted: Iterable[str], builtin: Iterable[str] = ()
) -> list[str]:
    """Paths (relative to the module dir) of ``wanted`` and their dependencies, in load order.

    Dependencies come before their users; ``wanted`` order is kept otherwise.  Modules built
    into the kernel are skipped; anything else missing raises :class:`VcanGuestError`.
    """
    table = parse_modules_dep(dep_text)
    builtin_names = {module_name(b) for b in builtin}
    order: list[str] = []
    done: set[str] = set()
    visiting: set[str] = set()

    def visit(name: str, chain: tuple[str, ...]) -> None:
        if name in done or name in builtin_names:
            return
        if name in visiting:
            raise VcanGuestError(f"module dependency cycle: {' -> '.join((*chain, name))}")
        if name not in table:
            via = f" (needed by {chain[-1]})" if chain else ""
            raise VcanGuestError(f"kernel module {name}{via} is neither a module nor built in")
        visiting.add(name)
        path, deps = table[name]
        for dep in deps:
            visit(dep, (*chain, name))
        visiting.discard(name)
        done.add(name)
        order.append(path)

    for want in wanted:
        visit(module_name(want), ())
    return order


def init_script(modules: Sequence[str]) -> str:
    """The initramfs ``/init``: load modules, mount the shares, create vcan0, run, power off.

    ``modules`` are module names in load order (files ``/lib/modules/NAME.ko``).  Everything
    specific to one run (paths, the command) is read from the results share's ``guest.conf``
    and ``cmd.sh``, so the initramfs is the same for every run and can be cached.
    """
    mods = " ".join(modules)
    return f"""#!/bin/busybox sh
# /init of the dphil vcan guest (generated by tools/vcan_guest.py; do not edit).
export PATH=/bin
/bin/busybox mount -t devtmpfs devtmpfs /dev
exec </dev/console >/dev/console 2>&1
mount -t proc proc /proc
mount -t sysfs sysfs /sys
echo "{MARK_INIT}"
stop() {{
    sync
    umount /results 2>/dev/null
    poweroff -f
    sleep 10
}}
die() {{
    echo "{MARK_ERROR} $*"
    [ -w /results ] && echo "$*" > /results/error
    stop
}}
for m in {mods}; do
    insmod "/lib/modules/$m.ko" || die "insmod $m failed"
done
mkdir -p /host /results
mount -t 9p -o {NINEP_OPTS} results /results || die "cannot mount the results share (9p)"
[ -r /results/guest.conf ] || die "no guest.conf in the results share"
. /results/guest.conf
mount -t 9p -o "{NINEP_OPTS},ro,cache=$HOST_CACHE" hostroot /host \
    || die "cannot mount the host root (9p, cache=$HOST_CACHE)"
mount -t proc proc /host/proc || die "mount /host/proc"
mount -t sysfs sysfs /host/sys || die "mount /host/sys"
mount -t devtmpfs devtmpfs /host/dev || die "mount /host/dev"
mkdir -p /host/dev/pts /host/dev/shm
mount -t devpts devpts /host/dev/pts
mount -t tmpfs -o mode=1777 tmpfs /host/dev/shm || die "mount /host/dev/shm"
if [ "$TMP_TMPFS" = 1 ]; then
    mount -t tmpfs -o mode=1777 tmpfs /host/tmp || die "mount /host/tmp"
fi
[ -d /host/run ] && mount -t tmpfs -o mode=755 tmpfs /host/run
mkdir -p "/host$SHARE" 2>/dev/null
mount --bind /results "/host$SHARE" || die "cannot bind the results share at $SHARE"
mount -t tmpfs -o mode=1777 tmpfs "/host$SHARE/tmp" || die "mount tmpfs at $SHARE/tmp"
ip link add dev vcan0 type vcan 2>/dev/null || chroot /host ip link add dev vcan0 type vcan \\
    || die "cannot create vcan0"
ip link set up vcan0 || die "cannot set vcan0 up"
echo "{MARK_READY}"
chroot /host /bin/sh "$SHARE/cmd.sh" </dev/null >/results/stdout 2>/results/stderr
rc=$?
echo "$rc" > /results/rc.tmp && mv /results/rc.tmp /results/rc
echo "{MARK_DONE} rc=$rc"
stop
"""


def guest_environment(
    host_env: Mapping[str, str], share: str, extra: Sequence[str] = ()
) -> dict[str, str]:
    """Environment for the command in the guest: selected host variables plus our own.

    ``extra`` holds ``NAME`` (copy from host) or ``NAME=VALUE`` items from ``--env``.
    The host root is read-only in the guest, so temp and cache dirs point at a tmpfs.
    """
    env = {k: host_env[k] for k in PASSED_ENV if k in host_env}
    env.update({k: v for k, v in host_env.items() if k.startswith("DPHIL_")})
    tmp = f"{share}/tmp"
    env.update(
        {
            "DPHIL_VCAN": "vcan0",
            "DPHIL_VCAN_OUT": f"{share}/out",
            "TMPDIR": tmp,
            "XDG_CACHE_HOME": f"{tmp}/.cache",
            "MPLCONFIGDIR": f"{tmp}/.matplotlib",
            "MPLBACKEND": "Agg",
            "PYTHONDONTWRITEBYTECODE": "1",
            "PYTHONUNBUFFERED": "1",
        }
    )
    env.setdefault("PATH", "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin")
    for item in extra:
        name, eq, value = item.partition("=")
        if eq:
            env[name] = value
        elif name in host_env:
            env[name] = host_env[name]
    return env


def command_script(argv: Sequence[str], env: Mapping[str, str], cwd: str,
                   python: str | None = None, share: str | None = None) -> str:
    """``cmd.sh`` run by the guest's /bin/sh inside the chroot: cd, measure the guest's
    speed with ``python`` (written to ``share/speed``, exported as $DPHIL_VCAN_SLOWDOWN),
    then exec the command in a clean environment."""
    if not argv:
        raise VcanGuestError("no command given (put it after --)", 2)
    if "=" in argv[0]:
        raise VcanGuestError(f"command name {argv[0]!r} contains '=' (env would misread it)", 2)
    assigns = " ".join(shlex.quote(f"{k}={v}") for k, v in sorted(env.items()))
    words = " ".join(shlex.quote(a) for a in argv)
    calibrate = ""
    if python is not None and share is not None:
        speed = shlex.quote(f"{share}/{SPEED_FILE}")
        measure = f"env -i {assigns} {shlex.quote(python)} -c {shlex.quote(CALIBRATION)}"
        failed = shlex.quote("vcan guest: the speed measurement failed")
        calibrate = (  # a warm-up run first (the 9p cache), as the host's runs are warm
            f"{measure} >/dev/null 2>&1\n"
            f"speed=$({measure}) || {{ echo failed > {speed}; echo {failed} >&2; exit 125; }}\n"
            f"echo \"$speed\" > {speed}.tmp && mv {speed}.tmp {speed}\n"
            "slowdown=${speed#* }\n"
        )
        assigns += " DPHIL_VCAN_SLOWDOWN=\"$slowdown\""
    return (
        "# generated by tools/vcan_guest.py\n"
        f"cd {shlex.quote(cwd)} || {{ echo {shlex.quote(f'vcan guest: cannot cd to {cwd}')} >&2; "
        "exit 125; }\n"
        f"{calibrate}exec env -i {assigns} {words}\n"
    )


def host_calibration(python: str, runs: int = 3) -> float:
    """Seconds :data:`CALIBRATION` takes on the host (the fastest of ``runs``)."""
    best = float("inf")
    for _ in range(runs):
        try:
            out = subprocess.run([python, "-c", CALIBRATION], capture_output=True, text=True,
                                 check=True, timeout=60).stdout.split()
            best = min(best, float(out[0]))
        except (OSError, subprocess.SubprocessError, ValueError, IndexError) as exc:
            raise VcanGuestError(f"the speed measurement failed on the host with {python}: "
                                 f"{exc}") from None
    if not (math.isfinite(best) and best > 0.0):
        raise VcanGuestError(f"the speed measurement on the host gave {best!r} s")
    return best


def run_deadline(budget_s: float, slowdown: float, fixed_timeout_s: float | None) -> float:
    """Seconds the command may run in the guest: ``--timeout`` if given, else the budget
    (stated at :data:`REFERENCE_SLOWDOWN`) scaled to the slowdown measured at boot."""
    if fixed_timeout_s is not None:
        return fixed_timeout_s
    return budget_s * max(1.0, slowdown / REFERENCE_SLOWDOWN)


def too_slow_message(slowdown: float, max_factor: float, budget_s: float) -> str | None:
    """Why the guest is too slow to run the command, or None if it is fast enough."""
    if slowdown <= REFERENCE_SLOWDOWN * max_factor:
        return None
    return (f"the guest runs Python {slowdown:.0f}x slower than the host (reference "
            f"{REFERENCE_SLOWDOWN:.0f}x, limit {REFERENCE_SLOWDOWN * max_factor:.0f}x): a "
            f"{budget_s:.0f}-s budget would take about "
            f"{budget_s * slowdown / REFERENCE_SLOWDOWN / 60:.0f} min; free CPU for the guest "
            "(another CPU-bound job?) or raise --max-slowdown")


def guest_conf(share: str, tmp_tmpfs: bool, host_cache: str = "loose") -> str:
    """``guest.conf`` sourced by /init: share path, tmpfs on /tmp or not, 9p cache mode."""
    return (
        f"SHARE={shlex.quote(share)}\nTMP_TMPFS={int(tmp_tmpfs)}\n"
        f"HOST_CACHE={shlex.quote(host_cache)}\n"
    )


def tmp_is_free(paths: Iterable[str]) -> bool:
    """Whether a tmpfs over /tmp would hide none of ``paths`` (checkout, venv, share...)."""
    return not any(p == "/tmp" or p.startswith("/tmp/") for p in paths)


def qemu_command(
    qemu: str,
    *,
    kernel: Path,
    initrd: Path,
    share: Path,
    accel: str,
    memory: int,
    smp: int,
) -> list[str]:
    """The qemu-system-x86_64 command line (serial console on stdout, no network)."""
    accel_opt = "kvm" if accel == "kvm" else "tcg,thread=multi"
    return [
        qemu,
        "-machine", "q35",
        "-accel", accel_opt,
        "-cpu", "max",
        "-m", str(memory),
        "-smp", str(smp),
        "-nographic",
        "-monitor", "none",
        "-no-reboot",
        "-nic", "none",
        "-kernel", str(kernel),
        "-initrd", str(initrd),
        "-append", "console=ttyS0 quiet panic=-1",
        "-virtfs",
        "local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap",
        "-virtfs", f"local,path={share},mount_tag=results,security_model=none",
    ]  # fmt: skip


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


_ESCAPES = re.compile(r"\x1b(\[[0-9;?]*[A-Za-z]|c)")


def console_tail(text: str, lines: int = CONSOLE_TAIL_LINES) -> str:
    """Last ``lines`` lines of the guest console without terminal escapes, for error messages."""
    return "\n".join(_ESCAPES.sub("", text).splitlines()[-lines:])


def is_static_elf(path: Path) -> bool:
    """True if ``path`` is an ELF64 executable without an interpreter (statically linked)."""
    data = path.read_bytes()[:65536]
    if data[:5] != b"\x7fELF\x02":
        return False
    (phoff,) = struct.unpack_from("<Q", data, 0x20)
    phentsize, phnum = struct.unpack_from("<HH", data, 0x36)
    for i in range(phnum):
        off = phoff + i * phentsize
        if off + 4 > len(data):
            return False
        (ptype,) = struct.unpack_from("<I", data, off)
        if ptype == 3:  # PT_INTERP
            return False
    return True


# --------------------------------------------------------------------------- host tools


def log(msg: str, quiet: bool = False) -> None:
    """Progress line on stderr (the command's own output goes to stdout/stderr as is)."""
    if not quiet:
        print(f"vcan-guest: {msg}", file=sys.stderr, flush=True)


def need_tool(name: str, package: str) -> str:
    """Path of a host tool, or a clear error naming the Debian package that has it."""
    found = shutil.which(name)
    if found is None:
        raise VcanGuestError(f"{name} not found on PATH (Debian package {package}); {SETUP_HINT}")
    return found


def run_tool(cmd: Sequence[str], what: str, **kw: object) -> subprocess.CompletedProcess[str]:
    """Run a host tool, turning a failure into a :class:`VcanGuestError` with its output."""
    proc = subprocess.run(list(cmd), capture_output=True, text=True, check=False, **kw)  # type: ignore[call-overload]
    if proc.returncode != 0:
        out = (proc.stdout + proc.stderr).strip()
        raise VcanGuestError(f"{what} failed ({shlex.join(cmd)}, exit {proc.returncode}):\n{out}")
    return proc


def cache_root() -> Path:
    """Cache for kernels and initramfs images: $DPHIL_VCAN_CACHE or ~/.cache/dphil-vcan."""
    env = os.environ.get("DPHIL_VCAN_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "dphil-vcan"


@contextlib.contextmanager
def locked(path: Path) -> Iterator[None]:
    """Exclusive lock so that parallel runs do not prepare the same cache entry twice."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


@dataclasses.dataclass(frozen=True)
class Kernel:
    """A prepared kernel: vmlinuz plus the guest's modules (decompressed) in load order."""

    version: str
    vmlinuz: Path
    modules: tuple[Path, ...]

    @property
    def module_names(self) -> list[str]:
        return [p.name.removesuffix(".ko") for p in self.modules]


def resolve_kernel_package() -> str:
    """Name of the package that ``linux-image-amd64`` depends on right now."""
    apt_cache = need_tool("apt-cache", "apt")
    proc = subprocess.run(
        [apt_cache, "depends", "linux-image-amd64"], capture_output=True, text=True, check=False
    )
    names = re.findall(r"^\s*Depends:\s*(linux-image-\S+)", proc.stdout, re.M)
    if proc.returncode != 0 or not names:
        raise VcanGuestError(
            "cannot resolve the kernel package: `apt-cache depends linux-image-amd64` gave "
            f"nothing (exit {proc.returncode}: {proc.stderr.strip()}); run `apt-get update`"
        )
    return names[0]


def decompress_module(src: Path, dest: Path) -> None:
    """Copy a module, decompressing .xz/.zst/.gz so that busybox insmod can load it."""
    name = src.name
    if name.endswith(".ko.xz"):
        dest.write_bytes(lzma.decompress(src.read_bytes()))
    elif name.endswith(".ko.gz"):
        dest.write_bytes(gzip.decompress(src.read_bytes()))
    elif name.endswith(".ko.zst"):
        try:
            import zstandard  # type: ignore[import-not-found]

            dest.write_bytes(zstandard.ZstdDecompressor().decompress(src.read_bytes()))
        except ImportError:
            zstd = need_tool("zstd", "zstd")
            with open(dest, "wb") as out:
                subprocess.run([zstd, "-dc", str(src)], stdout=out, check=True)
    else:
        shutil.copyfile(src, dest)


def prepare_kernel(cache: Path, quiet: bool = False) -> Kernel:
    """Find or download + unpack the current Debian kernel and pick the guest's modules."""
    kernels = cache / "kernels"
    try:
        package = resolve_kernel_package()
    except VcanGuestError as err:
        ready = sorted(kernels.glob("*/READY"), key=lambda p: p.stat().st_mtime)
        if not ready:
            raise
        log(f"{err}; using the cached kernel {ready[-1].parent.name}", quiet)
        package = ready[-1].parent.name
    kdir = kernels / package
    with locked(cache / "kernel.lock"):
        if not (kdir / "READY").exists():
            _download_kernel(package, kdir, quiet)
    version = (kdir / "version").read_text().strip()
    order = (kdir / "order").read_text().split()
    return Kernel(version, kdir / "vmlinuz", tuple(kdir / "modules" / f"{m}.ko" for m in order))


def _download_kernel(package: str, kdir: Path, quiet: bool) -> None:
    """apt-get download + dpkg -x + depmod; keep only vmlinuz, modules.dep and our modules."""
    apt_get = need_tool("apt-get", "apt")
    dpkg = need_tool("dpkg", "dpkg")
    depmod = need_tool("depmod", "kmod")
    if kdir.exists():
        shutil.rmtree(kdir)
    scratch = kdir.with_name(kdir.name + ".partial")
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir(parents=True)
    t0 = time.monotonic()
    log(f"downloading kernel package {package}", quiet)
    cmd = [apt_get, "download", "-q", package]
    if os.geteuid() == 0:
        cmd[1:1] = ["-o", "APT::Sandbox::User=root"]
    try:
        run_tool(cmd, f"kernel download ({package})", cwd=scratch)
    except VcanGuestError as err:
        raise VcanGuestError(f"{err}\nhint: `apt-get update` may help") from None
    debs = list(scratch.glob("*.deb"))
    if not debs:
        raise VcanGuestError(f"kernel download ({package}) produced no .deb in {scratch}")
    root = scratch / "root"
    run_tool([dpkg, "-x", str(debs[0]), str(root)], "dpkg -x of the kernel")
    vmlinuz = sorted((root / "boot").glob("vmlinuz-*"))
    moddirs = sorted((root / "lib" / "modules").glob("*")) or sorted(
        (root / "usr" / "lib" / "modules").glob("*")
    )
    if not vmlinuz or not moddirs:
        raise VcanGuestError(f"{debs[0].name} has no /boot/vmlinuz-* or lib/modules/VERSION")
    moddir = moddirs[0]
    version = moddir.name
    base = moddir.parent.parent.parent  # the dir that holds lib/modules
    run_tool([depmod, "-b", str(base), version], "depmod")
    dep_text = (moddir / "modules.dep").read_text()
    builtin_file = moddir / "modules.builtin"
    builtin = builtin_file.read_text().splitlines() if builtin_file.exists() else []
    order = module_load_order(dep_text, GUEST_MODULES, builtin)
    out_mods = scratch / "final" / "modules"
    out_mods.mkdir(parents=True)
    names = []
    for rel in order:
        name = module_name(rel)
        decompress_module(moddir / rel, out_mods / f"{name}.ko")
        names.append(name)
    final = scratch / "final"
    shutil.copyfile(vmlinuz[0], final / "vmlinuz")
    shutil.copyfile(moddir / "modules.dep", final / "modules.dep")
    (final / "version").write_text(version + "\n")
    (final / "order").write_text("\n".join(names) + "\n")
    (final / "READY").write_text(f"{package}\n")
    final.rename(kdir)
    shutil.rmtree(scratch, ignore_errors=True)
    log(f"kernel {version} ready in {time.monotonic() - t0:.1f} s: {' '.join(names)}", quiet)


def find_busybox() -> Path:
    """The static busybox (package busybox-static) to put into the initramfs."""
    candidates = [shutil.which("busybox"), "/bin/busybox", "/usr/bin/busybox"]
    for cand in candidates:
        if cand and Path(cand).is_file() and is_static_elf(Path(cand)):
            return Path(cand)
    raise VcanGuestError(f"no statically linked busybox (package busybox-static); {SETUP_HINT}")


def build_initramfs(kernel: Kernel, cache: Path, quiet: bool = False) -> Path:
    """The gzip'd newc cpio initramfs (busybox, modules, /init), cached by its content."""
    busybox = find_busybox()
    init = init_script(kernel.module_names)
    digest = hashlib.sha256(init.encode())
    digest.update(busybox.read_bytes())
    for mod in kernel.modules:
        digest.update(mod.name.encode())
        digest.update(mod.read_bytes())
    target = cache / "initramfs" / f"initrd-{kernel.version}-{digest.hexdigest()[:16]}.cpio.gz"
    if target.exists():
        return target
    cpio = need_tool("cpio", "cpio")
    applets = subprocess.run(
        [str(busybox), "--list"], capture_output=True, text=True, check=True
    ).stdout.split()
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="dphil-initrd-") as tmp:
        root = Path(tmp)
        for d in ("bin", "dev", "proc", "sys", "lib/modules", "host", "results", "tmp"):
            (root / d).mkdir(parents=True, exist_ok=True)
        shutil.copyfile(busybox, root / "bin" / "busybox")
        (root / "bin" / "busybox").chmod(0o755)
        for applet in applets:
            if applet != "busybox" and "/" not in applet:
                (root / "bin" / applet).symlink_to("busybox")
        for mod in kernel.modules:
            shutil.copyfile(mod, root / "lib" / "modules" / mod.name)
        (root / "init").write_text(init)
        (root / "init").chmod(0o755)
        files = sorted(str(p.relative_to(root)) for p in root.rglob("*"))
        proc = subprocess.run(
            [cpio, "-o", "-H", "newc", "-R", "0:0", "--quiet"],
            input=("\n".join(files) + "\n").encode(),
            capture_output=True,
            cwd=root,
            check=False,
        )
        if proc.returncode != 0:
            raise VcanGuestError(f"cpio failed: {proc.stderr.decode(errors='replace')}")
        partial = target.with_suffix(".partial")
        with gzip.GzipFile(partial, "wb", compresslevel=6, mtime=0) as gz:
            gz.write(proc.stdout)
        partial.rename(target)
    log(f"built initramfs {target.name}", quiet)
    return target


# --------------------------------------------------------------------------- running


class Console:
    """Reads the guest's serial console (qemu's stdout) into a log file and spots markers."""

    def __init__(self, stream: object, log_path: Path) -> None:
        self.log_path = log_path
        self.times: dict[str, float] = {}
        self.error: str | None = None
        self._stream = stream
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        with open(self.log_path, "ab") as logf:
            for raw in iter(self._stream.readline, b""):  # type: ignore[attr-defined]
                logf.write(raw)
                logf.flush()
                line = raw.decode(errors="replace")
                for mark in (MARK_INIT, MARK_READY, MARK_DONE):
                    if line.startswith(mark):
                        self.times.setdefault(mark, time.monotonic())
                if line.startswith(MARK_ERROR) and self.error is None:
                    self.error = line[len(MARK_ERROR) :].strip()

    def join(self, timeout: float = 5.0) -> None:
        self._thread.join(timeout)

    def tail(self) -> str:
        try:
            return console_tail(self.log_path.read_text(errors="replace"))
        except OSError:
            return "(no console log)"


class Tail:
    """Forwards what the guest appends to a file in the results share to a host stream."""

    def __init__(self, path: Path, out: object) -> None:
        self.path = path
        self.out = out
        self.offset = 0

    def pump(self) -> None:
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self.offset)
                data = fh.read()
        except FileNotFoundError:
            return
        if data:
            self.offset += len(data)
            self.out.write(data)  # type: ignore[attr-defined]
            self.out.flush()  # type: ignore[attr-defined]


@dataclasses.dataclass
class BootResult:
    """What one qemu run ended with."""

    probe_failed: bool = False
    returncode: int | None = None
    timings: dict[str, float] = dataclasses.field(default_factory=dict)


def kvm_usable() -> bool:
    """Whether /dev/kvm exists and is accessible (it may still hang: see the probe)."""
    return os.access("/dev/kvm", os.R_OK | os.W_OK)


def _kvm_probe_file(cache: Path) -> Path:
    return cache / f"kvm-broken-{os.uname().release}"


@dataclasses.dataclass
class Limits:
    """When a guest run is given up: boot, the speed measurement, the command's deadline."""

    boot_timeout_s: float = 180.0
    budget_s: float = 300.0
    fixed_timeout_s: float | None = None
    max_slowdown: float = 4.0
    calibration_timeout_s: float = 120.0


class Watch:
    """Follows one qemu run through its stages and says when it must be killed, and why."""

    def __init__(self, limits: Limits, share: Path, accel: str, quiet: bool) -> None:
        self.limits = limits
        self.share = share
        self.accel = accel
        self.quiet = quiet
        self.slowdown: float | None = None
        self.deadline_s: float | None = None  # seconds after the speed was known
        self._speed_at: float | None = None

    def _read_speed(self, now: float) -> tuple[str, int] | None:
        try:
            words = (self.share / SPEED_FILE).read_text().split()
        except OSError:
            return None
        lim = self.limits
        self._speed_at = now
        try:
            self.slowdown = float(words[1]) if len(words) == 2 else 0.0
        except ValueError:
            self.slowdown = 0.0
        if not (math.isfinite(self.slowdown) and self.slowdown > 0.0):
            return (f"the guest could not measure its speed (it wrote {' '.join(words)!r}; "
                    "see the command's stderr and the console log)", EXIT_TOOL)
        self.deadline_s = run_deadline(lim.budget_s, self.slowdown, lim.fixed_timeout_s)
        log(f"guest speed: {self.slowdown:.1f}x slower than the host; the command may run "
            f"{self.deadline_s:.0f} s", self.quiet)
        too_slow = too_slow_message(self.slowdown, lim.max_slowdown, lim.budget_s)
        return None if too_slow is None else (too_slow, EXIT_TOOL)

    def check(self, elapsed: float, times: Mapping[str, float],
              t0: float) -> tuple[str, int] | None:
        """Why the run must stop now and the exit code to use, or None to go on."""
        lim = self.limits
        if MARK_READY not in times:
            if elapsed > lim.boot_timeout_s:
                return (f"boot timeout: vcan0 was not up after {lim.boot_timeout_s:.0f} s "
                        f"({self.accel})", EXIT_TIMEOUT)
            return None
        if self._speed_at is None:
            too_slow = self._read_speed(t0 + elapsed)
            if too_slow:
                return too_slow
            if self._speed_at is None and (t0 + elapsed - times[MARK_READY]
                                           > lim.calibration_timeout_s):
                return (f"the guest's speed measurement took over "
                        f"{lim.calibration_timeout_s:.0f} s: the guest is far too slow",
                        EXIT_TIMEOUT)
            return None
        assert self.deadline_s is not None
        if t0 + elapsed - self._speed_at > self.deadline_s:
            how = ("--timeout" if lim.fixed_timeout_s is not None else
                   f"budget {lim.budget_s:.0f} s at {self.slowdown:.1f}x")
            return (f"timeout: the command ran over {self.deadline_s:.0f} s ({how}) and was "
                    "killed (raise --budget or --timeout)", EXIT_TIMEOUT)
        return None


def boot(
    cmd: Sequence[str],
    *,
    share: Path,
    console_log: Path,
    accel: str,
    probe_timeout: float | None,
    limits: Limits,
    quiet: bool,
) -> BootResult:
    """Run qemu once, streaming the command's output; kill it when ``limits`` say so."""
    t0 = time.monotonic()
    proc = subprocess.Popen(
        list(cmd), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    console = Console(proc.stdout, console_log)
    tails = [
        Tail(share / "stdout", sys.stdout.buffer),
        Tail(share / "stderr", sys.stderr.buffer),
    ]
    result = BootResult()
    watch = Watch(limits, share, accel, quiet)

    def kill() -> None:
        proc.kill()
        proc.wait()
        console.join()

    try:
        while proc.poll() is None:
            time.sleep(0.2)
            for tail in tails:
                tail.pump()
            elapsed = time.monotonic() - t0
            probing = probe_timeout is not None and MARK_INIT not in console.times
            if probing and elapsed > probe_timeout:  # type: ignore[operator]
                kill()
                result.probe_failed = True
                return result
            stop = watch.check(elapsed, console.times, t0)
            if stop is not None:
                kill()
                raise VcanGuestError(
                    f"{stop[0]}; console log {console_log}, its tail:\n{console.tail()}",
                    stop[1])
    except BaseException:
        if proc.poll() is None:
            kill()
        raise
    console.join()
    for tail in tails:
        tail.pump()
    if probe_timeout is not None and MARK_INIT not in console.times:
        result.probe_failed = True  # e.g. qemu could not use KVM at all
        return result
    return _finish(result, console, console_log, share, proc.returncode, t0, watch)


def _finish(result: BootResult, console: Console, console_log: Path, share: Path,
            qemu_rc: int | None, t0: float, watch: Watch) -> BootResult:
    """The timings and the command's exit code of a guest run that ended by itself."""
    t_end = time.monotonic()
    times = console.times
    result.timings = {"total": t_end - t0}
    if watch.slowdown is not None:
        result.timings["slowdown"] = watch.slowdown
    if MARK_READY in times:
        result.timings["boot"] = times[MARK_READY] - t0
        result.timings["command"] = times.get(MARK_DONE, t_end) - times[MARK_READY]
    if console.error:
        raise VcanGuestError(
            f"guest setup failed: {console.error}; console log {console_log}, its tail:\n"
            f"{console.tail()}"
        )
    rc_file = share / "rc"
    try:
        result.returncode = int(rc_file.read_text().strip())
    except (OSError, ValueError):
        raise VcanGuestError(
            f"the guest stopped (qemu exit {qemu_rc}) without reporting the command's "
            f"exit code; console log {console_log}, its tail:\n{console.tail()}"
        ) from None
    return result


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
