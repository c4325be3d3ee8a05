"""Classic libpcap capture files of 802.15.4 MPDUs (readable by Wireshark and tshark).

:class:`PcapWriter` writes little-endian, nanosecond-resolution files (magic 0xA1B23C4D,
version 2.4, snaplen 65535). Link type 195 = ``LINKTYPE_IEEE802_15_4_WITHFCS`` (the default of
the class): each record is one MPDU with its 2-byte FCS. Link type 283 =
``LINKTYPE_IEEE802_15_4_TAP`` (what the runs write): each record is a TAP header, then the MPDU
with its FCS. The TAP header (all little-endian) is ``version u8 = 0, reserved u8 = 0, length
u16`` (the whole header's bytes, TLVs included), then TLVs of ``type u16, length u16`` (of the
value, unpadded) and the value padded with zeros to a multiple of 4 bytes. wsrn writes the
TLVs FCS type (0: one byte, 1 = 16-bit CRC), channel assignment (3: channel u16, page u8) and,
when given, RSS (1: float32 dBm) and LQI (10: u8); :func:`split_tap` reads them back (unknown
types are kept as raw bytes). Wireshark shows them as ``wpan-tap.*`` fields.
:func:`read_pcap` reads classic pcap files of
either timestamp resolution (µs magic 0xA1B2C3D4, ns magic 0xA1B23C4D) and either byte
order. pcapng is not supported.

Global header (24 bytes): magic u32, version major u16 (2), minor u16 (4), thiszone i32,
sigfigs u32, snaplen u32, link type u32. Each record: ts seconds u32, ts fraction u32
(µs or ns), captured length u32, original length u32, then the captured bytes.
"""

from __future__ import annotations

import fcntl
import math
import numbers
import os
import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

from wsrn._atomic import file_mode
from wsrn.errors import PcapError, RadioError

__all__ = [
    "LINKTYPE_IEEE802_15_4_TAP",
    "LINKTYPE_IEEE802_15_4_WITHFCS",
    "TapInfo",
    "mpdus",
    "split_tap",
    "tap_header",
    "PCAP_MAGIC_NS",
    "PCAP_MAGIC_US",
    "PCAP_SNAPLEN_BYTES",
    "PcapWriter",
    "read_pcap",
]

LINKTYPE_IEEE802_15_4_WITHFCS = 195
LINKTYPE_IEEE802_15_4_TAP = 283
#: TAP TLV types (IEEE 802.15.4 TAP, the tcpdump.org link-type registry's definition).
TAP_FCS_TYPE, TAP_RSS, TAP_CHANNEL, TAP_LQI = 0, 1, 3, 10
#: FCS type values: 1 = 16-bit ITU-T CRC (the 2.4 GHz O-QPSK PHY's).
TAP_FCS_16_BIT = 1
PCAP_MAGIC_US = 0xA1B2C3D4
PCAP_MAGIC_NS = 0xA1B23C4D
PCAP_SNAPLEN_BYTES = 65535
PCAP_VERSION_MAJOR = 2
PCAP_VERSION_MINOR = 4

_GLOBAL_HEADER_BYTES = 24
_RECORD_HEADER_BYTES = 16
_NS_PER_S = 1_000_000_000
_US_PER_S = 1_000_000
_U32_MAX = 0xFFFF_FFFF
_PCAPNG_MAGIC = b"\x0a\x0d\x0d\x0a"


@dataclass(frozen=True)
class TapInfo:
    """What the TAP header of one record says (None where its TLV is absent).

    ``other`` holds the TLVs of types wsrn does not interpret, as ``(type, value bytes)``.
    """

    fcs_type: int | None = None
    channel: int | None = None
    page: int | None = None
    rss_dbm: float | None = None
    lqi: int | None = None
    other: tuple[tuple[int, bytes], ...] = ()


def _tlv(kind: int, value: bytes) -> bytes:
    pad = (-len(value)) % 4
    return struct.pack("<HH", kind, len(value)) + value + b"\0" * pad


def tap_header(channel: int, rss_dbm: float | None = None, lqi: int | None = None, page: int = 0,
               fcs_type: int = TAP_FCS_16_BIT) -> bytes:
    """The IEEE 802.15.4 TAP header of one frame (see the module docstring for the layout).

    Raises
    ------
    RadioError
        A field out of its range (channel 0..65535, page 0..255, LQI 0..255, RSS finite).
    """
    for name, v, hi in (("channel", channel, 0xFFFF), ("page", page, 0xFF), ("fcs_type", fcs_type, 0xFF)):
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or not 0 <= v <= hi:
            raise RadioError(f"tap {name}: must be an integer in 0..{hi}, got {v!r}")
    body = _tlv(TAP_FCS_TYPE, bytes([fcs_type])) + _tlv(TAP_CHANNEL, struct.pack("<HB", channel, page))
    if rss_dbm is not None:
        if not math.isfinite(float(rss_dbm)):
            raise RadioError(f"tap rss_dbm: must be finite, got {rss_dbm!r}")
        body += _tlv(TAP_RSS, struct.pack("<f", float(rss_dbm)))
    if lqi is not None:
        if isinstance(lqi, bool) or not isinstance(lqi, numbers.Integral) or not 0 <= lqi <= 0xFF:
            raise RadioError(f"tap lqi: must be an integer in 0..255, got {lqi!r}")
        body += _tlv(TAP_LQI, bytes([lqi]))
    return struct.pack("<BBH", 0, 0, 4 + len(body)) + body


def split_tap(record: bytes) -> tuple[TapInfo, bytes]:
    """``(TapInfo, MPDU)`` of one TAP record.

    Raises
    ------
    PcapError
        Not a version-0 TAP header, a length beyond the record, or a TLV running past it.
    """
    data = bytes(record)
    if len(data) < 4:
        raise PcapError(f"TAP record: {len(data)} bytes, shorter than the 4-byte header")
    version, _reserved, length = struct.unpack_from("<BBH", data, 0)
    if version != 0:
        raise PcapError(f"TAP record: header version {version}, only 0 is defined")
    if not 4 <= length <= len(data):
        raise PcapError(f"TAP record: header length {length} outside 4..{len(data)}")
    fields: dict[str, Any] = {}
    other: list[tuple[int, bytes]] = []
    pos = 4
    while pos < length:
        if pos + 4 > length:
            raise PcapError(f"TAP record: truncated TLV header at offset {pos}")
        kind, n = struct.unpack_from("<HH", data, pos)
        value = data[pos + 4: pos + 4 + n]
        if pos + 4 + n > length:
            raise PcapError(f"TAP record: TLV type {kind} at offset {pos} runs past the header ({n} bytes)")
        if kind == TAP_FCS_TYPE and n == 1:
            fields["fcs_type"] = value[0]
        elif kind == TAP_CHANNEL and n == 3:
            fields["channel"], fields["page"] = struct.unpack("<HB", value)
        elif kind == TAP_RSS and n == 4:
            fields["rss_dbm"] = float(struct.unpack("<f", value)[0])
        elif kind == TAP_LQI and n == 1:
            fields["lqi"] = value[0]
        else:
            other.append((kind, value))
        pos += 4 + n + (-n) % 4
    return TapInfo(**fields, other=tuple(other)), data[length:]


def mpdus(path: str | os.PathLike[str]) -> list[tuple[float, bytes, TapInfo | None]]:
    """The frames of a capture of link type 195 or 283: ``(time s, MPDU with FCS, TapInfo or None)``.

    Raises
    ------
    PcapError
        Unreadable, not pcap, another link type, or a malformed TAP header (the message says
        which record).
    """
    linktype, records = read_pcap(path)
    if linktype == LINKTYPE_IEEE802_15_4_WITHFCS:
        return [(t, m, None) for t, m in records]
    if linktype != LINKTYPE_IEEE802_15_4_TAP:
        raise PcapError(f"{path}: link type {linktype}, not 802.15.4 (195 or 283)")
    out = []
    for i, (t, rec) in enumerate(records):
        try:
            info, m = split_tap(rec)
        except PcapError as exc:
            raise PcapError(f"{path}: record {i}: {exc}") from None
        out.append((t, m, info))
    return out


class PcapWriter:
    """Write a pcap file atomically: a temporary file next to ``path``, renamed on close.

    Use it as a context manager. If the ``with`` body raises, the temporary file is deleted
    and ``path`` is left untouched (an older file of that name survives).

    Parameters
    ----------
    path : str or os.PathLike
        The file to create (replaced if it exists).
    linktype : int
        pcap link type; 195 (802.15.4 with FCS) by default.

    Raises
    ------
    PcapError
        The temporary file cannot be created.
    RadioError
        ``linktype`` is not a 32-bit unsigned integer.

    Examples
    --------
    >>> with PcapWriter("capture.pcap") as pcap:  # doctest: +SKIP
    ...     pcap.write(0.001, mpdu)
    """

    def __init__(
        self, path: str | os.PathLike[str], linktype: int = LINKTYPE_IEEE802_15_4_WITHFCS
    ) -> None:
        if isinstance(linktype, bool) or not isinstance(linktype, int):
            raise RadioError(f"linktype: must be an integer, got {linktype!r}")
        if not 0 <= linktype <= _U32_MAX:
            raise RadioError(f"linktype: must be in 0..{_U32_MAX}, got {linktype}")
        self.path = Path(path)
        self.linktype = linktype
        self.records = 0
        try:
            fd, tmp = tempfile.mkstemp(
                prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent
            )
        except OSError as exc:
            raise PcapError(f"{self.path}: cannot create pcap file: {exc}") from None
        self._tmp_path = Path(tmp)
        fcntl.flock(fd, fcntl.LOCK_EX)  # a live writer's temporary file: never taken for a killed one's
        os.fchmod(fd, file_mode())  # mkstemp made it private: the mode open() gives the run's other files
        self._file: BinaryIO | None = os.fdopen(fd, "wb")
        self._file.write(
            struct.pack(
                "<IHHiIII",
                PCAP_MAGIC_NS,
                PCAP_VERSION_MAJOR,
                PCAP_VERSION_MINOR,
                0,
                0,
                PCAP_SNAPLEN_BYTES,
                linktype,
            )
        )

    def write(self, ts_s: float, mpdu: bytes, *, channel: int | None = None, rss_dbm: float | None = None,
              lqi: int | None = None) -> None:
        """Append one record (for link type 283 the TAP header is built from ``channel``,
        ``rss_dbm`` and ``lqi``; ``channel`` is then required).

        Parameters
        ----------
        ts_s : float
            Timestamp in seconds (since the simulation epoch), >= 0, rounded to the
            nanosecond.
        mpdu : bytes
            The captured bytes (for link type 195: the MPDU with its FCS), at most 65535.

        Raises
        ------
        RadioError
            The writer is closed, ``ts_s`` is negative, not finite or beyond 2**32 s, or
            ``mpdu`` is too long.
        """
        if self._file is None:
            raise RadioError(f"{self.path}: pcap writer is closed")
        if isinstance(ts_s, bool) or not isinstance(ts_s, numbers.Real):
            raise RadioError(f"ts_s: must be a number of seconds, got {ts_s!r}")
        if not math.isfinite(ts_s):
            raise RadioError(f"ts_s: must be finite, got {ts_s!r}")
        ts_ns = round(float(ts_s) * _NS_PER_S)
        sec, frac = divmod(ts_ns, _NS_PER_S)
        if not 0 <= sec <= _U32_MAX:
            raise RadioError(f"ts_s: must be in 0..{_U32_MAX} s, got {ts_s!r}")
        if not isinstance(mpdu, bytes | bytearray | memoryview):
            raise RadioError(f"mpdu: must be bytes, got {type(mpdu).__name__}")
        data = bytes(mpdu)
        if self.linktype == LINKTYPE_IEEE802_15_4_TAP:
            if channel is None:
                raise RadioError("channel: a TAP capture (link type 283) needs each frame's channel")
            data = tap_header(channel, rss_dbm=rss_dbm, lqi=lqi) + data
        if len(data) > PCAP_SNAPLEN_BYTES:
            raise RadioError(
                f"mpdu: {len(data)} bytes, more than the snaplen {PCAP_SNAPLEN_BYTES}"
            )
        self._file.write(struct.pack("<IIII", sec, frac, len(data), len(data)))
        self._file.write(data)
        self.records += 1

    def close(self) -> None:
        """Flush, close and rename the temporary file onto ``path`` (idempotent)."""
        if self._file is None:
            return
        f, self._file = self._file, None
        try:
            f.flush()
            os.fsync(f.fileno())
            f.close()
            os.replace(self._tmp_path, self.path)
        except OSError as exc:
            f.close()
            self._tmp_path.unlink(missing_ok=True)
            raise PcapError(f"{self.path}: cannot write pcap file: {exc}") from None

    def abort(self) -> None:
        """Close and delete the temporary file, leaving ``path`` untouched (idempotent)."""
        if self._file is None:
            return
        f, self._file = self._file, None
        f.close()
        self._tmp_path.unlink(missing_ok=True)

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` or :meth:`abort` has been called."""
        return self._file is None

    def __enter__(self) -> PcapWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def read_pcap(path: str | os.PathLike[str]) -> tuple[int, list[tuple[float, bytes]]]:
    """Read a classic pcap file.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    linktype : int
        The link type (low 16 bits of the header's link-type field).
    records : list of (float, bytes)
        ``(timestamp in seconds, captured bytes)`` in file order.

    Raises
    ------
    PcapError
        The file cannot be read, is not a classic pcap file (pcapng included), has an
        unsupported version, or is truncated or inconsistent; the message says where.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise PcapError(f"{p}: cannot read pcap file: {exc}") from None
    if len(data) < _GLOBAL_HEADER_BYTES:
        raise PcapError(
            f"{p}: truncated global header ({len(data)} of {_GLOBAL_HEADER_BYTES} bytes)"
        )
    magic = data[:4]
    if magic == _PCAPNG_MAGIC:
        raise PcapError(f"{p}: pcapng files are not supported, only classic pcap")
    for order in ("<", ">"):
        (value,) = struct.unpack(order + "I", magic)
        if value in (PCAP_MAGIC_US, PCAP_MAGIC_NS):
            break
    else:
        raise PcapError(f"{p}: not a pcap file (magic bytes {magic.hex()})")
    frac_per_s = _NS_PER_S if value == PCAP_MAGIC_NS else _US_PER_S
    major, minor, _zone, _sigfigs, _snaplen, network = struct.unpack(
        order + "HHiIII", data[4:_GLOBAL_HEADER_BYTES]
    )
    if major != PCAP_VERSION_MAJOR:
        raise PcapError(f"{p}: unsupported pcap version {major}.{minor}")
    records: list[tuple[float, bytes]] = []
    pos = _GLOBAL_HEADER_BYTES
    header = struct.Struct(order + "IIII")
    while pos < len(data):
        index = len(records)
        if pos + _RECORD_HEADER_BYTES > len(data):
            raise PcapError(
                f"{p}: truncated header of record {index} at offset {pos} "
                f"({len(data) - pos} of {_RECORD_HEADER_BYTES} bytes)"
            )
        sec, frac, incl_len, orig_len = header.unpack_from(data, pos)
        if frac >= frac_per_s:
            raise PcapError(
                f"{p}: record {index} at offset {pos}: timestamp fraction {frac} "
                f"not below {frac_per_s}"
            )
        if incl_len > orig_len:
            raise PcapError(
                f"{p}: record {index} at offset {pos}: captured length {incl_len} "
                f"exceeds original length {orig_len}"
            )
        pos += _RECORD_HEADER_BYTES
        if pos + incl_len > len(data):
            raise PcapError(
                f"{p}: truncated data of record {index} at offset {pos} "
                f"({len(data) - pos} of {incl_len} bytes)"
            )
        records.append((sec + frac / frac_per_s, data[pos : pos + incl_len]))
        pos += incl_len
    return network & 0xFFFF, records
