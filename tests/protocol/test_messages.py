"""Protocol messages: byte layouts, round trips, frame helpers, fuzzing."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wsrn.errors import DecodeError, RadioError
from wsrn.protocol import (
    GET_MAC_HEADER_BYTES,
    HELLO_MAC_HEADER_BYTES,
    REPORT_MAC_HEADER_BYTES,
    SYNC_MAC_HEADER_BYTES,
    WSRN_PAN_ID,
    Hello,
    MsgType,
    RssiGet,
    RssiReport,
    Sync,
    decode_message,
    encode_message,
    frame_message,
    get_frame,
    hello_frame,
    max_get_order,
    max_hello_info_bytes,
    max_report_entries,
    report_frame,
    sync_frame,
)
from wsrn.radio import (
    BROADCAST_SHORT,
    MAX_MPDU_BYTES,
    AddrMode,
    FrameType,
    MacFrame,
    decode_frame,
    encode_frame,
)

FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
MAC = 0x0012_4B00_DEAD_BEEF

# -- exact byte layouts ---------------------------------------------------------------------------


def test_hello_bytes():
    msg = Hello(name="box", profile="carton", size_mm=(300, 200, 0x1234), info=b"\x07", seq=9)
    expected = (
        b"\x11"  # version 1, type HELLO
        + b"\x09"  # seq
        + b"\x2c\x01\xc8\x00\x34\x12"  # size_mm, u16 LE
        + b"\x03box"
        + b"\x06carton"
        + b"\x01\x07"
    )
    assert encode_message(msg) == expected
    assert decode_message(expected) == msg


def test_sync_bytes():
    msg = Sync(tmp_addr=3, rendezvous_us=0x01020304)
    assert encode_message(msg) == b"\x12\x03\x04\x03\x02\x01"


def test_rssi_get_bytes():
    msg = RssiGet(round=0x0102, next_channel=26, slot_us=10_000, order=(2, 1, 3))
    assert encode_message(msg) == b"\x13\x02\x01\x1a\x10\x27\x00\x00\x03\x02\x01\x03"


def test_rssi_report_bytes():
    msg = RssiReport(tmp_addr=2, round=5, next_channel=12, rssi_dbm=(-60, None, 127, -127))
    assert encode_message(msg) == b"\x14\x02\x05\x00\x0c\x04\xc4\x80\x7f\x81"
    assert decode_message(b"\x14\x02\x05\x00\x0c\x04\xc4\x80\x7f\x81") == msg


def test_unicode_name():
    msg = Hello(name="peluche ñ", profile="plush", size_mm=(1, 2, 3))
    assert decode_message(encode_message(msg)).name == "peluche ñ"
    assert encode_message(msg)[8] == len("peluche ñ".encode())  # byte length, not characters


# -- validation when building ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: Hello("x" * 33, "p", (1, 2, 3)), "name"),
        (lambda: Hello("é" * 17, "p", (1, 2, 3)), "name"),  # 34 UTF-8 bytes
        (lambda: Hello("n", "p" * 33, (1, 2, 3)), "profile"),
        (lambda: Hello("n", "p", (1, 2)), "size_mm"),
        (lambda: Hello("n", "p", (1, 2, 70000)), r"size_mm\[2\]"),
        (lambda: Hello("n", "p", (1, 2, 3), info=bytes(256)), "info"),
        (lambda: Hello("n", "p", (1, 2, 3), seq=256), "seq"),
        (lambda: Hello(5, "p", (1, 2, 3)), "name"),
        (lambda: Sync(0, 1), "tmp_addr"),
        (lambda: Sync(255, 1), "tmp_addr"),
        (lambda: Sync(1, -1), "rendezvous_us"),
        (lambda: Sync(1, 2**32), "rendezvous_us"),
        (lambda: RssiGet(2**16, 11, 1, (1,)), "round"),
        (lambda: RssiGet(0, 10, 1, (1,)), "next_channel"),
        (lambda: RssiGet(0, 27, 1, (1,)), "next_channel"),
        (lambda: RssiGet(0, 11, 0, (1,)), "slot_us"),
        (lambda: RssiGet(0, 11, 1, ()), "order"),
        (lambda: RssiGet(0, 11, 1, (1, 2, 1)), "duplicate"),
        (lambda: RssiGet(0, 11, 1, (0,)), r"order\[0\]"),
        (lambda: RssiGet(0, 11, 1, (1, 255)), r"order\[1\]"),
        (lambda: RssiReport(1, 0, 11, ()), "rssi_dbm"),
        (lambda: RssiReport(1, 0, 11, (-128,)), r"rssi_dbm\[0\]"),
        (lambda: RssiReport(1, 0, 11, (None, 128)), r"rssi_dbm\[1\]"),
        (lambda: RssiReport(1, 0, 11, (None,) * 256), "rssi_dbm"),
        (lambda: RssiReport(0, 0, 11, (None,)), "tmp_addr"),
    ],
)
def test_invalid_values_raise_radio_error(build, field):
    with pytest.raises(RadioError, match=field):
        build()


def test_sequences_become_tuples():
    g = RssiGet(0, 11, 1, [3, 4])
    assert g.order == (3, 4)
    h = Hello("n", "p", [1, 2, 3], info=bytearray(b"ab"))
    assert h.size_mm == (1, 2, 3) and h.info == b"ab"
    assert len({g, h}) == 2  # hashable


def test_encode_rejects_non_message():
    with pytest.raises(RadioError, match="not a protocol message"):
        encode_message("hello")


# -- decoding errors -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        (b"", "empty payload"),
        (b"\x31\x00", "unsupported message format version 3"),
        (b"\x21\x00", "HELLO: format version 2 is only for"),
        (b"\x01\x00", "unsupported message format version 0"),
        (b"\x15", "unknown message type 5"),
        (b"\x10", "unknown message type 0"),
        (b"\x12\x01\x00\x00", "truncated field 'tmp_addr/rendezvous_us'"),
        (b"\x12\x01\x00\x00\x00\x00\xff", "1 trailing bytes"),
        (b"\x12\x00\x00\x00\x00\x00", r"tmp_addr: must be in 1..254 \(or 256..65533, wide\), got 0"),
        (b"\x11\x00" + bytes(6) + b"\x02\xff\xfe\x00\x00", "invalid UTF-8 in name"),
        (b"\x11\x00" + bytes(6) + b"\x05ab", "truncated field 'name'"),
        (b"\x11\x00" + bytes(6) + b"\x00", "truncated field 'profile length'"),
        (b"\x11\x00" + bytes(6) + b"\x21" + b"a" * 33 + b"\x00\x00", "name: 33 UTF-8 bytes"),
        (b"\x11\x00" + bytes(6) + b"\x00\x00\x03ab", "truncated field 'info'"),
        (b"\x13\x00\x00\x0b\x01\x00\x00\x00\x02\x01", "truncated field 'order'"),
        (b"\x13\x00\x00\x0b\x01\x00\x00\x00\x02\x01\x01", "duplicate"),
        (b"\x13\x00\x00\x0a\x01\x00\x00\x00\x01\x01", "next_channel"),
        (b"\x13\x00\x00\x0b\x01\x00\x00\x00\x00", "at least one"),
        (b"\x14\x01\x00\x00\x0b\x00", "rssi_dbm: must have 1..255 entries, got 0"),
        (b"\x14\x01\x00\x00\x0b\x02\x80", "truncated field 'rssi_dbm'"),
        (b"\x14\xff\x00\x00\x0b\x01\x80", "tmp_addr"),
        (42, "must be bytes"),
    ],
)
def test_decode_errors_say_what_is_wrong(payload, message):
    with pytest.raises(DecodeError, match=message):
        decode_message(payload)


# -- frames ---------------------------------------------------------------------------------------


def test_header_sizes():
    assert HELLO_MAC_HEADER_BYTES == 15
    assert SYNC_MAC_HEADER_BYTES == 15
    assert GET_MAC_HEADER_BYTES == REPORT_MAC_HEADER_BYTES == 9


def test_hello_frame_addressing():
    h = Hello("box", "carton", (1, 2, 3))
    f = hello_frame(7, MAC, h)
    assert (f.frame_type, f.seq, f.dst_pan, f.src_pan) == (FrameType.DATA, 7, WSRN_PAN_ID, 0x22A5)
    assert (f.src_mode, f.src) == (AddrMode.EXTENDED, MAC)
    assert (f.dst_mode, f.dst) == (AddrMode.SHORT, 0xFFFF)
    mpdu = encode_frame(f)
    assert mpdu[:3] == b"\x41\xd8\x07"
    assert mpdu[3:15] == b"\xa5\x22\xff\xff" + MAC.to_bytes(8, "little")
    assert frame_message(decode_frame(mpdu)) == h


def test_sync_frame_addressing():
    s = Sync(4, 123_456)
    f = sync_frame(1, 0x0000, MAC, s)
    assert (f.src_mode, f.src, f.dst_mode, f.dst) == (AddrMode.SHORT, 0, AddrMode.EXTENDED, MAC)
    assert f.header_bytes == SYNC_MAC_HEADER_BYTES
    assert frame_message(decode_frame(encode_frame(f))) == s


def test_get_and_report_frame_addressing():
    g = RssiGet(1, 20, 10_000, (5, 6))
    fg = get_frame(2, g)
    assert (fg.src, fg.dst, fg.src_mode, fg.dst_mode) == (0, BROADCAST_SHORT, AddrMode.SHORT,
                                                          AddrMode.SHORT)
    r = RssiReport(6, 1, 20, (-70, -80))
    fr = report_frame(3, r)
    assert (fr.src, fr.dst) == (6, BROADCAST_SHORT)
    assert frame_message(decode_frame(encode_frame(fg))) == g
    assert frame_message(decode_frame(encode_frame(fr))) == r


def test_frame_message_checks_convention():
    report = encode_message(RssiReport(6, 1, 20, (-70,)))
    wrong_src = MacFrame.data(0, WSRN_PAN_ID, 7, AddrMode.SHORT, 0xFFFF, AddrMode.SHORT, report)
    with pytest.raises(DecodeError, match="wrong addressing"):
        frame_message(wrong_src)
    foreign = MacFrame.data(0, 0x1234, 6, AddrMode.SHORT, 0xFFFF, AddrMode.SHORT, report)
    with pytest.raises(DecodeError, match="foreign PAN 0x1234"):
        frame_message(foreign)
    hello = encode_message(Hello("a", "b", (1, 1, 1)))
    short_hello = MacFrame.data(0, WSRN_PAN_ID, 7, AddrMode.SHORT, 0xFFFF, AddrMode.SHORT, hello)
    with pytest.raises(DecodeError, match="Hello with wrong addressing"):
        frame_message(short_hello)
    with pytest.raises(DecodeError, match="not a data frame"):
        frame_message(MacFrame.ack(1))
    garbage = MacFrame.data(0, WSRN_PAN_ID, 7, AddrMode.SHORT, 0xFFFF, AddrMode.SHORT, b"\x99")
    with pytest.raises(DecodeError, match="unsupported message format version 9"):
        frame_message(garbage)


def test_capacity_limits_are_exact():
    n = max_get_order()
    assert n == 107
    assert len(encode_frame(get_frame(0, RssiGet(0, 11, 1, tuple(range(1, n + 1)))))) == 127
    with pytest.raises(RadioError, match="128 bytes"):
        encode_frame(get_frame(0, RssiGet(0, 11, 1, tuple(range(1, n + 2)))))
    m = max_report_entries()
    assert m == 110
    assert len(encode_frame(report_frame(0, RssiReport(1, 0, 11, (None,) * m)))) == 127
    with pytest.raises(RadioError, match="128 bytes"):
        encode_frame(report_frame(0, RssiReport(1, 0, 11, (None,) * (m + 1))))
    assert max_report_entries() >= n + 1  # a full GET's last reporter fits all its entries
    for name, profile in (("", ""), ("a" * 32, "b" * 32), ("é" * 16, "x")):
        k = max_hello_info_bytes(name, profile)
        full = Hello(name, profile, (0, 0, 0), bytes(k))
        assert len(encode_frame(hello_frame(0, MAC, full))) == 127
        with pytest.raises(RadioError, match="128 bytes"):
            encode_frame(hello_frame(0, MAC, Hello(name, profile, (0, 0, 0), bytes(k + 1))))
    assert max_hello_info_bytes("a" * 32, "b" * 32) == 35
    assert max_get_order(100) == 16 and max_get_order(200) == 0


# -- hypothesis ----------------------------------------------------------------------------------

_text = st.text(max_size=32).filter(lambda s: len(s.encode("utf-8")) <= 32)
_tmp = st.integers(1, 254)
_ch = st.integers(11, 26)

hellos = st.builds(
    Hello,
    name=_text,
    profile=_text,
    size_mm=st.tuples(*[st.integers(0, 65535)] * 3),
    info=st.binary(max_size=255),
    seq=st.integers(0, 255),
)
syncs = st.builds(Sync, tmp_addr=_tmp, rendezvous_us=st.integers(0, 2**32 - 1))
gets = st.builds(
    RssiGet,
    round=st.integers(0, 65535),
    next_channel=_ch,
    slot_us=st.integers(1, 2**32 - 1),
    order=st.lists(_tmp, min_size=1, max_size=254, unique=True).map(tuple),
)
reports = st.builds(
    RssiReport,
    tmp_addr=_tmp,
    round=st.integers(0, 65535),
    next_channel=_ch,
    rssi_dbm=st.lists(st.none() | st.integers(-127, 127), min_size=1, max_size=255).map(tuple),
)
messages = hellos | syncs | gets | reports


@given(messages)
@settings(max_examples=300, deadline=None)
def test_message_round_trip(msg):
    payload = encode_message(msg)
    assert payload[0] >> 4 == 1
    assert MsgType(payload[0] & 0x0F).name.replace("_", "").lower() == type(msg).__name__.lower()
    assert decode_message(payload) == msg
    assert decode_message(bytearray(payload)) == msg


@given(st.one_of(
    st.tuples(st.just("hello"), hellos.filter(lambda h: len(h.info) <= 35)),
    st.tuples(st.just("sync"), syncs),
    st.tuples(st.just("get"), gets.filter(lambda g: len(g.order) <= 107)),
    st.tuples(st.just("report"), reports.filter(lambda r: len(r.rssi_dbm) <= 110)),
), st.integers(0, 255))
@settings(max_examples=200, deadline=None)
def test_frame_round_trip(kind_msg, seq):
    kind, msg = kind_msg
    frame = {
        "hello": lambda: hello_frame(seq, MAC, msg),
        "sync": lambda: sync_frame(seq, 0, MAC, msg),
        "get": lambda: get_frame(seq, msg),
        "report": lambda: report_frame(seq, msg),
    }[kind]()
    if kind == "hello" and frame.mpdu_bytes > MAX_MPDU_BYTES:
        return  # long name + profile + info: too big for one frame (tested above)
    mpdu = encode_frame(frame)
    assert frame_message(decode_frame(mpdu)) == msg


def _decode_or_decode_error(data):
    try:
        msg = decode_message(data)
    except DecodeError as exc:
        assert str(exc)
        return None
    assert encode_message(msg) == bytes(data)  # the encoding is canonical
    return msg


@given(st.binary(max_size=64))
@FUZZ
def test_fuzz_random_bytes(data):
    _decode_or_decode_error(data)


@given(st.sampled_from([0x11, 0x12, 0x13, 0x14]), st.binary(max_size=64))
@FUZZ
def test_fuzz_random_bodies_of_each_type(type_byte, body):
    _decode_or_decode_error(bytes([type_byte]) + body)


@given(messages, st.data())
@FUZZ
def test_fuzz_mutated_and_truncated(msg, data):
    payload = bytearray(encode_message(msg))
    action = data.draw(st.sampled_from(["flip", "truncate", "extend", "set"]))
    if action == "truncate":
        cut = data.draw(st.integers(0, len(payload) - 1))
        payload = payload[:cut]
        assert _decode_or_decode_error(bytes(payload)) is None  # no prefix is a valid message
        return
    if action == "extend":
        payload += data.draw(st.binary(min_size=1, max_size=4))
        with pytest.raises(DecodeError, match="trailing"):
            decode_message(bytes(payload))
        return
    i = data.draw(st.integers(0, len(payload) - 1))
    if action == "flip":
        payload[i] ^= data.draw(st.integers(1, 255))
    else:
        payload[i] = data.draw(st.sampled_from([0, 1, 0x7F, 0x80, 0xFE, 0xFF]))
    _decode_or_decode_error(bytes(payload))


@given(messages, st.integers(0, 255), st.data())
@FUZZ
def test_fuzz_frame_message_on_mutated_frames(msg, seq, data):
    payload = bytearray(encode_message(msg))
    i = data.draw(st.integers(0, len(payload) - 1))
    payload[i] ^= data.draw(st.integers(0, 255))
    src = data.draw(st.integers(0, 0xFFFF))
    frame = MacFrame.data(seq, WSRN_PAN_ID, src, AddrMode.SHORT, 0xFFFF, AddrMode.SHORT,
                          bytes(payload))
    try:
        frame_message(frame)
    except DecodeError:
        pass



def test_docs_examples():
    """The hex dumps in docs/protocol.md are what the code produces."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text("utf-8")
    mac = 0x00124B0001020304
    frames = [
        hello_frame(0x01, mac, Hello("box", "carton", (300, 200, 150), info=b"\x01", seq=7)),
        sync_frame(0x02, 0x0000, mac, Sync(tmp_addr=1, rendezvous_us=1_500_000)),
        get_frame(0x03, RssiGet(round=1, next_channel=16, slot_us=10_000, order=(1, 2))),
        report_frame(0x04, RssiReport(2, 1, 16, (-62, -71, None))),
        MacFrame.ack(0x6A),
    ]
    for frame in frames:
        dump = encode_frame(frame).hex(" ")
        assert f"\n{dump}\n" in doc, dump
