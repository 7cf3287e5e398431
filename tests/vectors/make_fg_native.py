#!/usr/bin/env python3
"""Capture golden vectors of FlightGear's --native-fdm, --native-ctrls and --multiplay output.

One headless FlightGear 2020.3 start (``--fdm=null --aircraft=ufo --enable-freeze``, position and
controls set on the command line) sends all three on loopback; the properties behind them are read
back through the telnet property server. Writes tests/vectors/fg-native/:

* ``native-fdm.bin`` (FGNetFDM v24, 408 bytes), ``native-ctrls.bin`` (FGNetCtrls v27, 744 bytes),
  ``multiplay-position.bin`` (MP v2 position message): one datagram each, exactly as received;
* ``fg-native.json``: the FlightGear properties read back, the options, three datagrams of each kind;
* ``PROVENANCE.md``.

    python tests/vectors/make_fg_native.py [--fg-home DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.conformance.capture import fg_package_version  # noqa: E402
from tests.conformance.native_run import CALLSIGN, NativeCapture, capture_native  # noqa: E402

OUT = ROOT / "tests" / "vectors" / "fg-native"


def _three(datagrams: tuple[bytes, ...]) -> list[str]:
    picks = [datagrams[0], datagrams[len(datagrams) // 2], datagrams[-1]] if datagrams else []
    return [d.hex() for d in picks]


def write(capture: NativeCapture) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for name, data in (
        ("native-fdm", capture.fdm),
        ("native-ctrls", capture.ctrls),
        ("multiplay-position", capture.mp),
    ):
        if not data:
            raise RuntimeError(f"FlightGear sent no {name} datagram")
        (OUT / f"{name}.bin").write_bytes(data[-1])
    doc = {
        "fg_properties": capture.props,
        "options": list(capture.options),
        "callsign": CALLSIGN,
        "native_fdm_hex": _three(capture.fdm),
        "native_ctrls_hex": _three(capture.ctrls),
        "multiplay_hex": _three(capture.mp),
        "counts": {
            "native_fdm": len(capture.fdm),
            "native_ctrls": len(capture.ctrls),
            "multiplay": len(capture.mp),
        },
    }
    (OUT / "fg-native.json").write_text(json.dumps(doc, indent=1) + "\n")
    (OUT / "PROVENANCE.md").write_text(f"""# Provenance of the FlightGear native / multiplayer golden vectors

* FlightGear: Debian package `flightgear` {fg_package_version()} (`/usr/games/fgfs`), headless:
  `dbus-run-session -- xvfb-run -a -s "-screen 0 320x240x24" fgfs --fdm=null --aircraft=ufo
  {" ".join(capture.options)}` plus the light options of `testbed/fg/headless.py`.
* Made by `python tests/vectors/make_fg_native.py`; datagrams received on UDP sockets bound to
  127.0.0.1, at 10 Hz, for 1.5 s. The `.bin` files are the last datagram of each kind.
* `fg_properties` in `fg-native.json`: read through FlightGear's telnet property server right after
  the capture, with the sim frozen (`--enable-freeze`), so they are the values the datagrams carry.
* FGNetCtrls fields FlightGear never fills (`protocol.net_ctrls.UNFILLED`) may hold heap garbage:
  compare through `protocol.net_ctrls.masked`.
* Nothing here was edited by hand. Regenerate rather than edit.
""")


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--fg-home", type=Path, default=None, help="reuse an FG_HOME (warm nav cache)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="fg-native-") as tmp:
        work = Path(tmp)
        capture = capture_native(work, args.fg_home or work / "fg-home")
    write(capture)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
