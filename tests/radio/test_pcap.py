"""pcap writer and reader."""

from __future__ import annotations

import re
import shutil
import struct
import subprocess
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wsrn.errors import PcapError, RadioError
from wsrn.protocol import Hello, RssiGet, get_frame, hello_frame
from wsrn.radio import (
    LINKTYPE_IEEE802_15_4_TAP,
    LINKTYPE_IEEE802_15_4_WITHFCS,
    PcapWriter,
    encode_frame,
    mpdus,
    read_pcap,
    split_tap,
    tap_header,
)


def _frames() -> list[bytes]:
    hello = hello_frame(1, 0x0012_4B00_0102_0304, Hello("box", "carton", (300, 200, 100)))
    get = get_frame(2, RssiGet(round=1, next_channel=15, slot_us=10_000, order=(1, 2)))
    return [encode_frame(hello), encode_frame(get)]


def test_header_bytes(tmp_path):
    path = tmp_path / "a.pcap"
    with PcapWriter(path) as w:
        w.write(1.25, b"\x01\x02\x03")
    data = path.read_bytes()
    assert data[:4] == b"\x4d\x3c\xb2\xa1"  # 0xA1B23C4D little-endian: nanosecond pcap
    assert struct.unpack("<HHiIII", data[4:24]) == (2, 4, 0, 0, 65535, 195)
    assert struct.unpack("<IIII", data[24:40]) == (1, 250_000_000, 3, 3)
    assert data[40:] == b"\x01\x02\x03"


def test_round_trip(tmp_path):
    path = tmp_path / "cap.pcap"
    records = [(0.0, b""), (1.5, _frames()[0]), (2.000000123, _frames()[1]), (4e6, b"\xff" * 127)]
    with PcapWriter(path) as w:
        for ts, mpdu in records:
            w.write(ts, mpdu)
        assert w.records == 4
        assert not path.exists()  # only the temporary file exists until close
    linktype, got = read_pcap(path)
    assert linktype == LINKTYPE_IEEE802_15_4_WITHFCS
    assert [m for _, m in got] == [m for _, m in records]
    for (ts, _), (ts_got, _) in zip(records, got, strict=True):
        assert ts_got == pytest.approx(ts, abs=1e-9)
    assert list(tmp_path.iterdir()) == [path]


@given(st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 999_999_999),
                          st.binary(max_size=200)), max_size=20))
@settings(max_examples=30, deadline=None)
def test_round_trip_exact_nanoseconds(tmp_path_factory, records):
    path = tmp_path_factory.mktemp("p") / "x.pcap"
    with PcapWriter(path, linktype=147) as w:
        for sec, ns, data in records:
            w.write(sec + ns * 1e-9, data)
    linktype, got = read_pcap(path)
    assert linktype == 147
    assert [d for _, d in got] == [d for _, _, d in records]
    raw = path.read_bytes()
    pos = 24
    for sec, ns, data in records:  # on disk: the nanosecond (float sum rounding: +-1 ns)
        s, f, _, _ = struct.unpack_from("<IIII", raw, pos)
        assert abs((s * 10**9 + f) - (sec * 10**9 + ns)) <= 1
        pos += 16 + len(data)


def test_writer_replaces_existing_file(tmp_path):
    path = tmp_path / "cap.pcap"
    path.write_bytes(b"old")
    with PcapWriter(path) as w:
        w.write(0.0, b"new")
    assert read_pcap(path)[1] == [(0.0, b"new")]


def test_writer_leaves_nothing_on_exception(tmp_path):
    path = tmp_path / "cap.pcap"
    with pytest.raises(RuntimeError, match="boom"), PcapWriter(path) as w:
        w.write(0.0, b"x")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_writer_keeps_old_file_on_exception(tmp_path):
    path = tmp_path / "cap.pcap"
    path.write_bytes(b"previous")
    with pytest.raises(ValueError), PcapWriter(path) as w:
        w.write(0.0, b"x")
        raise ValueError
    assert path.read_bytes() == b"previous"
    assert list(tmp_path.iterdir()) == [path]


def test_writer_errors(tmp_path):
    w = PcapWriter(tmp_path / "e.pcap")
    for ts in (-1e-3, float("nan"), float("inf"), 2.0**33, "1"):
        with pytest.raises(RadioError, match="ts_s: must be"):
            w.write(ts, b"")
    with pytest.raises(RadioError, match="mpdu"):
        w.write(0.0, 5)
    with pytest.raises(RadioError, match="snaplen"):
        w.write(0.0, bytes(65536))
    w.close()
    w.close()  # idempotent
    assert w.closed
    with pytest.raises(RadioError, match="closed"):
        w.write(0.0, b"")
    with pytest.raises(RadioError, match="linktype"):
        PcapWriter(tmp_path / "f.pcap", linktype=-1)
    with pytest.raises(PcapError, match="cannot create"):
        PcapWriter(tmp_path / "missing-dir" / "g.pcap")


def _handmade_big_endian_us() -> bytes:
    header = struct.pack(">IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, 195)
    rec1 = struct.pack(">IIII", 10, 500_000, 3, 3) + b"\xaa\xbb\xcc"
    rec2 = struct.pack(">IIII", 11, 1, 2, 5) + b"\x01\x02"  # captured 2 of 5 bytes
    return header + rec1 + rec2


def test_reader_big_endian_microseconds(tmp_path):
    path = tmp_path / "be.pcap"
    path.write_bytes(_handmade_big_endian_us())
    linktype, records = read_pcap(path)
    assert linktype == 195
    assert records == [(10.5, b"\xaa\xbb\xcc"), (11.000001, b"\x01\x02")]


def test_reader_little_endian_microseconds(tmp_path):
    path = tmp_path / "le.pcap"
    path.write_bytes(struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, 1)
                     + struct.pack("<IIII", 3, 250_000, 1, 1) + b"\x42")
    assert read_pcap(path) == (1, [(3.25, b"\x42")])


def test_reader_big_endian_nanoseconds(tmp_path):
    path = tmp_path / "bens.pcap"
    path.write_bytes(struct.pack(">IHHiIII", 0xA1B23C4D, 2, 4, 0, 0, 65535, 195)
                     + struct.pack(">IIII", 3, 5, 1, 1) + b"\x42")
    assert read_pcap(path) == (195, [(3.000000005, b"\x42")])


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d[:10], "truncated global header"),
        (lambda d: b"\x00\x01\x02\x03" + d[4:], "not a pcap file"),
        (lambda d: b"\x0a\x0d\x0d\x0a" + d[4:], "pcapng"),
        (lambda d: d[:4] + struct.pack(">H", 3) + d[6:], "unsupported pcap version 3"),
        (lambda d: d[:30], "truncated header of record 0"),
        (lambda d: d[:-1], "truncated data of record 1"),
        (lambda d: d[:24 + 19 + 8], "truncated header of record 1"),
        (lambda d: d[:28] + struct.pack(">I", 1_000_000) + d[32:], "fraction"),
        (lambda d: d[:32] + struct.pack(">I", 9) + d[36:], "exceeds original length"),
    ],
)
def test_reader_errors(tmp_path, mutate, message):
    path = tmp_path / "bad.pcap"
    path.write_bytes(mutate(_handmade_big_endian_us()))
    with pytest.raises(PcapError, match=message):
        read_pcap(path)


def test_reader_missing_file(tmp_path):
    with pytest.raises(PcapError, match="cannot read"):
        read_pcap(tmp_path / "nope.pcap")


@given(st.binary(max_size=120))
@settings(max_examples=100, deadline=None)
def test_reader_fuzz_only_pcap_error(tmp_path_factory, tail):
    path = tmp_path_factory.mktemp("f") / "f.pcap"
    path.write_bytes(_handmade_big_endian_us()[:24] + tail)
    try:
        read_pcap(path)
    except PcapError as exc:
        assert str(exc)


@pytest.mark.skipif(shutil.which("tshark") is None, reason="tshark not installed")
def test_tshark_reads_wpan_with_correct_fcs(tmp_path):
    path = tmp_path / "ws.pcap"
    frames = _frames()
    bad = bytearray(frames[1])
    bad[-1] ^= 0x01
    with PcapWriter(path) as w:
        w.write(1.5, frames[0])
        w.write(2.000000123, frames[1])
        w.write(3.0, bytes(bad))
    out = subprocess.run(
        ["tshark", "-n", "-r", str(path), "-V"],
        capture_output=True, text=True, check=True, timeout=60,
    ).stdout
    protocols = re.findall(r"\[Protocols in frame: ([^\]]*)\]", out)
    assert len(protocols) == 3 and all(p.startswith("wpan") for p in protocols)
    fcs = re.findall(r"FCS: 0x([0-9a-fA-F]{4}) \((Correct|Incorrect)", out)
    expected = [f"{int.from_bytes(m[-2:], 'little'):04x}" for m in (*frames, bad)]
    assert [(v.lower(), s) for v, s in fcs] == list(
        zip(expected, ["Correct", "Correct", "Incorrect"], strict=True)
    )
    assert re.findall(r"Sequence Number: (\d+)", out) == ["1", "2", "2"]
    assert "Epoch Time: 2.000000123 seconds" in out
    assert out.count("Destination PAN: 0x22a5") == 3


# ----------------------------------------------------------------------------- 802.15.4 TAP (283)
@given(channel=st.integers(0, 0xFFFF), page=st.integers(0, 0xFF),
       rss=st.one_of(st.none(), st.floats(-150, 30, width=32)), lqi=st.one_of(st.none(), st.integers(0, 255)),
       mpdu=st.binary(max_size=127))
def test_tap_header_round_trip(channel, page, rss, lqi, mpdu):
    head = tap_header(channel, rss_dbm=rss, lqi=lqi, page=page)
    assert len(head) % 4 == 0 and struct.unpack_from("<BBH", head) == (0, 0, len(head))
    info, rest = split_tap(head + mpdu)
    assert rest == mpdu
    assert (info.fcs_type, info.channel, info.page, info.lqi) == (1, channel, page, lqi)
    assert info.rss_dbm == rss and info.other == ()


def test_tap_header_bytes_and_unknown_tlvs_kept():
    head = tap_header(26, rss_dbm=-71.5)
    assert head.hex() == "00001c00" "0000010001000000" "030003001a000000" "01000400" "0000 8fc2".replace(" ", "")
    extra = struct.pack("<HH", 5, 8) + bytes(range(8))  # start-of-frame timestamp, not read by wsrn
    rec = bytearray(head + extra + b"mpdu")
    rec[2:4] = struct.pack("<H", len(head) + len(extra))
    info, rest = split_tap(bytes(rec))
    assert rest == b"mpdu" and info.other == ((5, bytes(range(8))),) and info.channel == 26


@pytest.mark.parametrize("record, message", [
    (b"\x00\x00", "shorter than"), (b"\x01\x00\x04\x00", "version 1"), (b"\x00\x00\x40\x00", "header length 64"),
    (b"\x00\x00\x08\x00\x03\x00\x10\x00", "runs past"), (b"\x00\x00\x06\x00\x03\x00", "truncated TLV"),
])
def test_split_tap_errors(record, message):
    with pytest.raises(PcapError, match=message):
        split_tap(record)


def test_tap_writer_needs_the_channel_and_mpdus_reads_both_link_types(tmp_path):
    frames = _frames()
    tap = tmp_path / "tap.pcap"
    with PcapWriter(tap, linktype=LINKTYPE_IEEE802_15_4_TAP) as w:
        with pytest.raises(RadioError, match="channel"):
            w.write(0.5, frames[0])
        w.write(1.0, frames[0], channel=11, rss_dbm=-80.0)
        w.write(2.0, frames[1], channel=26)
    got = mpdus(tap)
    assert [(t, m) for t, m, _ in got] == [(1.0, frames[0]), (2.0, frames[1])]
    assert [(i.channel, i.rss_dbm) for _, _, i in got] == [(11, -80.0), (26, None)]
    plain = tmp_path / "plain.pcap"
    with PcapWriter(plain) as w:
        w.write(1.0, frames[0], channel=11)  # ignored for link type 195
    assert mpdus(plain) == [(1.0, frames[0], None)]
    other = tmp_path / "eth.pcap"
    with PcapWriter(other, linktype=1) as w:
        w.write(1.0, b"x")
    with pytest.raises(PcapError, match="link type 1"):
        mpdus(other)


LUA = Path(__file__).resolve().parents[2] / "tools" / "wireshark" / "wsrn.lua"


@pytest.mark.skipif(shutil.which("tshark") is None, reason="tshark not installed: the TAP and Lua tests need it")
def test_tshark_decodes_tap_fields_and_wsrn_messages_with_the_lua_dissector(tmp_path):
    from wsrn.protocol import RssiReport, Sync, report_frame, sync_frame
    from wsrn.protocol._transfer import DescriptorHeader, DescriptorRequest, data_frame, request_frame

    mac = 0x0012_4B00_0102_0304
    msgs = [
        hello_frame(1, mac, Hello("box", "carton", (300, 200, 150), info=b"\x01", seq=7)),
        sync_frame(2, 0x0000, mac, Sync(tmp_addr=3, rendezvous_us=1_500_000)),
        get_frame(3, RssiGet(round=9, next_channel=16, slot_us=10_000, order=(3, 1))),
        report_frame(4, RssiReport(tmp_addr=3, round=9, next_channel=16, rssi_dbm=(-61, None, -77))),
        request_frame(5, mac, DescriptorRequest(first=0, bitmap=b"\x05", tail=True)),
        data_frame(6, mac, DescriptorHeader(total_bytes=70_000, fragments=667, fragment_bytes=105, crc32=0xCBF43926)),
    ]
    path = tmp_path / "wsrn.pcap"
    with PcapWriter(path, linktype=LINKTYPE_IEEE802_15_4_TAP) as w:
        for i, m in enumerate(msgs):
            w.write(1.0 + i, encode_frame(m), channel=11 + i, rss_dbm=-50.0 - i)
    fields = ["wpan-tap.ch_num", "wpan-tap.rss", "wpan.fcs_ok", "wsrn.type", "wsrn.hello.name", "wsrn.hello.profile",
              "wsrn.hello.size_x_mm", "wsrn.sync.tmp_addr", "wsrn.sync.rendezvous_us", "wsrn.get.order",
              "wsrn.report.rssi_dbm", "wsrn.report.not_heard", "wsrn.request.tail", "wsrn.request.wanted",
              "wsrn.data.total_bytes", "wsrn.data.crc32"]
    cmd = ["tshark", "-n", "-X", f"lua_script:{LUA}", "-r", str(path), "-T", "fields", "-E", "separator=|",
           "-E", "aggregator=,"] + [a for f in fields for a in ("-e", f)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=60).stdout
    rows = [dict(zip(fields, line.split("|"), strict=True)) for line in out.splitlines()]
    assert [r["wpan-tap.ch_num"] for r in rows] == [str(11 + i) for i in range(6)]
    assert [float(r["wpan-tap.rss"]) for r in rows] == [-50.0 - i for i in range(6)]
    assert all(r["wpan.fcs_ok"] in ("1", "True") for r in rows)
    assert [r["wsrn.type"] for r in rows] == ["1", "2", "3", "4", "6", "7"]
    h, s, g, rep, req, dat = rows
    assert (h["wsrn.hello.name"], h["wsrn.hello.profile"], h["wsrn.hello.size_x_mm"]) == ("box", "carton", "300")
    assert (s["wsrn.sync.tmp_addr"], s["wsrn.sync.rendezvous_us"]) == ("3", "1500000")
    assert g["wsrn.get.order"] == "3,1"
    assert rep["wsrn.report.rssi_dbm"] == "-61,-77" and rep["wsrn.report.not_heard"] == "1"
    assert req["wsrn.request.tail"] in ("1", "True") and req["wsrn.request.wanted"] == "2"
    assert dat["wsrn.data.total_bytes"] == "70000" and dat["wsrn.data.crc32"].lower() == "0xcbf43926"


@pytest.mark.skipif(shutil.which("tshark") is None, reason="tshark not installed: the decryption test needs it")
def test_tshark_decrypts_a_secured_frame_with_the_network_key(tmp_path):
    # docs/protocol.md §8: with the run's key in Wireshark's IEEE 802.15.4 decryption keys (no hash),
    # a secured frame with an extended source decrypts and the Lua dissector reads the message
    from wsrn.radio._security import AuxSecurityHeader, SecurityLevel, secure_mpdu

    key = bytes(range(16))
    mac = 0x0012_4B00_0102_0304
    clear = encode_frame(hello_frame(1, mac, Hello("box", "carton", (300, 200, 150), seq=7)))
    path = tmp_path / "secured.pcap"
    with PcapWriter(path, linktype=LINKTYPE_IEEE802_15_4_TAP) as w:
        w.write(1.0, secure_mpdu(clear, key, mac, AuxSecurityHeader(SecurityLevel.ENC_MIC_32, 5)), channel=11)
    fields = ["wpan.aux_sec.sec_level", "wsrn.type", "wsrn.hello.name"]

    def read(*extra: str) -> list[str]:
        cmd = ["tshark", "-n", "-X", f"lua_script:{LUA}", "-r", str(path), *extra, "-T", "fields", "-E", "separator=|"]
        cmd += [a for f in fields for a in ("-e", f)]
        return subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=60).stdout.strip().split("|")

    assert read() == ["0x05", "", ""]  # without the key: the header, not the message
    key_row = f'uat:ieee802154_keys:"{key.hex()}","1","No hash"'
    assert read("-o", key_row) == ["0x05", "1", "box"]
