"""testbed.fg helpers that need no running FlightGear: command lines, install, missing programs."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

import protocol
from testbed.fg.command import viewer_command
from testbed.fg.headless import FlightGear, FlightGearConfig, FlightGearNotFound, find_programs
from testbed.fg.install import install_protocols, report
from testbed.fg.ports import PORT_MAX, free_port, unconnected_udp_ports


def test_viewer_command_has_both_multiplay_directions() -> None:
    argv = viewer_command(5001, 5002, callsign="view1")
    assert argv[0].endswith("fgfs")
    assert "--multiplay=out,10,127.0.0.1,5002" in argv
    assert "--multiplay=in,10,127.0.0.1,5001" in argv
    assert "--callsign=view1" in argv and "--fdm=null" in argv
    headless = viewer_command(5001, 5002, headless=True, lat_deg=37.5, lon_deg=-122.0, altitude_ft=3000)
    assert headless[:2] == ["dbus-run-session", "--"] and "--lat=37.5" in headless


@pytest.mark.parametrize("ports", [(32768, 5000), (5000, 57015), (0, 5000)])
def test_viewer_command_refuses_ports_multiplayer_cannot_use(ports: tuple[int, int]) -> None:
    with pytest.raises(ValueError, match="32767"):
        viewer_command(*ports)


def test_viewer_command_refuses_long_callsign() -> None:
    with pytest.raises(ValueError, match="7 bytes"):
        viewer_command(5001, 5002, callsign="TOOLONG8")


def test_free_port_is_below_32768_and_distinct() -> None:
    taken: set[int] = set()
    ports = [free_port(taken=taken) for _ in range(5)] + [free_port(udp=False, taken=taken)]
    assert len(set(ports)) == 6 and all(20000 <= p <= PORT_MAX for p in ports)


def test_unconnected_udp_ports_reads_back_a_child_process_port_0_receiving_socket() -> None:
    # A child binds a receiving socket on port 0 and a connected (sending) one, as fgfs does for an
    # input channel given port 0 and an output channel; only the receiving port on the host is found.
    child = subprocess.Popen([sys.executable, "-c", (
        "import socket, sys\n"
        "rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); rx.bind(('127.0.0.1', 0))\n"
        "tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); tx.connect(('127.0.0.1', 9))\n"
        "other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); other.bind(('127.0.0.2', 0))\n"
        "print(rx.getsockname()[1], tx.getsockname()[1], other.getsockname()[1], flush=True)\n"
        "sys.stdin.read()\n")], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        rx, tx, other = (int(v) for v in child.stdout.readline().split())
        assert unconnected_udp_ports([child.pid], "127.0.0.1") == [rx]
        assert unconnected_udp_ports([child.pid], "127.0.0.2") == [other]
        assert tx not in unconnected_udp_ports([child.pid, os.getpid()], "127.0.0.1")
    finally:
        child.kill()
        child.wait()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as mine:
        mine.bind(("127.0.0.1", 0))
        assert unconnected_udp_ports([child.pid], "127.0.0.1") == []  # a dead process holds nothing
        assert mine.getsockname()[1] in unconnected_udp_ports([os.getpid()], "127.0.0.1")


def test_install_copies_then_reports_unchanged_then_replaced(tmp_path: Path) -> None:
    first = install_protocols(tmp_path)
    assert {c.status for c in first} == {"copied"} and len(first) == 4
    assert (tmp_path / "Protocol" / "testbed-state.xml").read_bytes() == protocol.xml_path(
        "testbed-state"
    ).read_bytes()
    assert {c.status for c in install_protocols(tmp_path)} == {"unchanged"}
    (tmp_path / "Protocol" / "testbed-ctrls.xml").write_text("stale")
    statuses = {c.target.name: c.status for c in install_protocols(tmp_path)}
    assert statuses["testbed-ctrls.xml"] == "replaced" and statuses["testbed-state.xml"] == "unchanged"
    assert "unchanged testbed-ctrls.xml ->" in report(install_protocols(tmp_path))


def test_install_into_missing_root_names_it(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="does not exist"):
        install_protocols(tmp_path / "nope")


def test_missing_programs_name_the_apt_packages(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(FlightGearNotFound) as err:
        find_programs("/nonexistent/fgfs")
    text = str(err.value)
    assert "fgfs" in text and "apt-get install -y" in text and "flightgear" in text
    assert set(err.value.missing) <= {"fgfs", "xvfb-run", "xauth", "dbus-run-session"}
    assert "fgfs" in err.value.missing


def test_command_wraps_fgfs_in_dbus_and_xvfb(tmp_path: Path) -> None:
    fg = FlightGear(
        FlightGearConfig(fg_home=tmp_path / "home", data_dirs=(tmp_path,), options=("--prop:/a=1",))
    )
    argv = fg.command()
    assert argv[0].endswith("dbus-run-session") and argv[1] == "--" and argv[2].endswith("xvfb-run")
    assert f"--telnet=socket,bi,60,127.0.0.1,{fg.telnet_port},tcp" in argv
    assert f"--data={tmp_path}" in argv and argv[-1] == "--prop:/a=1"
    assert "--ignore-autosave" in argv
    fg.stop()  # never started: a no-op
