"""Temporary Addresses beyond 254: the wide (u16) encoding and a harvest that uses it."""

from __future__ import annotations

import pytest

from wsrn.errors import DecodeError, RadioError
from wsrn.mission import simulate_radio
from wsrn.protocol import (
    MSG_FORMAT_WIDE,
    RssiGet,
    RssiReport,
    Sync,
    decode_message,
    encode_message,
    max_get_order,
    max_report_entries,
)
from wsrn.protocol._robot import TemporaryAddresses

from ._world import config, ring_scenario
from .test_discovery import Recorder


def test_narrow_addresses_keep_the_one_byte_encoding():
    assert encode_message(Sync(254, 1000)) == bytes([0x12, 254]) + (1000).to_bytes(4, "little")
    assert encode_message(RssiGet(1, 26, 10_000, (1, 2, 254)))[-3:] == bytes([1, 2, 254])


@pytest.mark.parametrize("msg", [
    Sync(256, 123_456), Sync(0xFFFD, 0),
    RssiGet(7, 21, 10_000, (3, 300, 0xFFFD)),
    RssiReport(4000, 9, 11, (-60, None, -90)),
])
def test_wide_messages_round_trip(msg):
    raw = encode_message(msg)
    assert raw[0] >> 4 == MSG_FORMAT_WIDE
    assert decode_message(raw) == msg


def test_wide_encoding_is_canonical_and_255_reserved():
    wide_small = bytes([(MSG_FORMAT_WIDE << 4) | 2]) + (5).to_bytes(2, "little") + bytes(4)
    with pytest.raises(DecodeError, match="not canonical"):
        decode_message(wide_small)
    with pytest.raises(RadioError, match="got 255"):
        Sync(255, 0)
    with pytest.raises(RadioError, match="got 65534"):
        RssiReport(0xFFFE, 0, 11, (None,))
    assert max_get_order(wide=True) == 53 and max_report_entries(wide=True) == max_report_entries() - 1


def test_pool_recycles_released_addresses_before_new_wide_ones():
    pool = TemporaryAddresses()
    got = [pool.allocate() for _ in range(300)]
    assert got[:254] == list(range(1, 255)) and got[254] == 256 and 255 not in got
    for a in (17, 280, 3):
        pool.release(a)
    assert [pool.allocate() for _ in range(4)] == [3, 17, 280, 302]


def test_harvest_with_wide_addresses(monkeypatch):
    """Objects handed addresses above 254 are synchronised and harvested as usual (wide frames)."""
    monkeypatch.setattr(TemporaryAddresses, "FIRST", 1000)
    sc = ring_scenario(5)
    rec = Recorder()
    run = simulate_radio(sc, config(n_channels=2), 3, pcap=rec)
    h = run.harvests[0]
    assert len(h.members) == 5 and h.reports_received == h.reports_expected == 10
    gets = [m for _, _, m in rec.messages(RssiGet)]
    assert gets and all(min(g.order) >= 1000 for g in gets)
    reps = [m for _, _, m in rec.messages(RssiReport)]
    assert {r.tmp_addr for r in reps} == set(gets[0].order)
    assert any(s.tx != "robot" and s.rx != "robot" for s in run.samples)  # object-object ranges too
