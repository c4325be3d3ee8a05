"""Channel avoidance in the harvest: a per-channel loss estimate, and the channels it drops.

``[protocol.harvest] avoid_loss_above = 0.5`` turns it on (off by default). The robot counts,
on every channel, the RSSI_REPORTs its rounds expected and those it received; the estimate of a
channel's loss is ``1 - received / expected`` over the mission (every cause: interference,
collisions, a node that missed the RSSI_GET and stayed silent). Once at least ``min_reports``
reports were expected on a channel and its loss exceeds ``threshold``, the channel is avoided:
from the next station on, its rounds go to a substitute, so that a station keeps its ``k``
channels and its number of samples. The substitute is the channel, among the sixteen, neither
in the station's sequence nor avoided, of lowest estimated loss (an unused channel counts as
0), ties going first to the channels outside Wi-Fi channels 1, 6 and 11 (802.15.4 channels 15,
20, 25, 26: :data:`WIFI_FREE`), then to the one farthest from any avoided channel (interference
such as Wi-Fi covers neighbouring channels: 20-22 MHz, four 802.15.4 channels), then the higher
number. An avoided channel is never tried again (a simple,
stated rule: a mission lasts minutes). The discovery channel is never avoided: the objects
wake up on it, and the first round's RSSI_GET must reach them there.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["ChannelAvoidance"]

_ALL = tuple(range(11, 27))
#: The 802.15.4 channels outside Wi-Fi channels 1, 6 and 11 (the usual 2.4 GHz plan): preferred
#: as substitutes (``wsrn.radio._interference.wifi_overlap``).
WIFI_FREE = (15, 20, 25, 26)


@dataclass
class ChannelAvoidance:
    """The robot's per-channel report loss estimate and the channels it stopped using."""

    threshold: float
    min_reports: int
    discovery_channel: int
    expected: dict[int, int] = field(default_factory=dict)
    received: dict[int, int] = field(default_factory=dict)
    avoided: dict[int, float] = field(default_factory=dict)  # channel -> when it was dropped

    def loss(self, channel: int) -> float | None:
        """The estimate, or None before any report was expected on ``channel``."""
        n = self.expected.get(channel, 0)
        return None if n == 0 else 1.0 - self.received.get(channel, 0) / n

    def observe(self, channel: int, expected: int, received: int, now_s: float) -> None:
        """A round on ``channel`` expected ``expected`` reports and got ``received``."""
        self.expected[channel] = self.expected.get(channel, 0) + int(expected)
        self.received[channel] = self.received.get(channel, 0) + int(received)
        loss = self.loss(channel)
        if (channel != self.discovery_channel and channel not in self.avoided and loss is not None
                and self.expected[channel] >= self.min_reports and loss > self.threshold):
            self.avoided[channel] = float(now_s)

    def plan(self, channels: tuple[int, ...]) -> tuple[int, ...]:
        """``channels`` (a station's rounds) with every avoided channel replaced by a substitute."""
        if not self.avoided:
            return channels
        wanted = list(dict.fromkeys(channels))  # distinct, in order (repeats kept below)
        sub: dict[int, int] = {}
        in_use = {c for c in wanted if c not in self.avoided}
        for c in wanted:
            if c not in self.avoided:
                continue
            free = [x for x in _ALL if x not in in_use and x not in self.avoided]
            if not free:
                continue  # nothing left: the station has fewer channels
            best = min(free, key=lambda x: (self.loss(x) or 0.0, x not in WIFI_FREE,
                                            -min(abs(x - a) for a in self.avoided), -x))
            sub[c] = best
            in_use.add(best)
        return tuple(sub[c] if c in sub else c for c in channels if c not in self.avoided or c in sub)

    def summary(self) -> dict[str, Any]:
        return {
            "threshold": self.threshold,
            "min_reports": self.min_reports,
            "loss_by_channel": {str(c): round(self.loss(c) or 0.0, 6) for c in sorted(self.expected)},
            "reports_expected_by_channel": {str(c): self.expected[c] for c in sorted(self.expected)},
            "avoided": [{"channel": c, "at_s": t} for c, t in sorted(self.avoided.items(), key=lambda kv: kv[1])],
        }
