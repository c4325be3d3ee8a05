"""The robot's mote: discovery table, Temporary Addresses, Rendezvous Time, harvesting (§2, §3.1).

Rules implemented (each one has a test in ``tests/protocol``):

* The robot's radio is always on. Every HELLO creates or refreshes a soft-state table entry
  (MAC, profile, info, time last heard); an entry not refreshed for ``table_expiry_s`` is
  deleted and its Temporary Address released.
* Every HELLO is answered with a SYNC (CSMA-CA, within ``Tlisten``) carrying the object's
  Temporary Address (allocated once, reused while the entry lives, the lowest free one) and the
  Rendezvous Time ``RV = T* - t_end``: :class:`RendezvousTime` holds the planned harvest start
  ``T*`` of the current or next station, and ``t_end`` is the instant the SYNC frame ends
  (stamped when it goes on air), so every object becomes Active at the same ``T*``.
* At each station: listen ``rendezvous_wait_cycles * Tc`` (so every object in range has had
  an ON phase), then harvest: rounds over ``k`` channels (each repeated ``repeats`` times),
  each round an RSSI_GET listing the objects synchronised for this rendezvous in a permuted
  order, the next round's channel and the slot ``T``, then ``n`` TDMA slots, then a retune of
  ``S``. The last round announces the discovery channel.
* An object that fails to report in ``silent_rounds_to_delete`` (2) consecutive rounds is
  deleted and its Temporary Address released.
* The first RSSI_GET waits ``rendezvous_guard_s`` after ``T*`` (or, under ``[faults] drift_ppm``,
  a guard sized from the drift: :attr:`RobotNode.guard_policy`). With ``avoid_loss_above`` the
  robot estimates each channel's report loss and moves the rounds of a lossy channel to another
  (:mod:`wsrn.protocol._avoid`).
* When harvesting is complete, the robot moves to the next station (answering HELLOs on the
  way, with the next station's rendezvous) and repeats. Where the robot goes is the mission's
  (:mod:`wsrn.mission`: the body drives, the node keeps the radio).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import simpy

from wsrn.errors import DecodeError, ProtocolError
from wsrn.protocol._messages import (
    GET_MAC_HEADER_BYTES,
    TMP_ADDR_MAX,
    TMP_ADDR_WIDE_MAX,
    Hello,
    RssiGet,
    RssiReport,
    Sync,
    decode_on_air,
    get_frame,
    max_get_order,
    max_report_entries,
    report_frame,
    sync_frame,
)
from wsrn.protocol._params import ProtocolParams
from wsrn.protocol._transfer import TransferResult, _CloudFetch, fetch_cloud
from wsrn.radio._frames import AddrMode, airtime_s, encode_frame, mac_header_bytes
from wsrn.radio._medium import TURNAROUND_S, Medium, Radio, csma_ca_send

__all__ = [
    "RendezvousTime",
    "TableEntry",
    "TemporaryAddresses",
    "RobotNode",
    "RssiSample",
    "HarvestRecord",
    "ROBOT_SHORT_ADDR",
    "ROBOT_ID",
]

ROBOT_SHORT_ADDR = 0x0000
ROBOT_ID = "robot"


def report_mpdu_bytes(n: int, wide: bool = False, extended: bool = False) -> int:
    """MPDU length of the longest RSSI_REPORT of an ``n``-reporter round (the last slot's).

    ``extended``: sent from the reporter's MAC (a secured network), else from its Temporary Address.
    """
    probe = RssiReport(tmp_addr=TMP_ADDR_WIDE_MAX if wide else 1, round=0, next_channel=11, rssi_dbm=(None,) * n)
    return len(encode_frame(report_frame(0, probe, 1 if extended else None)))


class RendezvousTime:
    """The planned instant ``T*`` at which all synchronised objects become Active.

    ``interval_us(t_end)`` is the Rendezvous Time a SYNC ending at ``t_end`` must carry:
    ``RV = T* - t_end`` (recomputed for every SYNC, so that activations coincide).
    """

    def __init__(self) -> None:
        self.target_s: float | None = None

    def plan(self, target_s: float) -> None:
        self.target_s = float(target_s)

    def interval_us(self, t_end_s: float) -> int:
        if self.target_s is None:
            raise ProtocolError("no rendezvous planned")
        return max(0, int(round((self.target_s - t_end_s) * 1e6)))


class TemporaryAddresses:
    """Pool of Temporary Addresses, lowest free first: 1..254, then 256..65533.

    0 is the robot, 255 reserved, 0xFFFE and 0xFFFF are the 802.15.4 "no short address" and
    broadcast. Addresses up to :data:`NARROW_LAST` (254) travel in one byte; the first address
    above it switches the messages that carry it to the wide encoding (u16,
    :data:`wsrn.protocol.MSG_FORMAT_WIDE`). Released addresses (an entry deleted: silent, or
    expired because its object was left behind) are handed out again, lowest first, so a
    tour of a large warehouse needs only as many addresses as objects are in the table at
    once. Allocation and release are O(log n).
    """

    FIRST = 1
    NARROW_LAST = TMP_ADDR_MAX
    LAST = TMP_ADDR_WIDE_MAX

    def __init__(self) -> None:
        self._used: set[int] = set()
        self._free: list[int] = []  # released addresses below the high-water mark (a heap)
        self._next = self.FIRST  # lowest address never handed out

    def allocate(self) -> int:
        while self._free:
            a = heapq.heappop(self._free)
            if a not in self._used:
                self._used.add(a)
                return a
        a = self._next
        if a == 0xFF:
            a += 1  # reserved
        if a > self.LAST:
            raise ProtocolError(f"all {self.LAST - 1} Temporary Addresses (1..254, 256..{self.LAST}) are in use")
        self._next = a + 1
        self._used.add(a)
        return a

    def release(self, addr: int) -> None:
        if addr in self._used:
            self._used.discard(addr)
            heapq.heappush(self._free, addr)

    def in_use(self) -> set[int]:
        return set(self._used)


@dataclass
class TableEntry:
    mac: int
    name: str
    profile: str
    size_mm: tuple[int, int, int]
    info: bytes
    tmp_addr: int
    first_heard_s: float
    last_heard_s: float
    target_s: float | None = None  # rendezvous it was synchronised for
    hello_rssi_dbm: int = -128  # RSSI of the last HELLO heard
    silent_rounds: int = 0
    syncs_sent: int = 0
    sync_end_s: float | None = None  # end of the last SYNC sent to it (the drift guard counts from it)

    @property
    def id(self) -> str:
        return f"{self.mac:016x}"


@dataclass(frozen=True)
class RssiSample:
    time_s: float
    station: int
    tx: str
    rx: str
    channel: int
    rssi_dbm: int


@dataclass
class HarvestRecord:
    station: int
    rendezvous_s: float
    start_s: float
    end_s: float = math.nan
    rounds: int = 0
    members: list[str] = field(default_factory=list)
    reports_expected: int = 0
    reports_received: int = 0
    slot_s: float = 0.0
    channels: tuple[int, ...] = ()
    deleted: list[str] = field(default_factory=list)
    reset: str = ""  # "skipped": its rendezvous was lost in a reset of the robot's mote; "cut": reset during it

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


class RobotNode:
    """The robot's radio and its protocol logic.

    Parameters
    ----------
    env : simpy.Environment
    medium : Medium
    start_xyz : (3,) array
    params : ProtocolParams
    rng : numpy.random.Generator
    rssi_offset_db, tx_power_dbm : float
    on_sample : callable
        Receives every :class:`RssiSample`.
    """

    def __init__(
        self,
        env: simpy.Environment,
        medium: Medium,
        start_xyz: np.ndarray,
        params: ProtocolParams,
        rng: np.random.Generator,
        rssi_offset_db: float = 0.0,
        tx_power_dbm: float = 0.0,
        on_sample: Callable[[RssiSample], None] | None = None,
    ) -> None:
        self.env = env
        self.params = params
        self.rng = rng
        self.on_sample = on_sample
        self.radio = Radio(medium, ROBOT_ID, start_xyz, rssi_offset_db, tx_power_dbm, self._on_frame)
        self.radio.set_channel(params.discovery.channel)
        self.radio.turn_on()
        self.table: dict[int, TableEntry] = {}
        self._by_addr: dict[int, TableEntry] = {}  # the table by Temporary Address
        self.addresses = TemporaryAddresses()
        self.rendezvous = RendezvousTime()
        self.tx_lock = simpy.Resource(env, capacity=1)
        self.seq = 0
        self.station = -1
        self.harvests: list[HarvestRecord] = []
        self.deleted: list[tuple[float, str, str]] = []  # time, id, why
        self.syncs_sent = 0
        self.syncs_failed = 0
        self.hellos_heard = 0
        self.first_heard: dict[str, float] = {}
        self._round: tuple[int, tuple[int, ...], int, float] | None = None  # number, order, ch, t0
        self._round_heard: set[int] = set()
        self._round_number = 0
        self._harvest_rec: HarvestRecord | None = None
        # the body's logs (wsrn.mission.RobotBody), set by the mission for the run's outputs
        self.odometry: list[tuple[float, float, float]] = []  # time, delta_dist, delta_heading
        self.true_path: list[tuple[float, float, float, float]] = []  # time, x, y, heading
        self.station_times: list[float] = []
        self._cloud_fetch: _CloudFetch | None = None  # the descriptor transfer in progress (§4)
        self.first_heard_after_reset: dict[str, float] = {}
        self.resets: list[float] = []  # when the robot's mote was reset (a fault, [faults])
        self._epoch = 0  # resets so far: what a reset cut short sees it changed
        self._lost_target: float | None = None  # the rendezvous a reset made the robot forget
        self._lost_guard_s: float | None = None  # and its guard
        #: ``guard_policy(target_s, entries) -> s``: the rendezvous guard of a harvest (None: the
        #: configured ``rendezvous_guard_s``); set by ``[faults] drift_ppm`` (wsrn.mission._faults).
        self.guard_policy: Callable[[float, list[TableEntry]], float] | None = None
        self.guards_s: list[float] = []  # the guard of each harvest, when guard_policy sized it
        h = params.harvest
        self.avoidance: Any = None  # per-channel loss estimate and the channels avoided
        if h.avoid_loss_above is not None:
            from wsrn.protocol._avoid import ChannelAvoidance

            self.avoidance = ChannelAvoidance(h.avoid_loss_above, h.avoid_min_reports or 10,
                                              params.discovery.channel)
        self.env.process(self._expire_table())

    # -- a fault ------------------------------------------------------------------------------
    def reset(self) -> None:
        """The robot's mote resets: its table, Temporary Addresses and planned rendezvous are lost.

        A harvest in progress stops at its next round; the harvest whose rendezvous was lost
        (the objects SYNCed for it are unknown now) is skipped: the robot stays silent until
        every object still Active or about to become Active has timed out to Quiet (``Ttimeout``
        after the lost rendezvous), and rediscovers them from their HELLOs.
        """
        now = self.env.now
        self.resets.append(now)
        self._epoch += 1
        lost = self.rendezvous.target_s
        self._lost_target = max(lost, now) if lost is not None else now
        self._lost_guard_s = self.params.discovery.rendezvous_guard_s
        if self.guard_policy is not None and lost is not None:  # drift: as late as the lost harvest's guard
            self._lost_guard_s = self.guard_policy(lost, [e for e in self.table.values() if e.target_s == lost])
        for e in self.table.values():
            self.deleted.append((now, e.id, "reset"))
        self.table = {}
        self._by_addr = {}
        self.addresses = TemporaryAddresses()
        self.rendezvous.target_s = None
        self._round = None
        if not self.radio.transmitting:
            self.radio.set_channel(self.params.discovery.channel)

    # -- table --------------------------------------------------------------------------------
    def entry_by_addr(self, addr: int) -> TableEntry | None:
        return self._by_addr.get(addr)

    def delete(self, mac: int, why: str) -> None:
        e = self.table.pop(mac, None)
        if e is not None:
            self._by_addr.pop(e.tmp_addr, None)
            self.addresses.release(e.tmp_addr)
            self.deleted.append((self.env.now, e.id, why))

    def _expire_table(self) -> Generator[simpy.Event, Any, None]:
        expiry = self.params.discovery.table_expiry_s
        while True:
            yield self.env.timeout(expiry / 4)
            for mac, e in list(self.table.items()):
                if self.env.now - e.last_heard_s > expiry:
                    self.delete(mac, "expired")

    # -- discovery ----------------------------------------------------------------------------
    def _next_seq(self) -> int:
        self.seq = (self.seq + 1) & 0xFF
        return self.seq

    def _on_frame(self, mpdu: bytes, rssi: int, t_start: float, t_end: float) -> None:
        try:
            frame, msg = decode_on_air(mpdu)
        except DecodeError:
            return
        if self._cloud_fetch is not None:
            self._cloud_fetch.on_frame(frame, msg, t_end)
        if isinstance(msg, Hello) and frame.src_mode is AddrMode.EXTENDED:
            self._on_hello(frame.src, msg, rssi)
        elif isinstance(msg, RssiReport):
            self._on_report(msg, rssi, t_end)

    def _on_hello(self, mac: int, hello: Hello, rssi: int = -128) -> None:
        self.hellos_heard += 1
        now = self.env.now
        self.first_heard.setdefault(f"{mac:016x}", now)
        if self.resets:
            self.first_heard_after_reset.setdefault(f"{mac:016x}", now)
        e = self.table.get(mac)
        if e is None:
            e = TableEntry(
                mac=mac,
                name=hello.name,
                profile=hello.profile,
                size_mm=tuple(hello.size_mm),
                info=hello.info,
                tmp_addr=self.addresses.allocate(),
                first_heard_s=now,
                last_heard_s=now,
            )
            self.table[mac] = e
            self._by_addr[e.tmp_addr] = e
        else:
            e.last_heard_s = now
            e.name, e.profile, e.info = hello.name, hello.profile, hello.info
        e.hello_rssi_dbm = int(rssi)
        if self.rendezvous.target_s is None or self.rendezvous.target_s <= now:
            return  # no rendezvous to offer right now: the object keeps cycling
        e.target_s = self.rendezvous.target_s
        self.env.process(self._send_sync(e))

    def _send_sync(self, e: TableEntry) -> Generator[simpy.Event, Any, None]:
        epoch = self._epoch
        with self.tx_lock.request() as req:
            yield req
            if self._epoch != epoch:
                return  # the robot's mote was reset meanwhile: this entry is gone
            if self.radio.channel != self.params.discovery.channel or self.env.now - e.last_heard_s > (
                self.params.discovery.t_listen_s
            ):
                self.syncs_failed += 1
                return  # too late: the object's ON phase is over
            seq = self._next_seq()

            def build() -> bytes:
                # Stamped as the frame goes on air: RV counts from the frame's end.
                if self.rendezvous.target_s is None:  # a reset during the channel access
                    return encode_frame(sync_frame(seq, ROBOT_SHORT_ADDR, e.mac, Sync(e.tmp_addr, 0)))
                probe = encode_frame(sync_frame(seq, ROBOT_SHORT_ADDR, e.mac, Sync(e.tmp_addr, 0)))
                rv = self.rendezvous.interval_us(self.env.now + airtime_s(len(probe) + self._link()[0]))
                return encode_frame(sync_frame(seq, ROBOT_SHORT_ADDR, e.mac, Sync(e.tmp_addr, rv)))

            yield self.env.timeout(TURNAROUND_S)
            ok = yield from csma_ca_send(self.radio, build, self.rng, self.params.discovery.csma)
            if ok:
                self.syncs_sent += 1
                e.syncs_sent += 1
                e.sync_end_s = self.env.now
            else:
                self.syncs_failed += 1

    # -- descriptor transfer (§4) ------------------------------------------------------------
    def fetch_cloud(self, mac: int, deadline_s: float) -> Generator[simpy.Event, Any, TransferResult]:
        """Fetch the descriptor cloud of object ``mac`` over the radio, until ``deadline_s``.

        ``res = yield from robot.fetch_cloud(mac, deadline_s=env.now + 20)``. Works whether the
        object is Active or Quiet (a Quiet one is asked right after its next HELLO); asks again
        for missing fragments only; checks the CRC-32. See :func:`wsrn.protocol._transfer.fetch_cloud`.

        Parameters
        ----------
        mac : int
            The object's 64-bit MAC.
        deadline_s : float
            Simulated time at which to give up.

        Returns
        -------
        TransferResult
        """
        return (yield from fetch_cloud(self, mac, deadline_s))

    # -- harvesting ---------------------------------------------------------------------------
    def _link(self) -> tuple[int, bool]:
        """(bytes link-layer security adds to every frame, whether reports come from the MACs)."""
        sec = self.radio.security
        return (int(sec.overhead_bytes), bool(sec.secured)) if sec is not None else (0, False)

    def slot_s(self, n: int, wide: bool = False) -> float:
        """TDMA slot for ``n`` reporters: configured, or from the longest report's airtime."""
        h = self.params.harvest
        if h.slot_s == "airtime":
            extra, ext = self._link()
            longest = airtime_s(report_mpdu_bytes(n, wide, ext) + extra)
            return longest + TURNAROUND_S + h.slot_guard_s
        return float(h.slot_s)

    def _order(self, members: list[int], r: int) -> tuple[int, ...]:
        h = self.params.harvest
        if h.order == "fixed" or not members:
            return tuple(members)
        if h.order == "rotate":
            k = r % len(members)
            return tuple(members[k:] + members[:k][::-1]) if r % 2 else tuple(members[k:] + members[:k])
        return tuple(self.rng.permutation(members).tolist())

    def _schedule(self, members: list[int]) -> list[int]:
        """The Temporary Addresses (sorted) one RSSI_GET can list, the objects in range first.

        All of them when they fit (107 narrow addresses, 53 once one is wide); else those
        whose last HELLO was loudest (the objects nearest this station: one heard on the way
        from far behind would not answer here), the rest waiting for the next station.
        """
        extra, ext = self._link()  # security's aux header and MIC, a report's extended source
        g_hdr = GET_MAC_HEADER_BYTES + extra
        r_hdr = mac_header_bytes(AddrMode.SHORT, AddrMode.EXTENDED if ext else AddrMode.SHORT, True) + extra
        narrow = min(max_get_order(g_hdr), max_report_entries(r_hdr) - 1)  # n reporters: n + 1 entries
        if len(members) <= narrow and (not members or members[-1] <= TMP_ADDR_MAX):
            return members
        wide = min(max_get_order(g_hdr, wide=True), max_report_entries(r_hdr, wide=True) - 1)
        if len(members) <= wide:
            return members
        loud = sorted(members, key=lambda a: (-self._by_addr[a].hello_rssi_dbm, a))
        pick = sorted(loud[:narrow])
        if pick[-1] > TMP_ADDR_MAX:
            pick = sorted(loud[:wide])
        return pick

    def harvest(self, station: int) -> Generator[simpy.Event, Any, HarvestRecord]:
        """Run the harvesting rounds at the current position (rendezvous must be planned)."""
        d, h = self.params.discovery, self.params.harvest
        target = self.rendezvous.target_s
        if target is None and self.resets:  # the rendezvous was lost in a reset: no harvest here
            return (yield from self._skip_lost_harvest(station))
        assert target is not None
        epoch = self._epoch
        guard = d.rendezvous_guard_s
        if self.guard_policy is not None:  # sized from the drift: once every SYNC for it is sent
            if self.env.now < target:
                yield self.env.timeout(target - self.env.now)
            guard = self.guard_policy(target, [e for e in self.table.values() if e.target_s == target])
            self.guards_s.append(guard)
        if self.env.now < target + guard:
            yield self.env.timeout(target + guard - self.env.now)
        if self._epoch != epoch:
            return (yield from self._skip_lost_harvest(station))
        rec = HarvestRecord(station=station, rendezvous_s=target, start_s=self.env.now)
        self.harvests.append(rec)
        self._harvest_rec = rec
        members = sorted(e.tmp_addr for e in self.table.values() if e.target_s == target)
        members = self._schedule(members)
        rec.members = [self.entry_by_addr(a).id for a in members]  # type: ignore[union-attr]
        chans = h.channel_sequence(d.channel)
        if self.avoidance is not None:
            chans = self.avoidance.plan(chans)
        rec.channels = chans
        for r, ch in enumerate(chans):
            if self._epoch != epoch:
                break  # reset mid-harvest: the table is gone
            members = [a for a in members if self.entry_by_addr(a) is not None]
            if not members:
                break
            next_ch = chans[r + 1] if r + 1 < len(chans) else d.channel
            order = self._order(members, r)
            slot = self.slot_s(len(order), order[-1] > TMP_ADDR_MAX if order else False)
            rec.slot_s = slot
            self._round_number = (self._round_number + 1) & 0xFFFF
            get = RssiGet(round=self._round_number, next_channel=next_ch, slot_us=int(round(slot * 1e6)),
                          order=order)
            mpdu = encode_frame(get_frame(self._next_seq(), get))
            with self.tx_lock.request() as req:
                yield req
                ok = False
                while not ok:
                    ok = yield from csma_ca_send(self.radio, mpdu, self.rng, d.csma)
            t0 = self.env.now
            self._round = (self._round_number, order, ch, t0)
            self._round_heard = set()
            rec.rounds += 1
            rec.reports_expected += len(order)
            yield self.env.timeout(len(order) * slot)
            heard = self._round_heard
            self._round = None
            if self.avoidance is not None:
                self.avoidance.observe(ch, len(order), len(heard), self.env.now)
            if self._epoch != epoch:
                break  # reset during the round: its reports went to a table that is gone
            for a in order:
                e = self.entry_by_addr(a)
                if e is None:
                    continue
                if a in heard:
                    e.silent_rounds = 0
                else:
                    e.silent_rounds += 1
                    if e.silent_rounds >= h.silent_rounds_to_delete:
                        rec.deleted.append(e.id)
                        self.delete(e.mac, "silent")
            self.radio.retune(next_ch, h.switch_s)
            yield self.env.timeout(h.switch_s)
        if self._epoch != epoch:
            rec.reset = "cut"
            yield from self._quiet_after_reset()
        rec.end_s = self.env.now
        for e in self.table.values():
            if e.target_s == target:
                e.target_s = None
        self._harvest_rec = None
        return rec

    def _quiet_after_reset(self) -> Generator[simpy.Event, Any, None]:
        """Stay silent until every object SYNCed before the reset has timed out to Quiet."""
        d, h = self.params.discovery, self.params.harvest
        assert self._lost_target is not None
        guard = self._lost_guard_s if self._lost_guard_s is not None else d.rendezvous_guard_s
        until = self._lost_target + guard + h.t_timeout_s * (1 + 1e-3) + h.switch_s
        if self.env.now < until:
            yield self.env.timeout(until - self.env.now)
        if not self.radio.transmitting:
            self.radio.set_channel(d.channel)

    def _skip_lost_harvest(self, station: int) -> Generator[simpy.Event, Any, HarvestRecord]:
        rec = HarvestRecord(station=station, rendezvous_s=math.nan, start_s=self.env.now, reset="skipped")
        self.harvests.append(rec)
        yield from self._quiet_after_reset()
        rec.end_s = self.env.now
        return rec

    def _on_report(self, msg: RssiReport, rssi: int, t_end: float) -> None:
        if self._round is None:
            return
        number, order, ch, _t0 = self._round
        if msg.round != number or msg.tmp_addr not in order:
            return
        e = self.entry_by_addr(msg.tmp_addr)
        if e is None:
            return
        e.last_heard_s = self.env.now
        self._round_heard.add(msg.tmp_addr)
        if self._harvest_rec is not None:
            self._harvest_rec.reports_received += 1
        pos = order.index(msg.tmp_addr)
        emit = self.on_sample
        if emit is None:
            return
        st = self.station
        emit(RssiSample(t_end, st, e.id, ROBOT_ID, ch, rssi))
        for i, value in enumerate(msg.rssi_dbm[: pos + 1]):
            if value is None:
                continue
            if i == 0:
                src = ROBOT_ID
            else:
                peer = self.entry_by_addr(order[i - 1])
                if peer is None:
                    continue
                src = peer.id
            emit(RssiSample(t_end, st, src, e.id, ch, int(value)))
