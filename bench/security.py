"""What IEEE 802.15.4 link-layer security costs wsrn: airtime, harvest time, transfer time.

    python -m bench.security [--quick]

1. **Frames**: the on-air size of each wsrn frame in the clear and secured (auxiliary header
   of 6 bytes with key identifier mode 1, plus the MIC; an RSSI_REPORT also comes from the
   reporter's MAC, 6 bytes more), and its airtime.
2. **Descriptor transfer**: one Active object 1.5 m from the robot holds a random 70 000-byte
   cloud; the robot fetches it (``bench.transfer``'s setup, no extra loss), in the clear and at
   each security level. The chunks shrink from 105 to 105 - 6 - MIC bytes.
3. **Mission airtime**: ``wsrn run --scenario indoor --seed 1 --until map`` in the clear and
   with ``[security]`` (ENC-MIC-32, 64, 128): bytes and seconds on air, the harvest's duration
   (longer TDMA slots), frames rejected.
4. **CPU**: wall time of one secure + one check of a 127-byte frame on this machine (the
   simulator's cost; a CC2420 does CCM* in hardware).
"""

from __future__ import annotations

import time

import numpy as np
import simpy

from bench._common import cli, median, save, table
from wsrn.mission import MissionParams, RunConfig
from wsrn.mission._config import SecurityParams
from wsrn.protocol import link_limit_s
from wsrn.protocol._messages import (
    Hello,
    RssiGet,
    RssiReport,
    Sync,
    get_frame,
    hello_frame,
    report_frame,
    sync_frame,
)
from wsrn.protocol._mote import SmartObjectMote
from wsrn.protocol._params import ProtocolParams
from wsrn.protocol._robot import RobotNode
from wsrn.protocol._transfer import DescriptorData, DescriptorRequest, data_frame, request_frame
from wsrn.radio import airtime_s, encode_frame
from wsrn.radio._channel import ChannelModel
from wsrn.radio._medium import Medium
from wsrn.radio._security import LinkSecurity, SecurityLevel, level_for
from wsrn.world import Environment, RadioParams, Robot, Scenario, SmartObject

KEY = bytes(range(16))
KEY_HEX = KEY.hex()
CLOUD_BYTES = 70_000
MAC = 0x00124B0000000101
LEVELS = [None, (4, True), (8, True), (16, True), (8, False)]


def _name(lv: tuple[int, bool] | None) -> str:
    return "clear" if lv is None else level_for(*lv).name.replace("_", "-")


def frames_table() -> list[dict]:
    mac = 0x00124B0001020304
    frames = {
        "HELLO (box/carton)": (encode_frame(hello_frame(1, mac, Hello("box", "carton", (300, 200, 150)))), False),
        "SYNC": (encode_frame(sync_frame(2, 0, mac, Sync(1, 1_500_000))), False),
        "RSSI_GET, 5 objects": (encode_frame(get_frame(3, RssiGet(1, 16, 10_000, (1, 2, 3, 4, 5)))), False),
        "RSSI_REPORT, last of 5": (encode_frame(report_frame(4, RssiReport(5, 1, 16, (-60,) * 6))), True),
        "DESCRIPTOR_REQUEST, all": (encode_frame(request_frame(5, mac, DescriptorRequest.everything())), False),
        "DESCRIPTOR_DATA, full": (encode_frame(data_frame(6, mac, DescriptorData(1, bytes(105)))), False),
    }
    rows = []
    for name, (clear, is_report) in frames.items():
        row = {"frame": name, "clear_B": len(clear), "clear_ms": airtime_s(len(clear)) * 1e3}
        for mic in (4, 8, 16):
            n = len(clear) + 6 + mic + (6 if is_report else 0)
            if name.startswith("DESCRIPTOR_DATA"):
                n = 127  # the chunk shrinks to keep the frame at 127 bytes
            row[f"MIC-{mic * 8}_B"] = n
        row["ENC-MIC-32_ms"] = airtime_s(row["MIC-32_B"]) * 1e3
        rows.append(row)
    return rows


def transfer(level: tuple[int, bool] | None, seed: int) -> dict:
    s_med, s_cloud, s_mote, s_robot = np.random.SeedSequence(seed).spawn(4)
    obj = SmartObject(mac=MAC, name="box", position=(6.5, 5.0, 0.8), clock_offset_s=0.3)
    sc = Scenario(name="transfer", environment=Environment("room", (10.0, 10.0, 3.0)), objects=(obj,),
                  robot=Robot(start=(5.0, 5.0, 0.0), stations=((5.0, 5.0),)),
                  radio=RadioParams(shadowing_sigma_db=2.0, temporal_sigma_db=0.5))
    env = simpy.Environment()
    medium = Medium(env, ChannelModel(sc, seed=seed), np.random.default_rng(s_med), temporal_sigma_db=0.5)
    params = ProtocolParams()
    cloud = np.random.default_rng(s_cloud).bytes(CLOUD_BYTES)
    mote = SmartObjectMote(env, medium, obj, params, np.random.default_rng(s_mote), cloud=cloud)
    robot = RobotNode(env, medium, np.array([5.0, 5.0, 0.3]), params, np.random.default_rng(s_robot))
    if level is not None:
        lv = level_for(*level)
        mote.radio.security = LinkSecurity(KEY, MAC, lv, lookup={0: sc.robot.mac}.get)
        robot.radio.security = LinkSecurity(KEY, sc.robot.mac, lv)
    mote.tmp_addr = 1
    mote._activate()
    out = {}

    def run():
        out["res"] = yield from robot.fetch_cloud(MAC, deadline_s=env.now + 30.0)

    env.process(run())
    env.run(until=31.0)
    res = out["res"]
    return {"ok": res.ok and res.data == cloud, "time_s": res.duration_s, "fragments": res.fragments}


def mission(level: tuple[int, bool] | None) -> dict:
    from wsrn.mission import Mission
    from wsrn.radio._pcap import LINKTYPE_IEEE802_15_4_TAP

    class Bytes:
        linktype = LINKTYPE_IEEE802_15_4_TAP

        def __init__(self) -> None:
            self.n = self.on_air = 0
            self.air_s = 0.0

        def write(self, ts: float, mpdu: bytes, **_: object) -> None:
            self.n += 1
            self.on_air += len(mpdu)
            self.air_s += airtime_s(len(mpdu))

    sec = None if level is None else SecurityParams(KEY_HEX, mic_bytes=level[0], encrypt=level[1])
    cfg = RunConfig(scenario="indoor", mission=MissionParams(until="map"), security=sec)
    pcap = Bytes()
    t0 = time.perf_counter()
    res = Mission(cfg, 1, pcap=pcap).run()
    wall = time.perf_counter() - t0
    s = res.summary()
    harvest = sum(h["duration_s"] for h in s["harvest"])
    rejected = sum(s.get("security", {}).get("frames_rejected_by_reason", {}).values())
    return {"frames": pcap.n, "bytes_on_air": pcap.on_air, "airtime_s": pcap.air_s, "harvest_s": harvest,
            "mission_s": s["sim_time_s"], "samples": s["samples"], "rejected": rejected, "wall_s": wall,
            "complete": s["complete"]}


def cpu_us(n: int = 2000) -> dict:
    clear = encode_frame(data_frame(6, MAC, DescriptorData(1, bytes(95))))
    out = {}
    for mic in (4, 16):
        tx = LinkSecurity(KEY, MAC, level_for(mic, True))
        rx = LinkSecurity(KEY, 1, level_for(mic, True))
        frame = clear if mic == 4 else encode_frame(data_frame(6, MAC, DescriptorData(1, bytes(83))))
        t0 = time.perf_counter()
        for _ in range(n):
            rx.incoming(tx.outgoing(frame))
        out[f"ENC-MIC-{mic * 8}"] = (time.perf_counter() - t0) / n * 1e6
    return out


def main(quick: bool = False) -> dict:
    ft = frames_table()
    print(table(ft, ["frame", "clear_B", "MIC-32_B", "MIC-64_B", "MIC-128_B", "clear_ms", "ENC-MIC-32_ms"]))
    seeds = range(2 if quick else 5)
    rows = []
    for lv in LEVELS:
        res = [transfer(lv, s) for s in seeds]
        done = [r for r in res if r["ok"]]
        rows.append({"security": _name(lv), "completed": f"{len(done)}/{len(res)}",
                     "fragments": done[0]["fragments"] if done else 0,
                     "time_s": median([r["time_s"] for r in done])})
    base = rows[0]["time_s"]
    for r in rows:
        r["vs_clear"] = r["time_s"] / base
        r["time/limit"] = r["time_s"] / link_limit_s(CLOUD_BYTES)
    print(table(rows, ["security", "completed", "fragments", "time_s", "vs_clear", "time/limit"]))
    mrows = []
    for lv in ([None, (4, True)] if quick else [None, (4, True), (8, True), (16, True)]):
        m = mission(lv)
        m["security"] = _name(lv)
        mrows.append(m)
    for m in mrows:
        m["airtime_vs_clear"] = m["airtime_s"] / mrows[0]["airtime_s"]
        m["harvest_vs_clear"] = m["harvest_s"] / mrows[0]["harvest_s"]
    print(table(mrows, ["security", "frames", "bytes_on_air", "airtime_s", "airtime_vs_clear", "harvest_s",
                        "harvest_vs_clear", "mission_s", "samples", "rejected", "complete", "wall_s"]))
    cpu = cpu_us(500 if quick else 2000)
    print("CPU per 127-byte frame, secure + check: " + ", ".join(f"{k} {v:.1f} us" for k, v in cpu.items()))
    out = {"frames": ft, "transfer": rows, "mission": mrows, "cpu_us": cpu, "cloud_bytes": CLOUD_BYTES,
           "seeds": len(seeds), "level_names": {int(lv): lv.name for lv in SecurityLevel}}
    save("security", out)
    return out


if __name__ == "__main__":
    cli(main)
