"""The JSBSim wrapper: load a model, reset to initial conditions (trimmed or not), step, read state.

Only this module imports ``jsbsim``. JSBSim's ``False`` returns and exceptions become ``SimError``
(or ``UnknownAircraft``), so callers see one error type. JSBSim prints banners and trim reports on
the C-level stdout; ``__main__`` points file descriptor 1 away from the READY channel first.

Reset procedure (the same on every episode, so episodes are reproducible):

1. a fresh ``FGFDMExec`` (so nothing carries over from the previous episode, and every reset of
   the same initial conditions and seed is bit-for-bit the same);
2. JSBSim's random seed (``simulation/randomseed``) and the ``ic/*`` properties: geodetic latitude,
   longitude, altitude above sea level, true heading, calibrated airspeed (wings level, level
   flight path, no sideslip: the fresh defaults); then ``run_ic``, with the magnetos on both and
   every engine set running (``propulsion/set-running = -1``), so an episode starts
   in flight with the engine turning, as FlightGear's ``--in-air`` start does;
3. with ``trim``, JSBSim's full trim (``simulation/do_simple_trim = 1``). The controls the trim found
   (throttle, pitch trim, aileron, rudder...) are read back in FlightGear terms and reported, so the
   aircraft keeps flying trimmed until a client sends its own controls.

**Trim fallback** (JSBSim's trim can fail, e.g. below the stall speed): the aircraft is reset again
to the same initial conditions *untrimmed* — wings level, level flight path, angle of attack 0 —
with the catalogue's neutral controls (surfaces and trims centred, throttle 0.8, mixture full rich),
and the ``ResetReport`` says ``trimmed=False`` with JSBSim's error text. An untrimmed reset (``trim``
false) is the same documented state.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fdm_server import properties
from fdm_server.config import InitialConditions
from protocol.generic import Source

_LAT = "/position/latitude-deg"
_ALT = "/position/altitude-ft"


class SimError(Exception):
    """JSBSim refused or failed (a ``False`` return or a JSBSim exception)."""


class UnknownAircraft(SimError):
    """The aircraft model could not be found or loaded."""


@dataclass(frozen=True, slots=True)
class ResetReport:
    """What a reset produced."""

    trimmed: bool
    trim_error: str | None
    controls: dict[str, float]
    """FlightGear controls in effect after the reset (the trim result, or the neutral controls)."""

    def to_dict(self) -> dict[str, object]:
        """Plain dict (for JSON replies)."""
        return {"trimmed": self.trimmed, "trim_error": self.trim_error, "controls": dict(self.controls)}


class Sim:
    """One JSBSim ``FGFDMExec`` with the FlightGear mapping of ``properties`` on top."""

    def __init__(self, aircraft: str, dt_s: float, root: Path | None = None) -> None:
        import jsbsim  # heavy; only the server process needs it

        self._jsbsim = jsbsim
        self._root = str(root) if root is not None else str(jsbsim.get_default_root_dir())
        model_file = Path(self._root) / "aircraft" / aircraft / f"{aircraft}.xml"
        if not aircraft or "/" in aircraft or not model_file.is_file():
            raise UnknownAircraft(f"unknown aircraft {aircraft!r}: no {model_file}")
        self.aircraft = aircraft
        self.dt_s = dt_s
        self.frames = 0
        """Physics frames run since the process started."""
        self._state_paths: tuple[str, ...] = tuple(properties.STATE_BY_PATH)
        self.generation = -1
        """Counts the rebuilds of the state reader (every reset loads a fresh FGFDMExec, and
        ``select_state`` changes what is read): what ``state_sources`` returned holds while this
        number stays the same."""
        self._load()

    def _load(self) -> None:
        """A fresh ``FGFDMExec`` with the model loaded (about 5 ms for the c172p).

        Every reset starts from a fresh one: JSBSim's ``ResetToInitialConditions`` carries rounding
        from the previous initial conditions and engine state into the next episode, which would
        break bit-for-bit reproducible episodes.
        """
        fdm = self._jsbsim.FGFDMExec(self._root, None)
        fdm.set_debug_level(0)
        try:
            loaded = fdm.load_model(self.aircraft)
        except Exception as exc:  # JSBSim raises its own BaseError subclasses
            raise UnknownAircraft(f"aircraft {self.aircraft!r} failed to load: {exc}") from exc
        if not loaded:
            raise UnknownAircraft(f"aircraft {self.aircraft!r} failed to load")
        fdm.set_dt(self.dt_s)
        pm = fdm.get_property_manager()
        self._nodes = {path: self._node(pm, path) for path in properties.jsbsim_state_sources()}
        self._targets = {t.jsb: self._node(pm, t.jsb) for t in properties.JSB_TARGETS}
        self._setters = tuple((jsb, node.set_double_value) for jsb, node in self._targets.items())
        self._compile_applier()
        self._fdm = fdm
        self._compile_reader()

    @staticmethod
    def _node(pm: Any, path: str) -> Any:
        node = pm.get_node(path, False)
        if node is None:
            raise UnknownAircraft(f"JSBSim model has no property {path!r}")
        return node

    def _get(self, path: str) -> float:
        node = self._nodes.get(path) or self._targets.get(path)
        if node is not None:
            return float(node.get_double_value())
        return float(self._fdm.get_property_value(path))

    def reset(self, ic: InitialConditions, seed: int) -> ResetReport:
        """Reset to ``ic`` (see the module docstring); returns what the reset produced."""
        self._start(ic, seed)
        if not ic.trim:
            return ResetReport(False, None, self._apply_neutral())
        try:
            self._fdm.set_property_value("simulation/do_simple_trim", 1)
        except Exception as exc:  # jsbsim.TrimFailureError, or anything the trim raised
            self._start(ic, seed)
            return ResetReport(False, f"trim failed: {exc}", self._apply_neutral())
        return ResetReport(True, None, properties.controls_from_jsbsim(self._get))

    def _start(self, ic: InitialConditions, seed: int) -> None:
        self._load()
        fdm = self._fdm
        fdm.set_property_value("simulation/randomseed", float(seed))
        ic_values = {
            "ic/lat-geod-deg": ic.lat_deg,
            "ic/long-gc-deg": ic.lon_deg,
            "ic/h-sl-ft": ic.alt_ft,
            "ic/psi-true-deg": ic.heading_deg,
            "ic/vc-kts": ic.speed_kt,
        }
        # A fresh FGFDMExec has phi, alpha, beta and gamma at 0 already; setting them here would
        # be harmful: with zero airspeed still in the IC, setting beta wipes the heading.
        for path, value in ic_values.items():
            fdm.set_property_value(path, value)
        self._apply_jsbsim(properties.controls_to_jsbsim(properties.neutral_controls()))
        fdm.set_property_value("propulsion/magneto_cmd", 3.0)
        fdm.set_property_value("propulsion/starter_cmd", 0.0)
        fdm.set_property_value("propulsion/set-running", -1.0)
        try:
            ok = fdm.run_ic()
        except Exception as exc:
            raise SimError(f"JSBSim refused the initial conditions: {exc}") from exc
        if not ok:
            raise SimError("JSBSim refused the initial conditions")
        fdm.set_property_value("propulsion/set-running", -1.0)

    def _apply_neutral(self) -> dict[str, float]:
        controls = properties.neutral_controls()
        self.apply_controls(controls)
        return controls

    def _apply_jsbsim(self, values: Mapping[str, float]) -> None:
        for path, setter in self._setters:
            setter(values[path])

    def _compile_applier(self) -> None:
        # properties.controls_to_jsbsim's rules as bound node setters grouped by rule, so applying
        # the controls (every lockstep step) needs no intermediate dict and no rule tests; the
        # targets are distinct JSBSim inputs, so the order they are set in does not matter.
        copies, negated, braked, zeros = [], [], [], []
        for target in properties.JSB_TARGETS:
            setter = self._targets[target.jsb].set_double_value
            if target.rule == "copy":
                copies.append((setter, target.sources[0]))
            elif target.rule == "negate":
                negated.append((setter, target.sources[0]))
            elif target.rule == "max_with_parking":
                braked.append((setter, target.sources[0], target.sources[1]))
            else:
                zeros.append(setter)
        self._copies, self._negated = tuple(copies), tuple(negated)
        self._braked, self._zeros = tuple(braked), tuple(zeros)

    def apply_controls(self, controls: Mapping[str, float]) -> None:
        """Set a full set of FlightGear controls (already clamped) through FlightGear's mapping
        (the rules of ``properties.controls_to_jsbsim``)."""
        for setter, path in self._copies:
            setter(controls[path])
        for setter, path in self._negated:
            setter(-controls[path])
        for setter, path, parking in self._braked:
            setter(max(controls[path], controls[parking]))
        for zero in self._zeros:
            zero(0.0)

    def step(self, frames: int) -> None:
        """Run ``frames`` physics frames; raises SimError when JSBSim stops."""
        run = self._fdm.run
        for done in range(frames):
            if not run():
                self.frames += done
                raise SimError(f"JSBSim stopped at t={self.sim_time_s:.3f} s")
        self.frames += frames

    @property
    def sim_time_s(self) -> float:
        """Simulated seconds since the last reset."""
        return float(self._fdm.get_sim_time())

    def select_state(self, paths: Collection[str]) -> None:
        """Read only these FlightGear state paths from now on (default: the whole catalogue).

        Paths outside the catalogue (the lockstep numbers) are ignored.
        """
        self._state_paths = tuple(p for p in paths if p in properties.STATE_BY_PATH)
        self._compile_reader()

    def _compile_reader(self) -> None:
        # Bound node getters, so a state read is one comprehension with no lookups (it runs on
        # every lockstep step and every realtime state tick).
        self.generation += 1
        direct, self._geodetic = properties.state_plan(self._state_paths)
        self._reader = tuple((fg, self._nodes[src].get_double_value, scale) for fg, src, scale in direct)
        self._vrp_lat = self._nodes["position/vrp-gc-latitude_deg"].get_double_value
        self._vrp_radius = self._nodes["position/vrp-radius-ft"].get_double_value

    def read_state(self) -> dict[str, float]:
        """The selected state values (FlightGear units), keyed by FlightGear path."""
        # FlightGear sends "offset + x * factor", so a negated 0.0 (the centred rudder) goes out as
        # +0.0; adding 0.0 gives the same +0.0 here and changes no other value, which keeps the
        # state codec on its fast path (it hands any -0.0 to the per-chunk reference path).
        out = {fg: get() * scale + 0.0 for fg, get, scale in self._reader}
        if self._geodetic:
            out[_LAT], out[_ALT] = properties.geocentric_to_geodetic(self._vrp_lat(), self._vrp_radius())
        return out

    def state_sources(self) -> dict[str, Source]:
        """Where ``read_state`` takes each selected value, for an encoder that reads them itself
        (``protocol.generic.Direction.bind_sources``): ``(getter, scale)`` for a path read from
        one JSBSim node, whose value is ``getter() * scale + 0.0`` as in ``read_state``, and for a
        derived path its index in the tuple ``read_derived()`` returns. The getters belong to the
        current FGFDMExec: ask again once ``generation`` has changed."""
        sources: dict[str, Source] = {
            fg: (get, scale) for fg, get, scale in self._reader
        }
        if self._geodetic:
            sources.update({_LAT: 0, _ALT: 1})
        return sources

    def read_derived(self) -> tuple[float, ...]:
        """The derived values of ``state_sources`` (geodetic latitude and altitude), or ()."""
        if self._geodetic:
            return properties.geocentric_to_geodetic(self._vrp_lat(), self._vrp_radius())
        return ()

    def get(self, jsbsim_path: str) -> float:
        """One raw JSBSim property (for tests and diagnostics)."""
        return float(self._fdm.get_property_value(jsbsim_path))
