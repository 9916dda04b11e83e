"""What starts a simulated vehicle and what it reports: VehicleConfig, AutopilotState, VehicleInputError."""

from __future__ import annotations

import dataclasses
import math

from mission.autopilot.protocol import MISSION_RETRY_DEFAULT_S, MISSION_TIMEOUT_DEFAULT_S
from mission.errors import MissionError
from mission.link import LinkStats

DEFAULT_TELEMETRY_HZ = 4.0  # the fast streams' rate (simulated time); the 1 Hz ones stay at 1 Hz


class VehicleInputError(MissionError):
    """Raised when a vehicle option is invalid; the message names the option and the value found."""

    exit_code = 2


@dataclasses.dataclass(frozen=True)
class VehicleConfig:
    """How to start one simulated vehicle (SI units; altitudes AMSL; headings true, degrees)."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float
    aircraft: str = "c172p"
    airspeed_m_s: float | None = None  # None: the aircraft's cruise airspeed
    sysid: int = 1
    address: str = "tcpin:127.0.0.1:5760"  # tcpin:/udpin: listen, tcp:/udpout: connect
    speedup: float = 1.0
    epoch_unix_s: float | None = None  # None: the vehicle's own start
    seed: int = 0
    loss: float = 0.0
    signing_key: bytes | None = None
    telemetry_hz: float = DEFAULT_TELEMETRY_HZ
    wind_speed_m_s: float = 0.0
    wind_from_deg: float = 0.0
    turbulence: str = "none"  # none | light | moderate (JSBSim's Milspec model, seeded by `seed`)
    mission_retry_s: float = MISSION_RETRY_DEFAULT_S
    mission_timeout_s: float = MISSION_TIMEOUT_DEFAULT_S
    fdm_rate_hz: float = 120.0  # JSBSim integration rate (dynamics' flight times use 120 Hz)
    parent_pid: int | None = None  # exit when this process is gone (fleet children)
    # a pipe from the parent: a line "epoch <unix s>" sets the epoch (when none was given: the clock
    # stands still until then); end of file means the parent is gone and the vehicle stops
    control_fd: int | None = None

    def __post_init__(self) -> None:
        checks = [
            ("lat-deg", self.lat_deg, -90.0 <= self.lat_deg <= 90.0, "a latitude in [-90, 90]"),
            ("lon-deg", self.lon_deg, -180.0 <= self.lon_deg <= 180.0, "a longitude in [-180, 180]"),
            ("alt-m", self.alt_m, math.isfinite(self.alt_m) and 20.0 <= self.alt_m <= 15000.0,
             "an altitude AMSL in [20, 15000] m (the vehicle starts airborne)"),
            ("heading-deg", self.heading_deg, math.isfinite(self.heading_deg), "a finite heading"),
            ("sysid", self.sysid, 1 <= self.sysid <= 254, "a system id in 1..254"),
            ("speedup", self.speedup, math.isfinite(self.speedup) and 0.01 <= self.speedup <= 10000.0,
             "a factor in [0.01, 10000]"),
            ("loss", self.loss, 0.0 <= self.loss < 1.0, "a probability in [0, 1)"),
            ("telemetry-hz", self.telemetry_hz, 0.1 <= self.telemetry_hz <= 50.0, "a rate in [0.1, 50] Hz"),
            ("wind-speed-m-s", self.wind_speed_m_s, 0.0 <= self.wind_speed_m_s <= 40.0, "a speed in [0, 40] m/s"),
            ("mission-retry-s", self.mission_retry_s, 0.001 <= self.mission_retry_s <= 10.0, "[0.001, 10] s"),
            ("mission-timeout-s", self.mission_timeout_s, 0.1 <= self.mission_timeout_s <= 600.0, "[0.1, 600] s"),
            ("fdm-rate-hz", self.fdm_rate_hz, 20.0 <= self.fdm_rate_hz <= 1000.0, "a rate in [20, 1000] Hz"),
        ]
        if self.airspeed_m_s is not None:
            checks.append(("airspeed-m-s", self.airspeed_m_s,
                           math.isfinite(self.airspeed_m_s) and 5.0 <= self.airspeed_m_s <= 400.0,
                           "an airspeed in [5, 400] m/s"))
        for name, value, ok, expected in checks:
            if not ok:
                raise VehicleInputError(f"--{name}: expected {expected}, found {value!r}")


@dataclasses.dataclass(frozen=True)
class AutopilotState:
    """A snapshot of the simulated autopilot (simulated time; SI units; altitudes AMSL)."""

    sim_time_s: float
    mode: str
    custom_mode: int
    armed: bool
    expended: bool
    lat_deg: float
    lon_deg: float
    alt_m: float
    airspeed_m_s: float
    ground_speed_m_s: float
    heading_deg: float
    target_airspeed_m_s: float
    mission_count: int  # items including home (seq 0)
    current_seq: int
    reached: tuple[int, ...]  # seqs reported reached, in order
    lag_s: float  # simulated seconds behind the wall-clock pace now
    max_lag_s: float
    link: LinkStats
    handler_errors: int  # messages whose handling raised (logged with a traceback)

