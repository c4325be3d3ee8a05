"""Figures: the same figure gives the same bytes (no dates), SVG text stays editable."""

from __future__ import annotations

import numpy as np
import pytest

from wsrn.report._plots import plot_errors


@pytest.mark.parametrize("suffix", ["svg", "png", "pdf"])
def test_same_figure_same_bytes(tmp_path, suffix):
    errors = {"graph": np.array([0.8, 1.2, 0.5]), "ekf": np.array([1.1, 1.9, 0.7])}
    a = plot_errors(errors, ["box", "ball", "mug"], tmp_path / f"a.{suffix}", title="indoor seed 1")
    b = plot_errors(errors, ["box", "ball", "mug"], tmp_path / f"b.{suffix}", title="indoor seed 1")
    assert a.read_bytes() == b.read_bytes()
    if suffix == "svg":
        text = a.read_text()
        assert "<dc:date>" not in text
        assert text.count("<text") >= 5 and "ball" in text  # labels as editable text, not paths
