"""The smart object's mote: Quiet and Active states (§2), RSSI reporting (§3.1).

Rules implemented (each one has a test in ``tests/protocol``):

* **Quiet**: a periodic ON-OFF cycle of period ``Tc``. At each ON phase the mote switches the
  radio on, broadcasts a HELLO with CSMA-CA and stays on until the channel has been idle for
  ``Tlisten``; every frame it receives during ON restarts that wait. The first ON phase starts
  at the mote's ``clock_offset_s``; its timers run slow or fast by its crystal's drift.
* **SYNC** (addressed to its MAC): it stores the Temporary Address and schedules the
  Quiet→Active transition after the Rendezvous Time, measured from the end of the SYNC frame;
  it then stops cycling and sleeps until then. A mote that missed the SYNC keeps cycling.
* **Active**: transceiver always on. An RSSI_GET that lists its address gives its TDMA slot:
  ``slot_start = end of RSSI_GET + position * T``; it records the RSSI of the RSSI_GET and of
  the reports of earlier slots and broadcasts its RSSI_REPORT in its slot (no CSMA: the slot is
  its own). After the round's last slot it retunes to the announced next channel.
* **Resynchronisation**: a mote that missed the RSSI_GET but overhears an RSSI_REPORT of the
  round learns the next round's channel from it and retunes to it.
* **Release** (our reading of "Temporary Address is released"): an RSSI_GET that does not list
  the mote's address means the robot deleted it; the mote forgets the address and goes back
  to Quiet, so that it is rediscovered by its next HELLO.
* **Ttimeout**: an Active mote that hears no harvesting traffic (RSSI_GET, RSSI_REPORT) for
  ``Ttimeout`` goes back to Quiet. Discovery traffic of others (HELLO, SYNC to other motes)
  does not keep it awake.
* **Dormancy** (large scenarios, :class:`Dormancy`; not in the paper): a Quiet mote farther
  from the robot than the wake radius cannot be heard by it, nor hear it, before the robot,
  at its top speed, has come within that radius; it skips the ON phases until then and accounts
  for them analytically, as an isolated mote's ON phases (the HELLO sent after the mean CSMA
  backoff on a clear channel, then ``Tlisten`` of idle channel): energy, ``hellos_sent`` and the
  sequence number advance as if it had cycled. What is approximated: the skipped ON phases
  draw no CSMA backoffs (the mote's random stream differs), and a dormant mote neither sends to
  nor hears the motes near it (a mote just inside the wake radius misses the HELLOs of its
  dormant neighbours: at most their interference, and the restart of its ``Tlisten`` wait).
* **Descriptor transfer** (§4, :mod:`wsrn.protocol._transfer`): a DESCRIPTOR_REQUEST to its MAC
  (or, when Active, to its Temporary Address) is served when Active or during a Quiet ON phase:
  the radio stays on while the burst of DESCRIPTOR_DATA frames goes out (neither ``Tlisten``
  nor ``Ttimeout`` cut it), and at least ``linger_s`` after it; ``Ttimeout`` counts from the end
  of the burst. A mote without a cloud ignores requests.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import simpy

from wsrn.errors import DecodeError, ProtocolError
from wsrn.protocol._messages import (
    Hello,
    RssiGet,
    RssiReport,
    Sync,
    decode_on_air,
    hello_frame,
    report_frame,
)
from wsrn.protocol._params import ProtocolParams
from wsrn.protocol._transfer import CloudServer, DescriptorRequest, cloud_crc32, cloud_fragments
from wsrn.radio._frames import AddrMode, airtime_s, encode_frame
from wsrn.radio._medium import BACKOFF_PERIOD_S, CCA_S, TURNAROUND_S, Medium, Radio, csma_ca_send
from wsrn.world import SmartObject

__all__ = ["Dormancy", "MoteState", "SmartObjectMote", "MoteEvent"]


class MoteState(enum.Enum):
    QUIET = "quiet"
    SYNCED = "synced"  # Quiet, rendezvous scheduled, radio off
    ACTIVE = "active"
    OFF = "off"  # powered off by a fault ([faults]): dead, or rebooting


@dataclass(frozen=True)
class MoteEvent:
    """Something a mote did, for the ground-truth trace (not visible to the robot)."""

    time_s: float
    mote: str
    what: str
    detail: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Dormancy:
    """Which motes may skip their ON phases: those the robot cannot reach for a while.

    A mote at distance ``d`` from the ``watch`` radio (the robot's) in the plane stays out of
    ``wake_radius_m`` of it for at least ``(d - wake_radius_m - slack_m) / max_speed_m_s``
    seconds (``slack_m`` covers the motion step: the robot's position changes in steps).
    """

    watch: Radio
    wake_radius_m: float
    max_speed_m_s: float
    slack_m: float = 1.0

    def __post_init__(self) -> None:
        if not self.wake_radius_m > 0 or not self.max_speed_m_s > 0:
            raise ProtocolError("dormancy: wake_radius_m and max_speed_m_s must be > 0")

    def sleep_s(self, position: np.ndarray) -> float:
        """How long a mote at ``position`` is certainly beyond the wake radius."""
        w = self.watch.position
        d = math.hypot(float(position[0]) - float(w[0]), float(position[1]) - float(w[1]))
        return max(0.0, (d - self.wake_radius_m - self.slack_m) / self.max_speed_m_s)


@dataclass
class _Round:
    number: int
    order: tuple[int, ...]
    position: int
    slot_s: float
    t0: float
    next_channel: int
    heard: list[int | None]


class SmartObjectMote:
    """A smart object's mote as a SimPy process.

    Parameters
    ----------
    env : simpy.Environment
    medium : Medium
    obj : SmartObject
    params : ProtocolParams
    rng : numpy.random.Generator
        For CSMA backoffs.
    trace : callable, optional
        Receives a :class:`MoteEvent` for every state change.
    cloud : bytes, optional
        The object's descriptor cloud as opaque bytes (§4), served to DESCRIPTOR_REQUESTs; its
        CRC-32 is computed here, as when the mote is provisioned (:attr:`cloud_crc32`).
    """

    def __init__(
        self,
        env: simpy.Environment,
        medium: Medium,
        obj: SmartObject,
        params: ProtocolParams,
        rng: np.random.Generator,
        trace: Callable[[MoteEvent], None] | None = None,
        cloud: bytes | None = None,
    ) -> None:
        self.env = env
        self.obj = obj
        self.params = params
        self.rng = rng
        self.trace = trace
        self.radio = Radio(
            medium, obj.id, np.array(obj.position), obj.rssi_offset_db, obj.tx_power_dbm, self._on_frame
        )
        self.radio.set_channel(params.discovery.channel)
        self.state = MoteState.QUIET
        self.tmp_addr: int | None = None
        self.activation_at: float | None = None
        self.seq = int(rng.integers(0, 256))
        self.hellos_sent = 0
        self.reports_sent = 0
        self.synced_at: list[float] = []
        self.quiet_on_s = 0.0
        self.quiet_s = 0.0
        self._quiet_since: float | None = None
        self.activated_at: list[float] = []
        self._kick = env.event()
        self._last_activity = 0.0
        self._last_harvest_traffic = 0.0
        self._round: _Round | None = None
        self._round_generation = 0
        if isinstance(cloud, bytearray | memoryview):
            cloud = bytes(cloud)
        if cloud is not None and not isinstance(cloud, bytes):
            raise ProtocolError(f"cloud: must be bytes, got {type(cloud).__name__}")
        if cloud is not None:
            cloud_fragments(cloud, params.transfer.fragment_bytes)  # raises if it cannot be sent
        self.cloud = cloud
        self.cloud_crc32 = cloud_crc32(cloud) if cloud is not None else None
        self.cloud_server: CloudServer | None = None
        self.tx_lock = simpy.Resource(env, capacity=1)  # the HELLO's and a burst's CSMA-CA accesses
        self._linger_until = -math.inf
        self._in_on_phase = False
        #: Set by the mission for large scenarios (:class:`Dormancy`): skip far ON phases.
        self.dormancy: Dormancy | None = None
        self.dormant_cycles = 0
        self._isolated: tuple[float, float] | None = None
        self._dozing: list[Any] | None = None
        self.process = env.process(self._run())

    # -- helpers -----------------------------------------------------------------------------
    def local(self, dt: float) -> float:
        """Real duration of an interval ``dt`` timed by this mote's crystal."""
        return dt * (1.0 + self.obj.clock_drift_ppm * 1e-6)

    def _log(self, what: str, **detail: Any) -> None:
        if self.trace is not None:
            self.trace(MoteEvent(self.env.now, self.obj.id, what, detail))

    def _wake(self) -> None:
        if not self._kick.triggered:
            self._kick.succeed()

    def _next_seq(self) -> int:
        self.seq = (self.seq + 1) & 0xFF
        return self.seq

    def _leave_quiet(self) -> None:
        if self._quiet_since is not None:
            self.quiet_s += self.env.now - self._quiet_since
            self._quiet_since = None

    def quiet_duty_cycle(self) -> float:
        """Achieved radio duty cycle over the time spent Quiet (from the first ON phase)."""
        total = self.quiet_s
        if self._quiet_since is not None:
            total += self.env.now - self._quiet_since
        return self.quiet_on_s / total if total > 0 else 0.0

    # -- the state machine -------------------------------------------------------------------
    def _run(self) -> Generator[simpy.Event, Any, None]:
        d = self.params.discovery
        tc = self.local(d.tc_s)
        cycle_start = self.local(self.obj.clock_offset_s % d.tc_s)
        while True:
            try:
                if self.state is MoteState.QUIET:
                    if self.env.now < cycle_start:
                        yield self.env.timeout(cycle_start - self.env.now)
                        continue
                    skip = self._cycles_to_skip(tc)
                    if skip:
                        yield from self._doze(cycle_start, tc, skip)
                        cycle_start += skip * tc
                        continue
                    cycle_start += tc
                    yield from self._on_phase()
                    while cycle_start <= self.env.now:
                        cycle_start += tc
                elif self.state is MoteState.SYNCED:
                    assert self.activation_at is not None
                    if self.env.now < self.activation_at:
                        self._kick = self.env.event()
                        yield self.env.timeout(self.activation_at - self.env.now) | self._kick
                        continue
                    self._activate()
                else:  # ACTIVE
                    yield from self._active_phase()
                    # Back to Quiet: resume the ON-OFF cycle from the current instant.
                    cycle_start = self.env.now + self.local(float(self.rng.uniform(0, d.tc_s)))
            except simpy.Interrupt as stop:  # a fault (power_off): dead for good, or rebooting
                if stop.cause is None:
                    return
                self.state = MoteState.QUIET
                self._log("booted")
                cycle_start = self.env.now + float(stop.cause)

    def power_off(self, restart_in_s: float | None = None) -> None:
        """A fault: the mote loses power now (its radio must not be transmitting).

        ``restart_in_s`` None: it stays off for good (dead). Else it reboots: everything it
        held (Temporary Address, SYNC, rendezvous, the round, a burst in progress) is lost and
        its Quiet ON-OFF cycle resumes ``restart_in_s`` from now.
        """
        if self.radio.transmitting:
            raise ProtocolError(f"{self.obj.id}: power_off while transmitting")
        if self.state is MoteState.OFF:
            return
        if self._in_on_phase:
            self._in_on_phase = False
        self._leave_quiet()
        self.state = MoteState.OFF
        self.tmp_addr = None
        self.activation_at = None
        self._round = None
        self._round_generation += 1
        self._linger_until = -math.inf
        if self.cloud_server is not None:
            self.cloud_server.queue.clear()
        self.radio.turn_off()
        self.radio.set_channel(self.params.discovery.channel)
        self._log("power-off", reboot=restart_in_s is not None)
        self.process.interrupt(restart_in_s)

    # -- dormancy (large scenarios) ------------------------------------------------------------
    def _cycles_to_skip(self, tc: float) -> int:
        """ON phases (this one included) the robot cannot be near for; 0 to run this one."""
        if self.dormancy is None or self.radio.is_on or self._serving():
            return 0
        k = int(self.dormancy.sleep_s(self.radio.position) // tc)
        return k if k >= 2 else 0

    def _isolated_on_phase_s(self) -> tuple[float, float]:
        """(RX, TX) seconds of an ON phase on a clear channel: mean CSMA backoff, CCA and
        turnaround, the HELLO, then ``Tlisten`` of idle channel."""
        if self._isolated is not None:
            return self._isolated
        d = self.params.discovery
        hello = Hello(name=self.obj.name, profile=self.obj.profile,
                      size_mm=tuple(int(round(s * 1000)) for s in self.obj.size_m), seq=0)
        extra = int(getattr(self.radio.security, "overhead_bytes", 0) or 0)
        tx = airtime_s(len(encode_frame(hello_frame(0, self.obj.mac, hello))) + extra)
        backoff = (2**d.csma.min_be - 1) / 2.0 * BACKOFF_PERIOD_S
        self._isolated = (backoff + CCA_S + TURNAROUND_S + self.local(d.t_listen_s), tx)
        return self._isolated

    def _doze(self, cycle_start: float, tc: float, k: int) -> Generator[simpy.Event, Any, None]:
        """Skip the ``k`` ON phases from ``cycle_start`` dormant, accounting for each as it passes."""
        medium = self.radio.medium
        medium.set_dormant(self.radio, True)
        if self._quiet_since is None:
            self._quiet_since = self.env.now
        self._dozing = [cycle_start, tc, k, 0]  # first skipped start, period, skipped, accounted
        try:
            yield self.env.timeout(cycle_start + k * tc - self.env.now)
        finally:
            self.settle_dormancy()
            self._dozing = None
            medium.set_dormant(self.radio, False)

    def settle_dormancy(self) -> None:
        """Account for the skipped ON phases that have begun by now (the run's end calls it)."""
        if self._dozing is None:
            return
        start, tc, k, done = self._dozing
        rx, tx = self._isolated_on_phase_s()
        passed = self.env.now - start - (rx + tx)  # the ON phases that would have ended by now
        due = min(k, int(passed // tc) + 1) if passed >= 0 else 0
        n = due - done
        if n <= 0:
            return
        self._dozing[3] = due
        self.radio.credit_on_time(n * rx, n * tx)
        self.quiet_on_s += n * (rx + tx)
        self.hellos_sent += n
        self.seq = (self.seq + n) & 0xFF
        self.dormant_cycles += n

    def _on_phase(self) -> Generator[simpy.Event, Any, None]:
        d = self.params.discovery
        if self._quiet_since is None:
            self._quiet_since = self.env.now
        t_on = self.env.now
        self._in_on_phase = True
        while self._serving():  # a burst begun while Active outlived the Active state: let it end
            self._kick = self.env.event()
            yield self._kick
        self.radio.set_channel(d.channel)
        self.radio.turn_on()
        hello = Hello(
            name=self.obj.name,
            profile=self.obj.profile,
            size_mm=tuple(int(round(s * 1000)) for s in self.obj.size_m),
            seq=self.hellos_sent & 0xFF,
        )
        mpdu = encode_frame(hello_frame(self._next_seq(), self.obj.mac, hello))
        with self.tx_lock.request() as req:  # one CSMA-CA access at a time (a burst may start meanwhile)
            yield req
            sent = yield from csma_ca_send(self.radio, mpdu, self.rng, d.csma)
        if sent:
            self.hellos_sent += 1
        self._last_activity = self.env.now
        t_listen = self.local(d.t_listen_s)
        while self.state is MoteState.QUIET or self._serving():
            remaining = max(self._last_activity + t_listen, self._linger_until) - self.env.now
            if remaining <= 0 and not self._serving():
                break
            self._kick = self.env.event()
            yield (self.env.timeout(remaining) | self._kick) if remaining > 0 else self._kick
        self.radio.turn_off()
        self._in_on_phase = False
        self.quiet_on_s += self.env.now - t_on

    def _activate(self) -> None:
        self.state = MoteState.ACTIVE
        self.activated_at.append(self.env.now)
        self.radio.set_channel(self.params.discovery.channel)
        self.radio.turn_on()
        self._last_harvest_traffic = self.env.now
        self._log("active", tmp_addr=self.tmp_addr)

    def _active_phase(self) -> Generator[simpy.Event, Any, None]:
        t_timeout = self.local(self.params.harvest.t_timeout_s)
        while self.state is MoteState.ACTIVE:
            remaining = self._last_harvest_traffic + t_timeout - self.env.now
            if remaining <= 0 and not self._serving():
                self._go_quiet("timeout")
                break
            self._kick = self.env.event()
            yield (self.env.timeout(remaining) | self._kick) if remaining > 0 else self._kick

    def _go_quiet(self, why: str) -> None:
        self.state = MoteState.QUIET
        self._quiet_since = self.env.now
        self._round = None
        self._round_generation += 1
        if self.radio.transmitting:
            pass  # the report in flight finishes; the radio is turned off at the next ON phase end
        else:
            self.radio.turn_off()
        self.radio.set_channel(self.params.discovery.channel)
        if why == "released":
            self.tmp_addr = None
        self._log("quiet", why=why)
        self._wake()

    # -- receiving ---------------------------------------------------------------------------
    def _on_frame(self, mpdu: bytes, rssi: int, t_start: float, t_end: float) -> None:
        try:
            frame, msg = decode_on_air(mpdu)
        except DecodeError:
            return  # not ours, or garbage: a real mote drops it
        if self.state is MoteState.QUIET:
            self._last_activity = self.env.now
            if (
                isinstance(msg, Sync)
                and frame.dst_mode is AddrMode.EXTENDED
                and frame.dst == self.obj.mac
            ):
                self.tmp_addr = msg.tmp_addr
                self.activation_at = t_end + self.local(msg.rendezvous_us * 1e-6)
                self.state = MoteState.SYNCED
                self.synced_at.append(self.env.now)
                self._leave_quiet()
                self._log("synced", tmp_addr=msg.tmp_addr, rendezvous_s=msg.rendezvous_us * 1e-6)
            elif (isinstance(msg, DescriptorRequest) and self._in_on_phase
                  and self._addressed(frame, by_tmp_addr=False)):
                self._serve(msg)  # a Quiet mote processes packets during its ON phase only (§2)
            self._wake()
            return
        if self.state is not MoteState.ACTIVE:
            return
        if isinstance(msg, RssiGet):
            self._last_harvest_traffic = self.env.now
            if self.tmp_addr not in msg.order:
                self._go_quiet("released")
                return
            pos = msg.order.index(self.tmp_addr)
            self._round_generation += 1
            self._round = _Round(
                number=msg.round,
                order=msg.order,
                position=pos,
                slot_s=msg.slot_us * 1e-6,
                t0=t_end,
                next_channel=msg.next_channel,
                heard=[rssi] + [None] * pos,
            )
            self.env.process(self._report_in_slot(self._round, self._round_generation))
            self._wake()
        elif isinstance(msg, RssiReport):
            self._last_harvest_traffic = self.env.now
            r = self._round
            if r is not None and msg.round == r.number:
                if msg.tmp_addr in r.order:
                    i = r.order.index(msg.tmp_addr)
                    if i < r.position:
                        r.heard[i + 1] = rssi
            elif r is None:
                # Missed the RSSI_GET: resynchronise on the channel the report announces.
                self.radio.retune(msg.next_channel, self.params.harvest.switch_s)
                self._log("resync", channel=msg.next_channel, round=msg.round)
            self._wake()
        elif isinstance(msg, DescriptorRequest) and self._addressed(frame, by_tmp_addr=True):
            self._last_harvest_traffic = self.env.now
            self._serve(msg)
            self._wake()

    # -- descriptor transfer (§4) ------------------------------------------------------------
    def _serving(self) -> bool:
        return self.cloud_server is not None and self.cloud_server.busy

    def _addressed(self, frame: Any, by_tmp_addr: bool) -> bool:
        """A unicast to this mote: its MAC, or (Active only) its Temporary Address."""
        if frame.dst_mode is AddrMode.EXTENDED:
            return frame.dst == self.obj.mac
        return by_tmp_addr and self.tmp_addr is not None and frame.dst == self.tmp_addr

    def _serve(self, request: DescriptorRequest) -> None:
        if self.cloud is None:
            return
        if self.cloud_server is None:
            self.cloud_server = CloudServer(self)
        self.cloud_server.on_request(request)
        self._log("descriptor-request", first=request.first, tail=request.tail)

    def _transfer_done(self) -> None:
        """End of a burst (called by the :class:`CloudServer`): stay on a while, then resume."""
        now = self.env.now
        self._last_activity = now
        if self.state is MoteState.ACTIVE:
            self._last_harvest_traffic = now
        self._linger_until = now + self.local(self.params.transfer.linger_s)
        if self.state is MoteState.QUIET and not self._in_on_phase and self.radio.is_on and not self.radio.transmitting:
            self.radio.turn_off()  # it left Active during the burst (released): nothing keeps it on
        self._wake()

    def _report_in_slot(self, r: _Round, generation: int) -> Generator[simpy.Event, Any, None]:
        slot_start = r.t0 + self.local(r.position * r.slot_s)
        yield self.env.timeout(max(0.0, slot_start + TURNAROUND_S - self.env.now))
        if generation != self._round_generation or self.state is not MoteState.ACTIVE:
            return
        report = RssiReport(
            tmp_addr=self.tmp_addr,
            round=r.number,
            next_channel=r.next_channel,
            rssi_dbm=tuple(r.heard),
        )
        sec = self.radio.security  # a secured network reports from the MAC (the nonce's address)
        src_mac = self.obj.mac if sec is not None and sec.secured else None
        yield from self.radio.transmit(encode_frame(report_frame(self._next_seq(), report, src_mac)))
        self.reports_sent += 1
        round_end = r.t0 + self.local(len(r.order) * r.slot_s)
        if self.env.now < round_end:
            yield self.env.timeout(round_end - self.env.now)
        if generation != self._round_generation or self.state is not MoteState.ACTIVE:
            return
        self._round = None
        self.radio.retune(r.next_channel, self.params.harvest.switch_s)
