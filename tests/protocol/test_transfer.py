"""Descriptor cloud transfer (§4): DESCRIPTOR_REQUEST / DESCRIPTOR_DATA codecs, mote and robot."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import simpy
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from wsrn.config import from_dict
from wsrn.errors import ConfigError, DecodeError, ProtocolError, RadioError
from wsrn.mission import load_run_config
from wsrn.protocol import (
    DescriptorData,
    DescriptorHeader,
    DescriptorRequest,
    Hello,
    MsgType,
    TransferParams,
    cloud_crc32,
    data_frame,
    decode_message,
    decode_on_air,
    encode_message,
    frame_message,
    link_limit_s,
    max_request_bitmap_bytes,
    request_frame,
)
from wsrn.protocol._mote import MoteState, SmartObjectMote
from wsrn.protocol._params import ProtocolParams
from wsrn.protocol._robot import RobotNode
from wsrn.protocol._transfer import (
    DESCRIPTOR_CHUNK_MAX_BYTES,
    LIFS_S,
    MAX_FRAGMENT_BYTES,
    cloud_fragments,
    ifs_after_s,
)
from wsrn.radio import MAX_MPDU_BYTES, AddrMode, MacFrame, airtime_s, decode_frame, encode_frame
from wsrn.radio._channel import ChannelModel
from wsrn.radio._loss import GilbertElliott, IndependentLoss
from wsrn.radio._medium import Medium
from wsrn.world import Environment, RadioParams, Robot, Scenario, SmartObject

MAC = 0x00124B0000000101
CLOUD_BYTES = 70_000

# -- codecs -------------------------------------------------------------------------------------

requests = st.builds(
    DescriptorRequest,
    first=st.integers(0, 0xFFFF),
    bitmap=st.binary(min_size=1, max_size=105).filter(any),
    tail=st.booleans(),
) | st.builds(DescriptorRequest, first=st.integers(0, 0xFFFF), bitmap=st.binary(max_size=105), tail=st.just(True))


@st.composite
def headers(draw):
    size = draw(st.integers(1, DESCRIPTOR_CHUNK_MAX_BYTES))
    total = draw(st.integers(0, size * 0xFFFF))
    crc, left = draw(st.integers(0, 2**32 - 1)), draw(st.integers(0, 0xFFFF))
    return DescriptorHeader(total, -(-total // size), size, crc, left)


chunks = st.builds(
    DescriptorData,
    index=st.integers(1, 0xFFFF),
    chunk=st.binary(min_size=1, max_size=MAX_FRAGMENT_BYTES),
    left=st.integers(0, 0xFFFF),
)
transfer_messages = requests | headers() | chunks


@given(transfer_messages)
@settings(max_examples=300, deadline=None)
def test_message_round_trip(msg):
    payload = encode_message(msg)
    assert payload[0] >> 4 == 1
    mtype = MsgType(payload[0] & 0x0F)
    assert mtype is (MsgType.DESCRIPTOR_REQUEST if isinstance(msg, DescriptorRequest) else MsgType.DESCRIPTOR_DATA)
    assert decode_message(payload) == msg
    assert decode_message(bytearray(payload)) == msg


@given(transfer_messages, st.integers(0, 255), st.booleans())
@settings(max_examples=200, deadline=None)
def test_frame_round_trip_and_every_frame_fits_127_bytes(msg, seq, by_tmp_addr):
    if isinstance(msg, DescriptorRequest):
        frame = request_frame(seq, 7, msg, AddrMode.SHORT) if by_tmp_addr else request_frame(seq, MAC, msg)
    else:
        frame = data_frame(seq, MAC, msg, pending=by_tmp_addr)
    mpdu = encode_frame(frame)
    assert len(mpdu) <= MAX_MPDU_BYTES
    got_frame, got = decode_on_air(mpdu)
    assert got == msg
    assert got_frame.frame_pending is (by_tmp_addr and not isinstance(msg, DescriptorRequest))


def test_largest_frames_are_127_bytes():
    assert max_request_bitmap_bytes() == 105 and MAX_FRAGMENT_BYTES == 105
    full_request = DescriptorRequest(first=1, bitmap=b"\xff" * 105, tail=False)
    assert len(encode_frame(request_frame(0, MAC, full_request))) == MAX_MPDU_BYTES
    assert len(encode_frame(data_frame(0, MAC, DescriptorData(1, bytes(105))))) == MAX_MPDU_BYTES
    with pytest.raises(RadioError, match="127"):
        encode_frame(data_frame(0, MAC, DescriptorData(1, bytes(106))))
    with pytest.raises(RadioError, match="127"):
        encode_frame(request_frame(0, MAC, DescriptorRequest(first=1, bitmap=b"\xff" * 106, tail=False)))


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        (b"\x16", "truncated field 'flags/first/bitmap length'"),
        (b"\x16\x01\x00", "truncated field 'flags/first/bitmap length'"),
        (b"\x16\x01\x00\x00\x02\xff", "truncated field 'bitmap'"),
        (b"\x16\x01\x00\x00\x00\x00", "1 trailing bytes"),
        (b"\x16\x02\x00\x00\x00", "reserved flag bits"),
        (b"\x16\x00\x00\x00\x01\x00", "wants no fragment"),
        (b"\x17\x01\x00", "truncated field 'index/left'"),
        (b"\x17\x01\x00\x00\x00", "fragment 1 carries no bytes"),
        (b"\x17\x00\x00\x00\x00\x10\x00", "truncated field 'total_bytes/fragments/fragment_bytes/crc32'"),
        (b"\x17\x00\x00\x00\x00" + bytes(11), "fragment_bytes: must be in 1..111, got 0"),
        (b"\x17\x00\x00\x00\x00\x0a\x00\x00\x00\x01\x00\x05" + bytes(4), "make 2 fragments, got 1"),
        (b"\x17\x00\x00\x00\x00\x0a\x00\x00\x00\x02\x00\x05" + bytes(4) + b"\x00", "1 trailing bytes"),
        (b"\x17\x01\x00\x00\x00" + bytes(112), "chunk: 112 bytes, must be 1..111"),
        (b"\x15", "unknown message type 5"),
    ],
)
def test_decode_errors(payload, message):
    with pytest.raises(DecodeError, match=message):
        decode_message(payload)


@given(transfer_messages, st.data())
@settings(max_examples=200, deadline=None)
def test_truncated_and_garbled_frames_raise_decode_error(msg, data):
    frame = request_frame(1, MAC, msg) if isinstance(msg, DescriptorRequest) else data_frame(1, MAC, msg)
    mpdu = bytearray(encode_frame(frame))
    if data.draw(st.booleans()):
        cut = data.draw(st.integers(0, len(mpdu) - 1))
        # the CRC's one blind spot (test below): a cut that drops only zero bytes leaves a valid FCS
        assume(any(mpdu[cut:]))
        mpdu = mpdu[:cut]
    else:
        i = data.draw(st.integers(0, len(mpdu) - 1))
        mpdu[i] ^= data.draw(st.integers(1, 255))
    with pytest.raises(DecodeError):  # the FCS catches every other truncation and every garbled byte
        decode_on_air(bytes(mpdu))


def test_the_fcs_cannot_see_dropped_trailing_zero_bytes():
    """The 802.15.4 FCS (CRC-16, initial value 0) leaves a register of 0 unchanged by a 0x00 byte,
    so a frame whose FCS ends in 0x00 still checks with that byte cut off (hypothesis found
    DescriptorData(4326, b"\\xa7E", 5323)); on air the PHY header's frame length tells the
    receiver what it should have got, which is why the FCS alone is not asked to catch it."""
    mpdu = encode_frame(data_frame(1, MAC, DescriptorData(index=4326, chunk=b"\xa7E", left=5323)))
    assert mpdu[-1] == 0
    frame, msg = decode_on_air(mpdu[:-1])  # accepted by the FCS: a different, shorter chunk
    assert msg == DescriptorData(index=4326, chunk=b"\xa7", left=5323)
    with pytest.raises(DecodeError):
        decode_on_air(mpdu[:-2])


@given(transfer_messages, st.data())
@settings(max_examples=200, deadline=None)
def test_truncated_payloads_raise_decode_error(msg, data):
    payload = encode_message(msg)
    fixed = 5 if isinstance(msg, DescriptorData) else len(payload)  # a chunk may be cut anywhere
    cut = data.draw(st.integers(0, fixed - 1))
    with pytest.raises(DecodeError):
        decode_message(payload[:cut])


def test_wrong_addressing_is_a_decode_error():
    chunk = encode_message(DescriptorData(1, b"x"))
    req = encode_message(DescriptorRequest.everything())
    bad = [
        MacFrame.data(1, 0x22A5, MAC, AddrMode.EXTENDED, 0xFFFF, AddrMode.SHORT, chunk),  # broadcast data
        MacFrame.data(1, 0x22A5, 5, AddrMode.SHORT, 0, AddrMode.SHORT, chunk),  # data from a short address
        MacFrame.data(1, 0x22A5, MAC, AddrMode.EXTENDED, 0x0001, AddrMode.SHORT, req),  # request from a MAC
        MacFrame.data(1, 0x22A5, 0, AddrMode.SHORT, 0xFFFF, AddrMode.SHORT, req),  # broadcast request
    ]
    for frame in bad:
        with pytest.raises(DecodeError, match="wrong addressing"):
            frame_message(decode_frame(encode_frame(frame)))


def test_message_validation_names_the_field():
    with pytest.raises(RadioError, match="DescriptorRequest.first"):
        DescriptorRequest(first=70_000)
    with pytest.raises(RadioError, match="wants no fragment"):
        DescriptorRequest(first=0, bitmap=b"\x00", tail=False)
    with pytest.raises(RadioError, match="DescriptorData.index"):
        DescriptorData(0, b"x")
    with pytest.raises(RadioError, match="DescriptorData.chunk"):
        DescriptorData(1, b"")
    with pytest.raises(RadioError, match="DescriptorHeader.fragments"):
        DescriptorHeader(total_bytes=100, fragments=1, fragment_bytes=50, crc32=0)


def test_request_semantics():
    everything = DescriptorRequest.everything()
    assert everything.indices(3) == [0, 1, 2, 3]
    req = DescriptorRequest(first=2, bitmap=b"\x05", tail=False)  # bits 0 and 2: fragments 2 and 4
    assert req.indices(10) == [2, 4] and req.wants(4) and not req.wants(3) and not req.wants(11)
    assert DescriptorRequest(first=2, bitmap=b"\x01", tail=True).indices(12) == [2, 10, 11, 12]
    assert DescriptorRequest.for_missing([0, 5, 9], tail_from=20).indices(22) == [0, 5, 9, 20, 21, 22]


@given(st.integers(1, 2000), st.data())
@settings(max_examples=200, deadline=None)
def test_for_missing_asks_for_exactly_the_missing_fragments(n, data):
    missing = sorted(data.draw(st.sets(st.integers(0, n), min_size=1)))
    req = DescriptorRequest.for_missing(missing, max_bitmap_bytes=max_request_bitmap_bytes())
    got = req.indices(n)
    assert set(missing) <= set(got)
    if missing[-1] - missing[0] < 8 * max_request_bitmap_bytes():
        assert got == missing  # selective: nothing already received is asked for again
    assert len(encode_frame(request_frame(0, MAC, req))) <= MAX_MPDU_BYTES


def test_cloud_fragments_and_ifs():
    cloud = bytes(range(256)) * 3
    header, parts = cloud_fragments(cloud, 100)
    assert header == DescriptorHeader(768, 8, 100, cloud_crc32(cloud))
    assert b"".join(parts) == cloud and [len(p) for p in parts] == [100] * 7 + [68]
    assert header.chunk_bytes(8) == 68
    assert ifs_after_s(18) == pytest.approx(192e-6) and ifs_after_s(19) == pytest.approx(640e-6)
    assert cloud_crc32(b"123456789") == 0xCBF43926  # CRC-32/ISO-HDLC check value
    with pytest.raises(ProtocolError, match="fragments"):
        cloud_fragments(bytes(0x10000), 1)


def test_link_limit():
    # 70 000 B = 604 frames of 116 payload bytes: 80 268 B on air at 32 us, 603 LIFS, one turnaround.
    assert link_limit_s(70_000) == pytest.approx(80_268 * 32e-6 + 603 * 640e-6 + 192e-6)


# -- parameters ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"fragment_bytes": 0}, "fragment_bytes"),
        ({"fragment_bytes": 106}, "fragment_bytes"),
        ({"max_requests": 0}, "max_requests"),
        ({"request_timeout_s": 0.001}, "request_timeout_s"),
        ({"immediate_retries": -1}, "immediate_retries"),
        ({"max_retry_interval_s": 0.01}, "max_retry_interval_s"),
        ({"linger_s": -1.0}, "linger_s"),
        ({"burst_guard_s": 1.0}, "burst_guard_s"),
    ],
)
def test_transfer_params_validation_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}: "):
        TransferParams(**kwargs)


def test_transfer_params_from_dict_and_toml(tmp_path: Path):
    p = from_dict(ProtocolParams, {"transfer": {"fragment_bytes": 64, "linger_s": 0.25}})
    assert p.transfer == TransferParams(fragment_bytes=64, linger_s=0.25)
    with pytest.raises(ConfigError, match=r"transfer\.fragment_bytes: must be in 1\.\.105"):
        from_dict(ProtocolParams, {"transfer": {"fragment_bytes": 200}})
    with pytest.raises(ConfigError, match=r"transfer\.fragment_byte: unknown field"):
        from_dict(ProtocolParams, {"transfer": {"fragment_byte": 64}})
    cfg = tmp_path / "run.toml"
    cfg.write_text("[protocol.transfer]\nmax_requests = 7\nrequest_timeout_s = 0.05\n")
    got = load_run_config(cfg).protocol.transfer
    assert got.max_requests == 7 and got.request_timeout_s == 0.05


# -- the transfer in the simulator -------------------------------------------------------------


class Recorder:
    """Stands in for the pcap writer: every frame on air with its start time."""

    def __init__(self):
        self.frames: list[tuple[float, bytes]] = []

    def write(self, ts, mpdu):
        self.frames.append((ts, mpdu))

    def of(self, kind):
        return [(t, b, m) for t, b in self.frames if isinstance(m := decode_on_air(b)[1], kind)]


def world(*, loss=None, seed=3, active=True, offset_s=0.3, fault=None, cloud_bytes=CLOUD_BYTES, params=None):
    """One mote 1.5 m from the robot, holding a random cloud; Active (Temporary Address 1) or Quiet."""
    obj = SmartObject(mac=MAC, name="box", position=(6.5, 5.0, 0.8), clock_offset_s=offset_s)
    sc = Scenario(
        name="transfer",
        environment=Environment("room", (10.0, 10.0, 3.0)),
        objects=(obj,),
        robot=Robot(start=(5.0, 5.0, 0.0), stations=((5.0, 5.0),)),
        radio=RadioParams(shadowing_sigma_db=2.0, temporal_sigma_db=0.5),
    )
    env = simpy.Environment()
    s_med, s_loss, s_cloud, s_mote, s_robot = np.random.SeedSequence(seed).spawn(5)
    rec = Recorder()
    medium = Medium(env, ChannelModel(sc, seed=seed), np.random.default_rng(s_med), temporal_sigma_db=0.5,
                    loss=loss, loss_rng=np.random.default_rng(s_loss), pcap=rec, fault=fault)
    params = params or ProtocolParams()
    cloud = np.random.default_rng(s_cloud).bytes(cloud_bytes)
    events = []
    mote = SmartObjectMote(env, medium, obj, params, np.random.default_rng(s_mote), trace=events.append, cloud=cloud)
    robot = RobotNode(env, medium, np.array([5.0, 5.0, 0.3]), params, np.random.default_rng(s_robot))
    if active:
        mote.tmp_addr = 1
        mote._activate()
    return env, rec, mote, robot, cloud, events


def fetch(env, robot, mac=MAC, within_s=20.0, until_s=None):
    out = {}

    def run():
        out["res"] = yield from robot.fetch_cloud(mac, deadline_s=env.now + within_s)

    env.process(run())
    env.run(until=until_s if until_s is not None else within_s + 1.0)
    return out["res"]


def test_active_transfer_is_bit_exact_in_one_burst_and_not_cut_by_ttimeout():
    env, rec, mote, robot, cloud, events = world()
    res = fetch(env, robot, until_s=10.0)
    assert res.ok and res.reason == "ok" and res.data == cloud
    n = math.ceil(CLOUD_BYTES / MAX_FRAGMENT_BYTES)
    assert (res.fragments, res.frames_received, res.requests_sent, res.bytes) == (n, n + 1, 1, CLOUD_BYTES)
    assert all(len(b) <= MAX_MPDU_BYTES for _, b in rec.frames)
    data = rec.of((DescriptorHeader, DescriptorData))
    assert [m.index for _, _, m in data] == list(range(n + 1))
    assert [m.left for _, _, m in data] == list(range(n, -1, -1))
    # One CSMA access, then back to back: each frame starts LIFS after the previous one ends.
    for (t0, b0, _), (t1, _, _) in zip(data, data[1:]):
        assert t1 == pytest.approx(t0 + airtime_s(len(b0)) + LIFS_S, abs=1e-9)
    assert all(decode_frame(b).frame_pending for _, b, _ in data[:-1]) and not decode_frame(data[-1][1]).frame_pending
    # The transfer (> 3 s) outlasts Ttimeout (2 s): the mote went Quiet only Ttimeout after its end.
    assert res.duration_s > mote.params.harvest.t_timeout_s
    quiet = [e for e in events if e.what == "quiet"]
    assert len(quiet) == 1 and quiet[0].detail["why"] == "timeout"
    assert quiet[0].time_s == pytest.approx(data[-1][0] + airtime_s(len(data[-1][1])) + 2.0, abs=1e-6)
    assert mote.state is MoteState.QUIET
    # The ratio to the physical limit of the link (the benchmark's goal: <= 1.3).
    assert res.duration_s / link_limit_s(CLOUD_BYTES) < 1.2


@pytest.mark.parametrize(
    "loss", [IndependentLoss(0.3), GilbertElliott(0.3, mean_burst=4.0)], ids=["independent-30", "gilbert-elliott-30"]
)
def test_lossy_transfer_completes_by_selective_repeat(loss):
    env, rec, mote, robot, cloud, _ = world(loss=loss)
    heard: dict[int, float] = {}
    on_frame = robot.radio.on_frame

    def spy(mpdu, rssi, t_start, t_end):
        msg = decode_on_air(mpdu)[1]
        if isinstance(msg, DescriptorHeader | DescriptorData):
            heard.setdefault(msg.index, t_end)
        on_frame(mpdu, rssi, t_start, t_end)

    robot.radio.on_frame = spy
    res = fetch(env, robot)
    assert res.ok and res.data == cloud
    assert res.requests_sent > 1
    n = res.fragments
    reqs = rec.of(DescriptorRequest)
    for t, _, req in reqs[1:]:
        have = {i for i, te in heard.items() if te < t}
        if 0 in have:  # header known: only the missing fragments are asked for
            assert not have & set(req.indices(n))
    on_air = len(rec.of((DescriptorHeader, DescriptorData)))
    assert on_air < 1.25 * (n + 1) / 0.7  # each fragment sent about 1 / (1 - p) times, no more
    assert res.duration_s < 10.0


def test_fifty_percent_loss_still_completes():
    env, _, _, robot, cloud, _ = world(loss=IndependentLoss(0.5), seed=5)
    res = fetch(env, robot, within_s=30.0)
    assert res.ok and res.data == cloud


def test_corrupted_cloud_is_detected_by_the_crc():
    env, _, mote, robot, cloud, _ = world(cloud_bytes=5_000)
    damaged = bytearray(cloud)
    damaged[1234] ^= 0x10
    mote.cloud = bytes(damaged)  # flash damaged after provisioning: the stored CRC-32 no longer matches
    res = fetch(env, robot, within_s=5.0)
    assert not res.ok and res.reason == "crc" and res.data is None
    assert res.bytes == 5_000 and res.end_s < 1.0


def test_no_such_object_ends_with_no_hello_at_the_deadline():
    env, rec, _, robot, _, _ = world()
    res = fetch(env, robot, mac=0x00124B00DEADBEEF, within_s=3.0)
    assert not res.ok and res.reason == "no-hello" and res.data is None
    assert 3.0 <= res.end_s <= 3.05
    assert res.requests_sent == len(rec.of(DescriptorRequest)) <= 20  # retries back off
    assert robot._cloud_fetch is None


def test_object_dying_mid_transfer_ends_with_timeout_at_the_deadline():
    def dead_after_1s(sender, receiver, mpdu, t_start):
        return t_start > 1.0 and sender != "robot"

    env, _, _, robot, _, _ = world(fault=dead_after_1s)
    res = fetch(env, robot, within_s=4.0)
    assert not res.ok and res.reason == "timeout"
    assert 0 < res.bytes < CLOUD_BYTES and 4.0 <= res.end_s <= 4.05


def test_quiet_mote_is_served_after_its_hello_and_goes_back_to_quiet():
    env, rec, mote, robot, cloud, _ = world(active=False, offset_s=0.3)
    res = fetch(env, robot, within_s=20.0, until_s=8.0)
    assert res.ok and res.data == cloud
    t_hello, b_hello, _ = rec.of(Hello)[0]
    hello_end = t_hello + airtime_s(len(b_hello))
    heard_req = [t for t, _, _ in rec.of(DescriptorRequest) if t > hello_end]
    assert heard_req[0] - hello_end < mote.params.discovery.t_listen_s  # answered within Tlisten
    data = rec.of((DescriptorHeader, DescriptorData))
    assert data[0][0] > t_hello and len(data) == res.fragments + 1
    # Neither Tlisten nor the ON-phase end cut the burst; then the mote is Quiet again, cycling.
    assert mote.state is MoteState.QUIET and not mote.radio.is_on
    burst_end = data[-1][0] + airtime_s(len(data[-1][1]))
    later = [t for t, _, _ in rec.of(Hello) if t > burst_end]
    assert later and all((t - 0.3) % 1.0 < 0.01 for t in later)  # the ON-OFF cycle resumes on its phase
    assert mote.quiet_on_s > burst_end - t_hello


def test_active_mote_answers_a_request_to_its_temporary_address():
    env, rec, mote, robot, _, _ = world(cloud_bytes=300)

    def ask():
        req = request_frame(9, 1, DescriptorRequest(first=0, bitmap=b"\x06", tail=False), AddrMode.SHORT)
        yield from robot.radio.transmit(encode_frame(req))

    env.process(ask())
    env.run(until=0.1)
    assert [m.index for _, _, m in rec.of((DescriptorHeader, DescriptorData))] == [1, 2]
    assert mote.cloud_server is not None and mote.cloud_server.frames_sent == 2


def test_mote_without_cloud_ignores_requests_and_one_transfer_at_a_time():
    env, rec, mote, robot, _, _ = world()
    mote.cloud = None
    res = fetch(env, robot, within_s=1.0)
    assert not res.ok and res.reason == "no-hello" and not rec.of((DescriptorHeader, DescriptorData))
    env2, _, _, robot2, _, _ = world()

    def twice():
        first = env2.process(robot2.fetch_cloud(MAC, deadline_s=5.0))
        yield env2.timeout(0.01)
        with pytest.raises(ProtocolError, match="one at a time"):
            yield from robot2.fetch_cloud(MAC, deadline_s=5.0)
        yield first

    env2.run(env2.process(twice()))


def test_docs_examples():
    """The hex dumps of docs/protocol.md §7 are what the code produces."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text("utf-8")
    mac = 0x00124B0001020304
    cloud = bytes(range(250))
    header, parts = cloud_fragments(cloud, 105)
    assert header.crc32 == 0xB87B99AC
    frames = [
        request_frame(0x05, mac, DescriptorRequest.everything()),
        request_frame(0x06, mac, DescriptorRequest.for_missing([2, 3, 9])),
        data_frame(0x07, mac, DescriptorHeader(250, 3, 105, 0xB87B99AC, left=3), pending=True),
        data_frame(0x08, mac, DescriptorData(index=3, chunk=parts[2], left=0)),
    ]
    for frame in frames:
        dump = encode_frame(frame).hex(" ")
        assert f"\n{dump}\n" in doc, dump


@pytest.mark.parametrize("seed", range(6))
def test_request_heard_during_the_hello_backoff_waits_for_the_hello(seed):
    """A request that reaches a Quiet mote while its HELLO is still in CSMA-CA backoff (a robot's
    retry timer is not synchronised with the mote's cycle) must not start a second channel access
    beside the HELLO's: the burst follows the HELLO."""
    env, rec, mote, robot, cloud, _ = world(active=False, offset_s=0.3, seed=seed, cloud_bytes=600)

    def ask():
        yield env.timeout(0.3 + 50e-6)  # the ON phase has begun, the HELLO is in its backoff
        req = request_frame(9, MAC, DescriptorRequest(first=0, bitmap=b"", tail=True), AddrMode.EXTENDED)
        yield from robot.radio.transmit(encode_frame(req))

    env.process(ask())
    env.run(until=1.0)  # an overlapping second transmission would raise RadioError here
    (t_hello, b_hello, _), *_ = rec.of(Hello)
    data = rec.of((DescriptorHeader, DescriptorData))
    assert data and data[0][0] >= t_hello + airtime_s(len(b_hello))
    assert len(data) == len(cloud_fragments(cloud, mote.params.transfer.fragment_bytes, mote.cloud_crc32)[1]) + 1
