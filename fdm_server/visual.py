"""Realtime viewer outputs: FGNetFDM (``--native-fdm-to``) and multiplayer (``--mp-to``) datagrams.

Built from the same FlightGear state values as the state datagram, with the codecs of
``protocol.net_fdm`` and ``protocol.multiplayer``. Sent at ``state_hz`` with the state stream.

* FGNetFDM v24 as FlightGear's own native-fdm sender fills it: geodetic position of the VRP in
  rad/m, Euler angles and rates in rad, FlightGear's surface positions (rudder already negated),
  one engine (running state and rpm), no tanks or wheels (the c172p's fixed gear is drawn down
  anyway), ``cur_time`` 0 (the viewer keeps its own time of day), visibility 25 km.
* Multiplayer v2 position messages with ``--callsign`` and ``--model-path``: ECEF position,
  angle-axis orientation, body velocities and rates, surface positions, gear down and engine rpm
  as properties. The message time is the simulated time since the server started (monotonic across
  episode resets, as a viewer's interpolation expects); the lag is one state period.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from fdm_server.config import Addr, ServerConfig
from protocol import multiplayer, net_fdm

FT_TO_M = 0.3048
KT_TO_MPS = 1852.0 / 3600.0
_R = math.radians


class VisualOutputs:
    """``VisualWire`` for one server: encodes and addresses the viewer datagrams."""

    def __init__(self, config: ServerConfig) -> None:
        self._native_to: tuple[Addr, ...] = config.native_fdm_to
        self._mp_to: tuple[Addr, ...] = config.mp_to
        self._callsign = config.callsign
        self._model_path = config.model_path
        self._lag_s = 1.0 / config.state_hz

    def datagrams(self, state: Mapping[str, float], time_s: float) -> list[tuple[bytes, Addr]]:
        """Every viewer datagram for one state tick."""
        out: list[tuple[bytes, Addr]] = []
        if self._native_to:
            data = net_fdm.encode(native_fdm(state))
            out += [(data, addr) for addr in self._native_to]
        if self._mp_to:
            data = mp_position(state, self._callsign, self._model_path, time_s, self._lag_s)
            out += [(data, addr) for addr in self._mp_to]
        return out


def native_fdm(s: Mapping[str, float]) -> net_fdm.NetFDM:
    """The FGNetFDM frame FlightGear would send for these state values."""
    running = s["/engines/engine/running"] >= 0.5
    rudder = s["/surface-positions/rudder-pos-norm"]
    flap = s["/surface-positions/flap-pos-norm"]
    return net_fdm.NetFDM(
        lon_rad=_R(s["/position/longitude-deg"]),
        lat_rad=_R(s["/position/latitude-deg"]),
        alt_m=s["/position/altitude-ft"] * FT_TO_M,
        agl_m=s["/position/altitude-agl-ft"] * FT_TO_M,
        phi_rad=_R(s["/orientation/roll-deg"]),
        theta_rad=_R(s["/orientation/pitch-deg"]),
        psi_rad=_R(s["/orientation/heading-deg"]),
        alpha_rad=_R(s["/orientation/alpha-deg"]),
        beta_rad=_R(s["/orientation/side-slip-deg"]),
        phidot_radps=_R(s["/orientation/roll-rate-degps"]),
        thetadot_radps=_R(s["/orientation/pitch-rate-degps"]),
        psidot_radps=_R(s["/orientation/yaw-rate-degps"]),
        vcas_kt=s["/velocities/airspeed-kt"],
        climb_rate_fps=s["/velocities/vertical-speed-fps"],
        v_north_fps=s["/velocities/speed-north-fps"],
        v_east_fps=s["/velocities/speed-east-fps"],
        v_down_fps=s["/velocities/speed-down-fps"],
        v_body_u_fps=s["/velocities/uBody-fps"],
        v_body_v_fps=s["/velocities/vBody-fps"],
        v_body_w_fps=s["/velocities/wBody-fps"],
        a_x_pilot_fps2=s["/accelerations/pilot/x-accel-fps_sec"],
        a_y_pilot_fps2=s["/accelerations/pilot/y-accel-fps_sec"],
        a_z_pilot_fps2=s["/accelerations/pilot/z-accel-fps_sec"],
        slip_deg=s["/orientation/side-slip-deg"],
        num_engines=1,
        eng_state=(2 if running else 0, 0, 0, 0),
        rpm=(s["/engines/engine/rpm"], 0.0, 0.0, 0.0),
        num_tanks=0,
        num_wheels=0,
        cur_time_s=0,
        visibility_m=25000.0,
        elevator_norm=s["/surface-positions/elevator-pos-norm"],
        left_flap_norm=flap,
        right_flap_norm=flap,
        left_aileron_norm=s["/surface-positions/left-aileron-pos-norm"],
        right_aileron_norm=s["/surface-positions/right-aileron-pos-norm"],
        rudder_norm=rudder,
        nose_wheel_norm=rudder,
    )


def mp_position(s: Mapping[str, float], callsign: str, model_path: str, time_s: float, lag_s: float) -> bytes:
    """One multiplayer position datagram for these state values."""
    props: dict[int | str, float] = {
        f"surface-positions/{name}-pos-norm": s[f"/surface-positions/{name}-pos-norm"]
        for name in ("left-aileron", "right-aileron", "elevator", "rudder", "flap")
    }
    for i in range(3):
        props[f"gear/gear[{i}]/position-norm"] = 1.0
    props["engines/engine[0]/rpm"] = s["/engines/engine/rpm"]
    return multiplayer.position_message(
        callsign, model_path, time_s,
        lat_deg=s["/position/latitude-deg"], lon_deg=s["/position/longitude-deg"],
        alt_m=s["/position/altitude-ft"] * FT_TO_M,
        roll_deg=s["/orientation/roll-deg"], pitch_deg=s["/orientation/pitch-deg"],
        heading_deg=s["/orientation/heading-deg"],
        u_mps=s["/velocities/uBody-fps"] * FT_TO_M, v_mps=s["/velocities/vBody-fps"] * FT_TO_M,
        w_mps=s["/velocities/wBody-fps"] * FT_TO_M,
        p_radps=s["/orientation/p-body"], q_radps=s["/orientation/q-body"], r_radps=s["/orientation/r-body"],
        lag_s=lag_s, properties=props,
    )
