"""Link-layer security in a run (``[security]``) and the hostile frames of ``[attack]``.

:func:`install_link_security` gives every node of a built radio world its
:class:`~wsrn.radio._security.LinkSecurity` (the network key, the node's extended address, its
frame counter, its replay table; a mote's device table holds the robot's short address 0x0000)
and, with ``[attack]``, adds the :class:`Attacker` and the :class:`AttackBook` that counts what
became of each hostile frame. Nothing is installed when neither table is given: the run is then
byte for byte what it was before security existed.

The attacker has a CC2420 of its own on the discovery channel but not the network key. What it
sends, with security on, is what a keyless attacker can build: a frame of the right format
(security bit, auxiliary header with the network's level and key index and a fresh frame counter)
whose MIC it had to guess (it secures with a key of its own); a replay is a verbatim copy.

* ``spoof_hello``: HELLOs from invented objects (MACs ``02:00:5E:AD:00:00:00:k``, names
  ``spoof-k``): without security the robot puts them in its table, SYNCs them and schedules
  them in its harvests (they never report and are deleted as silent).
* ``forged_cloud``: the attacker watches for the robot's first descriptor request of a transfer
  (a unicast from the robot's short address to an object's MAC of that request's length) and
  answers at once, before the object can (a Quiet object answers only in its next ON phase),
  with a burst from the object's MAC carrying a cloud of its own with a consistent header and
  CRC-32: without security the robot takes it as the object's cloud.
* ``replay``: copies of HELLOs the robot has received, re-sent later (the attacker is granted a
  copy of every HELLO the robot heard: the worst case): without security the robot takes each
  as the object still being there (its table entry refreshed, a SYNC sent to a mote that is
  not listening). With security on, the copy's frame counter is not above the last one the
  robot accepted from that object: rejected as a replay.

The accounting is at the robot, the target of all three: each hostile frame is **accepted**
(its link layer passed it up), **rejected** (its link layer refused it; the reason counted) or
**unheard** (lost on the air, or the robot was on another channel). The objects' link layers
see the same frames; what they did is reported apart (``at_objects``).
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Generator
from dataclasses import replace
from typing import Any

import numpy as np
import simpy

from wsrn.errors import DecodeError
from wsrn.protocol._messages import ROBOT_SHORT_ADDR, Hello, decode_on_air, hello_frame
from wsrn.protocol._transfer import (
    DescriptorData,
    DescriptorRequest,
    cloud_fragments,
    data_frame,
    ifs_after_s,
    request_frame,
    secured_fragment_bytes,
)
from wsrn.radio._frames import BROADCAST_SHORT, MAC_FCS_BYTES, encode_frame
from wsrn.radio._medium import Radio, csma_ca_send
from wsrn.radio._security import (
    AuxSecurityHeader,
    LinkSecurity,
    LinkTap,
    SecurityError,
    SecurityLevel,
    _layout,
    secure_mpdu,
)

__all__ = ["ATTACKER_ID", "AttackBook", "Attacker", "LinkGuard", "install_link_security", "SPOOF_MAC_BASE"]

#: The attacker radio's name in the medium (and in the pcap's ground truth).
ATTACKER_ID = "attacker"
#: Invented objects' MACs: locally administered, ``02:00:5E:AD:00:00:00:00`` + k.
SPOOF_MAC_BASE = 0x02005EAD_00000000

_FCF_SECURITY = 0x0008
#: Channel accesses the attacker tries for a forged burst before it gives that one up.
_MAX_ACCESS_TRIES = 200


def _header_kind(mpdu: bytes) -> tuple[int, int | None, int, int | None]:
    """(source mode, source, destination mode, destination) from the clear MAC header of an
    MPDU as on air (FCS included); (0, None, 0, None) when the header does not parse."""
    try:
        lay = _layout(mpdu[:-MAC_FCS_BYTES])
    except SecurityError:
        return 0, None, 0, None
    return int(lay.src_mode), lay.src, int(lay.dst_mode), lay.dst


class AttackBook:
    """What became of every hostile frame, at the robot (and at the objects)."""

    KINDS = ("spoof_hello", "forged_cloud", "replay")

    def __init__(self) -> None:
        self.injected: list[tuple[str, bytes]] = []  # kind, the bytes object put on air
        self.outcome: dict[int, tuple[str, str]] = {}  # index -> (accepted|rejected, reason)
        self.at_objects: Counter[str] = Counter()
        self.current: tuple[int, bytes] | None = None  # the hostile frame on air now
        self.robot_hellos: deque[bytes] = deque(maxlen=64)  # HELLOs (as on air) the robot accepted
        self.spoofed_macs: set[int] = set()
        self.real_macs: set[int] = set()
        self.forged_clouds: set[bytes] = set()
        self.forged_taken = 0

    def robot_listener(self, event: str, mpdu: bytes, reason: str) -> None:
        cur = self.current
        if cur is not None and mpdu is cur[1]:
            self.outcome.setdefault(cur[0], (event, reason))
            return
        if event == "accepted":
            src_mode, src, dst_mode, dst = _header_kind(mpdu)
            if src_mode == 3 and dst == BROADCAST_SHORT and src in self.real_macs:
                # HELLOs are the only broadcasts from a MAC; a copy for the replay attack
                try:
                    if mpdu[0] & _FCF_SECURITY or isinstance(decode_on_air(mpdu)[1], Hello):
                        self.robot_hellos.append(mpdu)
                except DecodeError:
                    pass

    def object_listener(self, event: str, mpdu: bytes, reason: str) -> None:
        cur = self.current
        if cur is not None and mpdu is cur[1]:
            self.at_objects[event if event == "accepted" else f"rejected_{reason}"] += 1

    def counts(self, kind: str | None = None) -> dict[str, Any]:
        idx = [i for i, (k, _) in enumerate(self.injected) if kind is None or k == kind]
        got = [self.outcome.get(i) for i in idx]
        reasons = Counter(r for o in got if o is not None and o[0] == "rejected" for r in [o[1]])
        return {
            "injected": len(idx),
            "rejected": sum(1 for o in got if o is not None and o[0] == "rejected"),
            "accepted": sum(1 for o in got if o is not None and o[0] == "accepted"),
            "unheard": sum(1 for o in got if o is None),
            "rejected_by_reason": dict(sorted(reasons.items())),
        }


class Attacker:
    """The attacker node: a radio without the network key, injecting what ``[attack]`` asks.

    Parameters
    ----------
    env, medium
    position : (3,) array
    params : AttackParams
    book : AttackBook
    rng : numpy.random.Generator
    level : SecurityLevel or None
        The network's level when security is on (the attacker mimics its format), else None.
    key_index : int
    discovery_channel : int
    overhead_bytes : int
        What security adds to a frame (to recognise a descriptor request by its length).
    fragment_bytes : int
        The network's descriptor chunk size (the forged burst uses it too).
    """

    def __init__(self, env: simpy.Environment, medium: Any, position: np.ndarray, params: Any, book: AttackBook,
                 rng: np.random.Generator, *, level: SecurityLevel | None, key_index: int, discovery_channel: int,
                 overhead_bytes: int, fragment_bytes: int) -> None:
        self.env = env
        self.params = params
        self.book = book
        self.rng = rng
        self.level = level
        self.key_index = key_index
        self.fake_key = rng.bytes(16)  # what it secures with: not the network's
        self.counter = 0x8000_0000 + int(rng.integers(0, 1 << 20))  # above any honest node's
        self.radio = Radio(medium, ATTACKER_ID, position, 0.0, 0.0, self._on_frame)
        self.radio.set_channel(discovery_channel)
        self.radio.turn_on()
        self.seq = int(rng.integers(0, 256))
        probe = encode_frame(request_frame(0, 1, DescriptorRequest.everything()))
        self.request_len = len(probe) + overhead_bytes
        self.fragment_bytes = fragment_bytes
        self.forged_left = int(params.forged_cloud)
        self.busy = False
        self.lock = simpy.Resource(env, capacity=1)
        if params.spoof_hello:
            env.process(self._spoof())
        if params.replay:
            env.process(self._replay())

    # -- building frames --------------------------------------------------------------------
    def _next_seq(self) -> int:
        self.seq = (self.seq + 1) & 0xFF
        return self.seq

    def _forge(self, clear: bytes, src_mac: int) -> bytes:
        """The frame as a keyless attacker sends it into a secured network (right format, guessed MIC)."""
        if self.level is None:
            return clear
        self.counter += 1
        return secure_mpdu(clear, self.fake_key, src_mac, AuxSecurityHeader(self.level, self.counter, 1,
                                                                            self.key_index))

    def _send(self, kind: str, mpdu: bytes) -> Generator[simpy.Event, Any, bool]:
        with self.lock.request() as req:
            yield req
            mpdu = bytes(bytearray(mpdu))  # an object of its own: a replay is told from its original

            def on_air() -> bytes:
                self.book.current = (len(self.book.injected), mpdu)
                self.book.injected.append((kind, mpdu))
                return mpdu

            try:
                sent = yield from csma_ca_send(self.radio, on_air, self.rng)
            finally:
                self.book.current = None
        return bool(sent)

    def _burst(self, kind: str, frames: list[bytes]) -> Generator[simpy.Event, Any, None]:
        """Channel access (retried until it succeeds: an attacker waits for a gap, e.g. between
        an object's own burst frames), then back to back at the inter-frame spacing."""
        with self.lock.request() as req:
            yield req
            for k, mpdu in enumerate(frames):
                mpdu = bytes(bytearray(mpdu))

                def on_air(mpdu: bytes = mpdu) -> bytes:
                    self.book.current = (len(self.book.injected), mpdu)
                    self.book.injected.append((kind, mpdu))
                    return mpdu

                try:
                    if k == 0:
                        for _ in range(_MAX_ACCESS_TRIES):
                            if (yield from csma_ca_send(self.radio, on_air, self.rng)):
                                break
                        else:
                            return
                    else:
                        yield from self.radio.transmit(on_air)
                finally:
                    self.book.current = None
                yield self.env.timeout(ifs_after_s(len(mpdu)))

    # -- the attacks --------------------------------------------------------------------------
    def _spoof(self) -> Generator[simpy.Event, Any, None]:
        p = self.params
        yield self.env.timeout(p.start_s)
        for k in range(p.spoof_hello):
            mac = SPOOF_MAC_BASE + k + 1
            self.book.spoofed_macs.add(mac)
            hello = Hello(name=f"spoof-{k + 1}", profile="spoof", size_mm=(100, 100, 100), seq=0)
            clear = encode_frame(hello_frame(self._next_seq(), mac, hello))
            sent = False
            while not sent:
                sent = yield from self._send("spoof_hello", self._forge(clear, mac))
            yield self.env.timeout(p.interval_s)

    def _replay(self) -> Generator[simpy.Event, Any, None]:
        p = self.params
        yield self.env.timeout(p.start_s + 0.5 * p.interval_s)
        done = 0
        while done < p.replay:
            if not self.book.robot_hellos:
                yield self.env.timeout(p.interval_s)  # nothing captured yet
                continue
            copy = self.book.robot_hellos[-1]
            sent = yield from self._send("replay", copy)
            if sent:
                done += 1
                yield self.env.timeout(p.interval_s)

    def _on_frame(self, mpdu: bytes, rssi: int, t_start: float, t_end: float) -> None:
        """Watch for the robot's first descriptor request of a transfer (by addressing and length)."""
        if self.forged_left <= 0 or self.busy or len(mpdu) != self.request_len:
            return
        src_mode, src, dst_mode, dst = _header_kind(mpdu)
        if src_mode == 2 and src == ROBOT_SHORT_ADDR and dst_mode == 3 and dst is not None:
            if self.level is None:  # in the clear it can read the request (SYNCs have another length)
                try:
                    if not isinstance(decode_on_air(mpdu)[1], DescriptorRequest):
                        return
                except DecodeError:
                    return
            self.forged_left -= 1
            self.busy = True
            self.env.process(self._forged_cloud(dst))

    def _forged_cloud(self, mac: int) -> Generator[simpy.Event, Any, None]:
        cloud = b"wsrn forged descriptor cloud " + self.rng.bytes(227)
        self.book.forged_clouds.add(cloud)
        header, chunks = cloud_fragments(cloud, self.fragment_bytes)
        msgs = [header] + [DescriptorData(index=i + 1, chunk=c) for i, c in enumerate(chunks)]
        frames = []
        for k, msg in enumerate(msgs):
            left = len(msgs) - 1 - k
            frames.append(self._forge(encode_frame(data_frame(self._next_seq(), mac, replace(msg, left=left),
                                                              pending=left > 0)), mac))
        try:
            yield self.env.timeout(0.0)
            yield from self._burst("forged_cloud", frames)
        finally:
            self.busy = False


class LinkGuard:
    """What :func:`install_link_security` put into a world: the nodes' security, the attack."""

    def __init__(self, security: Any, attack: Any, nodes: list[Any], robot_link: Any,
                 attacker: Attacker | None, book: AttackBook | None) -> None:
        self.security = security
        self.attack = attack
        self.nodes = nodes
        self.robot_link = robot_link
        self.attacker = attacker
        self.book = book

    def summary(self, robot: Any) -> dict[str, Any]:
        """The ``"security"`` section of summary.json."""
        sec = self.security
        stats: Counter[str] = Counter()
        for n in self.nodes:
            stats.update(n.stats)
        out: dict[str, Any] = {"enabled": bool(sec is not None and sec.enabled)}
        if out["enabled"]:
            level = SecurityLevel(sec.level)
            out.update({
                "level": int(level), "level_name": level.name.replace("_", "-"), "mic_bytes": sec.mic_bytes,
                "encrypt": sec.encrypt, "key_index": sec.key_index,
                "overhead_bytes": int(self.robot_link.overhead_bytes),
                "frames_secured": int(stats.get("secured", 0)),
                "frames_accepted": int(stats.get("accepted", 0)),
                "frames_rejected_by_reason": {k[len("rejected_"):]: int(v) for k, v in sorted(stats.items())
                                              if k.startswith("rejected_")},
            })
        book = self.book
        if book is None:
            out.update({"injected": 0, "rejected": 0, "accepted": 0})
            return out
        out.update(book.counts())
        out["by_attack"] = {k: book.counts(k) for k in AttackBook.KINDS if getattr(self.attack, k)}
        ids = {f"{m:016x}" for m in book.spoofed_macs}
        out["effects"] = {
            "spoofed_objects_in_table": len(ids & set(robot.first_heard)),
            "forged_clouds_taken": book.forged_taken,
            "replayed_hellos_taken": book.counts("replay")["accepted"],
        }
        out["at_objects"] = dict(sorted(book.at_objects.items()))
        return out


def install_link_security(world: Any, scenario: Any, config: Any, seeds: np.random.SeedSequence) -> LinkGuard | None:
    """Give the world's nodes their link-layer security and add the attacker; None if neither is configured.

    ``seeds`` gives the attacker's random stream (one more child, spawned only with ``[attack]``).
    """
    sec = config.security if config.security is not None and config.security.enabled else None
    attack = config.attack if config.attack is not None and config.attack.any else None
    if sec is None and attack is None:
        return None
    book = AttackBook() if attack is not None else None
    robot = world.robot
    nodes: list[Any] = []
    if sec is not None:
        level = SecurityLevel(sec.level)
        robot_mac = scenario.robot.mac

        def robot_lookup(short: int) -> int | None:
            e = robot.entry_by_addr(short)
            return e.mac if e is not None else None

        for m in world.motes:
            m.radio.security = LinkSecurity(sec.key, m.obj.mac, level, key_index=sec.key_index,
                                            lookup={ROBOT_SHORT_ADDR: robot_mac}.get)
        robot.radio.security = LinkSecurity(sec.key, robot_mac, level, key_index=sec.key_index, lookup=robot_lookup)
    else:
        for m in world.motes:
            m.radio.security = LinkTap()
        robot.radio.security = LinkTap()
    nodes = [m.radio.security for m in world.motes] + [robot.radio.security]
    attacker = None
    if book is not None:
        robot.radio.security.listener = book.robot_listener
        for m in world.motes:
            m.radio.security.listener = book.object_listener
        book.real_macs = {m.obj.mac for m in world.motes}
        (s_attack,) = seeds.spawn(1)
        rb = scenario.robot
        xy = attack.position if attack.position is not None else (rb.start[0] + 1.0, rb.start[1])
        pos = np.array([float(xy[0]), float(xy[1]), rb.antenna_height_m], float)
        overhead = int(robot.radio.security.overhead_bytes)
        attacker = Attacker(world.env, world.medium, pos, attack, book, np.random.default_rng(s_attack),
                            level=SecurityLevel(sec.level) if sec is not None else None,
                            key_index=sec.key_index if sec is not None else 1,
                            discovery_channel=config.protocol.discovery.channel, overhead_bytes=overhead,
                            fragment_bytes=secured_fragment_bytes(config.protocol.transfer.fragment_bytes, overhead))
        _watch_transfers(robot, book)
    return LinkGuard(sec if sec is not None else config.security, attack, nodes, robot.radio.security, attacker, book)


def _watch_transfers(robot: Any, book: AttackBook) -> None:
    """Count the transfers whose result is a forged cloud (the robot's own fetch_cloud, wrapped)."""
    fetch = robot.fetch_cloud

    def watched(mac: int, deadline_s: float) -> Generator[simpy.Event, Any, Any]:
        res = yield from fetch(mac, deadline_s)
        if res.ok and res.data in book.forged_clouds:
            book.forged_taken += 1
        return res

    robot.fetch_cloud = watched

