"""The one wrapper around JSBSim: load a bundled aircraft, start it trimmed in the air, step it, SI properties.

This is the only module of avops that imports `jsbsim`. Feet, knots, pounds and slugs stop here:
every value crossing this module's boundary is SI with its unit in its name.

Usage::

    from dynamics.fdm import Fdm, Atmosphere, Turbulence
    from dynamics.geodesy import GeoPoint

    fdm = Fdm("c172p", dt_s=1 / 120)                 # loads quietly (JSBSIM_DEBUG=0, C++ output captured)
    fdm.set_atmosphere(Atmosphere(wind_speed_m_s=5.0, wind_from_deg=270.0,
                                  turbulence=Turbulence.LIGHT, seed=1))
    fdm.start_trimmed(GeoPoint(47.0, 8.0, 1500.0), heading_deg=90.0, airspeed_m_s=51.0,
                      gear_up=False)                 # raises TrimError if JSBSim cannot trim
    fdm.throttle_norm = 0.7                          # controls: aileron/elevator/rudder in [-1, 1],
    fdm.step(120)                                    # throttle in [0, 1]; step(n) runs n dt steps
    s = fdm.state()                                  # FdmState: lat/lon/alt_m, tas_m_s, roll_rad, ...
    fdm.alt_m, fdm.tas_m_s, fdm.time_s               # single typed reads are cheap (~0.1 µs)

Control sign conventions are JSBSim's: aileron +1 rolls right, elevator +1 pitches nose down
(stick forward), rudder +1 yaws left (JSBSim's rudder-cmd-norm sign), throttle 0 idle .. 1 full.
Wind is given as where it blows FROM (meteorological convention), in degrees true.
"""

from __future__ import annotations

import contextlib
import enum
import functools
import logging
import math
import os
import sys
import tempfile
from dataclasses import dataclass
from typing import Iterator

# JSBSim reads JSBSIM_DEBUG when FGFDMExec is created; without it a model load prints ~590 lines.
os.environ.setdefault("JSBSIM_DEBUG", "0")

import jsbsim  # noqa: E402  (the environment variable above must be set first)

from dynamics.errors import DynamicsError, DynamicsInputError, enum_member  # noqa: E402
from dynamics.geodesy import GeoPoint  # noqa: E402

log = logging.getLogger(__name__)

FT_M = 0.3048
KT_M_S = 1852.0 / 3600.0
LB_KG = 0.45359237
GRAVITY_M_S2 = 9.80665

#: The JSBSim version this process runs (keys the characterised-performance data).
JSBSIM_VERSION: str = jsbsim.__version__

#: Below this height above the ground `step` stops the flight (avops never flies lower on purpose).
GROUND_CLEARANCE_M = 3.0

#: Default integration step: JSBSim's own default rate of 120 Hz.
DEFAULT_DT_S = 1.0 / 120.0


class FdmError(DynamicsError):
    """Raised when JSBSim refuses a call (load, run) or the simulated aircraft leaves its envelope."""


class TrimError(FdmError):
    """Raised when JSBSim cannot trim the aircraft at the requested flight condition."""


class Turbulence(enum.Enum):
    """Turbulence intensity (JSBSim's MIL-F-8785C Dryden model, `atmosphere/turb-type` = 3)."""

    NONE = "none"
    LIGHT = "light"
    MODERATE = "moderate"

    @classmethod
    def parse(cls, value: str | Turbulence) -> Turbulence:
        """The member named `value` ('none', 'light', 'moderate'); DynamicsInputError names the choices."""
        return enum_member(cls, value, "turbulence")


# MIL-F-8785C reference values from JSBSim's FGWinds documentation: (wind at 20 ft AGL in ft/s, severity).
_TURBULENCE_MILSPEC = {Turbulence.LIGHT: (25.0, 3), Turbulence.MODERATE: (50.0, 4)}
_TURB_TYPE_NONE = 0
_TURB_TYPE_MILSPEC = 3


@dataclass(frozen=True)
class Atmosphere:
    """Steady wind (speed, direction it blows FROM, degrees true) and seeded turbulence."""

    wind_speed_m_s: float = 0.0
    wind_from_deg: float = 0.0
    turbulence: Turbulence = Turbulence.NONE
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.wind_speed_m_s) and self.wind_speed_m_s >= 0.0):
            raise DynamicsInputError(f"wind_speed_m_s: expected a finite speed >= 0, found {self.wind_speed_m_s!r}")
        if not math.isfinite(self.wind_from_deg):
            raise DynamicsInputError(f"wind_from_deg: expected a finite direction in degrees, found {self.wind_from_deg!r}")
        object.__setattr__(self, "turbulence", Turbulence.parse(self.turbulence))

    @property
    def wind_north_m_s(self) -> float:
        """North component of the air's velocity over the ground (wind from the south is positive)."""
        return -self.wind_speed_m_s * math.cos(math.radians(self.wind_from_deg))

    @property
    def wind_east_m_s(self) -> float:
        """East component of the air's velocity over the ground (wind from the west is positive)."""
        return -self.wind_speed_m_s * math.sin(math.radians(self.wind_from_deg))


CALM = Atmosphere()


@dataclass(frozen=True)
class FdmState:
    """A snapshot of the simulated aircraft, SI units, angles of attitude in radians, headings in degrees."""

    time_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float  # true heading of the nose, [0, 360)
    track_deg: float  # true course over the ground, [0, 360)
    roll_rad: float
    pitch_rad: float
    tas_m_s: float
    ground_speed_m_s: float
    climb_rate_m_s: float
    velocity_north_m_s: float
    velocity_east_m_s: float
    fuel_kg: float
    fuel_flow_kg_s: float

    @property
    def position(self) -> GeoPoint:
        """The position as a GeoPoint (altitude MSL)."""
        return GeoPoint(self.lat_deg, self.lon_deg, self.alt_m)


@dataclass(frozen=True, slots=True)
class GuidanceSample:
    """What one guidance update reads of JSBSim, SI units (`Fdm.guidance_sample`: one call, not a dozen reads).

    climb_rate_m_s is up positive; roll, pitch and heading (true, of the nose) in radians, the body rates in
    rad/s, beta (sideslip) in radians."""

    time_s: float
    alt_m: float  # MSL
    climb_rate_m_s: float
    tas_m_s: float
    velocity_north_m_s: float
    velocity_east_m_s: float
    roll_rad: float
    pitch_rad: float
    roll_rate_rad_s: float
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float
    beta_rad: float
    heading_rad: float


class _Read:
    """A typed, read-only JSBSim property: SI value = JSBSim value * scale."""

    __slots__ = ("path", "scale", "name")

    def __init__(self, path: str, scale: float = 1.0) -> None:
        self.path = path
        self.scale = scale

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, fdm: Fdm | None, owner: type) -> float:
        if fdm is None:
            return self  # type: ignore[return-value]
        return fdm._node(self.path).get_double_value() * self.scale


class _Control(_Read):
    """A typed, writable JSBSim control input, clamped to its range when set."""

    __slots__ = ("low", "high")

    def __init__(self, path: str, low: float, high: float) -> None:
        super().__init__(path)
        self.low = low
        self.high = high

    def __set__(self, fdm: Fdm, value: float) -> None:
        v = self.low if value < self.low else self.high if value > self.high else value
        fdm._node(self.path).set_double_value(v)


@contextlib.contextmanager
def _quiet_cxx() -> Iterator[None]:
    """Capture JSBSim's C++ console output (stdout: printf/cout, where its load and trim messages go)
    and log it at debug level. stderr is left alone: another thread (a progress bar) may be using it."""
    with tempfile.TemporaryFile(mode="w+b") as sink:
        sys.stdout.flush()
        saved = os.dup(1)
        try:
            os.dup2(sink.fileno(), 1)
            yield
        finally:
            try:
                # C stdio buffers must reach the file before we restore the descriptors.
                import ctypes

                ctypes.CDLL(None).fflush(None)
            except OSError:
                log.debug("could not flush C stdio buffers")
            os.dup2(saved, 1)
            os.close(saved)
            sink.seek(0)
            text = sink.read().decode("utf-8", "replace").strip()
            if text:
                log.debug("JSBSim output:\n%s", text)


#: avops' own JSBSim models, written from published airframe data (each file cites its source):
#: `models/<name>/<name>.xml`, engines and propellers in `models/<name>/Engines/`.
OWN_MODELS_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "models")


def root_dir() -> str:
    """The directory of the JSBSim data bundled with the `jsbsim` wheel (aircraft/, engine/, systems/)."""
    return jsbsim.get_default_root_dir()


def bundled_aircraft() -> list[str]:
    """Names of the loadable aircraft: the wheel's and avops' own (directories holding `<name>/<name>.xml`)."""
    return list(_bundled_aircraft())


@functools.lru_cache(maxsize=1)
def _bundled_aircraft() -> tuple[str, ...]:
    names = set()
    for base in (os.path.join(root_dir(), "aircraft"), OWN_MODELS_DIR):
        names.update(d for d in os.listdir(base) if os.path.isfile(os.path.join(base, d, f"{d}.xml")))
    return tuple(sorted(names))


class Fdm:
    """One JSBSim aircraft: FGFDMExec on the bundled root, loaded quietly, flown through SI properties.

    Reads (SI, units in the name): time_s, lat_deg, lon_deg, alt_m (MSL), alt_agl_m, heading_rad, roll_rad, pitch_rad,
    roll_rate_rad_s, pitch_rate_rad_s, yaw_rate_rad_s, tas_m_s, cas_m_s, climb_rate_m_s,
    velocity_north_m_s, velocity_east_m_s, velocity_down_m_s, alpha_rad, beta_rad, gamma_rad,
    fuel_kg. Controls (clamped): aileron_norm, elevator_norm, rudder_norm in [-1, 1],
    throttle_norm in [0, 1] (all engines), pitch_trim_norm in [-1, 1].
    """

    time_s = _Read("simulation/sim-time-sec")
    lat_deg = _Read("position/lat-geod-deg")
    lon_deg = _Read("position/long-gc-deg")
    alt_m = _Read("position/h-sl-ft", FT_M)
    alt_agl_m = _Read("position/h-agl-ft", FT_M)
    heading_rad = _Read("attitude/psi-rad")
    roll_rad = _Read("attitude/phi-rad")
    pitch_rad = _Read("attitude/theta-rad")
    roll_rate_rad_s = _Read("velocities/p-rad_sec")
    pitch_rate_rad_s = _Read("velocities/q-rad_sec")
    yaw_rate_rad_s = _Read("velocities/r-rad_sec")
    tas_m_s = _Read("velocities/vt-fps", FT_M)
    cas_m_s = _Read("velocities/vc-kts", KT_M_S)
    climb_rate_m_s = _Read("velocities/h-dot-fps", FT_M)
    velocity_north_m_s = _Read("velocities/v-north-fps", FT_M)
    velocity_east_m_s = _Read("velocities/v-east-fps", FT_M)
    velocity_down_m_s = _Read("velocities/v-down-fps", FT_M)
    alpha_rad = _Read("aero/alpha-rad")
    beta_rad = _Read("aero/beta-rad")
    gamma_rad = _Read("flight-path/gamma-rad")
    fuel_kg = _Read("propulsion/total-fuel-lbs", LB_KG)

    aileron_norm = _Control("fcs/aileron-cmd-norm", -1.0, 1.0)
    elevator_norm = _Control("fcs/elevator-cmd-norm", -1.0, 1.0)
    rudder_norm = _Control("fcs/rudder-cmd-norm", -1.0, 1.0)
    pitch_trim_norm = _Control("fcs/pitch-trim-cmd-norm", -1.0, 1.0)

    def __init__(self, aircraft: str, dt_s: float = DEFAULT_DT_S) -> None:
        """Create an FGFDMExec on the bundled root and load `aircraft` (a bundled or avops model name) quietly."""
        if not (math.isfinite(dt_s) and 0.0 < dt_s <= 0.1):
            raise DynamicsInputError(f"dt_s: expected a step in (0, 0.1] seconds, found {dt_s!r}")
        names = _bundled_aircraft()
        if aircraft not in names:
            import difflib

            close = difflib.get_close_matches(aircraft, names, n=3, cutoff=0.5)
            hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
            raise DynamicsInputError(f"aircraft: no bundled JSBSim model {aircraft!r}{hint} (bundled: {', '.join(names)})")
        self.aircraft = aircraft
        self.dt_s = dt_s
        os.environ["JSBSIM_DEBUG"] = "0"
        with _quiet_cxx():
            self._exec = jsbsim.FGFDMExec(root_dir())
            self._exec.set_debug_level(0)
            if os.path.isfile(os.path.join(OWN_MODELS_DIR, aircraft, f"{aircraft}.xml")):
                self._exec.set_aircraft_path(OWN_MODELS_DIR)  # engines: its Engines/, then the wheel's
            ok = self._exec.load_model(aircraft)
        if not ok:
            raise FdmError(f"JSBSim could not load aircraft {aircraft!r} from {root_dir()}")
        self._exec.set_dt(dt_s)
        self._manager = self._exec.get_property_manager()
        self._nodes: dict[str, object] = {}
        self._n_engines = self._exec.get_propulsion().get_num_engines()
        self._throttle_nodes = [self._node(f"fcs/throttle-cmd-norm[{i}]") for i in range(self._n_engines)]
        self._flow_nodes = [self._node(f"propulsion/engine[{i}]/fuel-flow-rate-pps") for i in range(self._n_engines)]
        self._run = self._exec.run
        self._sample_nodes = [
            self._node(p)
            for p in (
                "simulation/sim-time-sec", "position/h-sl-ft", "velocities/h-dot-fps", "velocities/vt-fps",
                "velocities/v-north-fps", "velocities/v-east-fps", "attitude/phi-rad", "attitude/theta-rad",
                "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec", "aero/beta-rad",
                "attitude/psi-rad",
            )
        ]
        self._control_nodes = [self._node(p) for p in ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm")]
        self._atmosphere = CALM
        self._started = False
        log.debug("loaded %s (%d engines) at dt %.5f s", aircraft, self._n_engines, dt_s)

    # -- raw property access (escape hatch; typed reads above are preferred) -------------------------

    def _node(self, path: str):
        node = self._nodes.get(path)
        if node is None:
            node = self._manager.get_node(path, False)
            if node is None:
                raise FdmError(f"{self.aircraft}: JSBSim has no property {path!r}")
            self._nodes[path] = node
        return node

    def has_property(self, path: str) -> bool:
        """Whether JSBSim defines the property `path` for this aircraft."""
        return bool(self._manager.hasNode(path))

    def get_raw(self, path: str) -> float:
        """The raw JSBSim value of property `path` in JSBSim's units (the path names them)."""
        return self._node(path).get_double_value()

    def set_raw(self, path: str, value: float) -> None:
        """Set property `path` to `value` in JSBSim's units (the path names them)."""
        self._node(path).set_double_value(float(value))

    # -- engines and controls ------------------------------------------------------------------------

    @property
    def n_engines(self) -> int:
        """Number of engines of the model."""
        return self._n_engines

    @property
    def throttle_norm(self) -> float:
        """Throttle command of engine 0 in [0, 1] (setting it sets every engine)."""
        return self._throttle_nodes[0].get_double_value() if self._throttle_nodes else 0.0

    @throttle_norm.setter
    def throttle_norm(self, value: float) -> None:
        v = 0.0 if value < 0.0 else 1.0 if value > 1.0 else value
        for node in self._throttle_nodes:
            node.set_double_value(v)

    @property
    def fuel_flow_kg_s(self) -> float:
        """Total fuel flow of all engines in kg/s (0 for models without fuel modelling)."""
        return sum(n.get_double_value() for n in self._flow_nodes) * LB_KG

    # -- atmosphere ------------------------------------------------------------------------------------

    @property
    def atmosphere(self) -> Atmosphere:
        """The wind and turbulence last set."""
        return self._atmosphere

    def set_atmosphere(self, atmosphere: Atmosphere) -> None:
        """Set steady wind and turbulence (seeded); may be called before or after `start_trimmed`."""
        self._atmosphere = atmosphere
        self.set_raw("atmosphere/wind-north-fps", atmosphere.wind_north_m_s / FT_M)
        self.set_raw("atmosphere/wind-east-fps", atmosphere.wind_east_m_s / FT_M)
        self.set_raw("atmosphere/wind-down-fps", 0.0)
        self.set_raw("atmosphere/randomseed", float(atmosphere.seed))
        if atmosphere.turbulence is Turbulence.NONE:
            self.set_raw("atmosphere/turb-type", _TURB_TYPE_NONE)
        else:
            wind20_fps, severity = _TURBULENCE_MILSPEC[atmosphere.turbulence]
            self.set_raw("atmosphere/turb-type", _TURB_TYPE_MILSPEC)
            self.set_raw("atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps", wind20_fps)
            self.set_raw("atmosphere/turbulence/milspec/severity", severity)

    # -- start and step ---------------------------------------------------------------------------------

    def start_trimmed(
        self, position: GeoPoint, heading_deg: float, airspeed_m_s: float, *, gear_up: bool = False
    ) -> None:
        """Place the aircraft at `position` (altitude MSL), true heading and TRUE airspeed, engines
        running, level flight, and trim it (JSBSim full trim). Raises TrimError if trim fails.

        Turbulence is switched off during the trim (it would make trim fail) and restored after.
        """
        if not (math.isfinite(airspeed_m_s) and airspeed_m_s > 0.0):
            raise DynamicsInputError(f"airspeed_m_s: expected a positive speed, found {airspeed_m_s!r}")
        if not math.isfinite(heading_deg):
            raise DynamicsInputError(f"heading_deg: expected a finite heading, found {heading_deg!r}")
        ex = self._exec
        self.set_raw("ic/lat-geod-deg", position.lat_deg)
        self.set_raw("ic/long-gc-deg", position.lon_deg)
        self.set_raw("ic/h-sl-ft", position.alt_m / FT_M)
        self.set_raw("ic/psi-true-deg", heading_deg)
        atmosphere = self._atmosphere
        # The trim keeps the initial ground velocity and takes the air velocity relative to the
        # initial-condition wind; so tell the IC the wind (its direction is where it blows TO) and
        # give the ground velocity = air velocity along the heading + wind, level.
        self.set_raw("ic/vw-mag-fps", atmosphere.wind_speed_m_s / FT_M)
        self.set_raw("ic/vw-dir-deg", (atmosphere.wind_from_deg + 180.0) % 360.0)
        h = math.radians(heading_deg)
        self.set_raw("ic/vn-fps", (airspeed_m_s * math.cos(h) + atmosphere.wind_north_m_s) / FT_M)
        self.set_raw("ic/ve-fps", (airspeed_m_s * math.sin(h) + atmosphere.wind_east_m_s) / FT_M)
        self.set_raw("ic/vd-fps", 0.0)
        calm_turbulence = Atmosphere(atmosphere.wind_speed_m_s, atmosphere.wind_from_deg, Turbulence.NONE, atmosphere.seed)
        self.set_atmosphere(calm_turbulence)

        def trim(mode: int) -> None:
            if not ex.run_ic():
                raise FdmError(f"{self.aircraft}: JSBSim run_ic() failed")
            self.set_raw("propulsion/set-running", -1)  # -1: every engine
            for i in range(self._n_engines):
                if self.has_property(f"fcs/mixture-cmd-norm[{i}]"):
                    self.set_raw(f"fcs/mixture-cmd-norm[{i}]", 1.0)
            if gear_up:
                self.set_raw("gear/gear-cmd-norm", 0.0)
                if self.has_property("gear/gear-pos-norm"):
                    self.set_raw("gear/gear-pos-norm", 0.0)
            self.throttle_norm = 0.7
            ex.do_trim(mode)

        with _quiet_cxx():
            try:
                trim(1)  # 1: full trim (longitudinal and lateral)
            except RuntimeError as full:  # jsbsim.TrimFailureError derives from RuntimeError
                # An aircraft without a rudder (the x8) cannot null the yaw acceleration the full trim meets far from
                # the equator in a tail wind ("rdot doesn't appear to be trimmable"); wings level and no sideslip
                # are the start itself, so the longitudinal trim (0) is the level flight asked for: the checks below
                # hold it to that.
                try:
                    trim(0)
                except RuntimeError as exc:
                    raise TrimError(
                        f"{self.aircraft}: JSBSim cannot trim at {position.alt_m:.0f} m, "
                        f"{airspeed_m_s:.1f} m/s true airspeed, heading {heading_deg:.0f} deg"
                        f"{' (gear up)' if gear_up else ''}: {full}; longitudinal only: {exc}"
                    ) from exc
                log.debug("%s: full trim failed (%s); trimmed longitudinally", self.aircraft, full)
        self.set_atmosphere(atmosphere)
        # JSBSim can report a trim that is not the flight asked for; check what matters.
        tas = self.tas_m_s
        beta_deg = math.degrees(self.beta_rad)
        if abs(tas - airspeed_m_s) > 0.5 or abs(beta_deg) > 2.0 or abs(self.climb_rate_m_s) > 0.5:
            raise TrimError(
                f"{self.aircraft}: JSBSim trimmed to {tas:.2f} m/s true airspeed, sideslip {beta_deg:.1f} deg, "
                f"climb {self.climb_rate_m_s:.2f} m/s instead of {airspeed_m_s:.2f} m/s level and coordinated"
            )
        self._started = True
        log.debug(
            "%s trimmed: throttle %.3f pitch-trim %.3f alpha %.2f deg",
            self.aircraft, self.throttle_norm, self.pitch_trim_norm, math.degrees(self.alpha_rad),
        )

    def step(self, n_steps: int = 1) -> None:
        """Advance `n_steps` integration steps of dt_s. Raises FdmError if JSBSim stops or the aircraft
        ends the steps less than GROUND_CLEARANCE_M above the ground."""
        run = self._run
        for _ in range(n_steps):
            if not run():
                raise FdmError(f"{self.aircraft}: JSBSim run() returned False at t={self.time_s:.2f} s")
        if self.alt_agl_m < GROUND_CLEARANCE_M:
            raise FdmError(
                f"{self.aircraft}: the aircraft reached the ground ({self.alt_agl_m:.1f} m above it) at t={self.time_s:.2f} s"
            )

    def run_raw_steps(self, n_steps: int) -> None:
        """Benchmark baseline: `n_steps` bare FGFDMExec.run() calls, no checks, no reads (use `step`)."""
        run = self._run
        for _ in range(n_steps):
            run()

    def run_for(self, duration_s: float) -> None:
        """Advance by `duration_s` seconds (rounded to whole steps)."""
        self.step(max(0, round(duration_s / self.dt_s)))

    # -- fast paths for guidance (one call per guidance update instead of a dozen) -------------------

    def guidance_sample(self) -> GuidanceSample:
        """The inputs of a guidance update in one call (the property nodes read in a row)."""
        n = self._sample_nodes
        return GuidanceSample(
            time_s=n[0].get_double_value(),
            alt_m=n[1].get_double_value() * FT_M,
            climb_rate_m_s=n[2].get_double_value() * FT_M,
            tas_m_s=n[3].get_double_value() * FT_M,
            velocity_north_m_s=n[4].get_double_value() * FT_M,
            velocity_east_m_s=n[5].get_double_value() * FT_M,
            roll_rad=n[6].get_double_value(),
            pitch_rad=n[7].get_double_value(),
            roll_rate_rad_s=n[8].get_double_value(),
            pitch_rate_rad_s=n[9].get_double_value(),
            yaw_rate_rad_s=n[10].get_double_value(),
            beta_rad=n[11].get_double_value(),
            heading_rad=n[12].get_double_value(),
        )

    def apply_controls(self, aileron_norm: float, elevator_norm: float, rudder_norm: float, throttle_norm: float) -> None:
        """Set the four flight-control inputs at once, each clamped to its range (throttle to all engines)."""
        a, e, r = self._control_nodes
        a.set_double_value(-1.0 if aileron_norm < -1.0 else 1.0 if aileron_norm > 1.0 else aileron_norm)
        e.set_double_value(-1.0 if elevator_norm < -1.0 else 1.0 if elevator_norm > 1.0 else elevator_norm)
        r.set_double_value(-1.0 if rudder_norm < -1.0 else 1.0 if rudder_norm > 1.0 else rudder_norm)
        t = 0.0 if throttle_norm < 0.0 else 1.0 if throttle_norm > 1.0 else throttle_norm
        for node in self._throttle_nodes:
            node.set_double_value(t)

    # -- snapshots -------------------------------------------------------------------------------------

    def state(self) -> FdmState:
        """A snapshot of the aircraft's state in SI units."""
        vn = self.velocity_north_m_s
        ve = self.velocity_east_m_s
        return FdmState(
            time_s=self.time_s,
            lat_deg=self.lat_deg,
            lon_deg=self.lon_deg,
            alt_m=self.alt_m,
            heading_deg=math.degrees(self.heading_rad) % 360.0,
            track_deg=math.degrees(math.atan2(ve, vn)) % 360.0,
            roll_rad=self.roll_rad,
            pitch_rad=self.pitch_rad,
            tas_m_s=self.tas_m_s,
            ground_speed_m_s=math.hypot(vn, ve),
            climb_rate_m_s=self.climb_rate_m_s,
            velocity_north_m_s=vn,
            velocity_east_m_s=ve,
            fuel_kg=self.fuel_kg,
            fuel_flow_kg_s=self.fuel_flow_kg_s,
        )

    @property
    def position(self) -> GeoPoint:
        """The current position (altitude MSL)."""
        return GeoPoint(self.lat_deg, self.lon_deg, self.alt_m)

    def __repr__(self) -> str:
        return f"Fdm({self.aircraft!r}, dt_s={self.dt_s:g})"
