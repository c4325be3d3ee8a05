"""A mission's run folder, committed whole: a killed run never looks complete.

Every output is written into a hidden temporary folder beside ``out`` (``.NAME.run-*``); only
when all of them are complete is that folder swapped into place with directory renames (the
previous ``out``, if any, is moved aside first and deleted after). An interrupted run leaves
at most its hidden temporary folder, which the next run into the same place removes (or, if it
was killed between the two renames, restores as ``out``); a failed mission writes nothing.
"""

from __future__ import annotations

import glob
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from wsrn.mission._config import RunConfig

__all__ = ["run_mission_to_dir", "RUN_FILES"]

#: What a mission run folder holds (report and MCAP only for missions that got that far).
RUN_FILES = ("summary.json", "rssi.csv", "odometry.csv", "truth_path.csv", "radio.pcap", "scenario.toml",
             "config.toml", "truth.tum", "odometry.tum", "estimate.tum", "mission.mcap", "report.html")
_TMP_PREFIX = ".run-"


def _clean_stale(out: Path) -> None:
    """Remove what killed runs left; a previous run moved aside (``old-``) comes back if ``out`` is gone."""
    stale = sorted(out.parent.glob(f".{glob.escape(out.name)}{_TMP_PREFIX}*"))
    for p in stale:
        if p.name.startswith(f".{out.name}{_TMP_PREFIX}old-") and not out.exists():
            p.rename(out)  # killed between the two renames of _commit: the earlier run is restored
        else:
            shutil.rmtree(p, ignore_errors=True)


def _commit(tmp: Path, out: Path) -> None:
    old = None
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}{_TMP_PREFIX}old-", dir=out.parent))
        os.rmdir(old)
        out.rename(old)
    try:
        tmp.rename(out)
    except BaseException:
        if old is not None and not out.exists():
            old.rename(out)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def run_mission_to_dir(config: RunConfig, seed: int, out_dir: str | Path,
                       progress: Callable[[str], None] | None = None, report: bool = True) -> tuple[Any, dict]:
    """Run a mission and write its whole run folder atomically.

    Returns ``(MissionResult, summary dict)``.
    """
    from wsrn.mission._controller import Mission
    from wsrn.mission._log import MissionLog
    from wsrn.mission._radio_run import summary_json, write_radio_outputs
    from wsrn.radio._pcap import LINKTYPE_IEEE802_15_4_TAP, PcapWriter

    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    _clean_stale(out)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}{_TMP_PREFIX}", dir=out.parent))
    try:
        log = MissionLog()
        with PcapWriter(tmp / "radio.pcap", linktype=LINKTYPE_IEEE802_15_4_TAP) as pcap:
            result = Mission(config, seed, pcap=pcap, log=log, progress=progress).run()
        summary = result.summary()
        write_radio_outputs(result.radio, summary, tmp)
        (tmp / "summary.json").write_text(summary_json(summary))
        est = log.estimated_path()
        if len(est):
            from wsrn.mission._tum import tum_text

            (tmp / "estimate.tum").write_text(tum_text(
                est[:, 0], est[:, 1:4], float(result.radio.scenario.robot.antenna_height_m),
                comment="wsrn: the robot's own pose estimate (online map + odometry)"))
        if report:
            from wsrn.report import write_mcap, write_report_html

            if progress:
                progress("report")
            write_mcap(log, tmp / "mission.mcap", scenario=result.radio.scenario)
            write_report_html(tmp / "report.html", summary, log, result.radio.scenario)
        for f in tmp.iterdir():
            f.chmod(0o644)
        tmp.chmod(0o755)  # mkdtemp made it private
        _commit(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return result, summary
