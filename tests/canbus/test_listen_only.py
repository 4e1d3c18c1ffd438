"""dphil.canbus.listen_only: how an unarmed role's bus is opened so that its CAN controller
takes no part in the bus (no acknowledge, no error frame), and when it is refused."""

from __future__ import annotations

import json
import subprocess
from types import SimpleNamespace

import can
import pytest

import dphil.canbus.listen_only as lo
import dphil.nodes.safety
from dphil.cli.main import build_parser


def test_interfaces_with_a_listen_only_mode_are_opened_in_it():
    assert lo.silence("pcan", "PCAN_USBBUS1").kwargs == {"state": can.BusState.PASSIVE}
    assert lo.silence("kvaser", "0").kwargs == {"driver_mode": False}
    assert lo.silence("vector", "0").kwargs == {"listen_only": True}
    assert lo.silence("udp_multicast", None).kwargs == {}  # software: no controller
    with pytest.raises(lo.NotSilent, match="ixxat interface has no listen-only mode"):
        lo.silence("ixxat", "0")


def _ip(monkeypatch, links: list[dict] | None, fails: bool = False) -> None:
    def run(argv, **kwargs):
        assert argv[1:] == ["-details", "-json", "link", "show", "dev", "can0"]
        if fails:
            raise subprocess.CalledProcessError(1, argv)
        return SimpleNamespace(stdout=json.dumps(links))

    monkeypatch.setattr(lo.shutil, "which", lambda name: "/sbin/ip")
    monkeypatch.setattr(lo.subprocess, "run", run)
    monkeypatch.setattr(lo, "_link_exists", lambda channel: True)


@pytest.mark.parametrize("ctrlmode,expected", [(["LISTEN-ONLY"], True),
                                               (["BERR-REPORTING"], False), ([], False)])
def test_a_socketcan_link_is_checked_with_ip(monkeypatch, ctrlmode, expected):
    """iproute2's ``ip -details -json link``: the flags switched on in ``ctrlmode``."""
    _ip(monkeypatch, [{"ifname": "can0", "link_type": "can", "linkinfo": {
        "info_kind": "can", "info_data": {"ctrlmode": ctrlmode, "state": "ERROR-ACTIVE"}}}])
    assert lo.socketcan_mode("can0") == ("listen-only" if expected else "active")
    if expected:
        assert lo.silence("socketcan", "can0").how == "can0 is set listen-only"
    else:
        with pytest.raises(lo.NotSilent, match="listen-only on"):
            lo.silence("socketcan", "can0")


def test_a_link_that_cannot_be_checked_is_not_taken_as_listen_only(monkeypatch):
    _ip(monkeypatch, None, fails=True)
    assert lo.socketcan_mode("can0") == "unknown"
    with pytest.raises(lo.NotSilent, match="cannot be checked"):
        lo.silence("socketcan", "can0")


@pytest.mark.parametrize("link,mode", [
    ({"link_type": "can", "linkinfo": {"info_kind": "vcan"}}, "virtual"),
    ({"link_type": "can", "linkinfo": {"info_kind": "vxcan"}}, "virtual"),
    ({"link_type": "loopback"}, "missing")])
def test_a_virtual_or_no_can_link_is_not_refused(monkeypatch, link, mode):
    """vcan/vxcan have no controller; a link that is no CAN link (lo) fails to open as
    SocketCAN, naming the bus, as a missing one does (review: both were refused, with a fix
    that could not work)."""
    _ip(monkeypatch, [link])
    assert lo.socketcan_mode("can0") == mode
    assert lo.silence("socketcan", "can0").kwargs == {}
    monkeypatch.setattr(lo, "_link_exists", lambda channel: False)
    assert lo.socketcan_mode("can0") == "missing"


def test_a_can_link_that_does_not_say_its_kind_or_no_channel_is_refused(monkeypatch):
    """slcan before Linux 6.0 has no linkinfo: a CAN controller dphil cannot see is refused;
    no channel is every CAN link to SocketCAN (review: both were let through)."""
    _ip(monkeypatch, [{"ifname": "can0", "link_type": "can"}])
    assert lo.socketcan_mode("can0") == "unknown"
    with pytest.raises(lo.NotSilent, match="cannot be checked"):
        lo.silence("socketcan", "can0")
    with pytest.raises(lo.NotSilent, match="no channel"):
        lo.silence("socketcan", None)


def _role(argv, monkeypatch):
    """``dphil ecu`` on a virtual bus taken as hardware, the python-can opens recorded."""
    import dphil.canbus.port as port

    monkeypatch.setattr(dphil.nodes.safety, "reaches_hardware", lambda i, c: True)
    opened = []
    real = port.can.Bus

    def bus(**kwargs):
        opened.append(kwargs)
        return real(**kwargs)

    monkeypatch.setattr(port.can, "Bus", bus)
    args = build_parser().parse_args(["ecu", "--thruster", "1", "-i", "virtual", "-c", "lo-t",
                                      "--duration", "0.1", "-q", *argv])
    return args.func(args), opened


def test_an_unarmed_role_is_refused_where_its_controller_would_be_active(monkeypatch, capsys):
    monkeypatch.setattr(lo, "NO_CONTROLLER", set())  # as if virtual had a CAN controller
    rc, opened = _role([], monkeypatch)
    assert rc == 2 and opened == []  # refused before the bus is opened
    err = capsys.readouterr().err
    assert "refused unarmed on virtual channel lo-t" in err and "--allow-acks" in err
    rc, opened = _role(["--allow-acks"], monkeypatch)
    assert rc == 0 and len(opened) == 1
    assert "its CAN controller ACTIVE (--allow-acks)" in capsys.readouterr().err


def test_an_unarmed_role_opens_the_controller_listen_only(monkeypatch, capsys):
    monkeypatch.setattr(lo, "NO_CONTROLLER", set())
    monkeypatch.setitem(lo.SILENT_OPEN, "virtual", {"silent_marker": 1})  # (BusABC takes it)
    rc, opened = _role([], monkeypatch)
    assert rc == 0 and opened[0]["silent_marker"] == 1
    assert "opened listen-only (silent_marker=1)" in capsys.readouterr().err
    rc, opened = _role(["--arm"], monkeypatch)  # armed: opened as asked
    assert rc == 0 and "silent_marker" not in opened[0]


def test_live_bus_load_listen_only(monkeypatch, capsys):
    """``dphil busload -i -c --listen-only``: the controller opened listen-only (CANoe's
    silent mode), or refused where dphil knows no way."""
    from dphil.cli.main import main

    monkeypatch.setattr(lo, "NO_CONTROLLER", set())
    assert main(["busload", "-i", "virtual", "-c", "lo-live", "--duration", "0.05", "-q",
                 "--listen-only"]) == 2
    assert "--listen-only: python-can's virtual interface has no listen-only mode" in \
        capsys.readouterr().err
    monkeypatch.setitem(lo.SILENT_OPEN, "virtual", {"silent_marker": 1})
    assert main(["busload", "-i", "virtual", "-c", "lo-live", "--duration", "0.05", "-q",
                 "--listen-only"]) == 0
    assert "opened listen-only (silent_marker=1)" in capsys.readouterr().err
