"""The map and error plots say what they show: title, ellipse level, names, floor plan, intervals."""

from __future__ import annotations

import re

import numpy as np
import pytest

from wsrn.mapping import GroundTruth, MapResult
from wsrn.report._plots import draw_errors, draw_map, ellipse_mass, map_title, plot_map
from wsrn.world import builtin_scenario


@pytest.fixture
def indoor():
    sc = builtin_scenario("indoor")
    ids = tuple(o.id for o in sc.objects)
    true_xy = np.array([o.position[:2] for o in sc.objects])
    est = true_xy + np.array([[0.3, 0.4]] + [[0.0, 0.0]] * (len(ids) - 1))  # 0.5 m off for the first
    res = MapResult("graph", ids, est, np.tile(np.eye(2) * 0.04, (len(ids), 1, 1)),
                    np.array([[1.0, 1.0, 0.0], [2.0, 1.0, 0.0]]), np.array([0.0, 1.0]))
    return sc, res, GroundTruth(true_xy)


def _axes():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    return plt, fig, ax


def test_map_title_names_scenario_seed_mapper_and_the_mean_error(indoor):
    sc, res, truth = indoor
    assert map_title(res, truth, "indoor", 3) == f"indoor, seed 3: graph, mean error {0.5 / len(res.object_ids):.2f} m"
    assert map_title(res) == "graph"


def test_the_map_shows_names_walls_obstacles_and_the_ellipse_level(indoor):
    sc, res, truth = indoor
    plt, fig, ax = _axes()
    draw_map(ax, res, truth, names={o.id: o.name for o in sc.objects}, scenario=sc,
             title=map_title(res, truth, "indoor", 1))
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "2\u03c3 ellipse (86 %)" in labels and "walls" in labels
    assert ("obstacles" in labels) == bool(sc.obstacles)
    texts = {t.get_text() for t in ax.texts}
    assert {o.name for o in sc.objects} <= texts and {ob.name for ob in sc.obstacles} <= texts
    assert ax.get_title().startswith("indoor, seed 1: graph, mean error")
    plt.close(fig)
    assert ellipse_mass(2.0) == pytest.approx(0.8647, abs=1e-4) and ellipse_mass(1.0) == pytest.approx(0.3935, abs=1e-4)


def test_svg_map_keeps_its_text_editable(indoor, tmp_path):
    sc, res, truth = indoor
    path = plot_map(res, truth, None, tmp_path / "m.svg", names={o.id: o.name for o in sc.objects}, scenario=sc)
    text = path.read_text()
    assert all(f">{o.name}<" in text for o in sc.objects)  # names as <text>, not glyph paths
    assert not re.search(r"<path[^>]+id=\"DejaVuSans-", text)


def test_error_bars_only_where_an_interval_exists():
    plt, fig, ax = _axes()
    draw_errors(ax, {"mds": np.array([1.0, 2.0]), "ekf": np.array([1.5, 0.5])}, ["box", "mug"],
                intervals={"mds": np.array([0.2, 0.3]), "ekf": np.array([np.nan, np.nan])})
    bars = [c for c in ax.containers if c.__class__.__name__ == "ErrorbarContainer"]
    assert len(bars) == 1
    segs = bars[0].lines[2][0].get_segments()
    assert [round(float(s[1, 1] - s[0, 1]), 6) for s in segs] == [0.4, 0.6]
    plt.close(fig)
