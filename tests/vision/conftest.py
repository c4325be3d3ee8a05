"""Fixtures shared by the vision tests."""

from __future__ import annotations

import numpy as np
import pytest

from wsrn.vision import build_cloud


@pytest.fixture(scope="session")
def exemplar_clouds():
    """Two clouds with exemplar templates: the plain-background objects 0 and 1 of
    tests/vision/test_exemplar.py, two views each (upright and turned by 90 degrees)."""
    from tests.vision.test_exemplar import _object

    views = {k: [np.ascontiguousarray(np.rot90(_object(k), r)) for r in range(2)] for k in (0, 1)}
    return [build_cloud(v, f"obj{k}", distances=(1.0, 2.0), per_view=20, train_frames=2) for k, v in views.items()]
