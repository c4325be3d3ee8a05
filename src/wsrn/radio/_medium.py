"""The shared 2.4 GHz medium in simulated time (SimPy), and the CC2420 transceivers on it.

Every transmission is a signal on one IEEE 802.15.4 channel, lasting its airtime (6 bytes of
PHY header + MPDU, 32 µs per byte). A receiver that is on, listening on that channel and not
already locked onto another frame synchronises to it when it arrives above the detection
threshold; every other signal on the channel that overlaps it in time adds interference. At
the end of the frame the packet succeeds with the probability given by the 802.15.4 O-QPSK
bit error rate over the piecewise-constant SINR of the frame (a receiver switching channel,
turning off or starting to transmit during the frame loses it). An optional per-link loss
model (independent or Gilbert-Elliott) then drops frames on top of the PHY. Every frame on air
is written to the pcap with its simulated start time, as a sniffer next to the sender would see
it.

Only this module and :mod:`wsrn.protocol` know about simulated time.

**Link culling** (``cull_range_m``, large scenarios): a spatial index (a uniform grid of
cells of that size) gives each sender the candidate radios within ``cull_range_m`` (the link
budget's worst-case range, :func:`cull_range_m`); the exact deterministic gain of each candidate
link (path loss, blockage, multipath on that channel, shadowing) is computed once per sender and
channel, and only the links that could be detected with :data:`CULL_TEMPORAL_SIGMAS` sigma of
temporal fading (``Ptx + G + 4 sigma_Z >= detection threshold``) are kept, as a sparse row per
(sender, channel): memory O(links that matter), not O(N^2). Only those links are evaluated
(temporal fading, detection, interference); a receiver beyond gets nothing, as if its power
were ``-inf`` (a culled link's power is at least 4 sigma_Z below the detection threshold, so it
could add at most that much interference). A moving radio (the robot) has its own row per
position and channel, computed from its side (the gain is reciprocal) over the candidates not
dormant (:meth:`Medium.set_dormant`) and completed on demand. With every radio within reach the
culled medium makes exactly the draws of the full one (the same samples, bit for bit); with
radios beyond it, the temporal-fading draws are made for the evaluated receivers only, so the
random streams, and from there the run, differ -- while no culled link could have carried a
frame.

Every frame is offered only to the radios that are on (:attr:`Medium.on`), in index order:
an off radio neither receives, senses nor is interfered with.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import simpy

from wsrn.errors import RadioError
from wsrn.radio._cc2420 import (
    CC2420_CCA_THRESHOLD_DBM,
    CC2420_DETECTION_THRESHOLD_DBM,
    NOISE_FLOOR_DBM,
    frame_detected,
    measured_rssi_dbm,
    packet_success_probability,
)
from wsrn.radio._channel import CHANNELS, ChannelModel
from wsrn.radio._frames import BYTE_S, airtime_s
from wsrn.radio._pcap import LINKTYPE_IEEE802_15_4_TAP

__all__ = [
    "cull_range_m",
    "Medium",
    "Radio",
    "Reception",
    "RadioEnergy",
    "CsmaParams",
    "csma_ca_send",
    "TURNAROUND_S",
    "CCA_S",
    "BACKOFF_PERIOD_S",
    "SYMBOL_S",
]

#: 802.15.4 O-QPSK symbol period (62.5 ksymbol/s).
SYMBOL_S = 16e-6
#: aTurnaroundTime: 12 symbols, RX<->TX.
TURNAROUND_S = 12 * SYMBOL_S
#: CCA detection time: 8 symbols.
CCA_S = 8 * SYMBOL_S
#: aUnitBackoffPeriod: 20 symbols.
BACKOFF_PERIOD_S = 20 * SYMBOL_S

# CC2420 currents (datasheet, 3 V), for the energy account.
CC2420_RX_A = 18.8e-3
CC2420_TX_0DBM_A = 17.4e-3
CC2420_OFF_A = 20e-6
#: MSP430F1611 in LPM3 with the 32 kHz clock running (TmoteSky datasheet).
MSP430_SLEEP_A = 5.1e-6
#: MSP430 active while the radio is on (the MCU services the radio).
MSP430_ACTIVE_A = 0.5e-3
#: Two AA cells.
BATTERY_MAH = 2500.0
#: Above this power, without interference, the SNR exceeds 15 dB and the PER of a 127-byte
#: frame is below 1e-12: skip the per-segment computation.
CLEAN_RECEPTION_DBM = -80.0


def _mw(dbm: np.ndarray | float) -> np.ndarray | float:
    return 10.0 ** (np.asarray(dbm) / 10.0)


#: Margin of the culling range over the median link budget: 4 sigma of shadowing, 8 dB of
#: constructive multipath, 4 sigma of temporal fading (see :func:`cull_range_m`).
CULL_MULTIPATH_DB = 8.0


#: Temporal fading sigmas a kept link may need to reach the detection threshold (exact culling).
CULL_TEMPORAL_SIGMAS = 4.0


def cull_range_m(radio: Any, tx_power_dbm: float, *, floor_m: float = 10.0) -> float | None:
    """Distance beyond which a link of these radio parameters can carry no frame, or None.

    ``-PL(d0) - 10 eta log10(R / d0) + tx + 4 sigma_X + CULL_MULTIPATH_DB + 4 sigma_Z`` equal to
    the CC2420's detection threshold. None (no culling) for a channel with a reverberant
    (diffuse) field: its power does not fall with distance (:class:`~wsrn.world.RadioParams`).
    """
    if radio.diffuse_paths > 0:
        return None
    margin = 4.0 * radio.shadowing_sigma_db + CULL_MULTIPATH_DB + 4.0 * radio.temporal_sigma_db
    return link_range_m(radio, tx_power_dbm, margin, floor_m=floor_m)


def link_range_m(radio: Any, tx_power_dbm: float, margin_db: float, *, floor_m: float = 10.0) -> float:
    """Distance at which the median link (eq. 1, no fading) plus ``margin_db`` meets the CC2420's
    detection threshold (at least ``floor_m``)."""
    budget = tx_power_dbm - radio.path_loss_d0_db + margin_db - CC2420_DETECTION_THRESHOLD_DBM
    return max(floor_m, radio.d0_m * 10.0 ** (budget / (10.0 * radio.path_loss_exponent)))


class _Grid:
    """Uniform grid over the radios' (x, y) positions: who is within ``r`` of a point."""

    def __init__(self, xy: np.ndarray, r: float) -> None:
        self.r = float(r)
        self.xy = xy
        cells = np.floor(xy / self.r).astype(np.int64)
        self.cells: dict[tuple[int, int], np.ndarray] = {}
        order = np.lexsort((cells[:, 1], cells[:, 0]))
        keys = cells[order]
        if len(order):
            cut = np.flatnonzero(np.any(np.diff(keys, axis=0) != 0, axis=1)) + 1
            for chunk in np.split(order, cut):
                c = cells[chunk[0]]
                self.cells[(int(c[0]), int(c[1]))] = np.sort(chunk)

    def near(self, p: np.ndarray) -> np.ndarray:
        cx, cy = int(np.floor(p[0] / self.r)), int(np.floor(p[1] / self.r))
        parts = [self.cells[k] for k in ((cx + i, cy + j) for i in (-1, 0, 1) for j in (-1, 0, 1)) if k in self.cells]
        if not parts:
            return np.zeros(0, np.int64)
        idx = np.concatenate(parts)
        d2 = np.sum((self.xy[idx] - p[:2]) ** 2, axis=1)
        return np.sort(idx[d2 <= self.r * self.r])


@dataclass(frozen=True)
class CsmaParams:
    """Unslotted CSMA-CA parameters (IEEE 802.15.4-2006 defaults)."""

    min_be: int = 3
    max_be: int = 5
    max_backoffs: int = 4

    def __post_init__(self) -> None:
        if not 0 <= self.min_be <= self.max_be <= 8:
            raise ValueError("csma: need 0 <= min_be <= max_be <= 8")
        if not 0 <= self.max_backoffs <= 5:
            raise ValueError("csma: max_backoffs must be in 0..5")


@dataclass
class _Signal:
    sender: Radio
    channel: int
    start: float
    end: float
    mpdu: bytes
    rx_dbm: np.ndarray  # true received power at every radio (by index), temporal term included
    reach: np.ndarray | None = None  # indices of the radios it reaches (culled medium), else all


@dataclass
class Reception:
    """A frame a receiver is locked onto, with the interference it suffers."""

    signal: _Signal
    power_dbm: float
    interferers: list[tuple[float, float, float]] = field(default_factory=list)  # start, end, mW
    aborted: bool = False

    def success_probability(self) -> float:
        """Probability that the frame decodes, over its piecewise-constant SINR."""
        s = self.signal
        edges = {s.start, s.end}
        for a, b, _ in self.interferers:
            edges.add(min(max(a, s.start), s.end))
            edges.add(min(max(b, s.start), s.end))
        ts = sorted(edges)
        signal_mw = float(_mw(self.power_dbm))
        noise_mw = float(_mw(NOISE_FLOOR_DBM))
        segments = []
        for a, b in zip(ts, ts[1:]):
            if b - a <= 0:
                continue
            mid = 0.5 * (a + b)
            interf = sum(p for (ia, ib, p) in self.interferers if ia <= mid < ib)
            sinr_db = 10.0 * np.log10(signal_mw / (noise_mw + interf))
            n_bits = (b - a) / BYTE_S * 8.0
            segments.append((sinr_db, n_bits))
        return float(packet_success_probability(segments))


@dataclass
class RadioEnergy:
    """Time spent in each transceiver state, and what it costs."""

    rx_s: float = 0.0
    tx_s: float = 0.0
    off_s: float = 0.0

    @property
    def on_s(self) -> float:
        return self.rx_s + self.tx_s

    @property
    def total_s(self) -> float:
        return self.on_s + self.off_s

    def duty_cycle(self) -> float:
        return self.on_s / self.total_s if self.total_s > 0 else 0.0

    def charge_mah(self) -> float:
        c = (
            self.rx_s * (CC2420_RX_A + MSP430_ACTIVE_A)
            + self.tx_s * (CC2420_TX_0DBM_A + MSP430_ACTIVE_A)
            + self.off_s * (CC2420_OFF_A + MSP430_SLEEP_A)
        )
        return c / 3.6  # A*s -> mAh

    def mean_current_ma(self) -> float:
        return self.charge_mah() * 3600.0 / self.total_s if self.total_s > 0 else 0.0

    def battery_life_days(self, battery_mah: float = BATTERY_MAH) -> float:
        """Battery life if the mote kept behaving as during the accounted interval."""
        i = self.mean_current_ma()
        return battery_mah / i / 24.0 if i > 0 else float("inf")

    def as_dict(self) -> dict[str, float]:
        return {
            "rx_s": self.rx_s,
            "tx_s": self.tx_s,
            "off_s": self.off_s,
            "duty_cycle": self.duty_cycle(),
            "charge_mah": self.charge_mah(),
            "mean_current_ma": self.mean_current_ma(),
            "battery_life_days": self.battery_life_days(),
        }


#: Callback a node gives its radio: ``on_frame(mpdu, rssi_dbm, t_start, t_end)``.
FrameHandler = Callable[[bytes, int, float, float], None]


class Radio:
    """A CC2420 transceiver attached to the medium.

    Parameters
    ----------
    medium : Medium
    name : str
        Node id used in logs (an object's MAC in hex, or ``"robot"``).
    position : (3,) array
        Antenna position; change it with :meth:`move_to`.
    rssi_offset_db : float
        The device's RSSI reading error.
    tx_power_dbm : float
    on_frame : callable
        Called for every frame this radio decodes.
    """

    def __init__(
        self,
        medium: Medium,
        name: str,
        position: np.ndarray,
        rssi_offset_db: float = 0.0,
        tx_power_dbm: float = 0.0,
        on_frame: FrameHandler | None = None,
    ) -> None:
        self.medium = medium
        self.name = name
        self.position = np.asarray(position, dtype=float).copy()
        self.rssi_offset_db = float(rssi_offset_db)
        self.tx_power_dbm = float(tx_power_dbm)
        self.on_frame = on_frame
        self.channel = CHANNELS[-1]
        self.is_on = False
        self.transmitting = False
        self.reception: Reception | None = None
        self.energy = RadioEnergy()
        self._state_since = medium.env.now
        self.index = medium._attach(self)
        self.frames_sent = 0
        self.frames_received = 0
        self.deaf_until = -1.0
        self.csma_attempts = 0
        self.csma_failures = 0
        #: The node's link-layer security (:class:`wsrn.radio._security.LinkSecurity`), or None:
        #: ``outgoing(mpdu)`` secures what is sent, ``incoming(mpdu)`` gives a received frame in
        #: the clear or None (rejected).
        self.security: Any = None

    # -- state and energy -------------------------------------------------------------------
    def _account(self) -> None:
        now = self.medium.env.now
        dt = now - self._state_since
        if self.transmitting:
            self.energy.tx_s += dt
        elif self.is_on:
            self.energy.rx_s += dt
        else:
            self.energy.off_s += dt
        self._state_since = now

    def credit_on_time(self, rx_s: float, tx_s: float) -> None:
        """Move ``rx_s`` + ``tx_s`` of the time accounted as off to RX and TX (a dormant mote's
        ON phases, advanced analytically: :class:`wsrn.protocol.Dormancy`)."""
        self._account()
        self.energy.rx_s += rx_s
        self.energy.tx_s += tx_s
        self.energy.off_s -= rx_s + tx_s

    def close_account(self) -> RadioEnergy:
        """Bring the energy account up to the current simulated time."""
        self._account()
        return self.energy

    def _abort_reception(self) -> None:
        if self.reception is not None:
            self.reception.aborted = True
            self.reception = None

    def turn_on(self) -> None:
        if not self.is_on:
            self._account()
            self.is_on = True
            self.medium.on.add(self.index)

    def turn_off(self) -> None:
        if self.transmitting:
            raise RadioError(f"{self.name}: cannot turn off while transmitting")
        if self.is_on:
            self._account()
            self.is_on = False
            self.medium.on.discard(self.index)
            self._abort_reception()

    def set_channel(self, channel: int) -> None:
        if channel not in CHANNELS:
            raise RadioError(f"{self.name}: channel {channel} is not an 802.15.4 2.4 GHz channel (11-26)")
        if channel != self.channel:
            self._abort_reception()
            self.channel = channel

    def retune(self, channel: int, delay_s: float) -> None:
        """Switch to ``channel``; the receiver is deaf for ``delay_s`` (PLL lock, software)."""
        self.set_channel(channel)
        self._abort_reception()
        self.deaf_until = self.medium.env.now + delay_s

    def move_to(self, position: np.ndarray) -> None:
        self.position = np.asarray(position, dtype=float).copy()
        self.medium._moved(self)

    # -- channel access ---------------------------------------------------------------------
    def energy_dbm(self) -> float:
        """Energy detected on the current channel (what CCA and RSSI read), dBm."""
        return self.medium.energy_dbm(self)

    def channel_clear(self) -> bool:
        """CCA mode 1 (energy above threshold)."""
        return self.energy_dbm() < CC2420_CCA_THRESHOLD_DBM

    def transmit(self, mpdu: bytes | Callable[[], bytes]) -> Generator[simpy.Event, Any, None]:
        """Put ``mpdu`` on air now (the caller did the channel access); returns after it.

        ``mpdu`` may be a callable that builds the frame at the instant it goes on air (the
        CC2420's SFD time stamping: a field such as the Rendezvous Time is exact).
        """
        if callable(mpdu):
            mpdu = mpdu()
        if self.security is not None:
            mpdu = self.security.outgoing(mpdu)
        if not self.is_on:
            raise RadioError(f"{self.name}: radio is off")
        if self.transmitting:
            raise RadioError(f"{self.name}: already transmitting")
        duration = airtime_s(len(mpdu))
        self._account()
        self.transmitting = True
        if self.reception is not None and not self.reception.aborted:
            self.medium.missed_half_duplex += 1  # starting to send drops the frame being received
        self._abort_reception()
        self.frames_sent += 1
        signal = self.medium._start(self, mpdu, duration)
        yield self.medium.env.timeout(duration)
        self.medium._end(signal)
        self._account()
        self.transmitting = False

    # -- called by the medium ---------------------------------------------------------------
    def _listening_on(self, channel: int) -> bool:
        return (
            self.is_on
            and not self.transmitting
            and self.channel == channel
            and self.medium.env.now >= self.deaf_until
        )


class Medium:
    """All radios, the channel model, and what is on air.

    Parameters
    ----------
    env : simpy.Environment
    channel : ChannelModel
    rng : numpy.random.Generator
        For the temporal fading term and packet success draws.
    temporal_sigma_db : float
        Std of the per-frame, per-receiver fluctuation (people moving, small-scale motion).
    loss : object with ``lost(key, rng) -> bool``, optional
        Extra per-link loss applied to frames that the PHY decoded.
    loss_rng : numpy.random.Generator, optional
        Stream for the loss model (so that turning loss on does not change the PHY's draws).
    fault : callable(sender, receiver, mpdu, t_start) -> bool, optional
        Fault injection: frames for which it returns True are dropped at that receiver
        (tests and what-if experiments: "lose every SYNC to object X").
    pcap : object with ``write(ts_s, mpdu)``, optional
        Where every frame on air goes. A :class:`~wsrn.radio.PcapWriter` of link type 283
        (802.15.4 TAP) also gets the frame's channel and the power at the sniffer, which
        stands at the radio named ``sniffer`` (the robot's: the RSS its harvest sees; a
        frame the sniffer sends itself carries no RSS).
    sniffer : str
        Name of the radio the capture's RSS is measured at (``"robot"``).
    """

    def __init__(
        self,
        env: simpy.Environment,
        channel: ChannelModel,
        rng: np.random.Generator,
        temporal_sigma_db: float = 0.0,
        loss: Any = None,
        pcap: Any = None,
        loss_rng: np.random.Generator | None = None,
        fault: Callable[[str, str, bytes, float], bool] | None = None,
        sniffer: str = "robot",
        cull_range_m: float | None = None,
    ) -> None:
        self.env = env
        self.cull_range_m = None if cull_range_m is None else float(cull_range_m)
        self._grid: _Grid | None = None  # over the static radios (culled medium)
        self._static = np.zeros(0, np.int64)
        self._pos_cache: np.ndarray | None = None
        self._mobile: set[int] = set()  # radios that have moved (the robot): checked by distance
        #: Radios that are on (index): the only ones a frame is offered to.
        self.on: set[int] = set()
        self._asleep = np.zeros(0, dtype=bool)  # dormant radios (culled medium: a moving radio skips them)
        self._wakes = 0  # times a radio left dormancy: a moving radio's rows are completed when it changes
        self.sniffer = sniffer
        self.channel_model = channel
        self.rng = rng
        self.temporal_sigma_db = float(temporal_sigma_db)
        self.loss = loss
        self.loss_rng = loss_rng if loss_rng is not None else rng
        self.fault = fault
        self.fault_drops = 0
        self.pcap = pcap
        self.radios: list[Radio] = []
        self._active: list[_Signal] = []
        # full medium: dense row per (sender, channel); culled: sparse rows (kept indices, gains)
        self._gain_cache: dict[tuple[int, int], Any] = {}
        self._stale: dict[tuple[int, int], set[int]] = {}
        self._mrows: dict[tuple[int, int], list[Any]] = {}  # culled: a moving radio's [gains (N,), wakes]
        self._positions: np.ndarray | None = None
        self.links_evaluated = 0  # culled medium: deterministic gains computed (link x channel)
        self.frames_on_air = 0
        self.phy_losses = 0
        self.model_losses = 0
        self.collisions = 0
        self.missed_half_duplex = 0  # frames a radio missed because it was transmitting itself
        self.observers: list[Callable[[_Signal], None]] = []
        self._sniffer_at: tuple[int, Radio | None] | None = None  # (radios seen, the sniffer's radio)
        #: External interference (:class:`wsrn.radio._interference.WifiInterference`), None: none.
        self.interference: Any = None

    def _sniffer_radio(self) -> Radio | None:
        """The radio the capture's RSS is measured at (looked up once per set of radios)."""
        if self._sniffer_at is None or self._sniffer_at[0] != len(self.radios):
            at = next((r for r in self.radios if r.name == self.sniffer), None)
            self._sniffer_at = (len(self.radios), at)
        return self._sniffer_at[1]

    def _attach(self, radio: Radio) -> int:
        self.radios.append(radio)
        self._gain_cache.clear()  # every cached array lacks the new radio
        self._stale.clear()
        self._mrows.clear()
        self._grid = None
        self._positions = None
        return len(self.radios) - 1

    def set_dormant(self, radio: Radio, dormant: bool) -> None:
        """Mark ``radio`` dormant (off, and staying off for a while) or awake again.

        In a culled medium a moving radio's frames skip the dormant radios' links (they are off:
        nothing to evaluate) and evaluate them once they wake. A dormant radio must be off.
        """
        if dormant and radio.is_on:
            raise RadioError(f"{radio.name}: a dormant radio must be off")
        if len(self._asleep) < len(self.radios):
            self._asleep = np.concatenate([self._asleep, np.zeros(len(self.radios) - len(self._asleep), bool)])
        if self._asleep[radio.index] and not dormant:
            self._wakes += 1
        self._asleep[radio.index] = dormant

    def _awake(self, idx: np.ndarray) -> np.ndarray:
        if not len(self._asleep):
            return idx
        asleep = np.zeros(len(idx), bool)
        inside = idx < len(self._asleep)
        asleep[inside] = self._asleep[idx[inside]]
        return idx[~asleep]

    def _moved(self, radio: Radio) -> None:
        """``radio`` moved: its own gains are stale, and its entry in everyone else's."""
        self._positions = None
        if self.cull_range_m is not None:
            if radio.index not in self._mobile:
                self._mobile.add(radio.index)
                self._grid = None
                self._gain_cache.clear()  # the static rows no longer hold it
            elif self._pos_cache is not None:
                self._positions = self._pos_cache
                self._positions[radio.index] = radio.position  # in place: O(1) per move
            for ch in CHANNELS:
                self._mrows.pop((radio.index, ch), None)
            return
        for key in list(self._gain_cache):
            if key[0] == radio.index:
                del self._gain_cache[key]
                self._stale.pop(key, None)
            else:
                self._stale.setdefault(key, set()).add(radio.index)

    def positions(self) -> np.ndarray:
        if self._positions is None:
            self._positions = np.array([r.position for r in self.radios], dtype=float)
            self._pos_cache = self._positions
        return self._positions

    def _static_reach(self, sender: Radio) -> np.ndarray:
        """The static radios within the culling range of ``sender`` (candidates), itself excluded."""
        pos = self.positions()
        if self._grid is None:
            static = np.array([i for i in range(len(self.radios)) if i not in self._mobile], np.int64)
            self._grid = _Grid(pos[static, :2], self.cull_range_m)  # type: ignore[arg-type]
            self._static = static
        near = self._static[self._grid.near(sender.position)]
        return near[near != sender.index]

    def _keep(self, sender: Radio, g: np.ndarray) -> np.ndarray:
        """Which links from ``sender`` could be detected: ``Ptx + G + 4 sigma_Z >= threshold``."""
        margin = CULL_TEMPORAL_SIGMAS * self.temporal_sigma_db
        return sender.tx_power_dbm + g + margin >= CC2420_DETECTION_THRESHOLD_DBM

    def _static_row(self, sender: Radio, channel: int) -> tuple[np.ndarray, np.ndarray]:
        """(kept static receivers, their gains) of a static ``sender``: computed once, sparse."""
        key = (sender.index, channel)
        hit = self._gain_cache.get(key)
        if hit is None:
            cand = self._static_reach(sender)
            g = self._gain_block(sender, cand, channel)
            keep = self._keep(sender, g)
            hit = (cand[keep], g[keep])
            self._gain_cache[key] = hit
        return hit

    def _mobile_row(self, radio: Radio, channel: int) -> np.ndarray:
        """Gains (N,) from a moving ``radio`` at its current position to the static candidates
        that are awake (NaN elsewhere); the links of radios woken since are added on demand."""
        key = (radio.index, channel)
        row = self._mrows.get(key)
        if row is None:
            row = [np.full(len(self.radios), np.nan), -1]
            self._mrows[key] = row
        if row[1] != self._wakes:
            cand = self._awake(self._static_reach(radio))
            cand = cand[np.isnan(row[0][cand])]
            if len(cand):
                row[0][cand] = self._gain_block(radio, cand, channel)
            row[1] = self._wakes
        return row[0]

    def _mobiles_near(self, sender: Radio) -> np.ndarray:
        if not self._mobile:
            return np.zeros(0, np.int64)
        if len(self._mobile) == 1 and sender.index in self._mobile:
            return np.zeros(0, np.int64)
        r2 = self.cull_range_m ** 2  # type: ignore[operator]
        near = []
        for i in sorted(self._mobile):
            if i != sender.index:
                p = self.radios[i].position
                dx, dy = float(p[0]) - float(sender.position[0]), float(p[1]) - float(sender.position[1])
                if dx * dx + dy * dy <= r2:
                    near.append(i)
        return np.array(near, np.int64)

    def _culled_gains(self, sender: Radio, channel: int) -> tuple[np.ndarray, np.ndarray]:
        """(indices reached, their gains) from ``sender`` on ``channel``, sorted by index.

        A static sender's links to the static radios come from its row (computed once); its
        links to a moving radio from that radio's row at its current position (reciprocity).
        A moving sender's links to the static radios come from its own row.
        """
        mob = self._mobiles_near(sender)
        if sender.index in self._mobile:
            row = self._mobile_row(sender, channel)
            idx = np.flatnonzero(~np.isnan(row))
            g = row[idx]
            if len(mob):  # another moving radio: evaluated directly
                idx = np.concatenate([idx, mob])
                g = np.concatenate([g, self._gain_block(sender, mob, channel)])
            keep = self._keep(sender, g)
            idx, g = idx[keep], g[keep]
            order = np.argsort(idx, kind="stable")
            return idx[order], g[order]
        idx, g = self._static_row(sender, channel)
        if not len(mob):
            return idx, g
        gm = np.empty(len(mob))
        for k, m in enumerate(mob):
            row = self._mobile_row(self.radios[int(m)], channel)
            if np.isnan(row[sender.index]):  # the sender was dormant when the row was computed
                row[sender.index] = self._gain_block(self.radios[int(m)], np.array([sender.index]), channel)[0]
            gm[k] = row[sender.index]
        keep = self._keep(sender, gm)
        mob, gm = mob[keep], gm[keep]
        if not len(mob):
            return idx, g
        all_idx = np.concatenate([idx, mob])
        order = np.argsort(all_idx, kind="stable")
        return all_idx[order], np.concatenate([g, gm])[order]

    def _gain_block(self, sender: Radio, idx: np.ndarray, channel: int) -> np.ndarray:
        if not len(idx):
            return np.zeros(0)
        self.links_evaluated += len(idx)
        return np.asarray(self.channel_model.path_gain_db(sender.position, self.positions()[idx],
                                                          np.array([channel]))[0], float)

    def gains_from(self, sender: Radio, channel: int) -> np.ndarray:
        """Deterministic link gain (dB) from ``sender`` to every radio, on ``channel``."""
        if self.cull_range_m is not None:
            idx, g = self._culled_gains(sender, channel)
            full = np.full(len(self.radios), -np.inf)
            full[idx] = g
            full[sender.index] = np.inf
            return full
        key = (sender.index, channel)
        g = self._gain_cache.get(key)
        stale = self._stale.pop(key, None)
        if g is not None and stale:
            idx = np.fromiter(sorted(stale), dtype=int)
            g[idx] = self.channel_model.path_gain_db(sender.position, self.positions()[idx], np.array([channel]))[0]
        if g is None:
            g = self.channel_model.path_gain_db(sender.position, self.positions(), np.array([channel]))[0]
            g = np.asarray(g, dtype=float)
            g[sender.index] = np.inf  # never used: a radio does not hear itself
            self._gain_cache[key] = g
        return g

    def energy_dbm(self, radio: Radio) -> float:
        total = float(_mw(NOISE_FLOOR_DBM))
        for s in self._active:
            if s.channel == radio.channel and s.sender is not radio:
                total += float(_mw(s.rx_dbm[radio.index]))
        if self.interference is not None:
            total += self.interference.power_mw(radio.channel, self.env.now)
        return float(10.0 * np.log10(total))

    def _on_radios(self, exclude: Radio | None = None) -> list[Radio]:
        """The radios that are on, in index order (``exclude`` left out)."""
        return [self.radios[i] for i in sorted(self.on) if exclude is None or i != exclude.index]

    def _start(self, sender: Radio, mpdu: bytes, duration: float) -> _Signal:
        now = self.env.now
        ch = sender.channel
        reach: np.ndarray | None = None
        if self.cull_range_m is not None:
            reach, g = self._culled_gains(sender, ch)
            rx = np.full(len(self.radios), -np.inf)
            # the sender's own entry is drawn too when nothing is culled: the full medium's draws
            full = len(reach) == len(self.radios) - 1
            at = np.arange(len(self.radios)) if full else reach
            vals = np.full(len(at), np.inf) if full else g.copy()
            if full:
                vals[reach] = g
            vals = sender.tx_power_dbm + vals
            if self.temporal_sigma_db > 0:
                vals = vals + self.rng.normal(0.0, self.temporal_sigma_db, size=vals.shape)
            rx[at] = vals
            rx[sender.index] = np.inf
        else:
            gains = self.gains_from(sender, ch)
            rx = sender.tx_power_dbm + gains
            if self.temporal_sigma_db > 0:
                rx = rx + self.rng.normal(0.0, self.temporal_sigma_db, size=rx.shape)
        signal = _Signal(sender, ch, now, now + duration, mpdu, rx, reach)
        self.frames_on_air += 1
        if self.pcap is not None:
            if getattr(self.pcap, "linktype", None) == LINKTYPE_IEEE802_15_4_TAP:
                at = self._sniffer_radio()
                rss = None if at is None or at is sender else float(rx[at.index])
                self.pcap.write(now, mpdu, channel=int(ch), rss_dbm=rss)
            else:
                self.pcap.write(now, mpdu)
        for obs in self.observers:
            obs(signal)
        # Only the radios that are on can receive, sense or be interfered with (in index order).
        radios = [r for r in self._on_radios(sender) if rx[r.index] > -np.inf]
        p_mw = {r.index: p for r, p in zip(radios, _mw(np.array([rx[r.index] for r in radios])).tolist())}
        # Interference on receptions already in progress on this channel.
        for r in radios:
            rec = r.reception
            if rec is not None and not rec.aborted and rec.signal.channel == ch:
                rec.interferers.append((now, now + duration, p_mw[r.index]))
        # Receivers that are idle-listening lock onto the new frame if they detect it.
        for r in radios:
            if r.reception is not None:
                continue
            if not r._listening_on(ch):
                if r.transmitting and r.channel == ch and frame_detected(float(rx[r.index])):
                    self.missed_half_duplex += 1
                continue
            if frame_detected(float(rx[r.index])):
                rec = Reception(signal, float(rx[r.index]))
                # Signals already on air overlap the new frame's start.
                for other in self._active:
                    if other.channel == ch and other.sender is not r:
                        rec.interferers.append((other.start, other.end, float(_mw(other.rx_dbm[r.index]))))
                r.reception = rec
        self._active.append(signal)
        return signal

    def _end(self, signal: _Signal) -> None:
        self._active.remove(signal)
        for r in self._on_radios():
            rec = r.reception
            if rec is None or rec.signal is not signal:
                continue
            r.reception = None
            if rec.aborted or not r._listening_on(signal.channel):
                continue
            own = bool(rec.interferers)  # other 802.15.4 frames
            hit = self.interference is not None and self.interference.corrupt(rec)
            clean = not rec.interferers and rec.power_dbm >= CLEAN_RECEPTION_DBM
            p = 1.0 if clean else rec.success_probability()
            if p < 1.0 and self.rng.random() >= p:
                self.phy_losses += 1
                if own:
                    self.collisions += 1
                if hit:
                    self.interference.lost(signal.channel)
                continue
            if self.loss is not None and self.loss.lost((signal.sender.index, r.index), self.loss_rng):
                self.model_losses += 1
                continue
            if self.fault is not None and self.fault(signal.sender.name, r.name, signal.mpdu, signal.start):
                self.fault_drops += 1
                continue
            mpdu = signal.mpdu
            if r.security is not None:
                mpdu = r.security.incoming(mpdu)
                if mpdu is None:
                    continue  # rejected by the link layer's security (counted there)
            r.frames_received += 1
            if r.on_frame is not None:
                rssi = int(measured_rssi_dbm(rec.power_dbm, r.rssi_offset_db))
                r.on_frame(mpdu, rssi, signal.start, signal.end)


def csma_ca_send(
    radio: Radio, mpdu: bytes | Callable[[], bytes], rng: np.random.Generator, params: CsmaParams = CsmaParams()
) -> Generator[simpy.Event, Any, bool]:
    """Unslotted CSMA-CA (IEEE 802.15.4-2006 §7.5.1.4), then transmit.

    Random backoff of ``0 .. 2**BE - 1`` unit periods, CCA over 8 symbols; a busy channel
    raises BE up to ``max_be`` and retries up to ``max_backoffs`` times. Returns ``True`` if the
    frame was sent, ``False`` on channel access failure.
    """
    env = radio.medium.env
    radio.csma_attempts += 1
    nb, be = 0, params.min_be
    while True:
        yield env.timeout(int(rng.integers(0, 2**be)) * BACKOFF_PERIOD_S)
        yield env.timeout(CCA_S)
        if not radio.is_on:
            return False
        if radio.medium.env.now < radio.deaf_until:
            yield env.timeout(radio.deaf_until - radio.medium.env.now)
        if radio.channel_clear():
            yield env.timeout(TURNAROUND_S)
            if not radio.is_on:
                return False
            yield from radio.transmit(mpdu)
            return True
        nb += 1
        be = min(be + 1, params.max_be)
        if nb > params.max_backoffs:
            radio.csma_failures += 1
            return False

