"""Descriptor cloud transfer over the radio: time to fetch a 70 kB cloud against loss, beside the link limit.

    python -m bench.transfer [--quick]

One object 1.5 m from the robot holds a random 70 000-byte cloud (≈ 540 × 128-byte descriptors,
§4); the robot calls ``fetch_cloud`` with a 30 s deadline. Extra per-link loss 0–50 %,
independent or Gilbert-Elliott (mean burst 4 frames), several seeds, medians. The link's
physical limit is :func:`wsrn.protocol.link_limit_s`: the bytes at 250 kbit/s in full 127-byte
frames with the shortest MAC header (PHY header, MAC header and FCS counted), LIFS between
frames, one turnaround; at loss ``p`` no ARQ can beat ``limit / (1 - p)`` (each frame must be
sent ``1 / (1 - p)`` times on average). Goal: ≤ 1.3× the limit at 0 % loss, and complete at
50 % loss. "Quiet" rows: the object is Quiet (Tc = 1 s, random phase), so the time includes the
wait for its HELLO.
"""

from __future__ import annotations

import numpy as np
import simpy

from bench._common import cli, median, save, table
from wsrn.protocol import DescriptorData, DescriptorHeader, decode_on_air, link_limit_s
from wsrn.protocol._mote import SmartObjectMote
from wsrn.protocol._params import ProtocolParams
from wsrn.protocol._robot import RobotNode
from wsrn.radio._channel import ChannelModel
from wsrn.radio._loss import GilbertElliott, IndependentLoss, NoLoss
from wsrn.radio._medium import Medium
from wsrn.world import Environment, RadioParams, Robot, Scenario, SmartObject

CLOUD_BYTES = 70_000
DEADLINE_S = 30.0
MEAN_BURST_FRAMES = 4.0
LOSS_RATES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
MAC = 0x00124B0000000101


class _DataCounter:
    """Counts the DESCRIPTOR_DATA frames put on air (stands in for the pcap writer)."""

    def __init__(self) -> None:
        self.data_frames = 0

    def write(self, ts: float, mpdu: bytes) -> None:
        if isinstance(decode_on_air(mpdu)[1], DescriptorHeader | DescriptorData):
            self.data_frames += 1


def transfer(model: str, rate: float, seed: int, active: bool = True) -> dict:
    """One fetch of a ``CLOUD_BYTES`` cloud; the object Active, or Quiet with a random ON-OFF phase."""
    s_med, s_loss, s_cloud, s_mote, s_robot, s_phase = np.random.SeedSequence(seed).spawn(6)
    obj = SmartObject(mac=MAC, name="box", position=(6.5, 5.0, 0.8),
                      clock_offset_s=float(np.random.default_rng(s_phase).uniform(0, 1)))
    sc = Scenario(name="transfer", environment=Environment("room", (10.0, 10.0, 3.0)), objects=(obj,),
                  robot=Robot(start=(5.0, 5.0, 0.0), stations=((5.0, 5.0),)),
                  radio=RadioParams(shadowing_sigma_db=2.0, temporal_sigma_db=0.5))
    if rate == 0.0:
        loss = NoLoss()
    elif model == "independent":
        loss = IndependentLoss(rate)
    else:
        loss = GilbertElliott(rate, MEAN_BURST_FRAMES)
    env = simpy.Environment()
    counter = _DataCounter()
    medium = Medium(env, ChannelModel(sc, seed=seed), np.random.default_rng(s_med), temporal_sigma_db=0.5,
                    loss=loss, loss_rng=np.random.default_rng(s_loss), pcap=counter)
    params = ProtocolParams()
    cloud = np.random.default_rng(s_cloud).bytes(CLOUD_BYTES)
    mote = SmartObjectMote(env, medium, obj, params, np.random.default_rng(s_mote), cloud=cloud)
    robot = RobotNode(env, medium, np.array([5.0, 5.0, 0.3]), params, np.random.default_rng(s_robot))
    if active:
        mote.tmp_addr = 1
        mote._activate()
    out = {}

    def run():
        out["res"] = yield from robot.fetch_cloud(MAC, deadline_s=env.now + DEADLINE_S)

    env.process(run())
    env.run(until=DEADLINE_S + 1.0)
    res = out["res"]
    return {"ok": res.ok and res.data == cloud, "time_s": res.duration_s, "requests": res.requests_sent,
            "fragments": res.fragments, "data_frames": counter.data_frames}


def main(quick: bool = False) -> dict:
    seeds = range(2 if quick else 7)
    rates = (0.0, 0.3, 0.5) if quick else LOSS_RATES
    limit = link_limit_s(CLOUD_BYTES)
    rows = []
    for state in ("active", "quiet"):
        for model in ("independent", "gilbert-elliott"):
            for rate in rates:
                if state == "quiet" and rate not in (0.0, 0.3, 0.5):
                    continue
                res = [transfer(model, rate, s, active=state == "active") for s in seeds]
                done = [r for r in res if r["ok"]]
                t = median([r["time_s"] for r in done])
                frames = median([r["data_frames"] / (r["fragments"] + 1) for r in done])
                rows.append({"object": state, "loss": model, "rate": rate, "completed": f"{len(done)}/{len(res)}",
                             "time_s": t, "limit_s": limit, "time/limit": t / limit,
                             "limit/(1-p)_s": limit / (1.0 - rate), "time/(limit/(1-p))": t * (1.0 - rate) / limit,
                             "requests": median([r["requests"] for r in done]), "sent/needed": frames})
    print(table(rows, ["object", "loss", "rate", "completed", "time_s", "limit_s", "time/limit", "limit/(1-p)_s",
                       "time/(limit/(1-p))", "requests", "sent/needed"]))
    base = next(r for r in rows if r["object"] == "active" and r["rate"] == 0.0)
    worst = [r for r in rows if r["object"] == "active" and r["rate"] == 0.5]
    ok50 = all(r["completed"].split("/")[0] == r["completed"].split("/")[1] for r in worst)
    print(f"{CLOUD_BYTES} B, link limit {limit:.3f} s: {base['time_s']:.3f} s at 0 % loss "
          f"({base['time/limit']:.3f}x, goal <= 1.3x); at 50 % loss "
          + ", ".join(f"{r['loss']} {r['time_s']:.2f} s ({r['completed']})" for r in worst)
          + (" — complete" if ok50 else " — NOT all complete"))
    out = {"rows": rows, "cloud_bytes": CLOUD_BYTES, "limit_s": limit, "ratio_at_0": base["time/limit"],
           "complete_at_50": ok50, "seeds": len(seeds), "deadline_s": DEADLINE_S,
           "mean_burst_frames": MEAN_BURST_FRAMES}
    save("transfer", out)
    return out


if __name__ == "__main__":
    cli(main)
