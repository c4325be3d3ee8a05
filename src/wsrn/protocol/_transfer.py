"""Descriptor cloud transfer over the radio: DESCRIPTOR_REQUEST / DESCRIPTOR_DATA (paper §4).

Near the target the robot sends a **Descriptor Request**; the object's mote replies with packets
carrying its descriptors (§4). The cloud (≈ 540 × 128 B ≈ 70 kB) is **opaque bytes** here: this
module never looks inside it (the vision layer encodes and decodes it).

Messages (byte layouts in ``docs/protocol.md`` §7):

=====================  =================================  ===================================
message                source                             destination
=====================  =================================  ===================================
DESCRIPTOR_REQUEST     robot short 0x0000                 object's extended MAC, or its
                                                          Temporary Address (short) when Active
DESCRIPTOR_DATA        object's extended MAC              robot short 0x0000
=====================  =================================  ===================================

* A :class:`DescriptorRequest` names the wanted fragments: a bitmap starting at fragment
  ``first``, plus, with ``tail``, every fragment after the bitmap ("everything" is ``first=0``,
  an empty bitmap and ``tail``).
* The reply is a **burst** of DESCRIPTOR_DATA frames in increasing fragment order. Fragment 0 is
  the :class:`DescriptorHeader` (total length, fragment count, fragment size, CRC-32 of the
  whole cloud); fragments ``1..N`` are :class:`DescriptorData` chunks, chunk ``i`` holding bytes
  ``(i - 1) * S`` to ``i * S`` of the cloud. Every frame says how many frames of the burst
  follow it (``left``), so the robot knows when the burst ends even when it loses its last
  frames; the MAC frame-pending bit is set on every frame but the last.
* The mote sends the burst after **one** CSMA-CA channel access, the frames separated by the
  802.15.4 inter-frame spacing (LIFS 640 µs after frames longer than 18 bytes, SIFS 192 µs
  otherwise): see ``docs/protocol.md`` §7 for why.
* Selective repeat: when a burst is over, the robot asks again for the fragments it misses
  only, until the cloud is complete and its CRC-32 matches, or the deadline passes.

Mote side: :class:`CloudServer` (used by :class:`~wsrn.protocol._mote.SmartObjectMote`). Robot
side: :func:`fetch_cloud` (called as :meth:`RobotNode.fetch_cloud
<wsrn.protocol._robot.RobotNode.fetch_cloud>`).
"""

from __future__ import annotations

import functools
import math
import struct
import zlib
from collections import deque
from collections.abc import Callable, Generator, Iterable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import simpy

from wsrn.errors import DecodeError, ProtocolError, RadioError
from wsrn.protocol._messages import (
    MSG_FORMAT_VERSION,
    ROBOT_SHORT_ADDR,
    WSRN_PAN_ID,
    Hello,
    MsgType,
    _check_int,
    encode_message,
    max_payload_bytes,
)
from wsrn.radio._frames import (
    BROADCAST_SHORT,
    BYTE_S,
    MAC_FCS_BYTES,
    MAX_MPDU_BYTES,
    PHY_HEADER_BYTES,
    AddrMode,
    MacFrame,
    airtime_s,
    encode_frame,
    mac_header_bytes,
)
from wsrn.radio._medium import SYMBOL_S, TURNAROUND_S, csma_ca_send

if TYPE_CHECKING:
    from wsrn.protocol._messages import _Reader
    from wsrn.protocol._mote import SmartObjectMote
    from wsrn.protocol._robot import RobotNode

__all__ = [
    "DATA_MAC_HEADER_BYTES",
    "DESCRIPTOR_CHUNK_MAX_BYTES",
    "DescriptorData",
    "DescriptorHeader",
    "DescriptorRequest",
    "LIFS_S",
    "MAX_FRAGMENT_BYTES",
    "MAX_FRAGMENTS",
    "MAX_SIFS_FRAME_BYTES",
    "REQUEST_MAC_HEADER_BYTES",
    "SIFS_S",
    "CloudServer",
    "TransferMessage",
    "TransferResult",
    "cloud_crc32",
    "cloud_fragments",
    "data_frame",
    "fetch_cloud",
    "ifs_after_s",
    "link_limit_s",
    "max_request_bitmap_bytes",
    "request_frame",
    "secured_fragment_bytes",
]

#: macSIFSPeriod: 12 symbols, the spacing after a frame of at most aMaxSIFSFrameSize bytes.
SIFS_S = 12 * SYMBOL_S
#: macLIFSPeriod: 40 symbols, the spacing after a longer frame.
LIFS_S = 40 * SYMBOL_S
#: aMaxSIFSFrameSize: an MPDU of at most this many bytes may be followed by SIFS only.
MAX_SIFS_FRAME_BYTES = 18

REQUEST_MAC_HEADER_BYTES = mac_header_bytes(AddrMode.EXTENDED, AddrMode.SHORT, True)
"""MAC header of a DESCRIPTOR_REQUEST to an extended MAC: 15 bytes (a Temporary Address: 9)."""
DATA_MAC_HEADER_BYTES = mac_header_bytes(AddrMode.SHORT, AddrMode.EXTENDED, True)
"""MAC header of a DESCRIPTOR_DATA frame: 15 bytes (object's extended MAC → robot short)."""

_REQUEST_FIXED_BYTES = 1 + 1 + 2 + 1  # type, flags, first, bitmap length
_DATA_FIXED_BYTES = 1 + 2 + 2  # type, index, left
_HEADER_BODY_BYTES = 4 + 2 + 1 + 4  # total, fragments, fragment_bytes, crc32
_REQUEST_FLAG_TAIL = 0x01

DESCRIPTOR_CHUNK_MAX_BYTES = max_payload_bytes(mac_header_bytes(AddrMode.SHORT, AddrMode.SHORT, True)) - (
    _DATA_FIXED_BYTES
)
"""Largest chunk a DESCRIPTOR_DATA message can carry (111 B, with the shortest 9-byte header)."""
MAX_FRAGMENT_BYTES = max_payload_bytes(DATA_MAC_HEADER_BYTES) - _DATA_FIXED_BYTES
"""Largest chunk of a DESCRIPTOR_DATA frame as wsrn sends it (105 B: the MPDU is then 127 B)."""
MAX_FRAGMENTS = 0xFFFF
"""Most data fragments a cloud can have (u16 index; the header is fragment 0)."""

_U8_MAX = 0xFF
_U16_MAX = 0xFFFF
_U32_MAX = 0xFFFF_FFFF


def _check_bytes(obj: object, name: str, lo: int, hi: int) -> bytes:
    value = getattr(obj, name)
    if isinstance(value, bytearray | memoryview):
        value = bytes(value)
        object.__setattr__(obj, name, value)
    cls = type(obj).__name__
    if not isinstance(value, bytes):
        raise RadioError(f"{cls}.{name}: must be bytes, got {type(value).__name__}")
    if not lo <= len(value) <= hi:
        raise RadioError(f"{cls}.{name}: {len(value)} bytes, must be {lo}..{hi}")
    return value


# -- messages ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class DescriptorRequest:
    """DESCRIPTOR_REQUEST: the robot asks the object's mote for fragments of its cloud (§4).

    Fragment ``first + k`` is wanted when bit ``k`` of ``bitmap`` is set (bit ``k % 8`` of
    byte ``k // 8``, least significant bit first); with ``tail``, every fragment from
    ``first + 8 * len(bitmap)`` on is wanted too. Fragment 0 is the header.

    Parameters
    ----------
    first : int
        Fragment number of bitmap bit 0, 0..65535.
    bitmap : bytes
        0..255 bytes (a frame fits fewer: :func:`max_request_bitmap_bytes`).
    tail : bool
        Also every fragment after the bitmap.

    Raises
    ------
    RadioError
        A field out of range, or a request that wants nothing (no bit set and no tail).
    """

    first: int = 0
    bitmap: bytes = b""
    tail: bool = True

    def __post_init__(self) -> None:
        _check_int("DescriptorRequest", "first", self.first, 0, _U16_MAX)
        bitmap = _check_bytes(self, "bitmap", 0, _U8_MAX)
        if not isinstance(self.tail, bool):
            raise RadioError(f"DescriptorRequest.tail: must be a bool, got {self.tail!r}")
        if not self.tail and not any(bitmap):
            raise RadioError("DescriptorRequest: wants no fragment (empty bitmap and no tail)")

    @classmethod
    def everything(cls) -> DescriptorRequest:
        """The header and every data fragment."""
        return cls(first=0, bitmap=b"", tail=True)

    @classmethod
    def for_missing(
        cls,
        missing: Iterable[int],
        tail_from: int | None = None,
        max_bitmap_bytes: int = _U8_MAX,
    ) -> DescriptorRequest:
        """The smallest request for ``missing`` fragments (and every one from ``tail_from`` on).

        Parameters
        ----------
        missing : iterable of int
            Wanted fragment numbers (0 is the header).
        tail_from : int, optional
            Every fragment from this one on is wanted too (the robot does not know yet how
            many there are).
        max_bitmap_bytes : int
            Longest bitmap that fits the frame. Wanted fragments beyond it are asked for with
            ``tail`` (possibly with fragments already received: the next request trims them).

        Returns
        -------
        DescriptorRequest
        """
        wanted = sorted(set(missing))
        if tail_from is not None and (not wanted or wanted[-1] < tail_from):
            wanted.append(tail_from)
        if not wanted:
            raise RadioError("DescriptorRequest.for_missing: nothing is missing")
        first = wanted[0]
        if not 0 <= first <= _U16_MAX:
            raise RadioError(f"DescriptorRequest.for_missing: fragment {first} out of 0..65535")
        n_bytes = min(max_bitmap_bytes, _U8_MAX, (wanted[-1] - first) // 8 + 1)
        end = first + 8 * n_bytes
        bits = bytearray(n_bytes)
        wanted_set = set(wanted)
        for k in range(8 * n_bytes):
            i = first + k
            if i in wanted_set or (tail_from is not None and i >= tail_from):
                bits[k // 8] |= 1 << (k % 8)
        tail = tail_from is not None or wanted[-1] >= end
        return cls(first=first, bitmap=bytes(bits), tail=tail)

    def wants(self, index: int) -> bool:
        """Whether fragment ``index`` is asked for."""
        k = index - self.first
        if k < 0:
            return False
        if k < 8 * len(self.bitmap):
            return bool(self.bitmap[k // 8] >> (k % 8) & 1)
        return self.tail

    def indices(self, n_fragments: int) -> list[int]:
        """Wanted fragments of a cloud of ``n_fragments`` data fragments, header 0 included, sorted."""
        last = n_fragments  # fragments 0..N
        out = [
            self.first + k
            for k in range(8 * len(self.bitmap))
            if self.first + k <= last and self.bitmap[k // 8] >> (k % 8) & 1
        ]
        if self.tail:
            out.extend(range(max(self.first + 8 * len(self.bitmap), 0), last + 1))
        return out


@dataclass(frozen=True)
class DescriptorHeader:
    """DESCRIPTOR_DATA fragment 0: what the cloud is, so that the robot can check it.

    Parameters
    ----------
    total_bytes : int
        Length of the cloud, 0..2**32-1.
    fragments : int
        Number of data fragments ``N``, 0..65535: ``ceil(total_bytes / fragment_bytes)``.
    fragment_bytes : int
        Chunk size ``S`` of every data fragment but the last, 1..111.
    crc32 : int
        CRC-32 (ISO-HDLC, as :func:`zlib.crc32`) of the whole cloud, stored with it when the
        mote was provisioned.
    left : int
        Frames of this burst after this one, 0..65535.
    """

    total_bytes: int
    fragments: int
    fragment_bytes: int
    crc32: int
    left: int = 0

    def __post_init__(self) -> None:
        _check_int("DescriptorHeader", "total_bytes", self.total_bytes, 0, _U32_MAX)
        _check_int("DescriptorHeader", "fragments", self.fragments, 0, MAX_FRAGMENTS)
        _check_int("DescriptorHeader", "fragment_bytes", self.fragment_bytes, 1, DESCRIPTOR_CHUNK_MAX_BYTES)
        _check_int("DescriptorHeader", "crc32", self.crc32, 0, _U32_MAX)
        _check_int("DescriptorHeader", "left", self.left, 0, _U16_MAX)
        expected = -(-self.total_bytes // self.fragment_bytes)
        if self.fragments != expected:
            raise RadioError(
                f"DescriptorHeader.fragments: {self.total_bytes} bytes in chunks of {self.fragment_bytes} "
                f"make {expected} fragments, got {self.fragments}"
            )

    @property
    def index(self) -> int:
        """Fragment number of the header: 0."""
        return 0

    def chunk_bytes(self, index: int) -> int:
        """Expected length of data fragment ``index`` (1..N)."""
        if not 1 <= index <= self.fragments:
            raise RadioError(f"fragment {index} is not in 1..{self.fragments}")
        if index < self.fragments:
            return self.fragment_bytes
        return self.total_bytes - (self.fragments - 1) * self.fragment_bytes


@dataclass(frozen=True)
class DescriptorData:
    """DESCRIPTOR_DATA fragment ``index >= 1``: one chunk of the cloud.

    Parameters
    ----------
    index : int
        Fragment number, 1..65535; it holds cloud bytes ``(index - 1) * S .. index * S``.
    chunk : bytes
        1..111 bytes (a frame from an extended MAC fits 105: :data:`MAX_FRAGMENT_BYTES`).
    left : int
        Frames of this burst after this one, 0..65535.
    """

    index: int
    chunk: bytes
    left: int = 0

    def __post_init__(self) -> None:
        _check_int("DescriptorData", "index", self.index, 1, MAX_FRAGMENTS)
        _check_bytes(self, "chunk", 1, DESCRIPTOR_CHUNK_MAX_BYTES)
        _check_int("DescriptorData", "left", self.left, 0, _U16_MAX)


TransferMessage = DescriptorRequest | DescriptorHeader | DescriptorData
"""Any message of the descriptor transfer."""

_TRANSFER_TYPES = (DescriptorRequest, DescriptorHeader, DescriptorData)


def _type_byte(t: MsgType) -> bytes:
    return bytes([(MSG_FORMAT_VERSION << 4) | int(t)])


def encode_transfer(msg: TransferMessage) -> bytes:
    """Encode a transfer message into a data-frame payload (called by ``encode_message``)."""
    if isinstance(msg, DescriptorRequest):
        flags = _REQUEST_FLAG_TAIL if msg.tail else 0
        return (
            _type_byte(MsgType.DESCRIPTOR_REQUEST)
            + struct.pack("<BHB", flags, msg.first, len(msg.bitmap))
            + msg.bitmap
        )
    if isinstance(msg, DescriptorHeader):
        return _type_byte(MsgType.DESCRIPTOR_DATA) + struct.pack(
            "<HHIHBI", 0, msg.left, msg.total_bytes, msg.fragments, msg.fragment_bytes, msg.crc32
        )
    if isinstance(msg, DescriptorData):
        return _type_byte(MsgType.DESCRIPTOR_DATA) + struct.pack("<HH", msg.index, msg.left) + msg.chunk
    raise RadioError(f"not a transfer message: {type(msg).__name__}")


def decode_transfer(mtype: MsgType, r: _Reader) -> TransferMessage:
    """Decode the rest of a transfer payload (called by ``decode_message``; byte 0 is read).

    Raises
    ------
    DecodeError
        Truncated field, trailing bytes, reserved flag bits; out-of-range values raise
        :class:`RadioError`, which ``decode_message`` turns into :class:`DecodeError`.
    """
    if mtype == MsgType.DESCRIPTOR_REQUEST:
        flags, first, n = r.unpack("BHB", "flags/first/bitmap length")
        if flags & ~_REQUEST_FLAG_TAIL:
            raise DecodeError(f"DESCRIPTOR_REQUEST: reserved flag bits set: 0x{flags:02X}")
        bitmap = r.take(n, "bitmap")
        r.end()
        return DescriptorRequest(first=first, bitmap=bitmap, tail=bool(flags & _REQUEST_FLAG_TAIL))
    if mtype == MsgType.DESCRIPTOR_DATA:
        index, left = r.unpack("HH", "index/left")
        if index == 0:
            total, fragments, fragment_bytes, crc = r.unpack("IHBI", "total_bytes/fragments/fragment_bytes/crc32")
            r.end()
            return DescriptorHeader(total, fragments, fragment_bytes, crc, left)
        chunk = r.data[r.pos :]
        r.pos = len(r.data)
        if not chunk:
            raise DecodeError(f"DESCRIPTOR_DATA: fragment {index} carries no bytes")
        return DescriptorData(index=index, chunk=chunk, left=left)
    raise DecodeError(f"not a transfer message type: {mtype!r}")


def transfer_addressing(frame: MacFrame, msg: TransferMessage) -> tuple[bool, str]:
    """Whether ``frame``'s addressing follows the convention for ``msg``, and the rule."""
    short, ext = AddrMode.SHORT, AddrMode.EXTENDED
    if isinstance(msg, DescriptorRequest):
        ok = frame.src_mode == short and (
            frame.dst_mode == ext or (frame.dst_mode == short and frame.dst != BROADCAST_SHORT)
        )
        return ok, "short source → extended or short unicast destination"
    ok = frame.src_mode == ext and frame.dst_mode == short and frame.dst != BROADCAST_SHORT
    return ok, "extended source → short unicast destination"


def link_overhead_bytes(radio: Any) -> int:
    """Bytes the radio's link-layer security adds to every frame (aux header + MIC), 0 without."""
    sec = getattr(radio, "security", None)
    return int(sec.overhead_bytes) if sec is not None else 0


def secured_fragment_bytes(fragment_bytes: int, overhead_bytes: int) -> int:
    """The chunk size actually sent: ``fragment_bytes``, at most what a 127-byte MPDU leaves
    once security adds ``overhead_bytes`` (105 - 10 = 95 with ENC-MIC-32, 83 with a 16-byte MIC)."""
    return max(1, min(int(fragment_bytes), MAX_FRAGMENT_BYTES - int(overhead_bytes)))


def max_request_bitmap_bytes(mac_header_bytes: int = REQUEST_MAC_HEADER_BYTES) -> int:
    """Longest bitmap a DESCRIPTOR_REQUEST frame can carry (105 bytes = 840 fragments to a MAC)."""
    return max(0, min(max_payload_bytes(mac_header_bytes) - _REQUEST_FIXED_BYTES, _U8_MAX))


def request_frame(
    seq: int, dst: int, request: DescriptorRequest, dst_mode: AddrMode = AddrMode.EXTENDED
) -> MacFrame:
    """DESCRIPTOR_REQUEST data frame: robot short 0x0000 → the object's MAC (or Temporary Address).

    Parameters
    ----------
    seq : int
        MAC sequence number, 0..255.
    dst : int
        The object's 64-bit MAC, or its Temporary Address with ``dst_mode=AddrMode.SHORT``.
    request : DescriptorRequest
    dst_mode : AddrMode
        EXTENDED (default) or SHORT.

    Returns
    -------
    MacFrame
        Encoding it raises :class:`RadioError` if the bitmap exceeds
        :func:`max_request_bitmap_bytes`.
    """
    return MacFrame.data(
        seq, WSRN_PAN_ID, ROBOT_SHORT_ADDR, AddrMode.SHORT, dst, dst_mode, encode_message(request)
    )


def data_frame(seq: int, src_mac: int, msg: DescriptorHeader | DescriptorData, pending: bool = False) -> MacFrame:
    """DESCRIPTOR_DATA data frame: the object's extended MAC → robot short 0x0000.

    Parameters
    ----------
    seq : int
        MAC sequence number, 0..255.
    src_mac : int
        The sender's 64-bit MAC.
    msg : DescriptorHeader or DescriptorData
    pending : bool
        MAC frame-pending bit: more frames of the burst follow.

    Returns
    -------
    MacFrame
    """
    frame = MacFrame.data(
        seq, WSRN_PAN_ID, src_mac, AddrMode.EXTENDED, ROBOT_SHORT_ADDR, AddrMode.SHORT, encode_message(msg)
    )
    return replace(frame, frame_pending=True) if pending else frame


# -- the cloud as fragments -------------------------------------------------------------------


def cloud_crc32(cloud: bytes) -> int:
    """CRC-32 of a cloud (ISO-HDLC: :func:`zlib.crc32`), as the header carries it."""
    return zlib.crc32(cloud) & _U32_MAX


def cloud_fragments(
    cloud: bytes, fragment_bytes: int, crc32: int | None = None
) -> tuple[DescriptorHeader, list[bytes]]:
    """Split ``cloud`` into its header and data chunks (chunk ``i`` at list position ``i - 1``).

    Parameters
    ----------
    cloud : bytes
    fragment_bytes : int
        Chunk size, 1..111.
    crc32 : int, optional
        The CRC-32 to announce (the one stored with the cloud); computed when omitted.

    Raises
    ------
    ProtocolError
        The cloud needs more than 65535 fragments of that size.
    """
    n = -(-len(cloud) // fragment_bytes)
    if n > MAX_FRAGMENTS:
        raise ProtocolError(
            f"a cloud of {len(cloud)} bytes needs {n} fragments of {fragment_bytes} bytes, "
            f"at most {MAX_FRAGMENTS}: raise transfer.fragment_bytes"
        )
    header = DescriptorHeader(len(cloud), n, fragment_bytes, cloud_crc32(cloud) if crc32 is None else crc32)
    chunks = [cloud[k * fragment_bytes : (k + 1) * fragment_bytes] for k in range(n)]
    return header, chunks


def ifs_after_s(mpdu_len: int) -> float:
    """Inter-frame spacing after an MPDU of ``mpdu_len`` bytes: SIFS up to 18 bytes, else LIFS."""
    return SIFS_S if mpdu_len <= MAX_SIFS_FRAME_BYTES else LIFS_S


def link_limit_s(n_bytes: int, mac_header: int = mac_header_bytes(AddrMode.SHORT, AddrMode.SHORT, True)) -> float:
    """The link's physical limit: least air time to carry ``n_bytes`` in 802.15.4 frames.

    Full 127-byte MPDUs with the shortest wsrn MAC header (9 bytes) and no payload header of
    our own, each with its 6-byte PHY header and 2-byte FCS, separated by LIFS, after one
    RX→TX turnaround: ``ceil(n / 116)`` frames for 116 payload bytes each.

    Parameters
    ----------
    n_bytes : int
        Bytes to carry.
    mac_header : int
        MAC header length assumed (9 by default).

    Returns
    -------
    float
        Seconds (2.955 s for 70 000 bytes).
    """
    per_frame = MAX_MPDU_BYTES - mac_header - MAC_FCS_BYTES
    n = max(1, -(-n_bytes // per_frame))
    on_air = n_bytes + n * (PHY_HEADER_BYTES + mac_header + MAC_FCS_BYTES)
    return TURNAROUND_S + on_air * BYTE_S + (n - 1) * LIFS_S


# -- mote side --------------------------------------------------------------------------------


class CloudServer:
    """The object's side of the transfer: serves DESCRIPTOR_REQUESTs from the mote's cloud.

    A request sets the queue of fragments to send (it replaces what is left of a burst in
    progress); the burst goes out after one CSMA-CA access, frame after frame separated by
    :func:`ifs_after_s`. While :attr:`busy`, the mote keeps its radio on whatever its state
    timers say; at the end it calls the mote's ``_transfer_done``.

    Parameters
    ----------
    mote : SmartObjectMote
        Its ``cloud``, ``cloud_crc32``, ``params.transfer.fragment_bytes``, radio and rng.
    """

    def __init__(self, mote: SmartObjectMote) -> None:
        self.mote = mote
        self.queue: deque[int] = deque()
        self.busy = False
        self.requests = 0
        self.bursts = 0
        self.frames_sent = 0
        self._last_len = 0
        self._header: DescriptorHeader | None = None
        self._chunks: list[bytes] = []

    def on_request(self, request: DescriptorRequest) -> None:
        """Queue the fragments ``request`` wants and start a burst if none is running."""
        m = self.mote
        cloud = m.cloud
        if cloud is None:
            return
        self.requests += 1
        size = secured_fragment_bytes(m.params.transfer.fragment_bytes, link_overhead_bytes(m.radio))
        self._header, self._chunks = cloud_fragments(cloud, size, m.cloud_crc32)
        wanted = request.indices(self._header.fragments)
        if not wanted:
            return
        self.queue = deque(wanted)
        if not self.busy:
            self.busy = True
            m.env.process(self._burst())

    def _next_mpdu(self) -> bytes:
        m = self.mote
        index = self.queue.popleft()
        left = len(self.queue)
        assert self._header is not None
        msg: DescriptorHeader | DescriptorData
        if index == 0:
            msg = replace(self._header, left=left)
        else:
            msg = DescriptorData(index=index, chunk=self._chunks[index - 1], left=left)
        mpdu = encode_frame(data_frame(m._next_seq(), m.obj.mac, msg, pending=left > 0))
        self._last_len = len(mpdu)
        self.frames_sent += 1
        return mpdu

    def _burst(self) -> Generator[simpy.Event, Any, None]:
        from wsrn.protocol._mote import MoteState

        m = self.mote
        env = m.env
        from_active = m.state is MoteState.ACTIVE
        self.bursts += 1

        def may_send() -> bool:
            return bool(self.queue) and m.radio.is_on and not (from_active and m.state is not MoteState.ACTIVE)

        req = m.tx_lock.request()
        try:
            yield req  # after a HELLO still contending for the channel, if any
            if may_send():
                sent = yield from csma_ca_send(m.radio, self._next_mpdu, m.rng, m.params.discovery.csma)
                while sent and self.queue:
                    yield env.timeout(ifs_after_s(self._last_len))
                    if not may_send():
                        break
                    yield from m.radio.transmit(self._next_mpdu)
        finally:
            m.tx_lock.release(req)
            self.busy = False
            self.queue.clear()
            m._transfer_done()


# -- robot side -------------------------------------------------------------------------------


@dataclass(frozen=True)
class TransferResult:
    """What :meth:`RobotNode.fetch_cloud <wsrn.protocol._robot.RobotNode.fetch_cloud>` got.

    Parameters
    ----------
    ok : bool
        The whole cloud arrived and its CRC-32 matches the header's.
    data : bytes or None
        The cloud when ``ok``, else None.
    reason : str
        ``"ok"``; ``"crc"`` (reassembled, but the CRC-32 differs: the stored cloud is
        damaged); ``"timeout"`` (the deadline passed, the object had answered);
        ``"no-hello"`` (the deadline passed and nothing at all was heard from the object:
        no HELLO, no fragment); ``"max-requests"`` (``TransferParams.max_requests`` sent).
    start_s, end_s : float
        Simulated time of the call and of the result.
    fragments : int
        Data fragments of the cloud (0 if the header never arrived).
    frames_received : int
        DESCRIPTOR_DATA frames received from the object, duplicates included.
    requests_sent : int
        DESCRIPTOR_REQUEST frames put on air.
    bytes : int
        Distinct cloud bytes received (``len(data)`` when ``ok``).
    """

    ok: bool
    data: bytes | None
    reason: str
    start_s: float
    end_s: float
    fragments: int
    frames_received: int
    requests_sent: int
    bytes: int

    @property
    def duration_s(self) -> float:
        """``end_s - start_s``."""
        return self.end_s - self.start_s


#: Upper bound of the time one more frame of a burst takes: a full frame and LIFS.
_BURST_FRAME_S = airtime_s(MAX_MPDU_BYTES) + LIFS_S


class _CloudFetch:
    """Reassembly state of one transfer on the robot; fed by the robot's frame handler."""

    def __init__(self, env: simpy.Environment, mac: int, guard_s: float) -> None:
        self.env = env
        self.mac = mac
        self.guard_s = guard_s
        self.header: DescriptorHeader | None = None
        self.chunks: dict[int, bytes] = {}
        self.frames = 0
        self.heard = False  # a fragment since the last request
        self.hello = False  # a HELLO since the last request
        self.ever_heard = False
        self.last_heard = -math.inf  # end of the last frame heard from the object
        self.burst_end = -math.inf
        self.kick = env.event()

    def _wake(self) -> None:
        if not self.kick.triggered:
            self.kick.succeed()

    def on_frame(self, frame: MacFrame, msg: object, t_end: float) -> None:
        if frame.src_mode is not AddrMode.EXTENDED or frame.src != self.mac:
            return
        if isinstance(msg, Hello):
            self.hello = self.ever_heard = True
            self._wake()
            return
        if not isinstance(msg, DescriptorHeader | DescriptorData):
            return
        self.last_heard = t_end
        self.frames += 1
        self.heard = self.ever_heard = True
        self.burst_end = t_end + msg.left * _BURST_FRAME_S + self.guard_s
        if isinstance(msg, DescriptorHeader):
            h = replace(msg, left=0)
            if self.header != h:
                self.header = h
                self.chunks = {i: c for i, c in self.chunks.items() if self._fits(i, c)}
        elif self.header is None or self._fits(msg.index, msg.chunk):
            self.chunks[msg.index] = msg.chunk
        self._wake()

    def _fits(self, index: int, chunk: bytes) -> bool:
        h = self.header
        assert h is not None
        return 1 <= index <= h.fragments and len(chunk) == h.chunk_bytes(index)

    def burst_moved(self, frames_seen: int) -> bool:
        """A frame arrived since ``frames_seen`` were counted, or the cloud is complete."""
        return self.frames != frames_seen or self.complete()

    def complete(self) -> bool:
        return self.header is not None and len(self.chunks) == self.header.fragments

    def assemble(self) -> bytes:
        assert self.header is not None
        return b"".join(self.chunks[i] for i in range(1, self.header.fragments + 1))

    def received_bytes(self) -> int:
        return sum(len(c) for c in self.chunks.values())

    def next_request(self, max_bitmap_bytes: int) -> DescriptorRequest:
        if self.header is None:
            if not self.chunks:
                return DescriptorRequest.everything()
            hi = max(self.chunks)
            missing = [0] + [i for i in range(1, hi) if i not in self.chunks]
            return DescriptorRequest.for_missing(missing, tail_from=hi + 1, max_bitmap_bytes=max_bitmap_bytes)
        missing = [i for i in range(1, self.header.fragments + 1) if i not in self.chunks]
        return DescriptorRequest.for_missing(missing, max_bitmap_bytes=max_bitmap_bytes)

    def wait(self, until: float, done: Callable[[], bool]) -> Generator[simpy.Event, Any, None]:
        """Wait until ``done()`` or simulated time ``until``, re-checking at every frame."""
        env = self.env
        while not done() and env.now < until:
            self.kick = env.event()
            yield env.timeout(until - env.now) | self.kick


def fetch_cloud(robot: RobotNode, mac: int, deadline_s: float) -> Generator[simpy.Event, Any, TransferResult]:
    """Fetch the descriptor cloud of the object with MAC ``mac`` (the robot's side, §4).

    1. Send a DESCRIPTOR_REQUEST to ``mac`` (CSMA-CA) and wait ``request_timeout_s`` for the
       first DESCRIPTOR_DATA frame. An Active object answers at once; a Quiet one answers
       only during an ON phase, so any HELLO heard from ``mac`` is answered at once with the
       request (inside its ``Tlisten``). An unanswered request is repeated after
       ``request_timeout_s`` while the object still listens after its last burst (``linger_s``
       after its last frame heard) and ``immediate_retries`` more times, then at intervals that
       double up to ``max_retry_interval_s``.
    2. Follow the burst to its end (each frame says how many follow), keeping the fragments.
    3. Ask for the missing fragments only (selective repeat) until the cloud is complete;
       check its length and CRC-32 against the header.

    Parameters
    ----------
    robot : RobotNode
    mac : int
        The object's 64-bit MAC (from its HELLO).
    deadline_s : float
        Simulated time at which to give up.

    Returns
    -------
    TransferResult
        Its ``end_s`` is at most one channel access past ``deadline_s``.

    Raises
    ------
    ProtocolError
        Another transfer of this robot is in progress.
    """
    env, tp = robot.env, robot.params.transfer
    if robot._cloud_fetch is not None:
        raise ProtocolError(
            f"fetch_cloud: a transfer from {robot._cloud_fetch.mac:016x} is in progress; one at a time"
        )
    s = _CloudFetch(env, mac, tp.burst_guard_s)
    robot._cloud_fetch = s
    start = env.now
    requests = 0
    interval = tp.request_timeout_s
    unanswered = 0
    data: bytes | None = None
    bitmap_bytes = max_request_bitmap_bytes(REQUEST_MAC_HEADER_BYTES + link_overhead_bytes(robot.radio))
    try:
        while True:
            if s.complete():
                blob = s.assemble()
                assert s.header is not None
                if cloud_crc32(blob) == s.header.crc32:
                    reason, data = "ok", blob
                else:
                    reason = "crc"
                break
            if env.now >= deadline_s:
                reason = "timeout" if s.ever_heard else "no-hello"
                break
            if requests >= tp.max_requests:
                reason = "max-requests"
                break
            s.heard = s.hello = False
            mpdu = encode_frame(request_frame(robot._next_seq(), mac, s.next_request(bitmap_bytes)))
            with robot.tx_lock.request() as req:
                yield req
                sent = yield from csma_ca_send(robot.radio, mpdu, robot.rng, robot.params.discovery.csma)
            requests += int(sent)
            yield from s.wait(min(deadline_s, env.now + interval), lambda: s.heard or s.hello)
            if s.heard:
                unanswered, interval = 0, tp.request_timeout_s
                while not s.complete():
                    end = min(deadline_s, s.burst_end)
                    if env.now >= end:
                        break
                    yield from s.wait(end, functools.partial(s.burst_moved, s.frames))
            elif s.hello:
                interval = tp.request_timeout_s  # a Quiet object's ON phase: ask right now
            elif env.now < s.last_heard + tp.linger_s:
                interval = tp.request_timeout_s  # it still listens after its burst: ask again now
            else:
                unanswered += 1
                if unanswered >= tp.immediate_retries:
                    interval = min(2.0 * interval, tp.max_retry_interval_s)
    finally:
        robot._cloud_fetch = None
    return TransferResult(
        ok=data is not None,
        data=data,
        reason=reason,
        start_s=start,
        end_s=env.now,
        fragments=s.header.fragments if s.header is not None else 0,
        frames_received=s.frames,
        requests_sent=requests,
        bytes=len(data) if data is not None else s.received_bytes(),
    )
