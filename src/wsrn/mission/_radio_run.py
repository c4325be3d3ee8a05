"""Phases 1-2 (radio half) of the mission: discovery and multichannel RSSI harvesting.

:func:`simulate_radio` builds the world (channel model, medium, one mote per smart object,
the robot), drives the robot through its stations and returns a :class:`RadioRun` with every
RSSI sample and the ground truth. :func:`write_radio_outputs` writes ``rssi.csv``,
``summary.json``, ``radio.pcap``, ``scenario.toml`` and ``config.toml`` into a run folder, each
file atomically, so that a crash leaves no half-written output.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import simpy

from wsrn import __version__
from wsrn.config import atomic_write, dump_toml
from wsrn.mission._body import RobotBody, visit_stations
from wsrn.mission._config import RunConfig
from wsrn.protocol._mote import Dormancy, MoteEvent, SmartObjectMote
from wsrn.protocol._robot import HarvestRecord, RobotNode, RssiSample
from wsrn.radio._channel import GEOMETRY_CACHE_SIZE, ChannelModel
from wsrn.radio._medium import Medium, RadioEnergy, cull_range_m, link_range_m
from wsrn.radio._pcap import LINKTYPE_IEEE802_15_4_TAP, PcapWriter
from wsrn.world import Scenario

__all__ = ["RadioRun", "RadioWorld", "build_radio_world", "simulate_radio", "write_radio_outputs", "RSSI_CSV_COLUMNS"]

RSSI_CSV_COLUMNS = ("time_s", "station", "tx", "rx", "channel", "rssi_dbm")


@dataclass
class RadioRun:
    """What a radio run produced."""

    scenario: Scenario
    config: RunConfig
    seed: int
    samples: list[RssiSample]
    harvests: list[HarvestRecord]
    sim_time_s: float
    motes: list[SmartObjectMote]
    robot: RobotNode
    medium: Medium
    events: list[MoteEvent] = field(default_factory=list)
    pcap_bytes: bytes | None = None

    def samples_array(self) -> dict[str, np.ndarray]:
        """Samples as columns (numpy arrays)."""
        return {
            "time_s": np.array([s.time_s for s in self.samples]),
            "station": np.array([s.station for s in self.samples], dtype=int),
            "tx": np.array([s.tx for s in self.samples]),
            "rx": np.array([s.rx for s in self.samples]),
            "channel": np.array([s.channel for s in self.samples], dtype=int),
            "rssi_dbm": np.array([s.rssi_dbm for s in self.samples], dtype=int),
        }

    def first_synced_s(self) -> dict[str, float | None]:
        """Ground truth: when each mote first received a SYNC (None: never)."""
        return {m.obj.id: (m.synced_at[0] if m.synced_at else None) for m in self.motes}

    def discovered_at_s(self) -> dict[str, float | None]:
        """When the robot first heard each object's HELLO (None: never)."""
        out: dict[str, float | None] = {m.obj.id: None for m in self.motes}
        for ident, t in self.robot.first_heard.items():
            out[ident] = t
        return out

    def summary(self) -> dict[str, Any]:
        sc = self.scenario
        synced = self.first_synced_s()
        discovered = self.discovered_at_s()
        energies = {m.obj.id: m.radio.energy for m in self.motes}
        robot_e = self.robot.radio.energy
        csma_fail = sum(m.radio.csma_failures for m in self.motes) + self.robot.radio.csma_failures
        all_sync = [t for t in synced.values() if t is not None]
        quiet = self._quiet_duty_cycles()
        return {
            "wsrn_version": __version__,
            "scenario": sc.name,
            "seed": self.seed,
            "sim_time_s": self.sim_time_s,
            "rounds": sum(h.rounds for h in self.harvests),
            "samples": len(self.samples),
            "samples_by_link": self._samples_by_kind(),
            "losses": {
                "frames_on_air": self.medium.frames_on_air,
                "phy_losses": self.medium.phy_losses,
                "collisions": self.medium.collisions,
                "missed_half_duplex": self.medium.missed_half_duplex,
                "model_losses": self.medium.model_losses,
                "csma_failures": csma_fail,
                "syncs_failed": self.robot.syncs_failed,
                "reports_expected": sum(h.reports_expected for h in self.harvests),
                "reports_received": sum(h.reports_received for h in self.harvests),
            },
            "discovery": {
                "objects_synchronised": len(all_sync),
                "all_synchronised_at_s": max(all_sync) if len(all_sync) == len(self.motes) else None,
                "hellos_heard": self.robot.hellos_heard,
                "syncs_sent": self.robot.syncs_sent,
                "deleted": [{"time_s": t, "id": i, "why": w} for t, i, w in self.robot.deleted],
            },
            "harvest": [
                {
                    "station": h.station,
                    "rendezvous_s": h.rendezvous_s,
                    "start_s": h.start_s,
                    "duration_s": h.duration_s,
                    "rounds": h.rounds,
                    "channels": list(h.channels),
                    "slot_s": h.slot_s,
                    "members": h.members,
                    "reports_expected": h.reports_expected,
                    "reports_received": h.reports_received,
                    "deleted": h.deleted,
                }
                for h in self.harvests
            ],
            "energy": {
                "objects": {k: e.as_dict() for k, e in energies.items()},
                "robot": robot_e.as_dict(),
                "quiet_duty_cycle": quiet,
                "quiet_battery_life_days": {k: quiet_battery_life_days(v) for k, v in quiet.items()},
                "nominal_duty_cycle": self.config.protocol.discovery.duty_cycle,
                "min_battery_life_days": min((e.battery_life_days() for e in energies.values()), default=None),
            },
            "objects": [
                {
                    "id": o.id,
                    "name": o.name,
                    "profile": o.profile,
                    "true_xy": [o.position[0], o.position[1]],
                    "true_z": o.position[2],
                    "discovered_at_s": discovered[o.id],
                    "synchronised_at_s": synced[o.id],
                }
                for o in sc.objects
            ],
            "stations": [
                {"index": i, "true_xy": [float(x), float(y)],
                 "arrived_s": self.robot.station_times[i] if i < len(self.robot.station_times) else None}
                for i, (x, y) in enumerate(sc.robot.stations)
            ],
            "robot": {"start": list(sc.robot.start), "antenna_height_m": sc.robot.antenna_height_m},
        }

    def _samples_by_kind(self) -> dict[str, int]:
        out = {"object_to_robot": 0, "robot_to_object": 0, "object_to_object": 0}
        for s in self.samples:
            if s.rx == "robot":
                out["object_to_robot"] += 1
            elif s.tx == "robot":
                out["robot_to_object"] += 1
            else:
                out["object_to_object"] += 1
        return out

    def _quiet_duty_cycles(self) -> dict[str, float]:
        """Achieved duty cycle of each mote over its Quiet time before its first SYNC."""
        return {m.obj.id: m.quiet_duty_cycle() for m in self.motes}


def quiet_battery_life_days(duty_cycle: float) -> float:
    """Battery life of a mote that stays Quiet at ``duty_cycle`` (radio RX when on, off else)."""
    return RadioEnergy(rx_s=duty_cycle, off_s=1.0 - duty_cycle).battery_life_days()


#: Memory the channel model's geometry cache may take (a result-neutral cache: it bounds how
#: many transmitters' link geometries it remembers in large scenarios).
GEOMETRY_CACHE_BYTES = 100_000_000

#: Scenarios with at least this many objects get a culled medium by default (``cull="auto"``).
CULL_MIN_OBJECTS = 50


def _cull(scenario: Scenario, cull: float | str | None) -> float | None:
    if cull != "auto":
        return None if cull is None else float(cull)
    if scenario.n_objects < CULL_MIN_OBJECTS:
        return None
    tx = max([o.tx_power_dbm for o in scenario.objects] + [scenario.robot.tx_power_dbm])
    return cull_range_m(scenario.radio, tx)


#: The wake radius's margin over the median link (``dormancy="auto"``), in sigmas of shadowing
#: and of temporal fading: a robot-mote link beyond it needs more than 2 sigma of shadowing and
#: 4 sigma of temporal fading to be detected (warehouse-10000: 49 m; 0.4 % of the robot's
#: detectable links at its stations lie beyond, docs/BENCHMARKS.md "Warehouse scale").
WAKE_SHADOWING_SIGMAS = 2.0
WAKE_TEMPORAL_SIGMAS = 4.0


def _wake_radius(scenario: Scenario, dormancy: float | str | None) -> float | None:
    if dormancy != "auto":
        return None if dormancy is None else float(dormancy)
    if _cull(scenario, "auto") is None:
        return None
    r = scenario.radio
    tx = max([o.tx_power_dbm for o in scenario.objects] + [scenario.robot.tx_power_dbm])
    margin = WAKE_SHADOWING_SIGMAS * r.shadowing_sigma_db + WAKE_TEMPORAL_SIGMAS * r.temporal_sigma_db
    return link_range_m(r, tx, margin)


@dataclass
class RadioWorld:
    """The simulated world of a run: SimPy environment, medium, the motes, the robot's node and body."""

    env: simpy.Environment
    medium: Medium
    motes: list[SmartObjectMote]
    robot: RobotNode
    body: RobotBody
    samples: list[RssiSample]
    events: list[MoteEvent]


def _refuse_mission_only(config: RunConfig) -> None:
    """The radio-only simulation does not model ``[faults]``, ``[security]`` or ``[attack]``
    (the mission controller installs them and reports what they cost): refuse them rather
    than run without them."""
    from wsrn.errors import ConfigError

    used = [name for name, on in (
        ("[faults]", config.faults is not None and config.faults.any),
        ("[security]", config.security is not None and config.security.enabled),
        ("[attack]", config.attack is not None and config.attack.any)) if on]
    if used:
        raise ConfigError(f"{', '.join(used)}: modelled by the mission (`wsrn run`, wsrn.mission.Controller), "
                          "not by the radio-only simulation (simulate_radio: sweeps, Table 1, the radio benches); "
                          "remove the table(s) or run the mission")


def build_radio_world(
    scenario: Scenario,
    config: RunConfig,
    seeds: np.random.SeedSequence,
    *,
    pcap: PcapWriter | None = None,
    fault: Callable[[str, str, bytes, float], bool] | None = None,
    trace: bool = False,
    clouds: dict[str, bytes] | None = None,
    cull: float | str | None = "auto",
    dormancy: float | str | None = "auto",
) -> RadioWorld:
    """The channel, the medium, one mote per object (with its cloud, if any), the robot's node and body.

    The first six children of ``seeds`` seed, in order, the channel, the medium, the robot's
    node, the loss model, the motes and the odometry (a run's bytes depend on that order).

    ``cull``: the medium's culling range in metres (:class:`~wsrn.radio.Medium`), None for
    none, ``"auto"`` (default) for the link budget's (:func:`~wsrn.radio._medium.cull_range_m`)
    in scenarios of :data:`CULL_MIN_OBJECTS` objects or more without a reverberant field.

    ``dormancy``: the motes' wake radius in metres (:class:`~wsrn.protocol.Dormancy`: a Quiet
    mote farther from the robot skips its ON phases), None for none, ``"auto"`` (default)
    wherever ``cull="auto"`` culls: the distance at which the median link is below the
    detection threshold by :data:`WAKE_SHADOWING_SIGMAS` sigma of shadowing and
    :data:`WAKE_TEMPORAL_SIGMAS` sigma of temporal fading.
    """
    s_channel, s_medium, s_robot, s_loss, s_motes, s_odometry = seeds.spawn(6)
    env = simpy.Environment()
    # The geometry cache holds ~200 B per receiver per transmitter: at most ~100 MB of it.
    n_radios = scenario.n_objects + 1
    channel = ChannelModel(scenario, seed=int(s_channel.generate_state(1)[0]),
                           cache_size=min(GEOMETRY_CACHE_SIZE, max(16, GEOMETRY_CACHE_BYTES // (200 * n_radios))))
    cull_m = _cull(scenario, cull)
    medium = Medium(env, channel, np.random.default_rng(s_medium), temporal_sigma_db=scenario.radio.temporal_sigma_db,
                    loss=config.loss.build(), loss_rng=np.random.default_rng(s_loss), pcap=pcap, fault=fault,
                    cull_range_m=cull_m)
    events: list[MoteEvent] = []
    clouds = clouds or {}
    motes = [
        SmartObjectMote(env, medium, obj, config.protocol, np.random.default_rng(s),
                        trace=events.append if trace else None, cloud=clouds.get(obj.id) or None)
        for obj, s in zip(scenario.objects, s_motes.spawn(len(scenario.objects)))
    ]
    samples: list[RssiSample] = []
    rb = scenario.robot
    robot = RobotNode(env, medium, np.array([rb.start[0], rb.start[1], rb.antenna_height_m]), config.protocol,
                      np.random.default_rng(s_robot), rssi_offset_db=rb.rssi_offset_db, tx_power_dbm=rb.tx_power_dbm,
                      on_sample=samples.append)
    wake = _wake_radius(scenario, dormancy)
    if wake is not None:
        dz = Dormancy(robot.radio, wake, rb.speed_m_s)
        for m in motes:
            m.dormancy = dz
    body = RobotBody(env, rb, np.random.default_rng(s_odometry), on_move=robot.radio.move_to)
    robot.odometry, robot.true_path = body.odometry, body.true_path  # the run's outputs read them there
    return RadioWorld(env, medium, motes, robot, body, samples, events)


def simulate_radio(
    scenario: Scenario,
    config: RunConfig,
    seed: int,
    *,
    pcap: PcapWriter | None = None,
    progress: Callable[[int, int], None] | None = None,
    trace: bool = False,
    until_s: float | None = None,
    fault: Callable[[str, str, bytes, float], bool] | None = None,
    cull: float | str | None = "auto",
    dormancy: float | str | None = "auto",
) -> RadioRun:
    """Simulate discovery and harvesting along the robot's path.

    Parameters
    ----------
    scenario : Scenario
    config : RunConfig
    seed : int
        Everything random in the run derives from it (bit-for-bit reproducible).
    pcap : PcapWriter, optional
        Receives every frame on air.
    progress : callable(done_stations, total_stations), optional
    trace : bool
        Keep the motes' state-change events.
    until_s : float, optional
        Simulate exactly until this time (the robot may not have finished, or may have
        finished long before); by default until the robot has visited every station.
    fault : callable, optional
        Fault injection passed to the :class:`~wsrn.radio.Medium` (drop chosen frames).
    cull : float, "auto" or None
        The medium's link culling (see :func:`build_radio_world`).
    dormancy : float, "auto" or None
        The motes' wake radius (see :func:`build_radio_world`).
    """
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    _refuse_mission_only(config)
    w = build_radio_world(scenario, config, np.random.SeedSequence(seed), pcap=pcap, fault=fault, trace=trace,
                          cull=cull, dormancy=dormancy)
    env, medium, motes, robot, body, samples, events = w.env, w.medium, w.motes, w.robot, w.body, w.samples, w.events
    rb = scenario.robot
    stations = np.array(rb.stations, dtype=float)
    done = [0]

    def on_station(k: int, rec: HarvestRecord) -> None:
        done[0] = k + 1
        if progress is not None:
            progress(k + 1, len(stations))

    proc = env.process(visit_stations(robot, body, stations, on_station))
    chunk = max(1.0, config.protocol.discovery.tc_s)
    while (not proc.triggered) if until_s is None else (env.now < until_s):
        stop = env.now + chunk if until_s is None else min(env.now + chunk, until_s)
        env.run(until=stop)
    for m in motes:
        m.settle_dormancy()
        m.radio.close_account()
    robot.radio.close_account()
    return RadioRun(scenario, config, seed, samples, robot.harvests, float(env.now), motes, robot, medium,
                    events)


def _rssi_csv(samples: list[RssiSample]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(RSSI_CSV_COLUMNS)
    for s in samples:
        w.writerow((f"{s.time_s:.6f}", s.station, s.tx, s.rx, s.channel, s.rssi_dbm))
    return buf.getvalue()


def _rows_csv(header: tuple[str, ...], rows: list[tuple[float, ...]], fmt: str = "{:.9g}") -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([f"{r[0]:.6f}", *(fmt.format(v) for v in r[1:])])
    return buf.getvalue()


ODOMETRY_CSV_COLUMNS = ("time_s", "delta_dist_m", "delta_heading_rad")
TRUTH_PATH_CSV_COLUMNS = ("time_s", "x_m", "y_m", "heading_rad")


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def summary_json(summary: dict[str, Any]) -> str:
    from wsrn._json import json_safe

    return json.dumps(json_safe(summary), indent=2, default=_json_default) + "\n"


def run_radio_to_dir(
    config: RunConfig,
    seed: int,
    out_dir: str | Path,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[RadioRun, dict[str, Any]]:
    """Simulate and write every output into ``out_dir`` (created; files replaced atomically).

    The outputs are first written into a temporary folder beside ``out_dir`` and moved into
    place only when all of them are complete.
    """
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    scenario = config.resolve_scenario()
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        with PcapWriter(tmp / "radio.pcap", linktype=LINKTYPE_IEEE802_15_4_TAP) as pcap:
            run = simulate_radio(scenario, config, seed, pcap=pcap, progress=progress)
        summary = run.summary()
        write_radio_outputs(run, summary, tmp)
        out.mkdir(exist_ok=True)
        for f in sorted(tmp.iterdir()):
            f.replace(out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return run, summary


def write_tum_trajectories(run: RadioRun, out_dir: Path) -> None:
    """``truth.tum`` (the true path) and ``odometry.tum`` (wheel odometry dead-reckoned from the
    true start, mid-step heading model), at the antenna's height, for evo."""
    from wsrn.mapping._observations import integrate_odometry
    from wsrn.mission._tum import tum_text

    z = float(run.scenario.robot.antenna_height_m)
    truth = np.asarray(run.robot.true_path, float).reshape(-1, 4)
    atomic_write(out_dir / "truth.tum", tum_text(truth[:, 0], truth[:, 1:4], z, comment="wsrn: true path"))
    odo = np.asarray(run.robot.odometry, float).reshape(-1, 3)
    start = truth[0] if len(truth) else np.array([0.0, *run.scenario.robot.start])
    poses = integrate_odometry(start[1:4], odo[:, 1], odo[:, 2])
    times = np.concatenate([[start[0]], odo[:, 0]])
    atomic_write(out_dir / "odometry.tum",
                 tum_text(times, poses, z, comment="wsrn: wheel odometry, dead-reckoned from the true start"))


def write_radio_outputs(run: RadioRun, summary: dict[str, Any], out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write(out_dir / "rssi.csv", _rssi_csv(run.samples))
    atomic_write(out_dir / "summary.json", summary_json(summary))
    atomic_write(out_dir / "odometry.csv", _rows_csv(ODOMETRY_CSV_COLUMNS, run.robot.odometry))
    atomic_write(out_dir / "truth_path.csv", _rows_csv(TRUTH_PATH_CSV_COLUMNS, run.robot.true_path))
    write_tum_trajectories(run, out_dir)
    atomic_write(out_dir / "scenario.toml", dump_toml(run.scenario))
    cfg_text = dump_toml(run.config)
    atomic_write(out_dir / "config.toml", f"# wsrn {__version__} run config; seed = {run.seed}\n" + cfg_text)
