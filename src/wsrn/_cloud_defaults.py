"""The descriptor cloud's build defaults, one source for :func:`wsrn.vision.build_cloud` and
``wsrn cloud build`` (no heavy imports: the command line's parser reads them for its help)."""

from __future__ import annotations

#: The paper's footprint: about 540 descriptors of 128 bytes.
DEFAULT_BUDGET_BYTES = 70_000
#: The TmoteSky's external flash (1 MB) is the hard limit on a cloud.
FLASH_LIMIT_BYTES = 1_048_576
#: The paper's virtual distances (SPEC §4).
PAPER_DISTANCES_M = (1.0, 3.0, 5.0)
#: :func:`build_cloud`'s (and so ``wsrn cloud build``'s) default virtual distances: the paper's
#: 1–5 m with the close range filled in (a ×1.5 ladder), where the robot's first sight of a
#: 64–128 px object falls (``bench.vision_robot``: top-1 0.20 against 0.09 with 1, 3, 5 m at 4
#: inliers).
DEFAULT_DISTANCES_M = (1.0, 1.5, 2.2, 3.3, 5.0)
#: The earlier name of :data:`DEFAULT_DISTANCES_M`.
BUILD_DISTANCES_M = DEFAULT_DISTANCES_M
#: :func:`build_cloud`'s default virtual motion blur (photo pixels; ``bench.vision_robot``).
DEFAULT_VIRTUAL_BLUR_PX = (6.0,)
#: :func:`build_cloud`'s default number of blur directions per length and view.
DEFAULT_BLUR_DIRECTIONS = 1
DEFAULT_PER_VIEW = 10
#: What :func:`~wsrn.vision.build_cloud` can select by (``"auto"`` picks one from the photos).
SELECTIONS = ("response", "distinctive", "spread", "clutter", "trained")
#: :func:`build_cloud` carries the exemplar templates (whitened-HOG channel) by default
#: (``bench.vision_robot``: docs/BENCHMARKS.md "Exemplar channel").
DEFAULT_EXEMPLAR = True
