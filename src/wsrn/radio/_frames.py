"""IEEE 802.15.4-2006 MAC frames: encoding, decoding, FCS and air time.

An MPDU (MAC protocol data unit, what the PHY length byte counts) is laid out as::

    | frame control | seq | dst PAN | dst addr | src PAN | src addr | payload | FCS |
    |      2        |  1  |  0/2    | 0/2/8    |  0/2    | 0/2/8    |   n     |  2  |

All multi-byte fields are little-endian. The frame control field (bit 0 first):

====== ================================================================
bits   meaning
====== ================================================================
0-2    frame type (:class:`FrameType`)
3      security enabled (refused here: no auxiliary security header)
4      frame pending
5      acknowledgement request
6      PAN ID compression (src PAN omitted, equal to dst PAN)
7-9    reserved, must be 0
10-11  destination addressing mode (:class:`AddrMode`)
12-13  frame version: 0 = 802.15.4-2003, 1 = 802.15.4-2006
14-15  source addressing mode (:class:`AddrMode`)
====== ================================================================

The FCS is CRC-16/KERMIT (ITU-T polynomial x^16 + x^12 + x^5 + 1, reflected, initial value
0) over every MPDU byte before it, appended least significant byte first.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from wsrn.errors import DecodeError, RadioError

__all__ = [
    "AddrMode",
    "BROADCAST_SHORT",
    "BYTE_S",
    "EXTENDED_ADDR_MAX",
    "FRAME_VERSION_2003",
    "FRAME_VERSION_2006",
    "FrameType",
    "MAC_FCS_BYTES",
    "MAX_MPDU_BYTES",
    "MIN_MPDU_BYTES",
    "MacFrame",
    "PAN_ID_MAX",
    "PHY_HEADER_BYTES",
    "SHORT_ADDR_MAX",
    "airtime_s",
    "crc16_kermit",
    "decode_frame",
    "encode_frame",
    "mac_header_bytes",
]

BROADCAST_SHORT = 0xFFFF
"""Broadcast short address (and broadcast PAN id)."""

PHY_HEADER_BYTES = 6
"""Synchronisation header (4 preamble bytes + SFD) plus the PHY length byte."""

BYTE_S = 32e-6
"""Air time of one byte at 250 kbit/s (O-QPSK, 2.4 GHz), in seconds."""

MAX_MPDU_BYTES = 127
"""aMaxPHYPacketSize: the largest MPDU, FCS included."""

MAC_FCS_BYTES = 2
"""Length of the frame check sequence."""

MIN_MPDU_BYTES = 5
"""The shortest MPDU: frame control, sequence number and FCS (an acknowledgement)."""

SHORT_ADDR_MAX = 0xFFFF
EXTENDED_ADDR_MAX = 0xFFFF_FFFF_FFFF_FFFF
PAN_ID_MAX = 0xFFFF

FRAME_VERSION_2003 = 0
FRAME_VERSION_2006 = 1

_FCF_TYPE_MASK = 0x0007
_FCF_SECURITY = 0x0008
_FCF_FRAME_PENDING = 0x0010
_FCF_ACK_REQUEST = 0x0020
_FCF_PAN_ID_COMPRESSION = 0x0040
_FCF_RESERVED_MASK = 0x0380
_FCF_DST_MODE_SHIFT = 10
_FCF_VERSION_SHIFT = 12
_FCF_SRC_MODE_SHIFT = 14

_CRC_POLY_REFLECTED = 0x8408


class FrameType(IntEnum):
    """MAC frame type (frame control bits 0-2); values 4-7 are reserved."""

    BEACON = 0
    DATA = 1
    ACK = 2
    MAC_COMMAND = 3


class AddrMode(IntEnum):
    """Addressing mode (frame control bits 10-11 and 14-15); value 1 is reserved."""

    NONE = 0
    SHORT = 2
    EXTENDED = 3


_ADDR_BYTES = {AddrMode.NONE: 0, AddrMode.SHORT: 2, AddrMode.EXTENDED: 8}
_ADDR_MAX = {AddrMode.SHORT: SHORT_ADDR_MAX, AddrMode.EXTENDED: EXTENDED_ADDR_MAX}


def _make_crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ _CRC_POLY_REFLECTED if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _make_crc_table()


def crc16_kermit(data: bytes) -> int:
    """CRC-16/KERMIT, the IEEE 802.15.4 frame check sequence.

    Parameters
    ----------
    data : bytes
        Bytes covered by the CRC (bytes-like).

    Returns
    -------
    int
        The 16-bit CRC (polynomial 0x1021 reflected = 0x8408, initial value 0, no final
        XOR). ``crc16_kermit(b"123456789") == 0x2189``.
    """
    crc = 0
    table = _CRC_TABLE
    for byte in bytes(data):
        crc = (crc >> 8) ^ table[(crc ^ byte) & 0xFF]
    return crc


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_int(name: str, value: object, lo: int, hi: int, *, hex_bounds: bool = False) -> None:
    """Raise :class:`RadioError` naming ``name`` unless ``value`` is an int (not a bool) in ``lo..hi``."""
    if not _is_int(value):
        raise RadioError(f"{name}: must be an integer, got {value!r}")
    if not lo <= value <= hi:  # type: ignore[operator]
        bounds = f"{lo}..{hi:#x}" if hex_bounds else f"{lo}..{hi}"
        raise RadioError(f"{name}: must be in {bounds}, got {value!r}")


def _check_uint(name: str, value: object, maximum: int) -> None:
    _check_int(name, value, 0, maximum, hex_bounds=True)


def mac_header_bytes(dst_mode: AddrMode, src_mode: AddrMode, pan_id_compression: bool) -> int:
    """Length of the MAC header (frame control, sequence number, addressing fields).

    Parameters
    ----------
    dst_mode, src_mode : AddrMode
        Addressing modes.
    pan_id_compression : bool
        Whether the source PAN id is omitted (only meaningful with both addresses present).

    Returns
    -------
    int
        Header bytes, FCS excluded.
    """
    n = 3 + _ADDR_BYTES[AddrMode(dst_mode)] + _ADDR_BYTES[AddrMode(src_mode)]
    if dst_mode != AddrMode.NONE:
        n += 2
    if src_mode != AddrMode.NONE and not (pan_id_compression and dst_mode != AddrMode.NONE):
        n += 2
    return n


@dataclass(frozen=True)
class MacFrame:
    """One IEEE 802.15.4 MAC frame (the MPDU without its FCS, as fields).

    Parameters
    ----------
    frame_type : FrameType
    seq : int
        Data sequence number, 0..255.
    dst_pan : int or None
        Destination PAN id; present exactly when ``dst_mode`` is not NONE.
    dst_mode : AddrMode
    dst : int or None
        Destination address (16-bit short or 64-bit extended per ``dst_mode``).
    src_pan : int or None
        Source PAN id; present exactly when ``src_mode`` is not NONE. When both addresses are
        present and ``src_pan == dst_pan`` the frame is sent with PAN ID compression and the
        source PAN is omitted on air.
    src_mode : AddrMode
    src : int or None
        Source address.
    payload : bytes
        MAC payload (opaque here; for a beacon it includes the superframe specification).
    ack_request, frame_pending : bool
        Frame control flags.
    security : bool
        Security enabled flag; a frame with it set can be built but not encoded.
    version : int
        Frame version, 0 (2003) or 1 (2006, the default).

    Raises
    ------
    RadioError
        A field out of range or inconsistent with the addressing modes or the frame type
        (an ACK has no addresses and no payload, a beacon has a source address and no
        destination, a data or command frame has at least one address).
    """

    frame_type: FrameType
    seq: int
    dst_pan: int | None
    dst_mode: AddrMode
    dst: int | None
    src_pan: int | None
    src_mode: AddrMode
    src: int | None
    payload: bytes = b""
    ack_request: bool = False
    frame_pending: bool = False
    security: bool = False
    version: int = FRAME_VERSION_2006

    def __post_init__(self) -> None:
        for name, enum in (
            ("frame_type", FrameType),
            ("dst_mode", AddrMode),
            ("src_mode", AddrMode),
        ):
            value = getattr(self, name)
            if not _is_int(value):
                raise RadioError(f"{name}: must be a {enum.__name__}, got {value!r}")
            try:
                object.__setattr__(self, name, enum(value))
            except ValueError:
                raise RadioError(f"{name}: invalid {enum.__name__} value {value!r}") from None
        _check_uint("seq", self.seq, 0xFF)
        if not _is_int(self.version) or self.version not in (
            FRAME_VERSION_2003,
            FRAME_VERSION_2006,
        ):
            raise RadioError(f"version: must be 0 (2003) or 1 (2006), got {self.version!r}")
        if isinstance(self.payload, bytearray | memoryview):
            object.__setattr__(self, "payload", bytes(self.payload))
        if not isinstance(self.payload, bytes):
            raise RadioError(f"payload: must be bytes, got {type(self.payload).__name__}")
        for name in ("ack_request", "frame_pending", "security"):
            if not isinstance(getattr(self, name), bool):
                raise RadioError(f"{name}: must be a bool, got {getattr(self, name)!r}")
        for side in ("dst", "src"):
            mode: AddrMode = getattr(self, f"{side}_mode")
            pan = getattr(self, f"{side}_pan")
            addr = getattr(self, side)
            if mode == AddrMode.NONE:
                if pan is not None:
                    raise RadioError(f"{side}_pan: must be None when {side}_mode is NONE")
                if addr is not None:
                    raise RadioError(f"{side}: must be None when {side}_mode is NONE")
            else:
                if pan is None:
                    raise RadioError(f"{side}_pan: required when {side}_mode is {mode.name}")
                _check_uint(f"{side}_pan", pan, PAN_ID_MAX)
                if addr is None:
                    raise RadioError(f"{side}: required when {side}_mode is {mode.name}")
                _check_uint(f"{side}", addr, _ADDR_MAX[mode])
        ftype = self.frame_type
        if ftype == FrameType.ACK:
            if self.dst_mode != AddrMode.NONE or self.src_mode != AddrMode.NONE:
                raise RadioError("dst_mode/src_mode: an ACK frame carries no addresses")
            if self.payload:
                raise RadioError("payload: an ACK frame carries no payload")
        elif ftype == FrameType.BEACON:
            if self.dst_mode != AddrMode.NONE:
                raise RadioError("dst_mode: a beacon frame has no destination address")
            if self.src_mode == AddrMode.NONE:
                raise RadioError("src_mode: a beacon frame needs a source address")
        elif self.dst_mode == AddrMode.NONE and self.src_mode == AddrMode.NONE:
            raise RadioError(
                f"dst_mode/src_mode: a {ftype.name} frame needs at least one address"
            )

    @property
    def pan_id_compression(self) -> bool:
        """Whether the source PAN id is omitted on air (both addresses, same PAN)."""
        return (
            self.dst_mode != AddrMode.NONE
            and self.src_mode != AddrMode.NONE
            and self.src_pan == self.dst_pan
        )

    @property
    def header_bytes(self) -> int:
        """MAC header length on air (frame control to source address), FCS excluded."""
        return mac_header_bytes(self.dst_mode, self.src_mode, self.pan_id_compression)

    @property
    def mpdu_bytes(self) -> int:
        """Length of the encoded MPDU, FCS included."""
        return self.header_bytes + len(self.payload) + MAC_FCS_BYTES

    @classmethod
    def data(
        cls,
        seq: int,
        pan: int,
        src: int,
        src_mode: AddrMode,
        dst: int,
        dst_mode: AddrMode,
        payload: bytes,
        *,
        ack_request: bool = False,
    ) -> MacFrame:
        """A data frame inside one PAN (sent with PAN ID compression).

        Parameters
        ----------
        seq : int
            Sequence number, 0..255.
        pan : int
            PAN id of both ends.
        src, dst : int
            Source and destination addresses.
        src_mode, dst_mode : AddrMode
            SHORT or EXTENDED.
        payload : bytes
            MAC payload.
        ack_request : bool
            Acknowledgement request flag.

        Returns
        -------
        MacFrame
        """
        return cls(
            frame_type=FrameType.DATA,
            seq=seq,
            dst_pan=pan,
            dst_mode=dst_mode,
            dst=dst,
            src_pan=pan,
            src_mode=src_mode,
            src=src,
            payload=payload,
            ack_request=ack_request,
        )

    @classmethod
    def ack(cls, seq: int, *, frame_pending: bool = False) -> MacFrame:
        """An acknowledgement frame for sequence number ``seq`` (a 5-byte MPDU)."""
        return cls(
            frame_type=FrameType.ACK,
            seq=seq,
            dst_pan=None,
            dst_mode=AddrMode.NONE,
            dst=None,
            src_pan=None,
            src_mode=AddrMode.NONE,
            src=None,
            frame_pending=frame_pending,
        )


def encode_frame(frame: MacFrame) -> bytes:
    """Encode a frame into its MPDU, FCS included.

    Parameters
    ----------
    frame : MacFrame

    Returns
    -------
    bytes
        The MPDU (what follows the PHY length byte on air).

    Raises
    ------
    RadioError
        ``frame.security`` is set (not supported), or the MPDU would exceed
        :data:`MAX_MPDU_BYTES`.
    """
    if frame.security:
        raise RadioError("security: security-enabled frames are not supported")
    length = frame.mpdu_bytes
    if length > MAX_MPDU_BYTES:
        raise RadioError(
            f"payload: MPDU would be {length} bytes, more than {MAX_MPDU_BYTES} "
            f"(header {frame.header_bytes}, payload {len(frame.payload)}, FCS {MAC_FCS_BYTES})"
        )
    compression = frame.pan_id_compression
    fcf = (
        int(frame.frame_type)
        | (_FCF_FRAME_PENDING if frame.frame_pending else 0)
        | (_FCF_ACK_REQUEST if frame.ack_request else 0)
        | (_FCF_PAN_ID_COMPRESSION if compression else 0)
        | (int(frame.dst_mode) << _FCF_DST_MODE_SHIFT)
        | (frame.version << _FCF_VERSION_SHIFT)
        | (int(frame.src_mode) << _FCF_SRC_MODE_SHIFT)
    )
    out = bytearray(fcf.to_bytes(2, "little"))
    out.append(frame.seq)
    if frame.dst_mode != AddrMode.NONE:
        assert frame.dst_pan is not None and frame.dst is not None
        out += frame.dst_pan.to_bytes(2, "little")
        out += frame.dst.to_bytes(_ADDR_BYTES[frame.dst_mode], "little")
    if frame.src_mode != AddrMode.NONE:
        assert frame.src_pan is not None and frame.src is not None
        if not compression:
            out += frame.src_pan.to_bytes(2, "little")
        out += frame.src.to_bytes(_ADDR_BYTES[frame.src_mode], "little")
    out += frame.payload
    out += crc16_kermit(out).to_bytes(MAC_FCS_BYTES, "little")
    return bytes(out)


def decode_frame(mpdu: bytes) -> MacFrame:
    """Decode an MPDU (FCS included) into a :class:`MacFrame`.

    A frame sent without PAN ID compression whose two PAN ids are equal decodes to the same
    :class:`MacFrame` as the compressed form (re-encoding it gives the compressed bytes).

    Parameters
    ----------
    mpdu : bytes
        The MPDU, bytes-like.

    Returns
    -------
    MacFrame

    Raises
    ------
    DecodeError
        The only exception raised, whatever the input: too short or too long, bad FCS,
        reserved frame type, reserved addressing mode, unsupported frame version, reserved
        bits set, security enabled, fields missing for the addressing modes, addresses
        inconsistent with the frame type.
    """
    if not isinstance(mpdu, bytes | bytearray | memoryview):
        raise DecodeError(f"MPDU must be bytes, got {type(mpdu).__name__}")
    data = bytes(mpdu)
    n = len(data)
    if n < MIN_MPDU_BYTES:
        raise DecodeError(f"MPDU too short: {n} bytes, at least {MIN_MPDU_BYTES} needed")
    if n > MAX_MPDU_BYTES:
        raise DecodeError(f"MPDU too long: {n} bytes, at most {MAX_MPDU_BYTES} allowed")
    body = data[:-MAC_FCS_BYTES]
    expected = crc16_kermit(body)
    got = int.from_bytes(data[-MAC_FCS_BYTES:], "little")
    if expected != got:
        raise DecodeError(f"bad FCS: expected 0x{expected:04X}, got 0x{got:04X}")
    fcf = int.from_bytes(body[:2], "little")
    raw_type = fcf & _FCF_TYPE_MASK
    if raw_type not in FrameType._value2member_map_:
        raise DecodeError(f"reserved frame type {raw_type}")
    if fcf & _FCF_SECURITY:
        raise DecodeError("security-enabled frames are not supported")
    if fcf & _FCF_RESERVED_MASK:
        raise DecodeError(f"reserved frame control bits 7-9 set (0x{fcf & _FCF_RESERVED_MASK:04X})")
    version = (fcf >> _FCF_VERSION_SHIFT) & 0x3
    if version not in (FRAME_VERSION_2003, FRAME_VERSION_2006):
        raise DecodeError(f"unsupported frame version {version}")
    modes = []
    for side, shift in (("destination", _FCF_DST_MODE_SHIFT), ("source", _FCF_SRC_MODE_SHIFT)):
        raw_mode = (fcf >> shift) & 0x3
        if raw_mode not in AddrMode._value2member_map_:
            raise DecodeError(f"reserved {side} addressing mode {raw_mode}")
        modes.append(AddrMode(raw_mode))
    dst_mode, src_mode = modes
    compression = bool(fcf & _FCF_PAN_ID_COMPRESSION)
    if compression and (dst_mode == AddrMode.NONE or src_mode == AddrMode.NONE):
        raise DecodeError("PAN ID compression set but the frame does not carry both addresses")
    pos = 3

    def take(size: int, what: str) -> int:
        nonlocal pos
        if pos + size > len(body):
            raise DecodeError(
                f"{what} missing: needs {size} bytes at offset {pos}, "
                f"only {len(body) - pos} before the FCS"
            )
        value = int.from_bytes(body[pos : pos + size], "little")
        pos += size
        return value

    dst_pan = dst = src_pan = src = None
    if dst_mode != AddrMode.NONE:
        dst_pan = take(2, "destination PAN id")
        dst = take(_ADDR_BYTES[dst_mode], f"destination {dst_mode.name.lower()} address")
    if src_mode != AddrMode.NONE:
        src_pan = dst_pan if compression else take(2, "source PAN id")
        src = take(_ADDR_BYTES[src_mode], f"source {src_mode.name.lower()} address")
    try:
        return MacFrame(
            frame_type=FrameType(raw_type),
            seq=body[2],
            dst_pan=dst_pan,
            dst_mode=dst_mode,
            dst=dst,
            src_pan=src_pan,
            src_mode=src_mode,
            src=src,
            payload=body[pos:],
            ack_request=bool(fcf & _FCF_ACK_REQUEST),
            frame_pending=bool(fcf & _FCF_FRAME_PENDING),
            security=False,
            version=version,
        )
    except RadioError as exc:
        raise DecodeError(f"invalid frame: {exc}") from None


def airtime_s(mpdu_len: int) -> float:
    """Air time of one PPDU carrying an MPDU of ``mpdu_len`` bytes.

    Parameters
    ----------
    mpdu_len : int
        MPDU length in bytes, FCS included, 5..127.

    Returns
    -------
    float
        ``(PHY_HEADER_BYTES + mpdu_len) * BYTE_S`` seconds (e.g. 4.256 ms for 127 bytes).

    Raises
    ------
    RadioError
        ``mpdu_len`` outside 5..127.
    """
    if not _is_int(mpdu_len) or not MIN_MPDU_BYTES <= mpdu_len <= MAX_MPDU_BYTES:
        raise RadioError(
            f"mpdu_len: must be an integer in {MIN_MPDU_BYTES}..{MAX_MPDU_BYTES}, "
            f"got {mpdu_len!r}"
        )
    return (PHY_HEADER_BYTES + mpdu_len) * BYTE_S
