"""Protocol parameters: discovery (§2), multichannel RSSI harvesting (§3.1), descriptor transfer (§4)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from wsrn._limits import MAX_RENDEZVOUS_S, MAX_REPEATS, MAX_SIM_TIME_S, check_range
from wsrn.protocol._transfer import MAX_FRAGMENT_BYTES
from wsrn.radio._medium import TURNAROUND_S, CsmaParams

__all__ = ["DiscoveryParams", "HarvestParams", "ProtocolParams", "TransferParams", "spaced_channels"]

#: A HELLO with a typical profile: 9-byte MAC header with extended source + FCS + payload.
TYPICAL_HELLO_AIRTIME_S = (6 + 45) * 32e-6
#: The longest listening window before a rendezvous (``rendezvous_wait_cycles * tc_s``): one hour,
#: which leaves the drive to the station 694 s of the SYNC's 4294 s.
MAX_RENDEZVOUS_WAIT_S = 3600.0


def spaced_channels(k: int, first: int = 26) -> tuple[int, ...]:
    """``k`` maximally spaced-apart 802.15.4 channels, starting from ``first``.

    ``spaced_channels(4) == (26, 21, 16, 11)``: the paper's "k = 4 maximally spaced-apart RF
    channels". The first one is the discovery channel, on which the objects wake up.
    """
    if not 1 <= k <= 16:
        raise ValueError(f"k must be in 1..16, got {k}")
    if k == 1:
        return (first,)
    lo, hi = 11, 26
    picks = [round(hi - i * (hi - lo) / (k - 1)) for i in range(k)]
    if first != 26:
        picks = sorted(picks, key=lambda c: abs(c - first))
        picks[0] = first
    out: list[int] = []
    for c in picks:
        while c in out:
            c = c - 1 if c - 1 >= lo and c - 1 not in out else c + 1
        out.append(c)
    return tuple(out)


@dataclass(frozen=True)
class DiscoveryParams:
    """Object discovery (§2).

    Parameters
    ----------
    tc_s : float
        Period ``Tc`` of the Quiet state's ON-OFF cycle.
    duty_cycle : float
        Nominal duty cycle ``d``: the ON phase is ``d * Tc`` long when the channel is idle
        (HELLO with CSMA, then ``Tlisten`` of idle channel, ``Tlisten = d*Tc - HELLO time``).
    channel : int
        RF channel of discovery (HELLO/SYNC) and of the first harvesting round.
    rendezvous_wait_cycles : float
        The robot sets the rendezvous this many ``Tc`` after it starts listening at a station,
        so that every object in range has had at least one ON phase to be heard in.
    rendezvous_guard_s : float
        Extra margin after the rendezvous before the first RSSI_GET (oscillator start-up, drift).
    table_expiry_s : float
        Soft state: a robot table entry not refreshed for this long is deleted.
    """

    tc_s: float = 1.0
    duty_cycle: float = 0.01
    channel: int = 26
    rendezvous_wait_cycles: float = 1.2
    rendezvous_guard_s: float = 0.005
    table_expiry_s: float = 120.0
    csma: CsmaParams = field(default_factory=CsmaParams)

    def __post_init__(self) -> None:
        check_range("tc_s", self.tc_s, 0, 3600, lo_open=True, unit="s")
        check_range("duty_cycle", self.duty_cycle, 0, 1, lo_open=True)
        check_range("channel", self.channel, 11, 26, integer=True)
        if self.t_listen_s < 4e-3:
            raise ValueError(
                f"duty_cycle: duty_cycle * tc_s = {self.duty_cycle * self.tc_s * 1e3:.2f} ms leaves "
                f"Tlisten = {self.t_listen_s * 1e3:.2f} ms after the HELLO, too short for the robot's SYNC "
                "(needs >= 4 ms: turnaround, CSMA backoff, airtime); raise tc_s or duty_cycle"
            )
        check_range("rendezvous_wait_cycles", self.rendezvous_wait_cycles, 1, 100)
        if self.rendezvous_wait_cycles * self.tc_s > MAX_RENDEZVOUS_WAIT_S:
            raise ValueError(
                "rendezvous_wait_cycles: rendezvous_wait_cycles * tc_s = "
                f"{self.rendezvous_wait_cycles * self.tc_s:g} s; "
                f"must be <= {MAX_RENDEZVOUS_WAIT_S:g} s (a SYNC's rendezvous, 32-bit microseconds, reaches "
                f"{MAX_RENDEZVOUS_S:.0f} s, and the drive to the station comes first)")
        check_range("rendezvous_guard_s", self.rendezvous_guard_s, 0, 1, unit="s")
        check_range("table_expiry_s", self.table_expiry_s, 0, MAX_SIM_TIME_S, lo_open=True, unit="s")
        if self.table_expiry_s < self.tc_s:
            raise ValueError(
                f"table_expiry_s: must be >= tc_s = {self.tc_s:g} s (an object is heard at most once per "
                f"cycle: a shorter expiry deletes objects still in range), got {self.table_expiry_s!r}")

    @property
    def t_listen_s(self) -> float:
        """``Tlisten``: idle-channel time that ends the ON phase."""
        return self.duty_cycle * self.tc_s - TYPICAL_HELLO_AIRTIME_S - TURNAROUND_S


@dataclass(frozen=True)
class HarvestParams:
    """Multichannel RSSI harvesting (§3.1).

    Parameters
    ----------
    n_channels : int
        ``k``: number of RF channels per station (maximally spaced, :func:`spaced_channels`),
        unless ``channels`` lists them.
    channels : tuple of int
        Explicit channel sequence (overrides ``n_channels``); the first should be the
        discovery channel.
    repeats : int
        Rounds per channel.
    slot_s : float or "airtime"
        TDMA slot ``T``. ``"airtime"``: derived from the longest RSSI_REPORT of the round plus
        turnaround and a drift guard.
    switch_s : float
        ``S``: time to retune and be ready for the next RSSI_GET (TmoteSky/TinyOS ≈ 50 ms).
    order : {"rotate", "random", "fixed"}
        How the transmission order is permuted across rounds.
    t_timeout_s : float
        ``Ttimeout``: an Active object that hears nothing for this long goes back to Quiet.
    silent_rounds_to_delete : int
        The robot deletes an object that failed to report this many consecutive rounds.
    slot_guard_s : float
        Guard inside each slot for clock drift when ``slot_s == "airtime"``.
    avoid_loss_above : float, optional
        Channel avoidance (off when None): the robot estimates each channel's report loss
        (reports missing / reports expected, over the mission) and stops using a channel whose
        loss exceeds this, in (0, 1), once ``avoid_min_reports`` reports were expected on it;
        its rounds move to the unused channel of lowest estimated loss, farthest from the
        avoided ones (:class:`wsrn.protocol._avoid.ChannelAvoidance`). The discovery channel is
        never avoided (the objects wake up on it).
    avoid_min_reports : int, optional
        Reports expected on a channel before its estimate counts, 1..10000 (None: 10).
    """

    n_channels: int = 4
    channels: tuple[int, ...] = ()
    repeats: int = 1
    slot_s: float | Literal["airtime"] = 0.010
    switch_s: float = 0.050
    order: Literal["rotate", "random", "fixed"] = "rotate"
    t_timeout_s: float = 2.0
    silent_rounds_to_delete: int = 2
    slot_guard_s: float = 200e-6
    avoid_loss_above: float | None = None
    avoid_min_reports: int | None = None

    def __post_init__(self) -> None:
        check_range("n_channels", self.n_channels, 1, 16, integer=True)
        if len(self.channels) > 16:
            raise ValueError(f"channels: at most 16 (the 2.4 GHz band's), got {len(self.channels)}")
        for c in self.channels:
            if not 11 <= c <= 26:
                raise ValueError(f"channels: {c} is not a 2.4 GHz 802.15.4 channel (11..26)")
        check_range("repeats", self.repeats, 1, MAX_REPEATS, integer=True)
        if self.slot_s != "airtime" and not (isinstance(self.slot_s, (int, float)) and 0 < self.slot_s < 1):
            raise ValueError(f"slot_s: must be in (0, 1) s or 'airtime', got {self.slot_s!r}")
        check_range("switch_s", self.switch_s, 0, 5, hi_open=True, unit="s")
        check_range("t_timeout_s", self.t_timeout_s, 0, 3600, lo_open=True, unit="s")
        if self.t_timeout_s <= self.switch_s:
            raise ValueError(f"t_timeout_s: must exceed switch_s = {self.switch_s:g} s, got {self.t_timeout_s!r}")
        check_range("silent_rounds_to_delete", self.silent_rounds_to_delete, 1, 1000, integer=True)
        check_range("slot_guard_s", self.slot_guard_s, 0, 0.1, unit="s")
        if self.avoid_loss_above is not None:
            check_range("avoid_loss_above", self.avoid_loss_above, 0, 1, lo_open=True, hi_open=True)
        if self.avoid_min_reports is not None:
            check_range("avoid_min_reports", self.avoid_min_reports, 1, 10_000, integer=True)

    def channel_sequence(self, discovery_channel: int) -> tuple[int, ...]:
        """Channels of the rounds at one station (each repeated ``repeats`` times)."""
        chans = self.channels or spaced_channels(self.n_channels, discovery_channel)
        return tuple(c for c in chans for _ in range(self.repeats))


@dataclass(frozen=True)
class TransferParams:
    """Descriptor cloud transfer over the radio (§4): DESCRIPTOR_REQUEST / DESCRIPTOR_DATA.

    Parameters
    ----------
    fragment_bytes : int
        Cloud bytes per DESCRIPTOR_DATA frame, 1..105 (105 fills a 127-byte MPDU).
    max_requests : int
        The robot gives up (reason ``"max-requests"``) after sending this many requests.
    request_timeout_s : float
        How long the robot waits for the first frame of a reply before asking again; the
        reply needs up to ≈ 7 ms (turnaround, CSMA-CA backoff, air time), so at least 10 ms.
    immediate_retries : int
        Unanswered requests repeated every ``request_timeout_s`` once the object's
        ``linger_s`` after its last burst is over (within it they always are); after them the
        interval doubles up to ``max_retry_interval_s`` (a Quiet object answers after its next
        HELLO, which the robot answers at once).
    max_retry_interval_s : float
        Longest interval between unanswered requests.
    linger_s : float
        After a burst the object's radio stays on this long (at least; Quiet: and ``Tlisten``
        after the last frame it hears) for the robot's next request.
    burst_guard_s : float
        Margin the robot adds to the expected end of a burst before it asks again.
    """

    fragment_bytes: int = MAX_FRAGMENT_BYTES
    max_requests: int = 500
    request_timeout_s: float = 0.030
    immediate_retries: int = 3
    max_retry_interval_s: float = 0.5
    linger_s: float = 0.500
    burst_guard_s: float = 0.001

    def __post_init__(self) -> None:
        check_range("fragment_bytes", self.fragment_bytes, 1, MAX_FRAGMENT_BYTES, integer=True)
        check_range("max_requests", self.max_requests, 1, 100_000, integer=True)
        if not 0.010 <= self.request_timeout_s <= 10.0:
            raise ValueError(
                f"request_timeout_s: must be in [0.01, 10] s (a reply needs up to 7 ms to start), "
                f"got {self.request_timeout_s}"
            )
        check_range("immediate_retries", self.immediate_retries, 0, 1000, integer=True)
        check_range("max_retry_interval_s", self.max_retry_interval_s, self.request_timeout_s, 3600, unit="s")
        check_range("linger_s", self.linger_s, 0, 10, unit="s")
        check_range("burst_guard_s", self.burst_guard_s, 0, self.request_timeout_s, hi_open=True, unit="s")


@dataclass(frozen=True)
class ProtocolParams:
    discovery: DiscoveryParams = field(default_factory=DiscoveryParams)
    harvest: HarvestParams = field(default_factory=HarvestParams)
    transfer: TransferParams = field(default_factory=TransferParams)

    def __post_init__(self) -> None:
        if self.discovery.rendezvous_guard_s >= self.harvest.t_timeout_s:
            raise ValueError(
                f"discovery.rendezvous_guard_s: must be < harvest.t_timeout_s = {self.harvest.t_timeout_s:g} s "
                "(the objects would go back to Quiet before the first RSSI_GET), "
                f"got {self.discovery.rendezvous_guard_s!r}")
