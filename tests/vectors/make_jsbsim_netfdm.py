#!/usr/bin/env python3
"""Capture FGNetFDM golden vectors from JSBSim's own FlightGear output (FGOutputFG), a real peer.

The real ``jsbsim`` package flies the c172p with an output directive

    <output name="127.0.0.1" type="FLIGHTGEAR" protocol="UDP" port="P" rate="30">
      <time type="simulation" resolution="1e-6"/></output>

and the datagrams are received on a UDP socket bound to 127.0.0.1. After every ``run()`` the
socket is drained; a datagram that arrived during that step is paired with a snapshot of the JSBSim
properties FGOutputFG reads (:data:`PROPERTIES`), taken right after the step -- or right before it
for the very first datagram, which JSBSim sends during the first ``run()`` with the initial state
(its ``cur_time`` says which). Writes
``tests/vectors/jsbsim-netfdm-<case>.bin`` (the datagram, exactly as received) and ``.json`` (the
snapshot plus how the frame was made). The tests import :func:`capture` to repeat this live.

    python tests/vectors/make_jsbsim_netfdm.py
"""

from __future__ import annotations

import json
import os
import socket
import struct
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
RATE_HZ = 30
DT_S = 1.0 / 120.0
FT_TO_M = 0.3048

#: NetFDM field -> (JSBSim property, factor). FGOutputFG sends ``(float)(property * factor)`` (the
#: three f64 fields without the float cast). Array fields use ``name[i]``. JSBSim's quirks show here:
#: fuel in lbs, gear compression in ft, rudder not negated, slip = beta in degrees.
SCALARS: dict[str, tuple[str, float]] = {
    "lon_rad": ("position/long-gc-rad", 1.0),
    "lat_rad": ("position/lat-geod-rad", 1.0),
    "alt_m": ("position/h-sl-ft", FT_TO_M),
    "agl_m": ("position/h-agl-ft", FT_TO_M),
    "phi_rad": ("attitude/phi-rad", 1.0),
    "theta_rad": ("attitude/theta-rad", 1.0),
    "psi_rad": ("attitude/psi-rad", 1.0),
    "alpha_rad": ("aero/alpha-rad", 1.0),
    "beta_rad": ("aero/beta-rad", 1.0),
    "phidot_radps": ("velocities/phidot-rad_sec", 1.0),
    "thetadot_radps": ("velocities/thetadot-rad_sec", 1.0),
    "psidot_radps": ("velocities/psidot-rad_sec", 1.0),
    "vcas_kt": ("velocities/vc-kts", 1.0),
    "climb_rate_fps": ("velocities/h-dot-fps", 1.0),
    "v_north_fps": ("velocities/v-north-fps", 1.0),
    "v_east_fps": ("velocities/v-east-fps", 1.0),
    "v_down_fps": ("velocities/v-down-fps", 1.0),
    "v_body_u_fps": ("velocities/u-fps", 1.0),
    "v_body_v_fps": ("velocities/v-fps", 1.0),
    "v_body_w_fps": ("velocities/w-fps", 1.0),
    "a_x_pilot_fps2": ("accelerations/a-pilot-x-ft_sec2", 1.0),
    "a_y_pilot_fps2": ("accelerations/a-pilot-y-ft_sec2", 1.0),
    "a_z_pilot_fps2": ("accelerations/a-pilot-z-ft_sec2", 1.0),
    "slip_deg": ("aero/beta-deg", 1.0),
    "rpm[0]": ("propulsion/engine[0]/engine-rpm", 1.0),
    "fuel_flow_gph[0]": ("propulsion/engine[0]/fuel-flow-rate-gph", 1.0),
    "cht_degf[0]": ("propulsion/engine[0]/cht-degF", 1.0),
    "mp_osi_inhg[0]": ("propulsion/engine[0]/map-inhg", 1.0),
    "oil_temp_degf[0]": ("propulsion/engine[0]/oil-temperature-degF", 1.0),
    "oil_px_psi[0]": ("propulsion/engine[0]/oil-pressure-psi", 1.0),
    "fuel_quantity_gal[0]": ("propulsion/tank[0]/contents-lbs", 1.0),
    "fuel_quantity_gal[1]": ("propulsion/tank[1]/contents-lbs", 1.0),
    "wow[0]": ("gear/unit[0]/WOW", 1.0),
    "wow[1]": ("gear/unit[1]/WOW", 1.0),
    "wow[2]": ("gear/unit[2]/WOW", 1.0),
    "gear_compression_norm[0]": ("gear/unit[0]/compression-ft", 1.0),
    "gear_compression_norm[1]": ("gear/unit[1]/compression-ft", 1.0),
    "gear_compression_norm[2]": ("gear/unit[2]/compression-ft", 1.0),
    "elevator_norm": ("fcs/elevator-pos-norm", 1.0),
    "elevator_trim_tab_norm": ("fcs/pitch-trim-cmd-norm", 1.0),
    "left_flap_norm": ("fcs/flap-pos-norm", 1.0),
    "right_flap_norm": ("fcs/flap-pos-norm", 1.0),
    "left_aileron_norm": ("fcs/left-aileron-pos-norm", 1.0),
    "right_aileron_norm": ("fcs/right-aileron-pos-norm", 1.0),
    "rudder_norm": ("fcs/rudder-pos-norm", 1.0),
    "nose_wheel_norm": ("fcs/rudder-pos-norm", 1.0),
    "speedbrake_norm": ("fcs/speedbrake-pos-norm", 1.0),
    "spoilers_norm": ("fcs/spoiler-pos-norm", 1.0),
}
#: Fields compared with a relative tolerance: FGOutputFG sends the piston's internal ``getRPM()``,
#: which trails the ``engine-rpm`` property by up to ~0.05 % while the engine spools.
LOOSE: dict[str, float] = {"rpm[0]": 2e-3}
#: Fields the peer fills with something no property explains (not compared; see PROVENANCE.md).
UNCHECKED: dict[str, str] = {
    "egt_degf": "JSBSim 1.3.3 sends FGPiston::GetEGT(), a constant 15.15 here, not egt-degF",
    "gear_steer_norm": "GetSteerNorm() has no property; 0 in these frames",
}
#: Also recorded: the sim time (cur_time = int(t * 1e6)) and the engine's running flag.
EXTRA = ("simulation/sim-time-sec", "propulsion/engine[0]/set-running", "gear/gear-pos-norm")
PROPERTIES: tuple[str, ...] = tuple(dict.fromkeys([p for p, _ in SCALARS.values()] + list(EXTRA)))
#: Fields FGOutputFG fills with constants (c172p: one piston engine, two tanks, >= 3 gear units).
CONSTANTS: dict[str, Any] = {
    "stall_warning_norm": 0.0,
    "num_engines": 1,
    "num_tanks": 2,
    "num_wheels": 3,
    "warp_s": 0,
    "visibility_m": 25000.0,
    "fuel_px_psi": (0.0,) * 4,
    "tit_degf": (0.0,) * 4,
}


@dataclass(frozen=True)
class Case:
    """One flight to capture from: initial conditions, controls, and which output frames to keep."""

    name: str
    ic: dict[str, float]
    controls: dict[str, float]
    seconds: float
    keep: tuple[int, ...] = (-1,)  # indices into the received datagrams
    notes: str = ""
    running: bool = True


CASES: tuple[Case, ...] = (
    Case(
        name="air",
        ic={
            "ic/lat-geod-deg": 37.6,
            "ic/long-gc-deg": -122.4,
            "ic/h-sl-ft": 3000.0,
            "ic/vc-kts": 100.0,
            "ic/psi-true-deg": 45.0,
        },
        controls={
            "fcs/throttle-cmd-norm": 0.8,
            "fcs/mixture-cmd-norm": 0.9,
            "fcs/aileron-cmd-norm": 0.2,
            "fcs/elevator-cmd-norm": -0.1,
            "fcs/rudder-cmd-norm": 0.3,
            "fcs/flap-cmd-norm": 0.33,
        },
        seconds=2.0,
        keep=(5, -1),
        notes="c172p in flight, engine running, controls deflected (rudder positive, not negated)",
    ),
    Case(
        name="ground",
        ic={
            "ic/lat-geod-deg": -33.9,
            "ic/long-gc-deg": 151.2,
            "ic/h-agl-ft": 4.6,
            "ic/vc-kts": 0.0,
            "ic/psi-true-deg": 270.0,
        },
        controls={"fcs/throttle-cmd-norm": 0.0, "fcs/rudder-cmd-norm": -0.5},
        seconds=3.0,
        notes="c172p at rest on its gear in the southern/eastern hemisphere: weight on wheels, compression",
        running=False,
    ),
)


@contextmanager
def _receiver() -> Iterator[socket.socket]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        yield sock
    finally:
        sock.close()


def _directive(port: int, folder: str) -> str:
    path = os.path.join(folder, "netfdm-output.xml")
    with open(path, "w", encoding="ascii") as f:
        f.write(
            '<?xml version="1.0"?>\n'
            f'<output name="127.0.0.1" type="FLIGHTGEAR" protocol="UDP" port="{port}" rate="{RATE_HZ}">\n'
            '  <time type="simulation" resolution="1e-6"/>\n'
            "</output>\n"
        )
    return path


def _drain(sock: socket.socket) -> list[bytes]:
    got = []
    while True:
        try:
            got.append(sock.recv(65536))
        except BlockingIOError:
            return got


def capture(case: Case) -> list[tuple[bytes, dict[str, float]]]:
    """Fly ``case`` in real JSBSim and return (datagram, property snapshot) for every output frame."""
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    import jsbsim

    frames: list[tuple[bytes, dict[str, float]]] = []
    with _receiver() as sock, tempfile.TemporaryDirectory() as folder:
        fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir())
        fdm.set_debug_level(0)
        if not fdm.load_model("c172p"):
            raise RuntimeError("JSBSim could not load c172p")
        if not fdm.set_output_directive(_directive(sock.getsockname()[1], folder)):
            raise RuntimeError("JSBSim rejected the FLIGHTGEAR output directive")
        fdm.set_dt(DT_S)
        for name, value in case.ic.items():
            fdm[name] = value
        if not fdm.run_ic():
            raise RuntimeError("JSBSim run_ic failed")
        before = _snapshot(fdm)  # the state JSBSim's first datagram carries: no engine start, no controls
        if case.running:
            fdm["propulsion/set-running"] = -1
        for name, value in case.controls.items():
            fdm[name] = value
        for _ in range(round(case.seconds / DT_S)):
            fdm.run()
            after = _snapshot(fdm)
            for data in _drain(sock):
                frames.append((data, before if _cur_time(data) == _cur_time_of(before) else after))
            before = after
    return frames


def _snapshot(fdm: Any) -> dict[str, float]:
    return {p: float(fdm[p]) for p in PROPERTIES}


def _cur_time(datagram: bytes) -> int:
    """FGNetFDM ``cur_time`` (offset 356), read raw so the capture does not depend on our codec."""
    value: int = struct.unpack_from(">I", datagram, 356)[0]
    return value


def _cur_time_of(props: dict[str, float]) -> int:
    return int(props["simulation/sim-time-sec"] * 1e6)


def main() -> int:
    import jsbsim

    for case in CASES:
        frames = capture(case)
        for n, index in enumerate(case.keep, start=1):
            data, props = frames[index]
            stem = f"jsbsim-netfdm-{case.name}-{n}"
            (HERE / f"{stem}.bin").write_bytes(data)
            doc = {
                "jsbsim_version": jsbsim.__version__,
                "aircraft": "c172p",
                "dt_s": DT_S,
                "output_rate_hz": RATE_HZ,
                "case": case.name,
                "notes": case.notes,
                "initial_conditions": case.ic,
                "controls": case.controls,
                "engine_running": case.running,
                "frame_index": index if index >= 0 else len(frames) + index,
                "frames_received": len(frames),
                "properties": props,
            }
            (HERE / f"{stem}.json").write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
            print(f"wrote {stem}.bin ({len(data)} bytes) and {stem}.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
