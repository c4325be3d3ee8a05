"""Protocol parameters: discovery (§2), multichannel RSSI harvesting (§3.1), descriptor transfer (§4)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from wsrn.protocol._transfer import MAX_FRAGMENT_BYTES
from wsrn.radio._medium import TURNAROUND_S, CsmaParams

__all__ = ["DiscoveryParams", "HarvestParams", "ProtocolParams", "TransferParams", "spaced_channels"]

#: A HELLO with a typical profile: 9-byte MAC header with extended source + FCS + payload.
TYPICAL_HELLO_AIRTIME_S = (6 + 45) * 32e-6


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
        if self.tc_s <= 0:
            raise ValueError(f"tc_s must be > 0, got {self.tc_s}")
        if not 0 < self.duty_cycle <= 1:
            raise ValueError(f"duty_cycle must be in (0, 1], got {self.duty_cycle}")
        if not 11 <= self.channel <= 26:
            raise ValueError(f"channel must be in 11..26, got {self.channel}")
        if self.t_listen_s < 4e-3:
            raise ValueError(
                f"duty_cycle * tc_s = {self.duty_cycle * self.tc_s * 1e3:.2f} ms leaves "
                f"Tlisten = {self.t_listen_s * 1e3:.2f} ms after the HELLO, too short for the robot's SYNC "
                "(needs >= 4 ms: turnaround, CSMA backoff, airtime); raise tc_s or duty_cycle"
            )
        if self.rendezvous_wait_cycles < 1.0:
            raise ValueError("rendezvous_wait_cycles must be >= 1 (one full ON-OFF cycle)")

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

    def __post_init__(self) -> None:
        if not 1 <= self.n_channels <= 16:
            raise ValueError(f"n_channels must be in 1..16, got {self.n_channels}")
        for c in self.channels:
            if not 11 <= c <= 26:
                raise ValueError(f"channels: {c} is not a 2.4 GHz 802.15.4 channel (11..26)")
        if self.repeats < 1:
            raise ValueError("repeats must be >= 1")
        if self.slot_s != "airtime" and not 0 < self.slot_s < 1:
            raise ValueError(f"slot_s must be in (0, 1) s or 'airtime', got {self.slot_s}")
        if not 0 <= self.switch_s < 5:
            raise ValueError(f"switch_s must be in [0, 5) s, got {self.switch_s}")
        if self.t_timeout_s <= self.switch_s:
            raise ValueError("t_timeout_s must exceed switch_s")
        if self.silent_rounds_to_delete < 1:
            raise ValueError("silent_rounds_to_delete must be >= 1")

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
        if not 1 <= self.fragment_bytes <= MAX_FRAGMENT_BYTES:
            raise ValueError(f"fragment_bytes: must be in 1..{MAX_FRAGMENT_BYTES}, got {self.fragment_bytes}")
        if self.max_requests < 1:
            raise ValueError(f"max_requests: must be >= 1, got {self.max_requests}")
        if not 0.010 <= self.request_timeout_s <= 10.0:
            raise ValueError(
                f"request_timeout_s: must be in [0.01, 10] s (a reply needs up to 7 ms to start), "
                f"got {self.request_timeout_s}"
            )
        if self.immediate_retries < 0:
            raise ValueError(f"immediate_retries: must be >= 0, got {self.immediate_retries}")
        if self.max_retry_interval_s < self.request_timeout_s:
            raise ValueError(
                f"max_retry_interval_s: must be >= request_timeout_s = {self.request_timeout_s}, "
                f"got {self.max_retry_interval_s}"
            )
        if not 0 <= self.linger_s <= 10.0:
            raise ValueError(f"linger_s: must be in [0, 10] s, got {self.linger_s}")
        if not 0 <= self.burst_guard_s < self.request_timeout_s:
            raise ValueError(
                f"burst_guard_s: must be in [0, request_timeout_s = {self.request_timeout_s}) s, "
                f"got {self.burst_guard_s}"
            )


@dataclass(frozen=True)
class ProtocolParams:
    discovery: DiscoveryParams = field(default_factory=DiscoveryParams)
    harvest: HarvestParams = field(default_factory=HarvestParams)
    transfer: TransferParams = field(default_factory=TransferParams)
