"""The stand-in pilot: flies an aircraft with the scripted pilot while its agent process is down.

``testbed up`` runs it as a thread beside the recorder, whose latest states it flies on. The
supervisor's view decides who is down: from an agent's death until it has been running again for
``handover_s``, the stand-in sends that aircraft's controls (the target: autopilot on the course;
a tracker: ``FormationGuidance`` on its slot). Between the two, the server's ``--on-silence hold``
keeps the last controls applied, so the aircraft never flies uncommanded.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable

from agents.envs.geometry import Slot
from agents.link.aircraft_state import AircraftState
from agents.pilots.live import ScriptedTarget, ScriptedTracker
from testbed.run.codecs import controls_encoder
from testbed.run.recorder import Recorder
from testbed.run.scenario import Scenario


class StandIn:
    """Scripted pilots for every aircraft, engaged one by one."""

    def __init__(self, scenario: Scenario, recorder: Recorder, ctrl_addrs: dict[str, tuple[str, int]],
                 t0_epoch: float, is_down: Callable[[str], bool]) -> None:
        self.recorder = recorder
        self.ctrl_addrs = ctrl_addrs
        self.is_down = is_down
        self.target = scenario.target.callsign
        self.period_s = 1.0 / scenario.rates.agent_hz
        t = scenario.target.initial
        self.pilots: dict[str, ScriptedTarget | ScriptedTracker] = {
            self.target: ScriptedTarget.for_course(scenario.course.seed, scenario.course.duration_s,
                                                   (t.heading_deg, t.alt_ft, t.speed_kt), t0_epoch)}
        for a in scenario.trackers:
            assert a.slot is not None
            self.pilots[a.callsign] = ScriptedTracker(Slot(a.slot.aft_m, a.slot.right_m, a.slot.up_m))
        self.flying: set[str] = set()
        self.datagrams = dict.fromkeys(self.pilots, 0)
        self._last = dict.fromkeys(self.pilots, -math.inf)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="stand-in", daemon=True)

    def restart_course(self, t0_epoch: float) -> None:
        """The target's course time counts from ``t0_epoch`` (the run's agents were started with it)."""
        target = self.pilots[self.target]
        assert isinstance(target, ScriptedTarget)
        target.t0_epoch = t0_epoch

    def start(self) -> None:
        """Start the thread."""
        self._thread.start()

    def close(self) -> None:
        """Stop the thread and close the socket."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self._sock.close()

    def engaged(self, callsign: str) -> bool:
        """Whether the stand-in flies ``callsign`` now."""
        with self._lock:
            return callsign in self.flying

    def _run(self) -> None:
        encode = controls_encoder()
        while not self._stop.wait(self.period_s):
            target = self.recorder.latest(self.target)
            for callsign, pilot in self.pilots.items():
                down = self.is_down(callsign)
                with self._lock:
                    (self.flying.add if down else self.flying.discard)(callsign)
                if down:
                    self._fly(callsign, pilot, target, encode)

    def _fly(self, callsign: str, pilot: ScriptedTarget | ScriptedTracker, target: AircraftState | None,
             encode: Callable[..., bytes]) -> None:
        own = self.recorder.latest(callsign)
        if own is None:
            return
        now = time.monotonic()
        if now - self._last[callsign] > 3 * self.period_s:
            pilot.reset()
        dt = min(max(now - self._last[callsign], 0.5 * self.period_s), 2 * self.period_s)
        controls = pilot.command(own, target, dt)
        if controls is not None:
            self._sock.sendto(encode(controls.to_wire()), self.ctrl_addrs[callsign])
            self._last[callsign] = now
            self.datagrams[callsign] += 1
