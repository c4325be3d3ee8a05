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
* **drift** (``drift_ppm``): each mote's crystal error is drawn uniform in ``+-drift_ppm``
  (replacing the scenario's); with ``size_guard`` the robot's rendezvous guard becomes
  ``rendezvous_guard_s + 2 * drift_ppm * 1e-6 * (T* - t_sync)``, ``t_sync`` the end of the
  oldest last SYNC of the harvest's members (the mote's rendezvous, timed by its crystal, is off
  by at most ``drift * RV``; twice that covers a robot clock as bad as the motes'). A mote that
  wakes after the first RSSI_GET missed its slot; it resynchronises on an overheard report
  (the protocol's rule) or, hearing none, times out to Quiet and is re-SYNCed from its HELLO.
* **flat batteries** (``battery_mAh``): each mote starts with that charge (times ``1 + u``, ``u``
  uniform in ``+-battery_spread``), drained by its energy account (CC2420 RX/TX/off and MSP430
  currents, :class:`~wsrn.radio.RadioEnergy`); when it is spent the mote stops for good, as a
  dead one. The account is read at the earliest instant the charge left could be spent (at the
  highest current, RX), again and again, until less than :data:`_FLAT_MAH` is left: exact to
  1 µAh, and a few dozen readings per mote rather than one per time step.
* **Wi-Fi** (``wifi_channels``): :class:`~wsrn.radio._interference.WifiInterference` on the
  medium (bursts that occupy those channels and corrupt the frames they overlap).

A fault never cuts a frame on air: it waits for the mote's radio to finish transmitting.
:meth:`FaultBook.summary` is summary.json's ``"faults"`` section: what happened and its cost.
"""

from __future__ import annotations

import bisect
from collections.abc import Generator
from typing import Any

import numpy as np
import simpy

__all__ = ["FaultBook", "install_faults"]

#: How often a pending fault looks again whether the mote's frame on air has ended.
_POLL_S = 1e-4
#: A battery with less than this left (mAh) is flat (0.19 ms of listening).
_FLAT_MAH = 1e-6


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
        self.drift_ppm: dict[str, float] = {}  # mote id -> its drawn crystal error
        self.resyncs: dict[str, int] = {}  # mote id -> resynchronisations on an overheard report
        self.capacity_mah: dict[str, float] = {}
        self.flat_s: dict[str, float] = {}  # mote id -> when its battery ran out
        self.flat_charge_mah: dict[str, float] = {}
        self.wifi: Any = None
        self.robot_tx_s: list[float] = []  # starts of the robot's frames (drift: the first RSSI_GET)

    def _on_signal(self, signal: Any) -> None:
        if signal.sender.name == "robot":
            self.robot_tx_s.append(float(signal.start))

    def _on_event(self, ev: Any) -> None:
        if ev.what == "resync":
            self.resyncs[ev.mote] = self.resyncs.get(ev.mote, 0) + 1

    def _battery(self, mote: Any, cap: float) -> Generator[simpy.Event, Any, None]:
        from wsrn.radio._medium import CC2420_RX_A, CC2420_TX_0DBM_A, MSP430_ACTIVE_A

        env, radio = mote.env, mote.radio
        peak_a = max(CC2420_RX_A, CC2420_TX_0DBM_A) + MSP430_ACTIVE_A  # the most a mote can draw
        while True:
            mote.settle_dormancy()  # a dormant mote's skipped ON phases count as they pass
            left = cap - radio.close_account().charge_mah()
            if left <= _FLAT_MAH:
                break
            # the earliest instant the charge could be spent: nothing runs out between readings
            yield env.timeout(left * 3.6 / peak_a)
        while radio.transmitting:
            yield env.timeout(_POLL_S)
        if mote.obj.id in self.happened and mote.obj.id not in self.restart_s:
            return  # already dead (die_fraction)
        self.flat_s[mote.obj.id] = float(env.now)
        self.flat_charge_mah[mote.obj.id] = float(radio.close_account().charge_mah())
        mote.power_off(None)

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
        cost = out["cost"]
        if p.drift_ppm is not None:
            out["drift"] = self._drift_summary(samples, mapped)
            cost["drift_slots_missed"] = out["drift"]["slots_missed"]
            cost["drift_not_recovered"] = out["drift"]["not_recovered"]
        if p.battery_mAh is not None:
            out["battery"] = self._battery_summary(outcomes, last_sample, mapped)
            cost["flat"] = out["battery"]["flat"]
            cost["flat_not_mapped"] = out["battery"]["flat_not_mapped"]
        if self.wifi is not None:
            out["wifi"] = self._wifi_summary(samples)
            cost["wifi_frames_lost"] = sum(out["wifi"]["frames_lost"].values())
        return out

    def _drift_summary(self, samples: list[Any], mapped: Any) -> dict[str, Any]:
        """Who woke after the first RSSI_GET of a harvest (missed its slot) and how it recovered."""
        p, w = self.params, self.world
        motes = {m.obj.id: m for m in w.motes}
        reported: dict[tuple[str, int], list[float]] = {}
        for smp in samples:
            if smp.rx == "robot" and smp.tx != "robot":
                reported.setdefault((smp.tx, smp.station), []).append(smp.time_s)
        late: list[dict[str, Any]] = []
        for h in w.robot.harvests:
            if h.reset or not h.members:
                continue
            for oid in h.members:
                m = motes.get(oid)
                if m is None:
                    continue
                acts = [a for a in m.activated_at if abs(a - h.rendezvous_s) < 1.0]
                if not acts:
                    continue
                act = min(acts, key=lambda a: abs(a - h.rendezvous_s))
                k = bisect.bisect_left(self.robot_tx_s, h.start_s)
                get_s = self.robot_tx_s[k] if k < len(self.robot_tx_s) else h.start_s  # first RSSI_GET
                if act <= get_s:
                    continue  # listening when the RSSI_GET began: it got it
                after = [t for t in reported.get((oid, h.station), []) if t > act]
                resynced = next((t for t in m.synced_at if t > h.start_s), None)
                later = [t for (i, st), ts in reported.items() if i == oid and st > h.station for t in ts]
                late.append({"id": oid, "name": m.obj.name, "station": h.station, "activated_s": act,
                             "late_by_s": act - h.rendezvous_s, "first_get_s": get_s,
                             "recovered": "same-harvest" if after else (
                                 "rediscovered" if resynced is not None and later else "not-yet"),
                             "reported_after_s": min(after) if after else None,
                             "resynchronised_at_s": None if after else resynced})
        guards = list(w.robot.guards_s)
        # inside a round a mote times its slot from the RSSI_GET's end: off by <= n * T * drift by
        # the last slot, against the slot's spare time (slot - longest report - turnaround)
        from wsrn.protocol._robot import report_mpdu_bytes
        from wsrn.radio._frames import airtime_s
        from wsrn.radio._medium import TURNAROUND_S

        worst, spare = 0.0, None
        for h in w.robot.harvests:
            n = len(h.members)
            if n and h.slot_s:
                worst = max(worst, n * h.slot_s * p.drift_ppm * 1e-6)
                sp = h.slot_s - airtime_s(report_mpdu_bytes(n)) - TURNAROUND_S
                spare = sp if spare is None else min(spare, sp)
        return {
            "drift_ppm": p.drift_ppm,
            "size_guard": p.size_guard,
            "mote_drift_ppm": {m.obj.name: self.drift_ppm.get(m.obj.id) for m in w.motes},
            "guard_s": {"min": min(guards), "max": max(guards)} if guards else
                       w.robot.params.discovery.rendezvous_guard_s,
            "slot_drift_max_s": worst,
            "slot_spare_min_s": spare,
            "slots_missed": len(late),
            "recovered_in_same_harvest": sum(r["recovered"] == "same-harvest" for r in late),
            "recovered_by_rediscovery": sum(r["recovered"] == "rediscovered" for r in late),
            "not_recovered": sum(r["recovered"] == "not-yet" for r in late),
            "resyncs_on_report": sum(self.resyncs.values()),
            "late": late,
        }

    def _battery_summary(self, outcomes: dict[str, Any], last_sample: dict[str, float], mapped: Any) -> dict[str, Any]:
        w = self.world
        rows = []
        for m in w.motes:
            oid = m.obj.id
            out = outcomes.get(oid)
            rows.append({"id": oid, "name": m.obj.name, "capacity_mah": self.capacity_mah[oid],
                         "used_mah": float(m.radio.energy.charge_mah()),
                         "flat_at_s": self.flat_s.get(oid), "charge_at_flat_mah": self.flat_charge_mah.get(oid),
                         "last_sample_s": last_sample.get(oid),
                         "mapped": mapped(oid), "map_error_m": out.map_error_m if out is not None else None})
        flat = [r for r in rows if r["flat_at_s"] is not None]
        return {"battery_mAh": self.params.battery_mAh, "battery_spread": self.params.battery_spread,
                "motes": rows, "flat": len(flat),
                "flat_not_mapped": sorted(r["name"] for r in flat if not r["mapped"])}

    def _wifi_summary(self, samples: list[Any]) -> dict[str, Any]:
        out = self.wifi.summary(float(self.world.env.now))
        by_ch: dict[int, int] = {}
        for smp in samples:
            if smp.rx == "robot":
                by_ch[smp.channel] = by_ch.get(smp.channel, 0) + 1
        out["reports_received_by_channel"] = {str(c): by_ch[c] for c in sorted(by_ch)}
        jammed = set(self.wifi.channels)
        out["samples_on_wifi_channels"] = sum(1 for smp in samples if smp.channel in jammed)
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
    # streams of their own (children of the faults' seed: the draws above are unchanged)
    s_drift, s_battery, s_wifi = s_faults.spawn(3)
    if p.drift_ppm is not None:
        _install_drift(book, world, config, np.random.default_rng(s_drift))
    if p.battery_mAh is not None:
        rng_b = np.random.default_rng(s_battery)
        for m in motes:
            cap = p.battery_mAh * (1.0 + float(rng_b.uniform(-p.battery_spread, p.battery_spread)))
            book.capacity_mah[m.obj.id] = cap
            world.env.process(book._battery(m, cap))
    if p.wifi_channels and p.wifi_duty > 0:
        from wsrn.radio._interference import WifiInterference

        book.wifi = WifiInterference(p.wifi_channels, p.wifi_duty, p.wifi_burst_s, p.wifi_power_dbm, s_wifi)
        world.medium.interference = book.wifi
    return book


def _install_drift(book: FaultBook, world: Any, config: Any, rng: np.random.Generator) -> None:
    """Redraw every mote's crystal error; size the robot's rendezvous guard from the bound."""
    from dataclasses import replace

    p = config.faults
    bound = float(p.drift_ppm)
    for m in world.motes:
        ppm = round(float(rng.uniform(-bound, bound)), 3)
        m.obj = replace(m.obj, clock_drift_ppm=ppm)  # read by the mote's timers (SmartObjectMote.local)
        book.drift_ppm[m.obj.id] = ppm
        prev = m.trace

        def trace(ev: Any, prev: Any = prev) -> None:
            book._on_event(ev)
            if prev is not None:
                prev(ev)

        m.trace = trace
    world.medium.observers.append(book._on_signal)
    if not p.size_guard:
        return
    base = config.protocol.discovery.rendezvous_guard_s

    def guard(target_s: float, entries: list[Any]) -> float:
        since = [target_s - e.sync_end_s for e in entries if e.sync_end_s is not None]
        return base + 2.0 * bound * 1e-6 * max(since, default=0.0)

    world.robot.guard_policy = guard
