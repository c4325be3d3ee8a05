"""Wi-Fi-like interference on chosen 802.15.4 channels (``[faults] wifi_channels``).

The model, stated so that a result can be checked against it:

* Each listed **802.15.4** channel (11..26; not Wi-Fi numbers) carries its own, independent
  alternating renewal process: bursts of exponential length, mean ``burst_s``, separated by
  idle gaps of exponential length, mean ``burst_s * (1 - duty) / duty``, so that the channel is
  busy a share ``duty`` of the time. The process starts in its stationary state (busy at t = 0
  with probability ``duty``, the memoryless lengths need no other warm-up).
* During a burst every radio on that channel sees ``power_dbm`` of interference (an access
  point in the room, the same level everywhere: no geometry): CCA reads it (the CC2420's CCA
  threshold is -77 dBm, so a burst above it defers CSMA-CA) and a frame it overlaps has that
  power added to its interference over the overlap; the medium's O-QPSK error model then
  decides whether the frame survives (at -50 dBm a frame received below about -45 dBm is lost).
  The RSSI a receiver reports is the frame's own power (the interference does not bias it).
* Which 802.15.4 channels a Wi-Fi network covers (IEEE 802.11 in 2.4 GHz: channel ``n`` at
  ``2407 + 5 n`` MHz, 20-22 MHz wide; 802.15.4 channel ``k`` at ``2405 + 5 (k - 11)`` MHz, 2 MHz
  wide): Wi-Fi 1 (2412 MHz) covers 802.15.4 channels 11-14, Wi-Fi 6 (2437) 16-19, Wi-Fi 11
  (2462) 21-24, Wi-Fi 13 (2472) 23-26 (:func:`wifi_overlap`). With Wi-Fi on 1, 6 and 11, the
  802.15.4 channels 15, 20, 25 and 26 are free. One Wi-Fi network's bursts are the same on its
  four 802.15.4 channels; here each listed channel has its own bursts (a stated simplification).

Nothing here runs as a SimPy process: the bursts of a channel are drawn lazily, in time order,
from the channel's own random stream, so the same seed gives the same bursts whatever is asked;
bursts more than a second older than the latest question are forgotten (memory stays bounded
over long missions; their busy time is kept for :meth:`WifiInterference.busy_share`).
"""

from __future__ import annotations

import bisect
from typing import Any

import numpy as np

__all__ = ["WifiInterference", "wifi_overlap"]


def wifi_overlap(wifi_channel: int, width_mhz: float = 22.0) -> tuple[int, ...]:
    """The 802.15.4 channels (11..26) whose 2 MHz band overlaps Wi-Fi channel 1..13's band."""
    if not 1 <= wifi_channel <= 13:
        raise ValueError(f"wifi_channel: must be in 1..13, got {wifi_channel!r}")
    centre = 2407.0 + 5.0 * wifi_channel
    lo, hi = centre - width_mhz / 2, centre + width_mhz / 2
    return tuple(k for k in range(11, 27) if 2405.0 + 5.0 * (k - 11) + 1.0 > lo and 2405.0 + 5.0 * (k - 11) - 1.0 < hi)


#: Bursts that ended this long before the latest question are forgotten (their busy time is kept):
#: the medium asks about the present only (CCA now, a frame of at most 4.3 ms that just ended).
_KEEP_S = 1.0


class _Bursts:
    """One channel's bursts, drawn on demand."""

    def __init__(self, rng: np.random.Generator, duty: float, burst_s: float) -> None:
        self.rng = rng
        self.on_mean = burst_s
        self.off_mean = burst_s * (1.0 - duty) / duty
        self.starts: list[float] = []
        self.ends: list[float] = []
        self.forgotten_busy_s = 0.0  # total length of the bursts forgotten
        self.forgotten_until = 0.0  # every burst ending before this is forgotten
        self.t = 0.0 if rng.random() < duty else float(rng.exponential(self.off_mean))  # next burst start

    def forget_before(self, t: float) -> None:
        """Drop the bursts that ended before ``t - _KEEP_S`` (in blocks, so that it costs O(1) a burst)."""
        k = bisect.bisect_left(self.ends, t - _KEEP_S)
        if k >= 1024:
            self.forgotten_busy_s += sum(e - s for s, e in zip(self.starts[:k], self.ends[:k]))
            self.forgotten_until = self.ends[k - 1]
            del self.starts[:k], self.ends[:k]

    def until(self, t: float) -> None:
        while self.t <= t:
            end = self.t + float(self.rng.exponential(self.on_mean))
            self.starts.append(self.t)
            self.ends.append(end)
            self.t = end + float(self.rng.exponential(self.off_mean))

    def busy(self, t: float) -> bool:
        self.until(t)
        self.forget_before(t)
        i = bisect.bisect_right(self.starts, t) - 1
        return i >= 0 and self.ends[i] > t

    def overlapping(self, a: float, b: float) -> list[tuple[float, float]]:
        if a < self.forgotten_until:
            raise ValueError(f"bursts before {self.forgotten_until:.6f} s are forgotten; asked from {a:.6f} s")
        self.until(b)
        self.forget_before(b)
        i = max(0, bisect.bisect_right(self.starts, a) - 1)
        out = []
        while i < len(self.starts) and self.starts[i] < b:
            if self.ends[i] > a:
                out.append((max(a, self.starts[i]), min(b, self.ends[i])))
            i += 1
        return out


class WifiInterference:
    """Bursts on ``channels``; the :class:`~wsrn.radio.Medium` asks it through ``medium.interference``.

    Parameters
    ----------
    channels : iterable of int
        802.15.4 channels under Wi-Fi traffic.
    duty, burst_s, power_dbm : float
        Busy share, mean burst length, power at every radio (see the module's docstring).
    seeds : numpy.random.SeedSequence
        One child per channel (in the order given).
    """

    def __init__(self, channels: Any, duty: float, burst_s: float, power_dbm: float,
                 seeds: np.random.SeedSequence) -> None:
        chans = [int(c) for c in channels]
        self.duty, self.burst_s, self.power_dbm = float(duty), float(burst_s), float(power_dbm)
        self.power_mw_level = 10.0 ** (self.power_dbm / 10.0)
        self._bursts = {c: _Bursts(np.random.default_rng(s), self.duty, self.burst_s)
                        for c, s in zip(chans, seeds.spawn(len(chans)))} if self.duty > 0 else {}
        self.frames_hit: dict[int, int] = {c: 0 for c in chans}
        self.frames_lost: dict[int, int] = {c: 0 for c in chans}
        self.channels = tuple(chans)

    def power_mw(self, channel: int, t: float) -> float:
        """Interference power on ``channel`` at time ``t`` (mW; 0 outside a burst)."""
        b = self._bursts.get(channel)
        return self.power_mw_level if b is not None and b.busy(t) else 0.0

    def corrupt(self, reception: Any) -> bool:
        """Add the bursts overlapping ``reception``'s frame to its interferers; True if any."""
        s = reception.signal
        b = self._bursts.get(s.channel)
        if b is None:
            return False
        hits = b.overlapping(s.start, s.end)
        for a, e in hits:
            reception.interferers.append((a, e, self.power_mw_level))
        if hits:
            self.frames_hit[s.channel] += 1
        return bool(hits)

    def lost(self, channel: int) -> None:
        """A frame the bursts hit was lost (counted by the medium)."""
        self.frames_lost[channel] = self.frames_lost.get(channel, 0) + 1

    def busy_share(self, channel: int, t_end: float) -> float:
        """The share of ``[0, t_end]`` that ``channel`` was busy (what was drawn)."""
        b = self._bursts.get(channel)
        if b is None or t_end <= 0:
            return 0.0
        if t_end < b.forgotten_until:
            raise ValueError(f"bursts before {b.forgotten_until:.6f} s are forgotten; asked until {t_end:.6f} s")
        b.until(t_end)
        kept = sum(max(0.0, min(e, t_end) - s) for s, e in zip(b.starts, b.ends) if s < t_end)
        return (b.forgotten_busy_s + kept) / t_end

    def summary(self, t_end: float) -> dict[str, Any]:
        return {
            "channels": list(self.channels),
            "duty": self.duty,
            "burst_s": self.burst_s,
            "power_dbm": self.power_dbm,
            "busy_share": {str(c): round(self.busy_share(c, t_end), 6) for c in self.channels},
            "frames_hit": {str(c): self.frames_hit[c] for c in self.channels},
            "frames_lost": {str(c): self.frames_lost[c] for c in self.channels},
        }
