"""report.html: standalone, complete, deterministic, tolerant of missing data; rendered by Chromium."""

from __future__ import annotations

import base64
import re
import shutil
import subprocess

import cv2
import numpy as np
import pytest

from tests.report._mission import TARGET_ID, scripted_mission, scripted_summary
from wsrn.mission import MissionLog
from wsrn.report import write_report_html
from wsrn.world import resolve_scenario

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def scenario():
    return resolve_scenario("indoor")


@pytest.fixture(scope="module")
def report(tmp_path_factory, scenario):
    path = tmp_path_factory.mktemp("html") / "report.html"
    assert write_report_html(path, scripted_summary(scenario), scripted_mission(scenario), scenario) == path
    return path, path.read_text(encoding="utf-8")


def _uris(text: str) -> list[str]:
    return re.findall(r"""(?:src|href)\s*=\s*["']([^"']*)["']""", text)


def test_standalone(report) -> None:
    _, text = report
    uris = _uris(text)
    assert len(uris) >= 3  # map, timeline, one stereo pair
    assert all(u.startswith(("data:image/svg+xml;base64,", "data:image/png;base64,")) for u in uris)
    assert "http://" not in text and "https://" not in text
    assert "<script" not in text and "<link" not in text and "url(" not in text
    for u in uris:
        data = base64.b64decode(u.split(",", 1)[1])
        if u.startswith("data:image/png"):
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
            assert img is not None and img.shape[1] > 600
        else:
            svg = data.decode()
            assert svg.lstrip().startswith("<?xml") and "<svg" in svg
            assert "<dc:date>" not in svg  # no date in the metadata


def test_contents(report, scenario) -> None:
    _, text = report
    for o in scenario.objects:
        assert f"<code>{o.id}</code>" in text
    row = re.search(rf"<tr class=\"good\"><td><code>{TARGET_ID}</code></td>(.*?)</tr>", text).group(1)
    assert "plush" in row and "approached" in row and "0.21" in row and "0.08" in row and "3.5" in row
    assert "lost in transfer" in text and "mug" in text  # name taken from the scenario when missing
    assert text.count('<tr class="bad">') == 1 and text.count('<tr class="none">') == 3
    for head in ("objects approached", "mean map error (m)", "mission time (s)"):
        assert head in text
    assert ">33.00<" in text
    for section in ("Map", "Objects", "Timeline", "Radio", "Visual recognition", "Recognised stereo frames"):
        assert f"<h2>{section}</h2>" in text
    assert "<h3>HARVEST</h3>" in text and "<h3>TRANSFER</h3>" in text
    assert "5: 0101, 0102, 0103, 0104, 0105" in text  # the members, compact
    assert "<td>left</td><td>3</td><td>1</td><td>2</td>" in text  # Table 2 style counts
    assert "seed 1" in text and "explore info_gain" in text
    assert "did not finish" not in text


def test_incomplete_banner(tmp_path, scenario) -> None:
    summary = scripted_summary(scenario) | {"complete": False}
    text = write_report_html(tmp_path / "r.html", summary, scripted_mission(scenario), scenario).read_text()
    assert "did not finish" in text


def test_deterministic(tmp_path, scenario) -> None:
    a, b = tmp_path / "a.html", tmp_path / "b.html"
    write_report_html(a, scripted_summary(scenario), scripted_mission(scenario), scenario)
    write_report_html(b, scripted_summary(scenario), scripted_mission(scenario), scenario)
    assert a.read_bytes() == b.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.html", "b.html"]  # no temp file left


def test_headline_computed_when_absent(tmp_path, scenario) -> None:
    summary = scripted_summary(scenario)
    del summary["headline"]
    text = write_report_html(tmp_path / "r.html", summary, scripted_mission(scenario), scenario).read_text()
    assert "objects approached" in text and "mean fused error (m)" in text
    assert ">0.21<" in text  # mean fused error over the objects that have one


@pytest.mark.parametrize("with_scenario", [True, False])
def test_empty_log_and_summary(tmp_path, scenario, with_scenario) -> None:
    """A mission stopped after discovery: nothing but a summary with no objects."""
    path = write_report_html(tmp_path / "r.html", {}, MissionLog(), scenario if with_scenario else None)
    text = path.read_text()
    assert "No per-object results" in text and "No phases recorded" in text
    assert "No radio events" in text and "No recognised stereo frame" in text
    assert all(u.startswith("data:") for u in _uris(text))


def test_discovery_only(tmp_path, scenario) -> None:
    log = MissionLog()
    log.phase("discover", 0.0, 6.0, outcome="done")
    for k, o in enumerate(scenario.objects):
        log.radio(0.5 + k, "HELLO", object=o.id)
    summary = {"objects": [{"id": o.id, "name": o.name} for o in scenario.objects]}
    text = write_report_html(tmp_path / "r.html", summary, log, scenario).read_text()
    assert text.count('<tr class="none">') == len(scenario.objects)
    assert "No phases recorded" not in text


def _screenshot(html_path, tmp_path):
    png = tmp_path / "shot.png"
    cmd = [
        CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        f"--user-data-dir={tmp_path / 'profile'}", f"--screenshot={png}", "--window-size=1280,2000",
        html_path.resolve().as_uri(),
    ]  # fmt: skip
    subprocess.run(cmd, capture_output=True, timeout=180, check=False)
    if not png.is_file():
        pytest.fail(f"chromium wrote no screenshot ({' '.join(map(str, cmd))})")
    return cv2.imread(str(png), cv2.IMREAD_COLOR)


@pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not installed (apt-get install chromium); report not rendered"
)
def test_chromium_renders_report(report, tmp_path) -> None:
    path, _ = report
    img = _screenshot(path, tmp_path)
    assert img is not None and img.shape == (2000, 1280, 3)
    assert img.std() > 20  # not a blank page
    colours = np.unique((img // 32).reshape(-1, 3), axis=0)
    assert len(colours) > 20  # text, figures, map colours
    # the map (an SVG image) is drawn: red estimates, blue path and stations appear on the page
    b, g, r = (img[..., i].astype(int) for i in range(3))
    assert np.count_nonzero((r > 180) & (g < 90) & (b < 90)) > 50
    assert np.count_nonzero((b > 150) & (r < 90)) > 50


def test_map_layers(scenario) -> None:
    from matplotlib.figure import Figure

    from wsrn.report._html import draw_mission_map

    ax = Figure().add_subplot()
    draw_mission_map(ax, scripted_mission(scenario), scenario, scripted_summary(scenario)["objects"])
    labels = set(ax.get_legend_handles_labels()[1])
    assert labels == {"obstacle", "true object", "true path", "start", "estimated path", "station", "visual fix",
                      "fused estimate", "approach stop", "95 % ellipse", "estimate"}  # fmt: skip
    station_labels = [t.get_text() for t in ax.texts if t.get_text().isdigit()]
    assert station_labels == ["0", "1", "2"]
    ax = Figure().add_subplot()
    draw_mission_map(ax, MissionLog())  # nothing to draw: no error, no legend
    assert ax.get_legend() is None
