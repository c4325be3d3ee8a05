"""IEEE 802.15.4-2006 MAC security (§7.5.8, §7.6.2, Annex B): AES-CCM* on the MPDU.

A secured frame has the *security enabled* bit (frame control bit 3) set and an **auxiliary
security header** between the MAC header and the payload; the payload is then encrypted
(ENC levels) and a **MIC** of 4, 8 or 16 bytes follows it, before the FCS::

    | MHR (FCF bit 3 = 1) | aux security header | payload (clear or encrypted) | MIC | FCS |

Auxiliary security header (all fields little-endian on air):

====== ====== =========================================================================
bytes  field  meaning
====== ====== =========================================================================
1      control bits 0-2 security level (:class:`SecurityLevel`), bits 3-4 key identifier
              mode (0 implicit, 1 key index, 2 4-byte key source + index, 3 8-byte
              key source + index), bits 5-7 reserved (0)
4      frame counter, u32: the sender's count of secured frames, never repeated for a key
0/1/5/9 key identifier: key source (0/4/8 bytes) then key index (1 byte), per the mode
====== ====== =========================================================================

**CCM*** (Annex B) is CCM with a 13-byte nonce, L = 2, and a MIC length M of 4, 8 or 16 bytes
(or 0 for the encryption-only level 4, which CCM proper does not allow). The nonce is::

    source extended address (8 bytes, big-endian) || frame counter (4 bytes, big-endian) || level

The authentication data ``a`` is the MHR, the auxiliary header and the open part of the payload
(for a data frame: nothing; for a command frame: the command identifier; for a beacon: the
superframe specification, GTS and pending-address fields); the private payload ``m`` is
encrypted for ENC levels. For the MIC-only levels (1-3) the whole payload is authenticated, in
the clear.

The AES-CCM primitive is the ``cryptography`` package's (OpenSSL); level 4 (no MIC) is AES in
counter mode with CCM's counter blocks ``A_i = 0x01 || nonce || i`` from ``i = 1``.

:class:`LinkSecurity` is one node's security state: the deployment's network key, the sender's
frame counter and, per source, the last frame counter accepted (replay rejection). It secures
every outgoing MPDU and checks every incoming one (:meth:`LinkSecurity.incoming` returns the
frame as if it had been sent in the clear, or ``None`` with the reason counted).
"""

from __future__ import annotations

import functools
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

from cryptography.exceptions import InvalidTag
from cryptography.hazmat.primitives.ciphers import Cipher, algorithms, modes
from cryptography.hazmat.primitives.ciphers.aead import AESCCM

from wsrn.errors import RadioError
from wsrn.radio._frames import (
    EXTENDED_ADDR_MAX,
    FRAME_VERSION_2006,
    MAC_FCS_BYTES,
    MAX_MPDU_BYTES,
    MIN_MPDU_BYTES,
    AddrMode,
    FrameType,
    _check_int,
    crc16_kermit,
    mac_header_bytes,
)

__all__ = [
    "AUX_HEADER_MAX_BYTES",
    "AuxSecurityHeader",
    "FRAME_COUNTER_MAX",
    "KEY_ID_BYTES",
    "LinkSecurity",
    "LinkTap",
    "NONCE_BYTES",
    "SecurityError",
    "SecurityLevel",
    "ccm_nonce",
    "ccm_star_decrypt",
    "ccm_star_encrypt",
    "level_for",
    "mic_length",
    "secure_mpdu",
    "parse_secured",
    "unsecure_mpdu",
]

NONCE_BYTES = 13
"""CCM* nonce length in 802.15.4 (so L = 2: payloads up to 65535 bytes)."""
FRAME_COUNTER_MAX = 0xFFFF_FFFF
"""A frame counter of this value may not be used (§7.5.8.2.1: the counter is exhausted)."""
KEY_ID_BYTES = {0: 0, 1: 1, 2: 5, 3: 9}
"""Length of the key identifier field for each key identifier mode."""
AUX_HEADER_MAX_BYTES = 1 + 4 + 9

_FCF_SECURITY = 0x0008
_FCF_PAN_ID_COMPRESSION = 0x0040
_FCF_DST_MODE_SHIFT = 10
_FCF_VERSION_SHIFT = 12
_FCF_SRC_MODE_SHIFT = 14


class SecurityError(RadioError):
    """A frame that fails the incoming security procedure, or cannot be secured.

    ``reason`` is one word: ``unsecured``, ``malformed``, ``level``, ``key``, ``device``,
    ``own``, ``counter``, ``replay``, ``mic``.
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class SecurityLevel(IntEnum):
    """Security level (Table 95): bit 2 = encryption, bits 0-1 = MIC length code."""

    NONE = 0
    MIC_32 = 1
    MIC_64 = 2
    MIC_128 = 3
    ENC = 4
    ENC_MIC_32 = 5
    ENC_MIC_64 = 6
    ENC_MIC_128 = 7


def mic_length(level: int) -> int:
    """MIC bytes of a security level: 0, 4, 8 or 16."""
    return (0, 4, 8, 16)[int(level) & 0x3]


def level_for(mic_bytes: int, encrypt: bool) -> SecurityLevel:
    """The security level with this MIC length (0, 4, 8, 16) and with or without encryption."""
    codes = {0: 0, 4: 1, 8: 2, 16: 3}
    if mic_bytes not in codes:
        raise RadioError(f"mic_bytes: must be 0, 4, 8 or 16, got {mic_bytes!r}")
    level = codes[mic_bytes] | (4 if encrypt else 0)
    if level == 0:
        raise RadioError("mic_bytes = 0 without encryption is security level 0: no security")
    return SecurityLevel(level)


@dataclass(frozen=True)
class AuxSecurityHeader:
    """The auxiliary security header (§7.6.2).

    Parameters
    ----------
    level : SecurityLevel
        1..7 (level 0 has no auxiliary header).
    frame_counter : int
        0..2**32 - 1.
    key_id_mode : int
        0..3.
    key_index : int
        1..255 for modes 1-3 (0x00 is reserved), ignored in mode 0.
    key_source : bytes
        4 bytes in mode 2, 8 in mode 3, empty otherwise.
    """

    level: SecurityLevel
    frame_counter: int
    key_id_mode: int = 1
    key_index: int = 1
    key_source: bytes = b""

    def __post_init__(self) -> None:
        if not isinstance(self.level, int) or not 1 <= int(self.level) <= 7:
            raise RadioError(f"level: must be a security level 1..7, got {self.level!r}")
        object.__setattr__(self, "level", SecurityLevel(int(self.level)))
        _check_int("frame_counter", self.frame_counter, 0, FRAME_COUNTER_MAX, hex_bounds=True)
        if self.key_id_mode not in KEY_ID_BYTES:
            raise RadioError(f"key_id_mode: must be 0..3, got {self.key_id_mode!r}")
        want = {0: 0, 1: 0, 2: 4, 3: 8}[self.key_id_mode]
        if not isinstance(self.key_source, bytes) or len(self.key_source) != want:
            raise RadioError(f"key_source: key identifier mode {self.key_id_mode} needs {want} bytes")
        if self.key_id_mode:
            _check_int("key_index", self.key_index, 1, 0xFF)

    @property
    def length(self) -> int:
        """Bytes on air: 5 + the key identifier (0, 1, 5 or 9)."""
        return 5 + KEY_ID_BYTES[self.key_id_mode]

    @property
    def mic_bytes(self) -> int:
        return mic_length(self.level)

    def encode(self) -> bytes:
        control = int(self.level) | (self.key_id_mode << 3)
        out = bytes([control]) + self.frame_counter.to_bytes(4, "little")
        if self.key_id_mode:
            out += self.key_source + bytes([self.key_index])
        return out

    @classmethod
    def decode(cls, data: bytes, offset: int = 0) -> AuxSecurityHeader:
        """Parse the header at ``data[offset:]``; raises :class:`SecurityError` (``malformed``)."""
        if offset + 5 > len(data):
            raise SecurityError("malformed", "auxiliary security header truncated")
        control = data[offset]
        level, mode = control & 0x7, (control >> 3) & 0x3
        if control & 0xE0:
            raise SecurityError("malformed", f"reserved security control bits set (0x{control:02X})")
        if level == 0:
            raise SecurityError("malformed", "security enabled with security level 0")
        counter = int.from_bytes(data[offset + 1 : offset + 5], "little")
        n = KEY_ID_BYTES[mode]
        if offset + 5 + n > len(data):
            raise SecurityError("malformed", "key identifier truncated")
        src = bytes(data[offset + 5 : offset + 5 + n - 1]) if n else b""
        index = data[offset + 4 + n] if n else 1
        try:
            return cls(SecurityLevel(level), counter, mode, index, src)
        except RadioError as exc:
            raise SecurityError("malformed", f"auxiliary security header: {exc}") from None


def ccm_nonce(ext_addr: int, frame_counter: int, level: int) -> bytes:
    """The 13-byte CCM* nonce: source extended address || frame counter (both big-endian) || level."""
    _check_int("ext_addr (a 64-bit address)", ext_addr, 0, EXTENDED_ADDR_MAX, hex_bounds=True)
    return ext_addr.to_bytes(8, "big") + frame_counter.to_bytes(4, "big") + bytes([int(level)])


def _check_key(key: bytes) -> bytes:
    if not isinstance(key, bytes | bytearray) or len(key) != 16:
        raise RadioError("key: an AES-128 key of 16 bytes is needed")
    return bytes(key)


@functools.lru_cache(maxsize=64)
def _aesccm(key: bytes, mic_bytes: int) -> AESCCM:
    """The AES-CCM context of a key (its key schedule made once, not per frame)."""
    return AESCCM(key, tag_length=mic_bytes)


def _ctr(key: bytes, nonce: bytes, data: bytes) -> bytes:
    """CCM* encryption without MIC: AES-CTR over the counter blocks A_1, A_2, ..."""
    enc = Cipher(algorithms.AES(key), modes.CTR(b"\x01" + nonce + b"\x00\x01")).encryptor()
    return enc.update(data) + enc.finalize()


def ccm_star_encrypt(key: bytes, nonce: bytes, a: bytes, m: bytes, mic_bytes: int) -> bytes:
    """CCM* forward transformation: the encrypted ``m`` followed by the MIC (``mic_bytes`` long).

    ``mic_bytes`` 0 encrypts only (level 4); to authenticate only (levels 1-3) give the whole
    payload in ``a`` and ``m = b""``.
    """
    key = _check_key(key)
    if len(nonce) != NONCE_BYTES:
        raise RadioError(f"nonce: must be {NONCE_BYTES} bytes, got {len(nonce)}")
    if mic_bytes == 0:
        return _ctr(key, nonce, bytes(m))
    if mic_bytes not in (4, 8, 16):
        raise RadioError(f"mic_bytes: must be 0, 4, 8 or 16, got {mic_bytes!r}")
    return _aesccm(key, mic_bytes).encrypt(nonce, bytes(m), bytes(a))


def ccm_star_decrypt(key: bytes, nonce: bytes, a: bytes, c: bytes, mic_bytes: int) -> bytes:
    """CCM* inverse transformation: ``c`` is the encrypted payload followed by its MIC.

    Raises
    ------
    SecurityError
        ``mic``: the MIC does not match (wrong key, nonce or a tampered frame).
    """
    key = _check_key(key)
    if mic_bytes == 0:
        return _ctr(key, nonce, bytes(c))
    if len(c) < mic_bytes:
        raise SecurityError("malformed", f"secured payload shorter than its {mic_bytes}-byte MIC")
    try:
        return _aesccm(key, mic_bytes).decrypt(nonce, bytes(c), bytes(a))
    except InvalidTag:
        raise SecurityError("mic", "MIC check failed") from None


# -- frames -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Layout:
    fcf: int
    frame_type: int
    mhr: int  # MAC header length (FCF to source address)
    src_mode: AddrMode
    src: int | None
    src_pan: int | None
    dst_mode: AddrMode
    dst: int | None


def _layout(body: bytes) -> _Layout:
    """Parse the MAC header of ``body`` (an MPDU without its FCS) far enough to secure it."""
    if len(body) < MIN_MPDU_BYTES - MAC_FCS_BYTES:
        raise SecurityError("malformed", f"MPDU too short: {len(body) + MAC_FCS_BYTES} bytes")
    fcf = int.from_bytes(body[:2], "little")
    modes_ = []
    for shift in (_FCF_DST_MODE_SHIFT, _FCF_SRC_MODE_SHIFT):
        raw = (fcf >> shift) & 0x3
        if raw == 1:
            raise SecurityError("malformed", "reserved addressing mode 1")
        modes_.append(AddrMode(raw))
    dst_mode, src_mode = modes_
    compression = bool(fcf & _FCF_PAN_ID_COMPRESSION)
    if compression and (dst_mode == AddrMode.NONE or src_mode == AddrMode.NONE):
        raise SecurityError("malformed", "PAN ID compression without both addresses")
    mhr = mac_header_bytes(dst_mode, src_mode, compression)
    if mhr > len(body):
        raise SecurityError("malformed", f"MAC header of {mhr} bytes in a {len(body)}-byte frame")
    pos = 3
    dst_pan = dst = None
    if dst_mode != AddrMode.NONE:
        dst_pan = int.from_bytes(body[pos : pos + 2], "little")
        n = 2 if dst_mode == AddrMode.SHORT else 8
        dst = int.from_bytes(body[pos + 2 : pos + 2 + n], "little")
        pos += 2 + n
    src = src_pan = None
    if src_mode != AddrMode.NONE:
        if compression:
            src_pan = dst_pan
        else:
            src_pan = int.from_bytes(body[pos : pos + 2], "little")
            pos += 2
        n = 2 if src_mode == AddrMode.SHORT else 8
        src = int.from_bytes(body[pos : pos + n], "little")
    return _Layout(fcf, fcf & 0x7, mhr, src_mode, src, src_pan, dst_mode, dst)


def _open_payload_bytes(frame_type: int, payload: bytes) -> int:
    """How many leading payload bytes stay in the clear under an ENC level (§7.5.8.2.1)."""
    if frame_type == FrameType.MAC_COMMAND:
        return min(1, len(payload))  # the command frame identifier
    if frame_type != FrameType.BEACON:
        return 0
    # superframe specification (2), GTS specification (1) [+ directions (1) + 3 per GTS],
    # pending address specification (1) + 2 per short + 8 per extended address
    pos = 2
    if len(payload) < pos + 1:
        raise SecurityError("malformed", "beacon payload truncated (GTS specification)")
    gts = payload[pos] & 0x7
    pos += 1 + ((1 + 3 * gts) if gts else 0)
    if len(payload) < pos + 1:
        raise SecurityError("malformed", "beacon payload truncated (pending address specification)")
    spec = payload[pos]
    pos += 1 + 2 * (spec & 0x7) + 8 * ((spec >> 4) & 0x7)
    if pos > len(payload):
        raise SecurityError("malformed", "beacon payload truncated (pending addresses)")
    return pos


def secure_mpdu(mpdu: bytes, key: bytes, ext_addr: int, aux: AuxSecurityHeader) -> bytes:
    """Secure an MPDU sent in the clear (FCS included): the outgoing frame procedure (§7.5.8.2.1).

    Sets the security enabled bit, inserts ``aux`` after the MAC header, encrypts the private
    payload (ENC levels), appends the MIC and a new FCS.

    Parameters
    ----------
    mpdu : bytes
        An unsecured 2006 frame (frame version 1), FCS included.
    key : bytes
        The 16-byte AES key.
    ext_addr : int
        The sender's extended address (the nonce's; the frame may carry a short source).
    aux : AuxSecurityHeader

    Raises
    ------
    RadioError
        The frame is already secured, is a 2003 frame or an ACK, or would exceed 127 bytes.
    """
    data = bytes(mpdu)
    body = data[:-MAC_FCS_BYTES]
    lay = _layout(body)
    if lay.fcf & _FCF_SECURITY:
        raise RadioError("security: the frame is already secured")
    if (lay.fcf >> _FCF_VERSION_SHIFT) & 0x3 != FRAME_VERSION_2006:
        raise RadioError("security: only 802.15.4-2006 frames (version 1) are secured this way")
    if lay.frame_type == FrameType.ACK:
        raise RadioError("security: acknowledgement frames are never secured")
    n = len(data) + aux.length + aux.mic_bytes
    if n > MAX_MPDU_BYTES:
        raise RadioError(
            f"payload: the secured MPDU would be {n} bytes, more than {MAX_MPDU_BYTES} "
            f"({len(data)} in the clear + {aux.length} auxiliary header + {aux.mic_bytes} MIC)"
        )
    fcf = lay.fcf | _FCF_SECURITY
    header = fcf.to_bytes(2, "little") + body[2 : lay.mhr] + aux.encode()
    payload = body[lay.mhr :]
    nonce = ccm_nonce(ext_addr, aux.frame_counter, aux.level)
    if aux.level & 0x4:
        k = _open_payload_bytes(lay.frame_type, payload)
        a, m = header + payload[:k], payload[k:]
        out = a + ccm_star_encrypt(key, nonce, a, m, aux.mic_bytes)
    else:
        a = header + payload
        out = a + ccm_star_encrypt(key, nonce, a, b"", aux.mic_bytes)
    return out + crc16_kermit(out).to_bytes(MAC_FCS_BYTES, "little")


def parse_secured(mpdu: bytes) -> tuple[_Layout, AuxSecurityHeader]:
    """The MAC header layout and auxiliary security header of a secured MPDU (FCS included)."""
    data = bytes(mpdu)
    body = data[:-MAC_FCS_BYTES]
    lay = _layout(body)
    if not lay.fcf & _FCF_SECURITY:
        raise SecurityError("unsecured", "the frame is not secured (security enabled bit clear)")
    aux = AuxSecurityHeader.decode(body, lay.mhr)
    if len(body) < lay.mhr + aux.length + aux.mic_bytes:
        raise SecurityError("malformed", "secured frame shorter than its headers and MIC")
    return lay, aux


def unsecure_mpdu(mpdu: bytes, key: bytes, ext_addr: int, aux: AuxSecurityHeader | None = None) -> bytes:
    """Check and decrypt a secured MPDU; returns it as sent in the clear (FCS recomputed).

    ``ext_addr`` is the source's extended address (the nonce's). The FCS is not checked here
    (the PHY did); replay and policy checks are :class:`LinkSecurity`'s.

    Raises
    ------
    SecurityError
        ``unsecured``, ``malformed`` or ``mic``.
    """
    data = bytes(mpdu)
    lay, parsed = parse_secured(data)
    aux = aux or parsed
    body = data[:-MAC_FCS_BYTES]
    header = body[: lay.mhr + aux.length]
    rest = body[lay.mhr + aux.length :]
    nonce = ccm_nonce(ext_addr, aux.frame_counter, aux.level)
    mic = aux.mic_bytes
    if aux.level & 0x4:
        k = _open_payload_bytes(lay.frame_type, rest[: len(rest) - mic])
        a = header + rest[:k]
        payload = rest[:k] + ccm_star_decrypt(key, nonce, a, rest[k:], mic)
    else:
        payload = rest[: len(rest) - mic]
        ccm_star_decrypt(key, nonce, header + payload, rest[len(rest) - mic :], mic)
    fcf = lay.fcf & ~_FCF_SECURITY
    out = fcf.to_bytes(2, "little") + body[2 : lay.mhr] + payload
    return out + crc16_kermit(out).to_bytes(MAC_FCS_BYTES, "little")


# -- one node's security state -----------------------------------------------------------------

#: ``listener(event, mpdu_on_air, reason)``: told of every frame a node accepts or rejects.
Listener = Callable[[str, bytes, str], None]


class LinkTap:
    """A node's link layer without security: passes every frame through, telling a listener.

    Installed only where something must watch a node's traffic (the ``[attack]`` accounting
    with security off); it changes no byte and no timing.
    """

    secured = False
    overhead_bytes = 0

    def __init__(self, listener: Listener | None = None) -> None:
        self.listener = listener
        self.stats: Counter[str] = Counter()

    def outgoing(self, mpdu: bytes) -> bytes:
        return mpdu

    def incoming(self, mpdu: bytes) -> bytes | None:
        self.stats["accepted"] += 1
        if self.listener is not None:
            self.listener("accepted", mpdu, "")
        return mpdu


class LinkSecurity:
    """One node's 802.15.4 security: the network key, its frame counter, the replay table.

    Parameters
    ----------
    key : bytes
        The deployment's 16-byte network key.
    ext_addr : int
        This node's extended address (the nonce of every frame it sends).
    level : SecurityLevel
        The level this node sends with and requires of every incoming frame.
    key_index : int
        Key identifier mode 1 with this key index (1..255).
    lookup : callable, optional
        ``lookup(short_addr) -> extended address or None``: the device table for frames sent
        from a short address (the robot's 0x0000 on a mote).
    frame_counter : int
        The first frame counter this node uses.

    Incoming frames are accepted when secured at ``level`` with this key index, from a known
    source that is not this node, with a frame counter above the last one accepted from that
    source and a valid MIC; anything else is counted in :attr:`stats` under its reason and
    dropped.
    """

    secured = True

    def __init__(self, key: bytes, ext_addr: int, level: SecurityLevel, *, key_index: int = 1,
                 lookup: Callable[[int], int | None] | None = None, frame_counter: int = 0,
                 listener: Listener | None = None) -> None:
        self.key = _check_key(key)
        self.ext_addr = int(ext_addr)
        self.level = SecurityLevel(int(level))
        self.key_index = int(key_index)
        AuxSecurityHeader(self.level, 0, 1, self.key_index)  # validates level and index
        self.lookup = lookup
        self.frame_counter = int(frame_counter)
        self.last_counter: dict[int, int] = {}  # source extended address -> last counter accepted
        self.listener = listener
        self.stats: Counter[str] = Counter()
        self.overhead_bytes = 1 + 4 + KEY_ID_BYTES[1] + mic_length(self.level)

    def outgoing(self, mpdu: bytes) -> bytes:
        """Secure ``mpdu`` with the next frame counter."""
        if self.frame_counter >= FRAME_COUNTER_MAX:
            raise SecurityError("counter", "frame counter exhausted: a new network key is needed")
        aux = AuxSecurityHeader(self.level, self.frame_counter, 1, self.key_index)
        out = secure_mpdu(mpdu, self.key, self.ext_addr, aux)
        self.frame_counter += 1
        self.stats["secured"] += 1
        return out

    def _reject(self, mpdu: bytes, reason: str) -> None:
        self.stats[f"rejected_{reason}"] += 1
        if self.listener is not None:
            self.listener("rejected", mpdu, reason)

    def check(self, mpdu: bytes) -> tuple[bytes, int, int]:
        """The incoming procedure: ``(mpdu in the clear, source extended address, counter)``.

        Raises :class:`SecurityError` with the reason; updates nothing.
        """
        lay, aux = parse_secured(mpdu)
        if aux.level != self.level:
            raise SecurityError("level", f"security level {int(aux.level)}, this network uses {int(self.level)}")
        if aux.key_id_mode != 1 or aux.key_index != self.key_index:
            raise SecurityError("key", f"unknown key (mode {aux.key_id_mode}, index {aux.key_index})")
        if lay.src_mode == AddrMode.EXTENDED:
            src = lay.src
        elif lay.src_mode == AddrMode.SHORT and self.lookup is not None:
            src = self.lookup(int(lay.src))  # type: ignore[arg-type]
        else:
            src = None
        if src is None:
            raise SecurityError("device", "source not in the device table")
        if src == self.ext_addr:
            raise SecurityError("own", "a frame from this node's own address")
        if aux.frame_counter == FRAME_COUNTER_MAX:
            raise SecurityError("counter", "frame counter 0xFFFFFFFF")
        last = self.last_counter.get(src)
        if last is not None and aux.frame_counter <= last:
            raise SecurityError("replay", f"frame counter {aux.frame_counter} <= {last} already accepted")
        return unsecure_mpdu(mpdu, self.key, src, aux), src, aux.frame_counter

    def incoming(self, mpdu: bytes) -> bytes | None:
        """The frame in the clear if it passes :meth:`check` (the replay table updated), else None."""
        try:
            plain, src, counter = self.check(mpdu)
        except SecurityError as exc:
            self._reject(mpdu, exc.reason)
            return None
        self.last_counter[src] = counter
        self.stats["accepted"] += 1
        if self.listener is not None:
            self.listener("accepted", mpdu, "")
        return plain

    def rejected(self) -> dict[str, int]:
        """Frames rejected, by reason."""
        return {k[len("rejected_"):]: v for k, v in sorted(self.stats.items()) if k.startswith("rejected_")}
