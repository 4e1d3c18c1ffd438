"""The guest's kernel (a stock Debian one, its vcan modules) and initramfs, cached."""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import gzip
import hashlib
import lzma
import os
import re
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from vcanguest.common import GUEST_MODULES, SETUP_HINT, VcanGuestError, log, need_tool, run_tool
from vcanguest.guest import init_script, is_static_elf, module_load_order, module_name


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
