"""IEEE 802.15.4-2006 security: AES-CCM* against the standard's own vectors (Annex C.2),
the auxiliary security header, round trips, tampering, replay, fuzzing."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wsrn.errors import DecodeError, RadioError
from wsrn.protocol._messages import Hello, hello_frame
from wsrn.radio import MAX_MPDU_BYTES, AddrMode, MacFrame, crc16_kermit, decode_frame, encode_frame
from wsrn.radio._security import (
    AuxSecurityHeader,
    LinkSecurity,
    SecurityError,
    SecurityLevel,
    ccm_nonce,
    ccm_star_decrypt,
    ccm_star_encrypt,
    level_for,
    mic_length,
    parse_secured,
    secure_mpdu,
    unsecure_mpdu,
)

FUZZ = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])

#: Annex C.2: the key C0 C1 ... CF, the source ACDE480000000001, frame counter 5, PAN 0x4321.
KEY = bytes(range(0xC0, 0xD0))
SRC = 0xACDE480000000001


def _fcs(body: bytes) -> bytes:
    return body + crc16_kermit(body).to_bytes(2, "little")


# -- the standard's vectors ------------------------------------------------------------------------

#: C.2.1: a beacon frame (superframe spec CF55, no GTS, no pending addresses, beacon payload
#: 51 52 53 54) at level 2, MIC-64, key identifier mode 0.
C21_CLEAR = bytes.fromhex("00D0842143010000000048DEAC" "55CF000051525354")
C21_SECURED = bytes.fromhex("08D0842143010000000048DEAC" "0205000000" "55CF000051525354" "223BC1EC841AB553")
C21_NONCE = bytes.fromhex("ACDE480000000001" "00000005" "02")
#: C.2.2: a data frame (ACK request, PAN ID compression, both addresses extended) with the
#: payload "abcd" at level 4 (ENC, no MIC).
C22_CLEAR = bytes.fromhex("61DC842143020000000048DEAC010000000048DEAC" "61626364")
C22_SECURED = bytes.fromhex("69DC842143020000000048DEAC010000000048DEAC" "0405000000" "D43E022B")
#: C.2.3: a MAC command frame (association request, capability CE) at level 6 (ENC-MIC-64):
#: the command identifier stays in the clear.
C23_CLEAR = bytes.fromhex("23DC842143020000000048DEACFFFF010000000048DEAC" "01CE")
C23_SECURED = bytes.fromhex("2BDC842143020000000048DEACFFFF010000000048DEAC" "0605000000" "01D84FDE529061F9C6F1")


@pytest.mark.parametrize(
    "clear, secured, level",
    [(C21_CLEAR, C21_SECURED, SecurityLevel.MIC_64), (C22_CLEAR, C22_SECURED, SecurityLevel.ENC),
     (C23_CLEAR, C23_SECURED, SecurityLevel.ENC_MIC_64)],
    ids=["C.2.1-beacon", "C.2.2-data", "C.2.3-command"],
)
def test_annex_c2_vectors_secure_and_unsecure(clear: bytes, secured: bytes, level: SecurityLevel) -> None:
    aux = AuxSecurityHeader(level, 5, key_id_mode=0)
    out = secure_mpdu(_fcs(clear), KEY, SRC, aux)
    assert out[:-2] == secured  # the standard lists the frames without their FCS
    assert int.from_bytes(out[-2:], "little") == crc16_kermit(secured)
    lay, parsed = parse_secured(out)
    assert parsed == aux
    assert unsecure_mpdu(out, KEY, SRC) == _fcs(clear)


def test_annex_c21_nonce_and_raw_ccm() -> None:
    assert ccm_nonce(SRC, 5, 2) == C21_NONCE
    mic = ccm_star_encrypt(KEY, C21_NONCE, C21_SECURED[:-8], b"", 8)
    assert mic == C21_SECURED[-8:]
    assert ccm_star_decrypt(KEY, C21_NONCE, C21_SECURED[:-8], mic, 8) == b""


def test_annex_c22_encryption_only_is_aes_ctr_with_ccm_counter_blocks() -> None:
    nonce = ccm_nonce(SRC, 5, 4)
    assert ccm_star_encrypt(KEY, nonce, b"", b"abcd", 0) == bytes.fromhex("D43E022B")
    assert ccm_star_decrypt(KEY, nonce, b"", bytes.fromhex("D43E022B"), 0) == b"abcd"


def test_a_wrong_key_nonce_or_bit_fails_the_mic() -> None:
    out = secure_mpdu(_fcs(C23_CLEAR), KEY, SRC, AuxSecurityHeader(SecurityLevel.ENC_MIC_64, 5, 0))
    with pytest.raises(SecurityError) as e:
        unsecure_mpdu(out, bytes(16), SRC)
    assert e.value.reason == "mic"
    with pytest.raises(SecurityError):
        unsecure_mpdu(out, KEY, SRC + 1)  # another source: another nonce
    for i in range(len(out) - 2):  # every byte of the MHR, aux header, payload and MIC is covered
        bad = bytearray(out)
        bad[i] ^= 0x01
        with pytest.raises(SecurityError):
            unsecure_mpdu(bytes(bad), KEY, SRC)


# -- levels, header ----------------------------------------------------------------------------------


def test_levels_and_mic_lengths() -> None:
    assert [mic_length(lv) for lv in range(8)] == [0, 4, 8, 16, 0, 4, 8, 16]
    assert level_for(4, True) == SecurityLevel.ENC_MIC_32
    assert level_for(16, False) == SecurityLevel.MIC_128
    assert level_for(0, True) == SecurityLevel.ENC
    with pytest.raises(RadioError):
        level_for(0, False)
    with pytest.raises(RadioError):
        level_for(6, True)


@given(level=st.integers(1, 7), counter=st.integers(0, 0xFFFFFFFF), mode=st.integers(0, 3),
       index=st.integers(1, 255), src=st.binary(min_size=8, max_size=8))
@FUZZ
def test_aux_header_round_trip(level: int, counter: int, mode: int, index: int, src: bytes) -> None:
    aux = AuxSecurityHeader(SecurityLevel(level), counter, mode, index, src[: {0: 0, 1: 0, 2: 4, 3: 8}[mode]])
    raw = aux.encode()
    assert len(raw) == aux.length == 5 + (0, 1, 5, 9)[mode]
    back = AuxSecurityHeader.decode(b"\xAA" + raw, 1)
    assert back.encode() == raw
    assert back.level == aux.level and back.frame_counter == counter


@given(st.binary(max_size=20))
@FUZZ
def test_aux_header_decoder_gives_only_the_typed_error(data: bytes) -> None:
    try:
        AuxSecurityHeader.decode(data)
    except SecurityError as exc:
        assert exc.reason == "malformed"


# -- wsrn frames -------------------------------------------------------------------------------------

MAC = 0x00124B0001020304


def _hello(seq: int = 1, info: bytes = b"") -> bytes:
    return encode_frame(hello_frame(seq, MAC, Hello(name="box", profile="carton", size_mm=(300, 200, 150),
                                                    info=info)))


@given(data=st.data(), mic=st.sampled_from([0, 4, 8, 16]), enc=st.booleans(), counter=st.integers(0, 2**32 - 2))
@FUZZ
def test_any_wsrn_frame_round_trips_at_every_level(data: st.DataObject, mic: int, enc: bool, counter: int) -> None:
    if mic == 0 and not enc:
        enc = True
    level = level_for(mic, enc)
    payload = data.draw(st.binary(min_size=1, max_size=MAX_MPDU_BYTES - 9 - 2 - 6 - mic))
    mode = data.draw(st.sampled_from([AddrMode.SHORT, AddrMode.EXTENDED]))
    src = data.draw(st.integers(0, 0xFFFF if mode == AddrMode.SHORT else 2**64 - 1))
    clear = encode_frame(MacFrame.data(7, 0x22A5, src, mode, 0xFFFF, AddrMode.SHORT, payload))
    if len(clear) + 6 + mic > MAX_MPDU_BYTES:
        return
    aux = AuxSecurityHeader(level, counter, 1, 1)
    out = secure_mpdu(clear, KEY, MAC, aux)
    assert len(out) == len(clear) + 6 + mic
    if enc and len(payload) >= 4:
        assert payload not in out
    assert unsecure_mpdu(out, KEY, MAC) == clear
    with pytest.raises(DecodeError):
        decode_frame(out)  # the plain decoder refuses secured frames


def test_the_127_byte_limit_holds() -> None:
    clear = encode_frame(MacFrame.data(1, 0x22A5, 1, AddrMode.SHORT, 0xFFFF, AddrMode.SHORT, bytes(116)))
    assert len(clear) == 127
    with pytest.raises(RadioError, match="127"):
        secure_mpdu(clear, KEY, MAC, AuxSecurityHeader(SecurityLevel.ENC_MIC_32, 0))


@given(st.binary(max_size=130))
@FUZZ
def test_the_incoming_procedure_gives_only_the_typed_error(data: bytes) -> None:
    node = LinkSecurity(KEY, 0x1, SecurityLevel.ENC_MIC_32)
    assert node.incoming(data) is None or isinstance(node.incoming(data), bytes)


# -- one node's state: counters, replay, policy ---------------------------------------------------


def _pair(level: SecurityLevel = SecurityLevel.ENC_MIC_32) -> tuple[LinkSecurity, LinkSecurity]:
    sender = LinkSecurity(KEY, MAC, level)
    receiver = LinkSecurity(KEY, 0x00124B00000000FF, level, lookup={0x0000: MAC}.get)
    return sender, receiver


def test_frame_counter_per_sender_and_replay_rejection_per_source() -> None:
    a, rx = _pair()
    b = LinkSecurity(KEY, MAC + 1, SecurityLevel.ENC_MIC_32)
    f1, f2 = a.outgoing(_hello(1)), a.outgoing(_hello(2))
    assert parse_secured(f1)[1].frame_counter == 0 and parse_secured(f2)[1].frame_counter == 1
    assert a.frame_counter == 2
    g1 = b.outgoing(encode_frame(hello_frame(1, MAC + 1, Hello("b", "c", (1, 1, 1)))))
    assert parse_secured(g1)[1].frame_counter == 0  # its own counter
    assert rx.incoming(f2) == _hello(2)
    assert rx.incoming(f1) is None  # older than the last accepted from this source
    assert rx.incoming(f2) is None  # the same frame again
    assert rx.incoming(g1) is not None  # another source, its own counter
    assert rx.rejected() == {"replay": 2}
    assert rx.last_counter == {MAC: 1, MAC + 1: 0}


def test_policy_rejections_name_their_reason() -> None:
    a, rx = _pair()
    assert rx.incoming(_hello()) is None  # in the clear
    assert rx.incoming(LinkSecurity(KEY, MAC, SecurityLevel.ENC_MIC_64).outgoing(_hello())) is None
    assert rx.incoming(LinkSecurity(KEY, MAC, SecurityLevel.ENC_MIC_32, key_index=2).outgoing(_hello())) is None
    assert rx.incoming(LinkSecurity(bytes(16), MAC, SecurityLevel.ENC_MIC_32).outgoing(_hello())) is None
    own = LinkSecurity(KEY, rx.ext_addr, SecurityLevel.ENC_MIC_32)
    assert rx.incoming(own.outgoing(encode_frame(hello_frame(1, rx.ext_addr, Hello("x", "y", (1, 1, 1)))))) is None
    # a short source: the device table gives its extended address (0x0000 is MAC), else refused
    from wsrn.protocol._messages import RssiGet, get_frame

    get = encode_frame(get_frame(3, RssiGet(round=1, next_channel=16, slot_us=10_000, order=(1, 2))))
    assert rx.incoming(a.outgoing(get)) == get
    stranger = LinkSecurity(KEY, 0x42, SecurityLevel.ENC_MIC_32)
    from dataclasses import replace

    other = encode_frame(replace(decode_frame(get), src=0x0007))
    assert rx.incoming(stranger.outgoing(other)) is None
    assert rx.rejected() == {"device": 1, "key": 1, "level": 1, "mic": 1, "own": 1, "unsecured": 1}


def test_mic_only_levels_send_the_payload_in_the_clear_enc_levels_do_not() -> None:
    clear = _hello()
    for mic in (4, 8, 16):
        out = LinkSecurity(KEY, MAC, level_for(mic, False)).outgoing(clear)
        assert clear[15:-2] in out and len(out) == len(clear) + 6 + mic
        out = LinkSecurity(KEY, MAC, level_for(mic, True)).outgoing(clear)
        assert b"carton" not in out and len(out) == len(clear) + 6 + mic


def test_an_exhausted_frame_counter_is_refused() -> None:
    node = LinkSecurity(KEY, MAC, SecurityLevel.ENC_MIC_32, frame_counter=0xFFFFFFFE)
    node.outgoing(_hello())
    with pytest.raises(SecurityError) as e:
        node.outgoing(_hello())
    assert e.value.reason == "counter"
