"""Faults in a mission (``[faults]``): motes that die or reboot, a robot whose mote resets.

:func:`install_faults` draws, from a random stream of its own (one more child of the run's
seed, spawned only with ``[faults]``), which motes fail and when, and adds one SimPy process
per fault to the world. Nothing is installed or drawn without the table: the run is then byte
for byte what it was before faults existed.

* **die**: ``round(die_fraction * n)`` motes, each at a moment uniform in ``window_s``, lose
  power for good (:meth:`~wsrn.protocol.SmartObjectMote.power_off`). The robot's soft state
  forgets them by itself: silent in its harvests, they are deleted (``silent``), or their entry
  expires.
* **reboot**: ``round(reboot_fraction * n)`` other motes power off once and come back
  ``boot_s`` plus a random phase of their cycle later, in Quiet, with nothing of what they
  held (Temporary Address, SYNC, rendezvous). They recover through the soft state: their next
  HELLO refreshes (or re-creates) their table entry and is answered with a SYNC.
* **robot reset** at ``robot_reset_at_s``: :meth:`~wsrn.protocol.RobotNode.reset`.

A fault never cuts a frame on air: it waits for the mote's radio to finish transmitting.
:meth:`FaultBook.summary` is summary.json's ``"faults"`` section: what happened and its cost.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any

import numpy as np
import simpy

__all__ = ["FaultBook", "install_faults"]

#: How often a pending fault looks again whether the mote's frame on air has ended.
_POLL_S = 1e-4


class FaultBook:
    """The faults drawn for a run and what became of them."""

    def __init__(self, params: Any, world: Any) -> None:
        self.params = params
        self.world = world
        self.planned: list[tuple[str, str, float]] = []  # kind, mote id, planned time
        self.happened: dict[str, float] = {}  # mote id -> when it powered off
        self.restart_s: dict[str, float] = {}
        self.robot_reset_s: float | None = None
        self.robot_table_lost = 0

    def _power_off(self, mote: Any, t: float, restart: float | None) -> Generator[simpy.Event, Any, None]:
        env = mote.env
        yield env.timeout(t)
        while mote.radio.transmitting:
            yield env.timeout(_POLL_S)
        self.happened[mote.obj.id] = float(env.now)
        if restart is not None:
            self.restart_s[mote.obj.id] = float(env.now + restart)
        mote.power_off(restart)

    def _reset(self, robot: Any, t: float) -> Generator[simpy.Event, Any, None]:
        env = robot.env
        yield env.timeout(t)
        while robot.radio.transmitting:
            yield env.timeout(_POLL_S)
        self.robot_reset_s = float(env.now)
        self.robot_table_lost = len(robot.table)
        robot.reset()

    def summary(self, outcomes: dict[str, Any], samples: list[Any]) -> dict[str, Any]:
        """summary.json's ``"faults"``: which motes failed, when, and what it cost."""
        w = self.world
        motes = {m.obj.id: m for m in w.motes}
        robot = w.robot
        deleted: dict[str, list[tuple[float, str]]] = {}
        for t, oid, why in robot.deleted:
            deleted.setdefault(oid, []).append((t, why))
        last_sample: dict[str, float] = {}
        for s in samples:
            for oid in (s.tx, s.rx):
                if oid != "robot":
                    last_sample[oid] = max(last_sample.get(oid, 0.0), s.time_s)

        def mapped(oid: str) -> bool:
            o = outcomes.get(oid)
            return o is not None and o.map_error_m is not None

        def row(kind: str, oid: str, planned: float) -> dict[str, Any]:
            m = motes[oid]
            at = self.happened.get(oid)
            out = outcomes.get(oid)
            r: dict[str, Any] = {"id": oid, "name": m.obj.name, "planned_s": planned, "at_s": at,
                                 "outcome": out.outcome if out is not None else None,
                                 "mapped": mapped(oid),
                                 "map_error_m": out.map_error_m if out is not None else None}
            after = [(t, why) for t, why in deleted.get(oid, []) if at is not None and t >= at]
            if kind == "die":
                r["forgotten_at_s"] = after[0][0] if after else None
                r["forgotten_why"] = after[0][1] if after else None
                r["last_sample_s"] = last_sample.get(oid)
            else:
                back = self.restart_s.get(oid)
                r["restarted_at_s"] = back
                r["resynchronised_at_s"] = next((t for t in m.synced_at if back is not None and t >= back), None)
                r["harvested_after"] = bool(back is not None and last_sample.get(oid, -1.0) > back)
            return r

        died = [row("die", oid, t) for kind, oid, t in self.planned if kind == "die"]
        rebooted = [row("reboot", oid, t) for kind, oid, t in self.planned if kind == "reboot"]
        p = self.params
        out: dict[str, Any] = {
            "die_fraction": p.die_fraction,
            "reboot_fraction": p.reboot_fraction,
            "window_s": list(p.window_s),
            "died": died,
            "rebooted": rebooted,
            "cost": {
                "died_not_mapped": sorted(r["name"] for r in died if not r["mapped"]),
                "rebooted_not_mapped": sorted(r["name"] for r in rebooted if not r["mapped"]),
                "rebooted_not_resynchronised": sorted(r["name"] for r in rebooted
                                                      if r["at_s"] is not None and r["resynchronised_at_s"] is None),
                "objects_mapped": sum(mapped(oid) for oid in motes),
                "objects": len(motes),
            },
        }
        if p.robot_reset_at_s is not None:
            rec = {"planned_s": p.robot_reset_at_s, "at_s": self.robot_reset_s, "table_lost": self.robot_table_lost}
            if self.robot_reset_s is not None:
                back = robot.first_heard_after_reset
                rec["rediscovered"] = len(back)
                rec["rediscovered_by_s"] = max(back.values()) if back else None
                rec["harvests_skipped"] = sum(1 for h in robot.harvests if h.reset == "skipped")
                rec["harvests_cut"] = sum(1 for h in robot.harvests if h.reset == "cut")
            out["robot_reset"] = rec
        return out


def install_faults(world: Any, config: Any, seeds: np.random.SeedSequence) -> FaultBook | None:
    """Draw the faults of ``config.faults`` and add their processes to ``world``; None without any."""
    p = config.faults
    if p is None or not p.any:
        return None
    (s_faults,) = seeds.spawn(1)
    rng = np.random.default_rng(s_faults)
    book = FaultBook(p, world)
    motes = list(world.motes)
    n = len(motes)
    n_die = int(round(p.die_fraction * n))
    n_reboot = min(int(round(p.reboot_fraction * n)), n - n_die)
    order = rng.permutation(n)
    lo, hi = p.window_s
    tc = config.protocol.discovery.tc_s
    for k, i in enumerate(order[: n_die + n_reboot]):
        m = motes[int(i)]
        t = float(rng.uniform(lo, hi))
        if k < n_die:
            book.planned.append(("die", m.obj.id, t))
            world.env.process(book._power_off(m, t, None))
        else:
            restart = p.boot_s + float(rng.uniform(0.0, tc))
            book.planned.append(("reboot", m.obj.id, t))
            world.env.process(book._power_off(m, t, restart))
    if p.robot_reset_at_s is not None:
        world.env.process(book._reset(world.robot, float(p.robot_reset_at_s)))
    return book
