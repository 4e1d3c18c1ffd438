"""Host-side tests of tools/vcan_guest.py's pure parts (no QEMU boot; fast)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import vcan_guest as vg  # tools/ is on pytest's pythonpath (pyproject)

# Shaped like the real modules.dep of Debian's 6.1 kernel (trimmed to what matters).
MODULES_DEP = """\
kernel/fs/netfs/netfs.ko:
kernel/fs/fscache/fscache.ko: kernel/fs/netfs/netfs.ko
kernel/fs/9p/9p.ko: kernel/net/9p/9pnet.ko kernel/fs/fscache/fscache.ko kernel/fs/netfs/netfs.ko
kernel/net/9p/9pnet.ko:
kernel/net/9p/9pnet_virtio.ko: kernel/drivers/virtio/virtio_ring.ko kernel/net/9p/9pnet.ko \
kernel/drivers/virtio/virtio.ko
kernel/drivers/virtio/virtio.ko: kernel/drivers/virtio/virtio_ring.ko
kernel/drivers/virtio/virtio_ring.ko:
kernel/drivers/virtio/virtio_pci_modern_dev.ko:
kernel/drivers/virtio/virtio_pci_legacy_dev.ko:
kernel/drivers/virtio/virtio_pci.ko: kernel/drivers/virtio/virtio_pci_legacy_dev.ko \
kernel/drivers/virtio/virtio_pci_modern_dev.ko kernel/drivers/virtio/virtio.ko \
kernel/drivers/virtio/virtio_ring.ko
kernel/net/can/can.ko:
kernel/net/can/can-raw.ko: kernel/net/can/can.ko
kernel/net/can/can-bcm.ko: kernel/net/can/can.ko
kernel/drivers/net/can/dev/can-dev.ko:
kernel/drivers/net/can/vcan.ko:
kernel/drivers/net/can/spi/hi311x.ko: kernel/drivers/net/can/dev/can-dev.ko
"""


def names(paths: list[str]) -> list[str]:
    return [vg.module_name(p) for p in paths]


def test_module_name_normalises_dashes_and_compression() -> None:
    assert vg.module_name("kernel/net/can/can-raw.ko") == "can_raw"
    assert vg.module_name("kernel/net/can/can-raw.ko.xz") == "can_raw"
    assert vg.module_name("a/vcan.ko.zst") == "vcan"
    assert vg.module_name("9pnet_virtio") == "9pnet_virtio"


def test_load_order_puts_dependencies_first() -> None:
    order = names(vg.module_load_order(MODULES_DEP, vg.GUEST_MODULES))
    assert sorted(order) == sorted(vg.module_name(m) for m in vg.GUEST_MODULES)
    table = vg.parse_modules_dep(MODULES_DEP)
    for i, name in enumerate(order):
        for dep in table[name][1]:
            assert order.index(dep) < i, f"{dep} must load before {name}"
    assert "can_bcm" not in order and "hi311x" not in order


def test_load_order_pulls_in_unlisted_dependencies() -> None:
    order = names(vg.module_load_order(MODULES_DEP, ["9p", "vcan"]))
    assert order == ["9pnet", "netfs", "fscache", "9p", "vcan"]


def test_load_order_skips_builtin_and_reports_missing() -> None:
    order = names(vg.module_load_order(MODULES_DEP, ["can-raw"], builtin=["kernel/net/can/can.ko"]))
    assert order == ["can_raw"]
    with pytest.raises(vg.VcanGuestError, match="nosuch"):
        vg.module_load_order(MODULES_DEP, ["nosuch"])
    with pytest.raises(vg.VcanGuestError, match="needed by a"):
        vg.module_load_order("a.ko: b.ko\n", ["a"])


def test_load_order_of_relative_paths_keeps_compression_suffix() -> None:
    dep = "kernel/x/vcan.ko.xz: kernel/x/can-dev.ko.xz\nkernel/x/can-dev.ko.xz:\n"
    assert vg.module_load_order(dep, ["vcan"]) == ["kernel/x/can-dev.ko.xz", "kernel/x/vcan.ko.xz"]


def test_init_script_loads_modules_in_order_and_runs_the_command(tmp_path: Path) -> None:
    script = vg.init_script(["virtio", "9p", "can", "can_raw", "vcan"])
    assert script.startswith("#!/bin/busybox sh\n")
    assert "for m in virtio 9p can can_raw vcan; do" in script
    for needle in (
        "hostroot /host",
        "results /results",
        ". /results/guest.conf",
        "ip link add dev vcan0 type vcan",
        "ip link set up vcan0",
        'chroot /host /bin/sh "$SHARE/cmd.sh"',
        "/results/rc",
        "poweroff -f",
        vg.MARK_READY,
        vg.MARK_DONE,
    ):
        assert needle in script, needle
    # The results share is mounted before the read-only host root reads guest.conf's cache.
    assert script.index("results /results") < script.index("hostroot /host")
    assert script.index("ip link set up vcan0") < script.index(vg.MARK_READY)
    init = tmp_path / "init"
    init.write_text(script)
    subprocess.run(["sh", "-n", str(init)], check=True)  # valid shell syntax


def test_guest_environment_and_command_script() -> None:
    host = {"PATH": "/v/bin:/usr/bin", "HOME": "/root", "SECRET": "x", "DPHIL_SEED": "7"}
    env = vg.guest_environment(host, "/w/share", ["SECRET", "EXTRA=1"])
    assert env["PATH"] == "/v/bin:/usr/bin" and env["HOME"] == "/root"
    assert env["DPHIL_VCAN"] == "vcan0"
    assert env["DPHIL_VCAN_OUT"] == "/w/share/out"
    assert env["TMPDIR"] == "/w/share/tmp"
    assert env["DPHIL_SEED"] == "7" and env["SECRET"] == "x" and env["EXTRA"] == "1"
    assert "SECRET" not in vg.guest_environment(host, "/w/share")

    script = vg.command_script(["python", "-c", "print('a b')"], {"A": "1 2"}, "/work/x y")
    assert "cd '/work/x y'" in script
    assert "exec env -i 'A=1 2' python -c 'print('\"'\"'a b'\"'\"')'" in script
    with pytest.raises(vg.VcanGuestError):
        vg.command_script([], {}, "/")
    with pytest.raises(vg.VcanGuestError):
        vg.command_script(["A=1"], {}, "/")


def test_guest_conf_and_tmp_rule() -> None:
    assert vg.guest_conf("/w/s", True, "loose") == "SHARE=/w/s\nTMP_TMPFS=1\nHOST_CACHE=loose\n"
    assert vg.tmp_is_free(["/work/main", "/root/.pyenv"])
    assert not vg.tmp_is_free(["/work/main", "/tmp/dphil-vcan-1/share"])
    assert vg.tmp_is_free(["/tmpx"])


def test_qemu_command_has_shares_and_accel() -> None:
    cmd = vg.qemu_command(
        "qemu", kernel=Path("/k"), initrd=Path("/i"), share=Path("/s"), accel="tcg",
        memory=512, smp=1,
    )  # fmt: skip
    joined = " ".join(cmd)
    assert "-accel tcg,thread=multi" in joined and "-m 512" in joined and "-smp 1" in joined
    assert "-no-reboot" in cmd and "-nographic" in cmd and cmd[cmd.index("-nic") + 1] == "none"
    assert "path=/,mount_tag=hostroot,security_model=none,readonly=on" in joined
    assert "path=/s,mount_tag=results,security_model=none" in joined
    kvm = vg.qemu_command(
        "qemu", kernel=Path("/k"), initrd=Path("/i"), share=Path("/s"), accel="kvm",
        memory=512, smp=1,
    )  # fmt: skip
    assert kvm[kvm.index("-accel") + 1] == "kvm"


def test_parse_args() -> None:
    args = vg.parse_args(["--timeout", "30", "--memory", "512", "--keep", "--", "pytest", "-x"])
    assert args.timeout == 30 and args.memory == 512 and args.keep
    assert args.command == ["pytest", "-x"]
    assert vg.parse_args(["--", "ls", "--", "x"]).command == ["ls", "--", "x"]
    default = vg.parse_args(["--", "true"])
    assert default.timeout is None and default.budget == 300
    assert default.memory == 1024 and default.workdir is None
    with pytest.raises(SystemExit):
        vg.parse_args(["--keep"])


def test_console_tail_and_static_elf(tmp_path: Path) -> None:
    assert vg.console_tail("\n".join(str(i) for i in range(100)), 3) == "97\n98\n99"
    script = tmp_path / "s"
    script.write_text("#!/bin/sh\n")
    assert not vg.is_static_elf(script)
    assert not vg.is_static_elf(Path(sys.executable).resolve())  # dynamically linked


def test_missing_qemu_gives_install_hint(tmp_path: Path) -> None:
    empty = tmp_path / "bin"
    empty.mkdir()
    env = {**os.environ, "PATH": str(empty), "DPHIL_VCAN_CACHE": str(tmp_path / "cache")}
    proc = subprocess.run(
        [sys.executable, vg.__file__, "--", "true"],
        capture_output=True, text=True, env=env, timeout=60, check=False,
    )  # fmt: skip
    assert proc.returncode == vg.EXIT_TOOL
    assert "qemu-system-x86_64 not found" in proc.stderr
    assert "apt-get install" in proc.stderr and "qemu-system-x86" in proc.stderr
    assert not (tmp_path / "cache").exists()  # failed before downloading anything


def test_decompress_module(tmp_path: Path) -> None:
    import gzip
    import lzma

    raw = b"\x7fELF fake module"
    (tmp_path / "a.ko.xz").write_bytes(lzma.compress(raw))
    (tmp_path / "b.ko.gz").write_bytes(gzip.compress(raw))
    (tmp_path / "c.ko").write_bytes(raw)
    for name in ("a.ko.xz", "b.ko.gz", "c.ko"):
        vg.decompress_module(tmp_path / name, tmp_path / "out.ko")
        assert (tmp_path / "out.ko").read_bytes() == raw


def test_deadline_scales_with_the_measured_slowdown() -> None:
    ref = vg.REFERENCE_SLOWDOWN
    assert vg.run_deadline(100.0, ref, None) == 100.0
    assert vg.run_deadline(100.0, 2 * ref, None) == 200.0
    assert vg.run_deadline(100.0, ref / 3, None) == 100.0  # never below the budget
    assert vg.run_deadline(100.0, 10 * ref, 42.0) == 42.0  # --timeout wins
    assert vg.too_slow_message(3 * ref, 4.0, 300.0) is None
    msg = vg.too_slow_message(5 * ref, 4.0, 300.0)
    assert msg is not None and "slower than the host" in msg and "--max-slowdown" in msg


def test_command_script_measures_speed_first(tmp_path: Path) -> None:
    script = vg.command_script(["pytest", "-x"], {"A": "1"}, "/w", sys.executable, "/s")
    lines = script.splitlines()
    assert "speed=$(" in script and "/s/speed" in script
    assert lines[-1].startswith("exec env -i A=1 DPHIL_VCAN_SLOWDOWN=")
    subprocess.run(["sh", "-n", "-c", script], check=True)


def test_calibration_prints_seconds_and_ratio() -> None:
    env = {**os.environ, "DPHIL_VCAN_HOST_CALIB_S": "0.0001"}
    out = subprocess.run([sys.executable, "-c", vg.CALIBRATION], capture_output=True,
                         text=True, env=env, check=True).stdout.split()
    seconds, ratio = float(out[0]), float(out[1])
    assert seconds > 0 and ratio == pytest.approx(seconds / 0.0001, rel=0.01)


@pytest.mark.parametrize("cwd", ["/tmp/it's dir", "/tmp/a b", '/tmp/q"uote', "/tmp/$(x)"])
def test_command_script_quotes_odd_working_directories(cwd: str) -> None:
    script = vg.command_script(["true"], {"A": "1"}, cwd, sys.executable, "/s")
    subprocess.run(["sh", "-n", "-c", script], check=True)


@pytest.mark.parametrize("content", ["1.0 abc", "1.0 nan", "1.0 inf", "failed", "1.0 -3", ""])
def test_a_bad_speed_file_stops_the_run_as_a_tool_failure(tmp_path: Path, content: str) -> None:
    (tmp_path / vg.SPEED_FILE).write_text(content)
    watch = vg.Watch(vg.Limits(), tmp_path, "tcg", quiet=True)
    stop = watch.check(10.0, {vg.MARK_READY: 0.0}, 0.0)
    assert stop is not None and stop[1] == vg.EXIT_TOOL and "could not measure" in stop[0]


def test_a_fast_enough_guest_gets_a_scaled_deadline(tmp_path: Path) -> None:
    ref = vg.REFERENCE_SLOWDOWN
    (tmp_path / vg.SPEED_FILE).write_text(f"1.0 {2 * ref}")
    watch = vg.Watch(vg.Limits(budget_s=100.0), tmp_path, "tcg", quiet=True)
    assert watch.check(10.0, {vg.MARK_READY: 0.0}, 0.0) is None
    assert watch.deadline_s == 200.0
    assert watch.check(150.0, {vg.MARK_READY: 0.0}, 0.0) is None
    stop = watch.check(211.0, {vg.MARK_READY: 0.0}, 0.0)
    assert stop is not None and stop[1] == vg.EXIT_TIMEOUT


@pytest.mark.parametrize("flag", ["--budget", "--timeout", "--max-slowdown"])
@pytest.mark.parametrize("value", ["-1", "0", "nan"])
def test_non_positive_limits_are_refused(flag: str, value: str) -> None:
    with pytest.raises(SystemExit):
        vg.parse_args([flag, value, "--", "true"])
