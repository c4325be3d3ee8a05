"""A mission's run folder, committed whole: a killed run never looks complete.

Every output is written into a hidden staging folder beside ``out`` (``.NAME.run-*``,
:class:`wsrn._atomic.Staging`): locked by its writer and holding an ``INCOMPLETE`` marker until
all files are complete; then the marker goes and the folder is swapped into place by renames (the
previous ``out``, if any, moved aside first and deleted after). A run killed at any point leaves
either the complete folder (the new one or the previous one) or a hidden staging folder that is
marked incomplete (``wsrn map --run`` refuses it) and is removed by the next run into the same
place, once no live process holds it; a run killed between the two renames has its previous
folder restored by that next run. A failed mission writes nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from wsrn._atomic import INCOMPLETE, Staging
from wsrn.mission._config import RunConfig

__all__ = ["run_mission_to_dir", "RUN_FILES", "INCOMPLETE"]

#: What a mission run folder holds (report and MCAP only for missions that got that far).
RUN_FILES = ("summary.json", "rssi.csv", "odometry.csv", "truth_path.csv", "radio.pcap", "scenario.toml",
             "config.toml", "truth.tum", "odometry.tum", "estimate.tum", "mission.mcap", "report.html")
_TMP_PREFIX = ".run-"


def run_mission_to_dir(config: RunConfig, seed: int, out_dir: str | Path,
                       progress: Callable[[str], None] | None = None, report: bool = True) -> tuple[Any, dict]:
    """Run a mission and write its whole run folder atomically.

    Returns ``(MissionResult, summary dict)``.
    """
    from wsrn.mission._controller import Mission
    from wsrn.mission._log import MissionLog
    from wsrn.mission._radio_run import write_radio_outputs
    from wsrn.radio._pcap import LINKTYPE_IEEE802_15_4_TAP, PcapWriter

    out = Path(out_dir)
    with Staging(out, _TMP_PREFIX) as tmp:
        log = MissionLog()
        with PcapWriter(tmp / "radio.pcap", linktype=LINKTYPE_IEEE802_15_4_TAP) as pcap:
            result = Mission(config, seed, pcap=pcap, log=log, progress=progress).run()
        summary = result.summary()
        write_radio_outputs(result.radio, summary, tmp)  # summary.json among them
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
    return result, summary
