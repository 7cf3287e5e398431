"""One frozen FlightGear start capturing its --native-fdm, --native-ctrls and --multiplay output.

Used live by the conformance tests and by ``tests/vectors/make_fg_native.py``. After the capture,
the properties those messages are built from are read back through the telnet property server, so
a test can require our decoders to recover FlightGear's own state.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from testbed.fg.headless import FlightGear, FlightGearConfig
from testbed.fg.ports import free_port
from tests.conformance.capture import UdpSink, collect, decode_probe, probe_xml, record_start

CALLSIGN = "FGCAP01"
RATE_HZ = 10
CAPTURE_S = 1.5

STATE_OPTIONS: tuple[str, ...] = (
    "--lat=37.5",
    "--lon=-122.25",
    "--altitude=1500",
    "--heading=123.5",
    "--prop:double:/controls/flight/aileron=0.25",
    "--prop:double:/controls/flight/elevator=-0.125",
    "--prop:double:/controls/flight/rudder=0.0625",
    "--prop:double:/controls/flight/flaps=0.5",
    "--prop:double:/controls/flight/elevator-trim=0.1",
    "--prop:double:/controls/engines/engine[0]/throttle=0.75",
    "--prop:double:/controls/engines/engine[0]/mixture=0.875",
    "--prop:double:/controls/gear/brake-left=0.25",
    "--prop:double:/controls/gear/brake-right=0.5",
    "--prop:int:/controls/engines/engine[0]/magnetos=3",
)

READ_BACK: tuple[str, ...] = (
    "/position/latitude-deg",
    "/position/longitude-deg",
    "/position/altitude-ft",
    "/position/altitude-agl-ft",
    "/orientation/roll-deg",
    "/orientation/pitch-deg",
    "/orientation/heading-deg",
    "/velocities/airspeed-kt",
    "/velocities/uBody-fps",
    "/velocities/vBody-fps",
    "/velocities/wBody-fps",
    "/controls/flight/aileron",
    "/controls/flight/elevator",
    "/controls/flight/rudder",
    "/controls/flight/flaps",
    "/controls/flight/elevator-trim",
    "/controls/engines/engine[0]/throttle",
    "/controls/engines/engine[0]/mixture",
    "/controls/gear/brake-left",
    "/controls/gear/brake-right",
    "/controls/engines/engine[0]/magnetos",
    "/sim/multiplay/callsign",
    "/sim/model/path",
    "/sim/multiplay/protocol-version",
    "/sim/multiplay/tx-rate-hz",
)
STRINGS = ("/sim/multiplay/callsign", "/sim/model/path")


@dataclass(frozen=True)
class NativeCapture:
    fdm: tuple[bytes, ...]
    ctrls: tuple[bytes, ...]
    mp: tuple[bytes, ...]
    props: dict[str, str]
    """Strings as the telnet server prints them; numbers exactly (repr of the double FG holds)."""
    options: tuple[str, ...]


def capture_native(work: Path, fg_home: Path) -> NativeCapture:
    """Start FlightGear (--fdm=null, ufo, frozen) with the three outputs; capture, read back, stop.

    Numbers are read back exactly by a probe channel (a generic output of binary doubles), since the
    telnet server rounds doubles to 10 significant digits (37.59999794).
    """
    numbers = [p for p in READ_BACK if p not in STRINGS]
    (work / "data" / "Protocol").mkdir(parents=True, exist_ok=True)
    (work / "data" / "Protocol" / "probe-native.xml").write_text(probe_xml(numbers))
    taken: set[int] = set()
    fdm, ctrls, mp, probe = (UdpSink.bind(free_port(taken=taken)) for _ in range(4))
    mp_in = free_port(taken=taken)
    options = (
        *STATE_OPTIONS,
        "--enable-freeze",
        f"--callsign={CALLSIGN}",
        f"--native-fdm=socket,out,{RATE_HZ},127.0.0.1,{fdm.port},udp",
        f"--native-ctrls=socket,out,{RATE_HZ},127.0.0.1,{ctrls.port},udp",
        f"--multiplay=out,{RATE_HZ},127.0.0.1,{mp.port}",
        f"--multiplay=in,{RATE_HZ},127.0.0.1,{mp_in}",
        f"--generic=socket,out,{RATE_HZ},127.0.0.1,{probe.port},udp,probe-native",
    )
    config = FlightGearConfig(
        fg_home=fg_home,
        airport=None,
        options=options,
        data_dirs=(work / "data",),
        log_path=work / "fgfs-native.log",
    )
    sinks = [fdm, ctrls, mp, probe]
    try:
        with FlightGear(config) as fg:
            record_start("native/MP output (frozen ufo)", fg.startup_s)
            collect(sinks, CAPTURE_S)
            props = {path: fg.get(path) for path in STRINGS}
    finally:
        for sink in sinks:
            sink.close()
    if not probe.datagrams:
        raise RuntimeError("the probe channel sent nothing")
    props |= {path: repr(value) for path, value in decode_probe(probe.datagrams[-1], numbers).items()}
    return NativeCapture(tuple(fdm.datagrams), tuple(ctrls.datagrams), tuple(mp.datagrams), props, options)
