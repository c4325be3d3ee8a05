"""Run configuration: which scenario, protocol and loss parameters, radio overrides.

A config TOML file looks like::

    scenario = "indoor"            # a built-in name or a path to a scenario TOML

    [radio]                        # overrides of the scenario's RadioParams (partial)
    shadowing_sigma_db = 5.0

    [protocol.discovery]
    tc_s = 0.5
    duty_cycle = 0.02

    [protocol.harvest]
    n_channels = 16
    slot_s = "airtime"

    [loss]
    model = "gilbert-elliott"
    rate = 0.2
    mean_burst = 4.0

    [mission]                      # the autonomous mission (controller, planner, phases)
    explore = "information"        # or "path": the scenario's fixed path and stations
    stations = 0                   # budget; 0: the scenario's number of stations
    until = "approach"             # or "discover", "map"

    [camera]                       # the simulated stereo rig and the light
    light = 1.0

    [online]                       # the online map (wsrn.mapping.OnlineMapParams)
    init_max_std_m = 1.25

    [vision]                       # recognition on the robot
    min_inliers = 6

    [security]                     # IEEE 802.15.4 link-layer security (off without this table)
    key_hex = "000102030405060708090a0b0c0d0e0f"
    mic_bytes = 4                  # 4, 8 or 16
    encrypt = true                 # ENC-MIC levels (false: MIC only, payload in the clear)

    [attack]                       # hostile frames from an attacker node (docs/RELIABILITY.md)
    spoof_hello = 3
    forged_cloud = 1
    replay = 3

    [faults]                       # motes that die or reboot, a robot reset (docs/RELIABILITY.md)
    die_fraction = 0.2             # share of the motes that stop for good
    reboot_fraction = 0.2          # share that reboots once, losing its state
    robot_reset_at_s = 40.0        # the robot's mote resets: its table is lost
    window_s = [5.0, 100.0]        # the motes' faults happen at random moments in this window
    drift_ppm = 200.0              # each mote's crystal off by a value uniform in +-200 ppm
    battery_mAh = 0.1              # charge left in each mote's battery at the start (mAh)
    wifi_channels = [11, 16, 21]   # 802.15.4 channels under Wi-Fi-like bursts

Every key is checked; a typo is an error that names it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from wsrn._limits import MAX_PHASE_TIMEOUT_S, MAX_RENDER_SIDE, MAX_SIM_TIME_S, MAX_STATIONS, check_range
from wsrn.config import from_dict, load_toml, merge, to_dict
from wsrn.errors import ConfigError
from wsrn.mapping._online import OnlineMapParams
from wsrn.protocol._params import ProtocolParams
from wsrn.radio._loss import LossParams
from wsrn.world import RadioParams, Scenario, resolve_scenario

__all__ = ["RunConfig", "MissionParams", "CameraParams", "VisionParams", "SecurityParams", "AttackParams",
           "FaultParams", "load_run_config", "EXPLORE_POLICIES", "PHASES"]

#: Station policies: choose by expected information gain per metre, or follow the scenario's path.
EXPLORE_POLICIES = ("information", "path")
#: The mission's phases, in order; ``until`` stops after one of them.
PHASES = ("discover", "map", "approach")


@dataclass(frozen=True)
class MissionParams:
    """The autonomous mission: where the robot goes and how long each phase may take.

    Parameters
    ----------
    explore : {"information", "path"}
        ``information``: after harvesting at its start, the robot chooses each next station as
        the candidate with the largest expected drop in the map's log-det uncertainty per metre
        driven (plus ``station_cost_m``); ``path``: the scenario's stations in order (the
        paper's behaviour).
    stations : int
        Station budget; 0 means the scenario's number of stations (so both policies get the
        same budget).
    until : {"discover", "map", "approach"}
        Stop after this phase.
    target : str
        Approach only the object of this name (as in its HELLO profile); empty: every object
        the map has placed, nearest first.
    interaction_distance_m : float
        Where the approach ends: the robot's centre this far from the object's surface,
        facing it.
    candidate_spacing_m : float
        Lattice of candidate stations on the free floor plan.
    station_cost_m : float
        Fixed cost of a station, in metres of driving (the harvest's time), added to the path
        length when scoring a candidate.
    min_station_separation_m : float
        A candidate closer than this to a visited station is not considered.
    discover_timeout_s, transfer_timeout_s, search_timeout_s, approach_timeout_s : float
        Bounds of the phases (simulated seconds; search and approach per target).
    view_distance_m : float
        Distance from the mapped estimate at which the robot first looks for the target.
    approach_speed_m_s : float
        Speed of the final, camera-guided approach.
    """

    explore: Literal["information", "path"] = "information"
    stations: int = 0
    until: Literal["discover", "map", "approach"] = "approach"
    target: str = ""
    interaction_distance_m: float = 0.5
    candidate_spacing_m: float = 0.5
    station_cost_m: float = 8.0
    min_station_separation_m: float = 0.25
    discover_timeout_s: float = 120.0
    transfer_timeout_s: float = 30.0
    search_timeout_s: float = 120.0
    approach_timeout_s: float = 120.0
    view_distance_m: float = 2.2
    approach_speed_m_s: float = 0.15

    def __post_init__(self) -> None:
        check_range("stations", self.stations, 0, MAX_STATIONS, integer=True)
        for name in ("discover_timeout_s", "transfer_timeout_s", "search_timeout_s", "approach_timeout_s"):
            check_range(name, getattr(self, name), 0, MAX_PHASE_TIMEOUT_S, lo_open=True, unit="s")
        check_range("interaction_distance_m", self.interaction_distance_m, 0, 100, lo_open=True, unit="m")
        check_range("candidate_spacing_m", self.candidate_spacing_m, 0.05, 100, unit="m")
        check_range("station_cost_m", self.station_cost_m, 0, 1e6, unit="m")
        check_range("min_station_separation_m", self.min_station_separation_m, 0, 1e3, unit="m")
        check_range("view_distance_m", self.view_distance_m, 0, 100, lo_open=True, unit="m")
        check_range("approach_speed_m_s", self.approach_speed_m_s, 0, 10, lo_open=True, unit="m/s")


@dataclass(frozen=True)
class CameraParams:
    """The robot's simulated stereo rig (see :class:`wsrn.camera.StereoRig`) and the scene's light.

    Parameters
    ----------
    width, height : int
        Image size in pixels. Default half the paper's 1032 x 778 with the same field of view
        (f = 500 px): recognition and stereo as good at 1-3 m, five times cheaper to render
        and match (docs/BENCHMARKS.md, "The mission's visual fix").
    f_px, baseline_m, height_m, forward_m : float
        Focal length, stereo baseline, height of the optical axes (0.8 m: the middle of the
        objects' heights, so that the +-21 degree vertical field holds them at 1.5 m), mounting
        offset ahead of the axle.
    light : float
        Scene illumination relative to a lit room (1.0); dim light lengthens the exposure.
    coil_dir : str
        A folder of COIL-100 views to dress the objects with real photographs; empty: the
        built-in procedural looks (no data set needed).
    textures : {"synthetic", "photo", "auto"}
        The room's surfaces (docs/rendering.md): seeded synthetic clutter, or real photographs
        made into the walls', floor's and furniture's materials (read from ``$WSRN_DATA`` or
        ``../shared/data``); ``"auto"``: photo when the photographs are there, else synthetic
        with a notice.
    """

    width: int = 516
    height: int = 389
    f_px: float = 500.0
    baseline_m: float = 0.12
    height_m: float = 0.8
    forward_m: float = 0.1
    light: float = 1.0
    coil_dir: str = ""
    textures: str = "synthetic"

    def __post_init__(self) -> None:
        if self.textures not in ("synthetic", "photo", "auto"):
            raise ValueError(f"textures: must be 'synthetic', 'photo' or 'auto', got {self.textures!r}")
        check_range("width", self.width, 64, MAX_RENDER_SIDE, integer=True, unit="px")
        check_range("height", self.height, 64, MAX_RENDER_SIDE, integer=True, unit="px")
        check_range("f_px", self.f_px, 0, 1e5, lo_open=True, unit="px")
        check_range("baseline_m", self.baseline_m, 0, 10, lo_open=True, unit="m")
        check_range("height_m", self.height_m, 0, 10, lo_open=True, unit="m")
        check_range("forward_m", self.forward_m, -10, 10, unit="m")
        check_range("light", self.light, 0, 100, lo_open=True)


@dataclass(frozen=True)
class VisionParams:
    """Recognition on the robot (SPEC §4).

    Parameters
    ----------
    method : {"sift", "mobif"}
        Features of the frames (the cloud's own method is used for the cloud).
    min_inliers : int
        Geometric inliers for a detection in one frame (4: chosen on held-out rendered frames,
        ``bench.render_threshold``).
    contrast_threshold : float
        The frames' SIFT contrast threshold (0.02: small and blurred objects keep their
        low-contrast extrema; OpenCV's default is 0.04).
    confirm_frames : int
        Frames of one look that must agree (detections at a consistent position) before the
        robot accepts the target: evidence accumulated over frames.
    colour : bool
        Also detect on the object's colour (``Recognizer(colour=True)``: a 2-inlier fit whose
        box has the object's colours). Off in the mission: ``bench.mission`` measured it worse
        there (indoor, seeds 1-5: 23/25 objects within 10 cm with it, the largest 12.1 cm,
        against 25/25 without), because its weak detections steer the robot's "seen, not
        measured" steps; the single-frame benchmarks, where it helps, are in docs/BENCHMARKS.md.
    prior : bool
        Search the frame first where the radio estimate puts the target
        (:func:`wsrn.vision.predicted_region`: its 2-sigma ellipse, floored like the radio
        gate), that region upsampled for the object's expected size (its HELLO size over the
        estimate's depth), then the whole frame where the region gave no detection. Off by
        default: ``bench.mission --quick`` measured the same outcomes with it (indoor 10/10
        within 10 cm, outdoor 9/10) and slightly larger approach errors (mean 4.5 / 2.8 cm
        against 3.5 / 1.9); the mission searches at 1.2-2.2 m, where the single-frame gain
        (``bench.render``: 3-5 m) is small.
    """

    method: Literal["sift", "mobif"] = "sift"
    min_inliers: int = 4
    contrast_threshold: float = 0.02
    confirm_frames: int = 2
    colour: bool = False
    prior: bool = False

    def __post_init__(self) -> None:
        check_range("min_inliers", self.min_inliers, 3, 10_000, integer=True)
        check_range("contrast_threshold", self.contrast_threshold, 0, 1, lo_open=True, hi_open=True)
        check_range("confirm_frames", self.confirm_frames, 1, 1000, integer=True)


@dataclass(frozen=True)
class SecurityParams:
    """``[security]``: IEEE 802.15.4-2006 link-layer security on every wsrn frame (AES-CCM*).

    The table's presence turns it on (``enabled = false`` keeps it and turns it off); without
    it every frame is sent in the clear, as before. See ``docs/protocol.md``, "Link-layer
    security".

    Parameters
    ----------
    key_hex : str
        The deployment's network key: 32 hexadecimal digits (AES-128), shared by the robot and
        every object's mote.
    mic_bytes : int
        Length of the message integrity code, 4, 8 or 16 bytes.
    encrypt : bool
        Encrypt the payload (security levels 5-7, ENC-MIC) or only authenticate it (1-3, MIC).
    key_index : int
        Key identifier mode 1's key index, 1..255.
    enabled : bool
    """

    key_hex: str
    mic_bytes: int = 4
    encrypt: bool = True
    key_index: int = 1
    enabled: bool = True

    def __post_init__(self) -> None:
        text = self.key_hex.strip()
        if len(text) != 32 or any(c not in "0123456789abcdefABCDEF" for c in text):
            raise ValueError(f"key_hex: must be 32 hexadecimal digits (a 128-bit AES key), got {len(text)} "
                             "characters" + ("" if len(text) != 32 else " with a non-hexadecimal one"))
        if self.mic_bytes not in (4, 8, 16):
            raise ValueError(f"mic_bytes: must be 4, 8 or 16, got {self.mic_bytes!r}")
        check_range("key_index", self.key_index, 1, 255, integer=True)

    @property
    def key(self) -> bytes:
        return bytes.fromhex(self.key_hex.strip())

    @property
    def level(self) -> int:
        """The 802.15.4 security level: 1-3 (MIC-32/64/128) or 5-7 (ENC-MIC-32/64/128)."""
        from wsrn.radio._security import level_for

        return int(level_for(self.mic_bytes, self.encrypt))


#: The most hostile frames of one kind an ``[attack]`` may ask for.
MAX_ATTACK_FRAMES = 10_000


@dataclass(frozen=True)
class AttackParams:
    """``[attack]``: an attacker node injects hostile frames (without the network key).

    Parameters
    ----------
    spoof_hello : int
        HELLOs from invented objects (each a MAC of its own), one every ``interval_s`` from
        ``start_s``.
    forged_cloud : int
        Descriptor clouds forged in answer to the robot's descriptor requests (a burst from the
        requested object's MAC, sent before the object can answer).
    replay : int
        Copies of HELLOs the robot has already received, re-sent one every ``interval_s``.
    start_s, interval_s : float
        When the spoofed and replayed frames start, and their spacing (simulated seconds).
    position : (x, y), optional
        Where the attacker stands (default: 1 m from the robot's start, along x), antenna at
        the robot's antenna height.
    """

    spoof_hello: int = 0
    forged_cloud: int = 0
    replay: int = 0
    start_s: float = 1.0
    interval_s: float = 2.0
    position: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("spoof_hello", "forged_cloud", "replay"):
            check_range(name, getattr(self, name), 0, MAX_ATTACK_FRAMES, integer=True)
        check_range("start_s", self.start_s, 0, MAX_PHASE_TIMEOUT_S, unit="s")
        check_range("interval_s", self.interval_s, 0, 3600, lo_open=True, unit="s")
        if self.position is not None:
            for i, v in enumerate(self.position):
                check_range(f"position[{i}]", v, -1000, 1000, unit="m")

    @property
    def any(self) -> bool:
        return bool(self.spoof_hello or self.forged_cloud or self.replay)


@dataclass(frozen=True)
class FaultParams:
    """``[faults]``: the faults a real testbed meets, injected into the mission (off without the table).

    Which motes fail and when is drawn from the run's seed (a random stream of its own, spawned
    only with this table: a run without it is byte for byte what it was). See
    ``docs/RELIABILITY.md``, "Faults".

    Parameters
    ----------
    die_fraction : float
        Share of the motes (rounded to a whole number of motes) that stop for good, each at a
        random moment of ``window_s``: radio off, no more HELLOs or reports.
    reboot_fraction : float
        Share of the motes (others than the dying ones) that reboot once, each at a random
        moment of ``window_s``: its Temporary Address, SYNC and rendezvous are lost, it is back
        in Quiet after ``boot_s`` plus a random phase of its cycle.
    robot_reset_at_s : float, optional
        The robot's mote resets at this simulated time: its discovery table, Temporary
        Addresses and planned rendezvous are lost; it rediscovers the objects from their HELLOs.
    window_s : (start, end)
        Simulated seconds between which the motes' faults happen (uniformly).
    boot_s : float
        A rebooted mote's boot time, before its Quiet cycle resumes.
    drift_ppm : float, optional
        Each mote's crystal error is drawn uniform in ``[-drift_ppm, +drift_ppm]`` (replacing the
        scenario's ``clock_drift_ppm``), in [0, 1000] ppm. With ``size_guard`` the robot sizes
        its rendezvous guard from it: ``rendezvous_guard_s + 2 * drift_ppm * 1e-6 * (T* - t_sync)``,
        ``t_sync`` the end of the oldest SYNC for that rendezvous.
    size_guard : bool
        False: the robot keeps ``protocol.discovery.rendezvous_guard_s`` whatever the drift
        (the deliberately too small guard of the tests and the figure).
    battery_mAh : float, optional
        Charge left in each mote's battery when the mission starts, in (0, 100000] mAh; drained
        by the energy account (CC2420 and MSP430 currents); an empty mote stops for good.
    battery_spread : float
        Each mote's charge is ``battery_mAh * (1 + u)``, ``u`` uniform in ``[-spread, +spread]``, in [0, 1).
    wifi_channels : list of int, optional
        802.15.4 channels (11..26, not Wi-Fi numbers) under Wi-Fi-like traffic: bursts that
        occupy the channel (CCA busy) and corrupt the frames they overlap
        (:mod:`wsrn.radio._interference`).
    wifi_duty : float
        Share of the time a Wi-Fi channel is busy, in [0, 0.95].
    wifi_burst_s : float
        Mean length of a burst (exponential; idle gaps exponential of mean
        ``wifi_burst_s * (1 - duty) / duty``), in [1e-5, 1] s.
    wifi_power_dbm : float
        The bursts' power at every radio, in [-100, 0] dBm.
    """

    die_fraction: float = 0.0
    reboot_fraction: float = 0.0
    robot_reset_at_s: float | None = None
    window_s: tuple[float, float] = (5.0, 100.0)
    boot_s: float = 0.5
    drift_ppm: float | None = None
    size_guard: bool = True
    battery_mAh: float | None = None
    battery_spread: float = 0.0
    wifi_channels: tuple[int, ...] | None = None
    wifi_duty: float = 0.5
    wifi_burst_s: float = 0.002
    wifi_power_dbm: float = -50.0

    def __post_init__(self) -> None:
        check_range("die_fraction", self.die_fraction, 0, 1)
        check_range("reboot_fraction", self.reboot_fraction, 0, 1)
        if self.die_fraction + self.reboot_fraction > 1:
            raise ValueError(f"reboot_fraction: die_fraction + reboot_fraction must be <= 1 (a mote fails one "
                             f"way), got {self.die_fraction!r} + {self.reboot_fraction!r}")
        if self.robot_reset_at_s is not None:
            check_range("robot_reset_at_s", self.robot_reset_at_s, 0, MAX_SIM_TIME_S, unit="s")
        check_range("window_s[0]", self.window_s[0], 0, MAX_SIM_TIME_S, unit="s")
        check_range("window_s[1]", self.window_s[1], 0, MAX_SIM_TIME_S, unit="s")
        if self.window_s[1] < self.window_s[0]:
            raise ValueError(f"window_s: must be [start, end] with start <= end, got {list(self.window_s)!r}")
        check_range("boot_s", self.boot_s, 0, 60, unit="s")
        if self.drift_ppm is not None:
            check_range("drift_ppm", self.drift_ppm, 0, 1000, unit="ppm")
        if self.battery_mAh is not None:
            check_range("battery_mAh", self.battery_mAh, 0, 1e5, lo_open=True, unit="mAh")
        check_range("battery_spread", self.battery_spread, 0, 1, hi_open=True)
        if self.wifi_channels is not None:
            if len(self.wifi_channels) > 16 or len(set(self.wifi_channels)) != len(self.wifi_channels):
                raise ValueError(f"wifi_channels: at most 16 distinct 802.15.4 channels, got "
                                 f"{list(self.wifi_channels)!r}")
            for c in self.wifi_channels:
                if isinstance(c, bool) or not isinstance(c, int) or not 11 <= c <= 26:
                    raise ValueError(f"wifi_channels: {c!r} is not an 802.15.4 channel (11..26; Wi-Fi channels 1, 6, "
                                     "11 cover 802.15.4 channels 11-14, 16-19, 21-24)")
        check_range("wifi_duty", self.wifi_duty, 0, 0.95)
        check_range("wifi_burst_s", self.wifi_burst_s, 1e-5, 1, unit="s")
        check_range("wifi_power_dbm", self.wifi_power_dbm, -100, 0, unit="dBm")

    @property
    def any(self) -> bool:
        return bool(self.die_fraction or self.reboot_fraction or self.robot_reset_at_s is not None
                    or self.drift_ppm is not None or self.battery_mAh is not None
                    or (self.wifi_channels and self.wifi_duty > 0))


@dataclass(frozen=True)
class RunConfig:
    """Everything a run needs besides its seed."""

    scenario: str = "indoor"
    protocol: ProtocolParams = field(default_factory=ProtocolParams)
    loss: LossParams = field(default_factory=LossParams)
    radio: dict[str, Any] = field(default_factory=dict)
    mission: MissionParams = field(default_factory=MissionParams)
    online: OnlineMapParams = field(default_factory=lambda: OnlineMapParams(shadowing_corr_m=1.5, height_offset_m=0.4))
    camera: CameraParams = field(default_factory=CameraParams)
    vision: VisionParams = field(default_factory=VisionParams)
    security: SecurityParams | None = None
    attack: AttackParams | None = None
    faults: FaultParams | None = None

    def resolve_scenario(self) -> Scenario:
        """The scenario with this config's radio overrides applied."""
        sc = resolve_scenario(self.scenario)
        if self.radio:
            radio = from_dict(RadioParams, merge(to_dict(sc.radio), self.radio), "radio")
            sc = replace(sc, radio=radio)
        return sc

    def with_overrides(self, data: dict[str, Any]) -> RunConfig:
        return from_dict(RunConfig, merge(to_dict(self), data))


def load_run_config(path: str | Path | None, base: RunConfig | None = None) -> RunConfig:
    """Load a run config TOML over ``base`` (defaults when None)."""
    base = base or RunConfig()
    if path is None:
        return base
    data = load_toml(path)
    try:
        cfg = base.with_overrides(data)
        cfg.resolve_scenario()  # validates the radio overrides and the scenario reference
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return cfg
