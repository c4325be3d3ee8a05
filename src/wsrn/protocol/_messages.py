"""Discovery and RSSI-harvesting messages (paper §2, §3.1), carried in MAC data frames.

Every message payload starts with one byte: high nibble the format version
(:data:`MSG_FORMAT_VERSION` = 1), low nibble the :class:`MsgType`. All multi-byte fields are
little-endian. Byte layouts are tabulated in ``docs/protocol.md``.

Addressing convention (all frames are DATA frames in PAN :data:`WSRN_PAN_ID`, sent with PAN
ID compression, no acknowledgement request):

=============  ================================  ======================================
message        source                            destination
=============  ================================  ======================================
HELLO          object's extended (64-bit) MAC    broadcast short 0xFFFF
SYNC           robot short 0x0000                object's extended MAC
RSSI_GET       robot short 0x0000                broadcast short 0xFFFF
RSSI_REPORT    short = reporter's tmp_addr       broadcast short 0xFFFF
=============  ================================  ======================================

The HELLO carries no MAC: the object's MAC is the frame's extended source address.
"""

from __future__ import annotations

import functools
import struct
from dataclasses import dataclass
from enum import IntEnum

from wsrn.errors import DecodeError, RadioError
from wsrn.radio._frames import (
    BROADCAST_SHORT,
    MAC_FCS_BYTES,
    MAX_MPDU_BYTES,
    AddrMode,
    FrameType,
    MacFrame,
    _is_int,
    decode_frame,
    mac_header_bytes,
)
from wsrn.radio._frames import _check_int as _check_field

__all__ = [
    "decode_on_air",
    "CHANNEL_MAX",
    "CHANNEL_MIN",
    "GET_MAC_HEADER_BYTES",
    "HELLO_MAC_HEADER_BYTES",
    "HELLO_NAME_MAX_BYTES",
    "HELLO_PROFILE_MAX_BYTES",
    "HELLO_INFO_MAX_BYTES",
    "Hello",
    "MSG_FORMAT_VERSION",
    "Message",
    "MsgType",
    "REPORT_MAC_HEADER_BYTES",
    "ROBOT_SHORT_ADDR",
    "RSSI_MAX_DBM",
    "RSSI_MIN_DBM",
    "RSSI_NOT_HEARD_CODE",
    "RssiGet",
    "RssiReport",
    "SYNC_MAC_HEADER_BYTES",
    "Sync",
    "TMP_ADDR_MAX",
    "TMP_ADDR_MIN",
    "TMP_ADDR_WIDE_MAX",
    "MSG_FORMAT_WIDE",
    "WSRN_PAN_ID",
    "decode_message",
    "encode_message",
    "frame_message",
    "get_frame",
    "hello_frame",
    "max_get_order",
    "max_hello_info_bytes",
    "max_payload_bytes",
    "max_report_entries",
    "report_frame",
    "sync_frame",
]

MSG_FORMAT_VERSION = 1
WSRN_PAN_ID = 0x22A5
ROBOT_SHORT_ADDR = 0x0000
"""The robot's short address (Temporary Address 0)."""

TMP_ADDR_MIN = 1
TMP_ADDR_MAX = 254
"""Temporary Addresses of the narrow (format version 1, one byte) encoding; 0 is the robot,
255 is reserved."""
TMP_ADDR_WIDE_MAX = 0xFFFD
"""The largest Temporary Address: the 802.15.4 short address space, less 0xFFFE ("no short
address") and 0xFFFF (broadcast). Addresses above :data:`TMP_ADDR_MAX` (255 stays reserved)
travel in the wide encoding, format version :data:`MSG_FORMAT_WIDE` (two bytes each)."""
MSG_FORMAT_WIDE = 2
"""Format version of a SYNC, RSSI_GET or RSSI_REPORT whose Temporary Addresses are u16: used
only when one of them exceeds :data:`TMP_ADDR_MAX`, so a run that never hands out more than
254 addresses is byte for byte what it was."""

CHANNEL_MIN = 11
CHANNEL_MAX = 26
RSSI_MIN_DBM = -127
RSSI_MAX_DBM = 127
RSSI_NOT_HEARD_CODE = -128
"""On-air int8 code of a ``None`` RSSI entry (not heard)."""

HELLO_NAME_MAX_BYTES = 32
HELLO_PROFILE_MAX_BYTES = 32
HELLO_INFO_MAX_BYTES = 255

_U8_MAX = 0xFF
_U16_MAX = 0xFFFF
_U32_MAX = 0xFFFF_FFFF

HELLO_MAC_HEADER_BYTES = mac_header_bytes(AddrMode.SHORT, AddrMode.EXTENDED, True)
"""MAC header of a HELLO frame: 15 bytes (FCF, seq, dst PAN, dst short, src extended)."""
SYNC_MAC_HEADER_BYTES = mac_header_bytes(AddrMode.EXTENDED, AddrMode.SHORT, True)
"""MAC header of a SYNC frame: 15 bytes (FCF, seq, dst PAN, dst extended, src short)."""
GET_MAC_HEADER_BYTES = mac_header_bytes(AddrMode.SHORT, AddrMode.SHORT, True)
"""MAC header of an RSSI_GET frame: 9 bytes (FCF, seq, dst PAN, dst short, src short)."""
REPORT_MAC_HEADER_BYTES = GET_MAC_HEADER_BYTES
"""MAC header of an RSSI_REPORT frame: 9 bytes, same addressing as RSSI_GET."""

_HELLO_FIXED_BYTES = 1 + 1 + 6 + 1 + 1 + 1  # type, seq, size_mm, three length bytes
_GET_FIXED_BYTES = 1 + 2 + 1 + 4 + 1  # type, round, next_channel, slot_us, count
_REPORT_FIXED_BYTES = 1 + 1 + 2 + 1 + 1  # type, tmp_addr, round, next_channel, count


class MsgType(IntEnum):
    """Message type (low nibble of the first payload byte)."""

    HELLO = 1
    SYNC = 2
    RSSI_GET = 3
    RSSI_REPORT = 4
    # 5 is unassigned. The descriptor transfer (§4) lives in _transfer.py.
    DESCRIPTOR_REQUEST = 6
    DESCRIPTOR_DATA = 7


def _check_int(msg: str, name: str, value: object, lo: int, hi: int) -> None:
    _check_field(f"{msg}.{name}", value, lo, hi)


def _check_text(msg: str, name: str, value: object, max_bytes: int) -> None:
    if not isinstance(value, str):
        raise RadioError(f"{msg}.{name}: must be a str, got {type(value).__name__}")
    try:
        n = len(value.encode("utf-8"))
    except UnicodeEncodeError:
        raise RadioError(f"{msg}.{name}: not encodable as UTF-8: {value!r}") from None
    if n > max_bytes:
        raise RadioError(f"{msg}.{name}: {n} UTF-8 bytes, at most {max_bytes}: {value!r}")


def _check_tmp_addr(msg: str, name: str, value: object) -> None:
    if not _is_int(value):
        raise RadioError(f"{msg}.{name}: must be an integer, got {value!r}")
    if not (TMP_ADDR_MIN <= value <= TMP_ADDR_MAX or TMP_ADDR_MAX + 2 <= value <= TMP_ADDR_WIDE_MAX):  # type: ignore[operator]
        raise RadioError(f"{msg}.{name}: must be in {TMP_ADDR_MIN}..{TMP_ADDR_MAX} "
                         f"(or {TMP_ADDR_MAX + 2}..{TMP_ADDR_WIDE_MAX}, wide), got {value}")


def _wide(*addrs: int) -> bool:
    return any(a > TMP_ADDR_MAX for a in addrs)


def _as_tuple(obj: object, name: str, value: object) -> tuple[object, ...]:
    if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
        raise RadioError(f"{type(obj).__name__}.{name}: must be a sequence, got {value!r}")
    t = tuple(value)  # type: ignore[call-overload]
    object.__setattr__(obj, name, t)
    return t


@dataclass(frozen=True)
class Hello:
    """HELLO: a Quiet object's beacon at each ON phase (§2).

    Parameters
    ----------
    name : str
        Object name, at most 32 UTF-8 bytes.
    profile : str
        Object profile (class, e.g. ``"box"``), at most 32 UTF-8 bytes.
    size_mm : tuple of 3 int
        Bounding-box size (x, y, z) in millimetres, each 0..65535.
    info : bytes
        Other information, at most 255 bytes (a frame fits less:
        :func:`max_hello_info_bytes`).
    seq : int
        HELLO counter of the sender, 0..255 (wraps).
    """

    name: str
    profile: str
    size_mm: tuple[int, int, int]
    info: bytes = b""
    seq: int = 0

    def __post_init__(self) -> None:
        _check_text("Hello", "name", self.name, HELLO_NAME_MAX_BYTES)
        _check_text("Hello", "profile", self.profile, HELLO_PROFILE_MAX_BYTES)
        size = _as_tuple(self, "size_mm", self.size_mm)
        if len(size) != 3:
            raise RadioError(f"Hello.size_mm: must have 3 values, got {len(size)}")
        for i, v in enumerate(size):
            _check_int("Hello", f"size_mm[{i}]", v, 0, _U16_MAX)
        if isinstance(self.info, bytearray | memoryview):
            object.__setattr__(self, "info", bytes(self.info))
        if not isinstance(self.info, bytes):
            raise RadioError(f"Hello.info: must be bytes, got {type(self.info).__name__}")
        if len(self.info) > HELLO_INFO_MAX_BYTES:
            raise RadioError(
                f"Hello.info: {len(self.info)} bytes, at most {HELLO_INFO_MAX_BYTES}"
            )
        _check_int("Hello", "seq", self.seq, 0, _U8_MAX)


@dataclass(frozen=True)
class Sync:
    """SYNC: the robot's answer to a HELLO (§2).

    Parameters
    ----------
    tmp_addr : int
        Temporary Address assigned to the object, 1..254, or 256..65533 in the wide encoding
        (0 is the robot, 255 reserved).
    rendezvous_us : int
        Rendezvous Time RV in microseconds, 0..2**32-1: the interval from the end of this
        frame's reception to the object's Quiet→Active transition.
    """

    tmp_addr: int
    rendezvous_us: int

    def __post_init__(self) -> None:
        _check_tmp_addr("Sync", "tmp_addr", self.tmp_addr)
        _check_int("Sync", "rendezvous_us", self.rendezvous_us, 0, _U32_MAX)


@dataclass(frozen=True)
class RssiGet:
    """RSSI_GET: the robot's broadcast that opens a harvesting round (§3.1).

    Parameters
    ----------
    round : int
        Round number, 0..65535 (wraps).
    next_channel : int
        RF channel of the next round, 11..26.
    slot_us : int
        TDMA slot length in microseconds, 1..2**32-1. Slot ``k`` (0-based) is the k-th
        address of ``order``.
    order : tuple of int
        Temporary Addresses that must report, in transmission order: at least one, no
        duplicates, each 1..254 (or up to 65533: the wide encoding, u16 addresses).
    """

    round: int
    next_channel: int
    slot_us: int
    order: tuple[int, ...]

    def __post_init__(self) -> None:
        _check_int("RssiGet", "round", self.round, 0, _U16_MAX)
        _check_int("RssiGet", "next_channel", self.next_channel, CHANNEL_MIN, CHANNEL_MAX)
        _check_int("RssiGet", "slot_us", self.slot_us, 1, _U32_MAX)
        order = _as_tuple(self, "order", self.order)
        if not order:
            raise RadioError("RssiGet.order: must list at least one Temporary Address")
        for i, a in enumerate(order):
            _check_tmp_addr("RssiGet", f"order[{i}]", a)
        if len(set(order)) != len(order):
            dups = sorted({a for a in order if order.count(a) > 1})  # type: ignore[type-var]
            raise RadioError(f"RssiGet.order: duplicate Temporary Addresses {dups}")


@dataclass(frozen=True)
class RssiReport:
    """RSSI_REPORT: one node's report in its TDMA slot (§3.1).

    Parameters
    ----------
    tmp_addr : int
        The reporter's Temporary Address, 1..254 (or up to 65533: the wide encoding).
    round : int
        Round number the report belongs to, 0..65535.
    next_channel : int
        RF channel of the next round (echoed from RSSI_GET), 11..26.
    rssi_dbm : tuple of (int or None)
        Positional RSSI vector, 1..255 entries: entry 0 is the RSSI at which the reporter
        heard this round's RSSI_GET (the robot); entry ``i >= 1`` is the RSSI of the report
        sent in slot ``i - 1`` of the round, in the GET's order. ``None`` = not heard (the
        reporter's own slot and the slots after it are ``None`` or left out). Values
        -127..127 dBm.
    """

    tmp_addr: int
    round: int
    next_channel: int
    rssi_dbm: tuple[int | None, ...]

    def __post_init__(self) -> None:
        _check_tmp_addr("RssiReport", "tmp_addr", self.tmp_addr)
        _check_int("RssiReport", "round", self.round, 0, _U16_MAX)
        _check_int("RssiReport", "next_channel", self.next_channel, CHANNEL_MIN, CHANNEL_MAX)
        values = _as_tuple(self, "rssi_dbm", self.rssi_dbm)
        if not 1 <= len(values) <= _U8_MAX:
            raise RadioError(
                f"RssiReport.rssi_dbm: must have 1..{_U8_MAX} entries, got {len(values)}"
            )
        for i, v in enumerate(values):
            if v is not None:
                _check_int("RssiReport", f"rssi_dbm[{i}]", v, RSSI_MIN_DBM, RSSI_MAX_DBM)


Message = Hello | Sync | RssiGet | RssiReport
"""Any protocol message."""


def _type_byte(t: MsgType, wide: bool = False) -> bytes:
    return bytes([((MSG_FORMAT_WIDE if wide else MSG_FORMAT_VERSION) << 4) | int(t)])


def encode_message(msg: Message) -> bytes:
    """Encode a message into a data-frame payload.

    Parameters
    ----------
    msg : Hello, Sync, RssiGet or RssiReport

    Returns
    -------
    bytes

    Raises
    ------
    RadioError
        ``msg`` is not a message (its fields are validated when it is built).
    """
    if isinstance(msg, Hello):
        name = msg.name.encode("utf-8")
        profile = msg.profile.encode("utf-8")
        return b"".join(
            (
                _type_byte(MsgType.HELLO),
                struct.pack("<B3H", msg.seq, *msg.size_mm),
                bytes([len(name)]),
                name,
                bytes([len(profile)]),
                profile,
                bytes([len(msg.info)]),
                msg.info,
            )
        )
    if isinstance(msg, Sync):
        wide = _wide(msg.tmp_addr)
        return _type_byte(MsgType.SYNC, wide) + struct.pack("<HI" if wide else "<BI", msg.tmp_addr, msg.rendezvous_us)
    if isinstance(msg, RssiGet):
        wide = _wide(*msg.order)
        return (
            _type_byte(MsgType.RSSI_GET, wide)
            + struct.pack("<HBIB", msg.round, msg.next_channel, msg.slot_us, len(msg.order))
            + (struct.pack(f"<{len(msg.order)}H", *msg.order) if wide else bytes(msg.order))
        )
    if isinstance(msg, RssiReport):
        codes = [RSSI_NOT_HEARD_CODE if v is None else v for v in msg.rssi_dbm]
        wide = _wide(msg.tmp_addr)
        return (
            _type_byte(MsgType.RSSI_REPORT, wide)
            + struct.pack("<HHBB" if wide else "<BHBB", msg.tmp_addr, msg.round, msg.next_channel, len(codes))
            + struct.pack(f"<{len(codes)}b", *codes)
        )
    from wsrn.protocol import _transfer

    if isinstance(msg, _transfer._TRANSFER_TYPES):
        return _transfer.encode_transfer(msg)
    raise RadioError(f"not a protocol message: {type(msg).__name__}")


class _Reader:
    """Sequential little-endian reader raising :class:`DecodeError` on truncation."""

    def __init__(self, data: bytes, what: str) -> None:
        self.data = data
        self.pos = 1
        self.what = what

    def take(self, size: int, field: str) -> bytes:
        end = self.pos + size
        if end > len(self.data):
            raise DecodeError(
                f"{self.what}: truncated field {field!r} at offset {self.pos}: "
                f"needs {size} bytes, {len(self.data) - self.pos} left"
            )
        chunk = self.data[self.pos : end]
        self.pos = end
        return chunk

    def unpack(self, fmt: str, field: str) -> tuple[int, ...]:
        return struct.unpack("<" + fmt, self.take(struct.calcsize("<" + fmt), field))

    def u8(self, field: str) -> int:
        return self.take(1, field)[0]

    def text(self, field: str) -> str:
        n = self.u8(f"{field} length")
        raw = self.take(n, field)
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise DecodeError(f"{self.what}: invalid UTF-8 in {field}: {exc.reason}") from None

    def end(self) -> None:
        extra = len(self.data) - self.pos
        if extra:
            raise DecodeError(f"{self.what}: {extra} trailing bytes after the message")


def decode_message(payload: bytes) -> Message:
    """Decode a data-frame payload into a message.

    Parameters
    ----------
    payload : bytes
        Bytes-like.

    Returns
    -------
    Hello, Sync, RssiGet or RssiReport

    Raises
    ------
    DecodeError
        The only exception raised, whatever the input: empty payload, unsupported format
        version, unknown type, truncated field, trailing bytes, invalid UTF-8, value out of
        range (the message says which).
    """
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise DecodeError(f"payload must be bytes, got {type(payload).__name__}")
    data = bytes(payload)
    if not data:
        raise DecodeError("empty payload: no message type byte")
    version, raw_type = data[0] >> 4, data[0] & 0x0F
    if version not in (MSG_FORMAT_VERSION, MSG_FORMAT_WIDE):
        raise DecodeError(
            f"unsupported message format version {version} (expected {MSG_FORMAT_VERSION}, "
            f"or {MSG_FORMAT_WIDE} for wide Temporary Addresses)"
        )
    if raw_type not in MsgType._value2member_map_:
        raise DecodeError(f"unknown message type {raw_type}")
    mtype = MsgType(raw_type)
    wide = version == MSG_FORMAT_WIDE
    if wide and mtype not in (MsgType.SYNC, MsgType.RSSI_GET, MsgType.RSSI_REPORT):
        raise DecodeError(f"{mtype.name}: format version {MSG_FORMAT_WIDE} is only for SYNC, RSSI_GET and RSSI_REPORT")
    a = "H" if wide else "B"

    def canonical(*addrs: int) -> None:
        if wide and not _wide(*addrs):
            raise DecodeError(f"{mtype.name}: wide encoding (version {MSG_FORMAT_WIDE}) without an address above "
                              f"{TMP_ADDR_MAX}: not canonical")

    r = _Reader(data, mtype.name)
    msg: Message
    try:
        if mtype == MsgType.HELLO:
            (seq,) = r.unpack("B", "seq")
            sx, sy, sz = r.unpack("3H", "size_mm")
            name = r.text("name")
            profile = r.text("profile")
            info = r.take(r.u8("info length"), "info")
            r.end()
            msg = Hello(name=name, profile=profile, size_mm=(sx, sy, sz), info=info, seq=seq)
        elif mtype == MsgType.SYNC:
            tmp_addr, rv = r.unpack(a + "I", "tmp_addr/rendezvous_us")
            r.end()
            canonical(tmp_addr)
            msg = Sync(tmp_addr=tmp_addr, rendezvous_us=rv)
        elif mtype == MsgType.RSSI_GET:
            rnd, ch, slot_us, count = r.unpack("HBIB", "round/next_channel/slot_us/count")
            order = r.unpack(f"{count}H", "order") if wide else tuple(r.take(count, "order"))
            r.end()
            canonical(*order)
            msg = RssiGet(round=rnd, next_channel=ch, slot_us=slot_us, order=order)
        elif mtype in (MsgType.DESCRIPTOR_REQUEST, MsgType.DESCRIPTOR_DATA):
            from wsrn.protocol._transfer import decode_transfer

            msg = decode_transfer(mtype, r)
        else:
            tmp_addr, rnd, ch, count = r.unpack(a + "HBB", "tmp_addr/round/next_channel/count")
            codes = r.unpack(f"{count}b", "rssi_dbm")
            r.end()
            canonical(tmp_addr)
            values = tuple(None if c == RSSI_NOT_HEARD_CODE else c for c in codes)
            msg = RssiReport(tmp_addr=tmp_addr, round=rnd, next_channel=ch, rssi_dbm=values)
    except DecodeError:
        raise
    except RadioError as exc:
        raise DecodeError(f"{mtype.name}: value out of range: {exc}") from None
    return msg


def max_payload_bytes(mac_header_bytes: int) -> int:
    """MAC payload bytes left in a 127-byte MPDU after a header of ``mac_header_bytes``."""
    return MAX_MPDU_BYTES - mac_header_bytes - MAC_FCS_BYTES


def max_get_order(mac_header_bytes: int = GET_MAC_HEADER_BYTES, wide: bool = False) -> int:
    """How many Temporary Addresses an RSSI_GET frame can list (107 with our addressing; 53 wide).

    Parameters
    ----------
    mac_header_bytes : int
        MAC header length, :data:`GET_MAC_HEADER_BYTES` (9) by default.
    wide : bool
        The wide encoding (u16 addresses, :data:`MSG_FORMAT_WIDE`).

    Returns
    -------
    int
    """
    fit = max_payload_bytes(mac_header_bytes) - _GET_FIXED_BYTES
    if wide:
        return max(0, fit // 2)
    return max(0, min(fit, TMP_ADDR_MAX - TMP_ADDR_MIN + 1))


def max_report_entries(mac_header_bytes: int = REPORT_MAC_HEADER_BYTES, wide: bool = False) -> int:
    """How many RSSI entries an RSSI_REPORT frame can carry (110 with our addressing; 109 wide).

    Parameters
    ----------
    mac_header_bytes : int
        MAC header length, :data:`REPORT_MAC_HEADER_BYTES` (9) by default.
    wide : bool
        The wide encoding (a u16 ``tmp_addr``).

    Returns
    -------
    int
        Entries, the RSSI_GET's entry 0 included.
    """
    fit = max_payload_bytes(mac_header_bytes) - _REPORT_FIXED_BYTES - int(wide)
    return max(0, min(fit, _U8_MAX))


def max_hello_info_bytes(
    name: str, profile: str, mac_header_bytes: int = HELLO_MAC_HEADER_BYTES
) -> int:
    """How many ``info`` bytes a HELLO frame with this name and profile can carry.

    Parameters
    ----------
    name, profile : str
        The HELLO's name and profile.
    mac_header_bytes : int
        MAC header length, :data:`HELLO_MAC_HEADER_BYTES` (15) by default.

    Returns
    -------
    int
        0 or more (35 with 32-byte name and profile, 99 with empty ones).
    """
    used = _HELLO_FIXED_BYTES + len(name.encode("utf-8")) + len(profile.encode("utf-8"))
    fit = max_payload_bytes(mac_header_bytes) - used
    return max(0, min(fit, HELLO_INFO_MAX_BYTES))


def hello_frame(seq: int, mac: int, hello: Hello) -> MacFrame:
    """HELLO data frame: object's extended MAC → broadcast.

    Parameters
    ----------
    seq : int
        MAC sequence number, 0..255.
    mac : int
        The sender's 64-bit extended address.
    hello : Hello

    Returns
    -------
    MacFrame
        Encoding it raises :class:`RadioError` if ``info`` is too long for one frame.
    """
    return MacFrame.data(
        seq, WSRN_PAN_ID, mac, AddrMode.EXTENDED, BROADCAST_SHORT, AddrMode.SHORT,
        encode_message(hello),
    )


def sync_frame(seq: int, robot_short: int, dst_mac: int, sync: Sync) -> MacFrame:
    """SYNC data frame: robot short address → object's extended MAC.

    Parameters
    ----------
    seq : int
        MAC sequence number, 0..255.
    robot_short : int
        The robot's short address (:data:`ROBOT_SHORT_ADDR` by convention).
    dst_mac : int
        The object's 64-bit MAC, from its HELLO.
    sync : Sync

    Returns
    -------
    MacFrame
    """
    return MacFrame.data(
        seq, WSRN_PAN_ID, robot_short, AddrMode.SHORT, dst_mac, AddrMode.EXTENDED,
        encode_message(sync),
    )


def get_frame(seq: int, get: RssiGet) -> MacFrame:
    """RSSI_GET data frame: robot short 0x0000 → broadcast.

    Raises :class:`RadioError` when encoded if ``get.order`` exceeds :func:`max_get_order`.
    """
    return MacFrame.data(
        seq, WSRN_PAN_ID, ROBOT_SHORT_ADDR, AddrMode.SHORT, BROADCAST_SHORT, AddrMode.SHORT,
        encode_message(get),
    )


def report_frame(seq: int, report: RssiReport, src_mac: int | None = None) -> MacFrame:
    """RSSI_REPORT data frame: short address = reporter's tmp_addr → broadcast.

    With ``src_mac`` the source is the reporter's extended MAC instead (what a secured network
    sends: a receiver needs the sender's extended address for the CCM* nonce, and the other
    objects cannot map a Temporary Address to a MAC; docs/protocol.md, "Link-layer security").

    Raises :class:`RadioError` when encoded if ``report.rssi_dbm`` exceeds
    :func:`max_report_entries`.
    """
    if src_mac is not None:
        return MacFrame.data(seq, WSRN_PAN_ID, src_mac, AddrMode.EXTENDED, BROADCAST_SHORT, AddrMode.SHORT,
                             encode_message(report))
    return MacFrame.data(
        seq, WSRN_PAN_ID, report.tmp_addr, AddrMode.SHORT, BROADCAST_SHORT, AddrMode.SHORT,
        encode_message(report),
    )


def frame_message(frame: MacFrame) -> Message:
    """Decode the message carried by a frame, checking the addressing convention.

    Parameters
    ----------
    frame : MacFrame
        A decoded frame (:func:`wsrn.radio.decode_frame`).

    Returns
    -------
    Hello, Sync, RssiGet or RssiReport
        For a HELLO, the sender's MAC is ``frame.src``.

    Raises
    ------
    DecodeError
        Not a DATA frame of PAN :data:`WSRN_PAN_ID`, a payload that is not a valid
        message, or addressing that breaks the convention for its type (e.g. an
        RSSI_REPORT whose short source address differs from its ``tmp_addr``).
    """
    if not isinstance(frame, MacFrame):
        raise DecodeError(f"not a MacFrame: {type(frame).__name__}")
    if frame.frame_type != FrameType.DATA:
        raise DecodeError(f"not a data frame: {frame.frame_type.name}")
    if frame.dst_pan != WSRN_PAN_ID:
        pan = "none" if frame.dst_pan is None else f"0x{frame.dst_pan:04X}"
        raise DecodeError(f"foreign PAN {pan} (expected 0x{WSRN_PAN_ID:04X})")
    msg = decode_message(frame.payload)
    short, ext = AddrMode.SHORT, AddrMode.EXTENDED
    name = type(msg).__name__
    if isinstance(msg, Hello):
        ok = frame.src_mode == ext and frame.dst_mode == short and frame.dst == BROADCAST_SHORT
        rule = "extended source → broadcast"
    elif isinstance(msg, Sync):
        ok = frame.src_mode == short and frame.dst_mode == ext
        rule = "short source → extended destination"
    elif isinstance(msg, RssiGet):
        ok = frame.src_mode == short and frame.dst_mode == short and frame.dst == BROADCAST_SHORT
        rule = "short source → broadcast"
    elif not isinstance(msg, RssiReport):
        from wsrn.protocol._transfer import transfer_addressing

        ok, rule = transfer_addressing(frame, msg)
    else:
        ok = (
            (frame.src_mode == ext or (frame.src_mode == short and frame.src == msg.tmp_addr))
            and frame.dst_mode == short
            and frame.dst == BROADCAST_SHORT
        )
        rule = "short source = tmp_addr (or the extended MAC) → broadcast"
    if not ok:
        raise DecodeError(
            f"{name} with wrong addressing: src {frame.src_mode.name} {frame.src!r} → "
            f"dst {frame.dst_mode.name} {frame.dst!r} (expected {rule})"
        )
    return msg



@functools.lru_cache(maxsize=512)
def decode_on_air(mpdu: bytes) -> tuple[MacFrame, Message]:
    """Decode an MPDU and its message once, however many receivers hear it.

    Frames and messages are immutable, so receivers can share the decoded objects. Raises
    :class:`~wsrn.errors.DecodeError` like :func:`frame_message` (errors are not cached).
    """
    frame = decode_frame(mpdu)
    return frame, frame_message(frame)
