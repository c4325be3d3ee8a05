"""Descriptor cloud: binary format, corruption, budget, dedup, and recognition on COIL-100."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import shared_dataset
from wsrn.errors import WsrnError
from wsrn.vision._cloud import (
    CLOUD_MAGIC,
    DEFAULT_BUDGET_BYTES,
    FLASH_LIMIT_BYTES,
    PAPER_DISTANCES_M,
    CloudError,
    DescriptorCloud,
    build_cloud,
    cloud_info,
    cloud_nbytes,
)

#: Objects for the recognition test: two confusable pairs (5/24 Rolaids, 26/71 Herb-Ox) and one more.
COIL_OBJECTS = (5, 24, 26, 71, 9)
#: Measured 60/60 (1.000) with every selection; the bar leaves room for OpenCV version drift.
MIN_COIL_ACCURACY = 0.9
RATIO = 0.8


def _cloud(n: int = 7, keypoints: bool = True, name: str = "box", seed: int = 0) -> DescriptorCloud:
    rng = np.random.default_rng(seed)
    return DescriptorCloud(
        name=name,
        size_m=(0.3, 0.2, 0.1),
        descriptors=rng.integers(0, 256, (n, 128), dtype=np.uint8),
        view_index=rng.integers(0, 4, n).astype(np.uint16),
        distance_tag=rng.integers(0, 3, n).astype(np.uint8),
        distances=(1.0, 3.0, 5.0),
        n_views=4,
        keypoints=rng.uniform(0, 100, (n, 4)).astype(np.float16).astype(np.float32) if keypoints else None,
        method="sift",
    )


def _assert_same(a: DescriptorCloud, b: DescriptorCloud) -> None:
    assert a.name == b.name
    assert a.method == b.method
    assert a.n_views == b.n_views
    np.testing.assert_array_equal(a.descriptors, b.descriptors)
    np.testing.assert_array_equal(a.view_index, b.view_index)
    np.testing.assert_array_equal(a.distance_tag, b.distance_tag)
    np.testing.assert_allclose(a.size_m, b.size_m, rtol=1e-6)
    np.testing.assert_allclose(a.distances, b.distances, rtol=1e-6)
    if a.keypoints is None:
        assert b.keypoints is None
    else:
        np.testing.assert_array_equal(a.keypoints, b.keypoints)


# ----------------------------------------------------------------------------- format


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(0, 40),
    name=st.text(max_size=30),
    keypoints=st.booleans(),
    method=st.sampled_from(["sift", "mobif"]),
    seed=st.integers(0, 2**32 - 1),
)
def test_round_trip(n: int, name: str, keypoints: bool, method: str, seed: int) -> None:
    c = _cloud(n, keypoints, name, seed)
    c.method = method
    b = c.to_bytes()
    assert len(b) == c.nbytes == cloud_nbytes(n, len(name.encode()), 3, keypoints)
    back = DescriptorCloud.from_bytes(b)
    _assert_same(c, back)
    assert back.to_bytes() == b


def test_save_load(tmp_path) -> None:
    c = _cloud()
    p = tmp_path / "box.cloud"
    c.save(p)
    _assert_same(c, DescriptorCloud.load(p))
    assert not list(tmp_path.glob(".*.tmp"))


def test_error_types() -> None:
    assert issubclass(CloudError, WsrnError) and issubclass(CloudError, ValueError)


def _field_offsets(n: int, name_len: int, k: int, keypoints: bool) -> list[tuple[str, int]]:
    fields = [
        ("magic", 7),
        ("version", 1),
        ("flags", 1),
        ("method", 1),
        ("name_length", 2),
        ("count", 4),
        ("descriptor_length", 2),
        ("n_views", 2),
        ("n_distances", 1),
        ("reserved", 1),
        ("size_m", 12),
        ("distances", 4 * k),
        ("name", name_len),
        ("descriptors", 128 * n),
        ("view_index", 2 * n),
        ("distance_tag", n),
    ]
    if keypoints:
        fields.append(("keypoints", 8 * n))
    fields.append(("crc32", 4))
    out, off = [], 0
    for name, size in fields:
        out.append((name, off))
        off += size
    assert off == cloud_nbytes(n, name_len, k, keypoints)
    return out


@pytest.mark.parametrize("keypoints", [True, False])
def test_truncated_at_every_field_boundary(keypoints: bool) -> None:
    c = _cloud(5, keypoints, name="crate")
    b = c.to_bytes()
    for field, off in _field_offsets(5, 5, 3, keypoints):
        with pytest.raises(CloudError, match=rf"^truncated: field '{field}' needs \d+ bytes at offset {off}, got 0$"):
            DescriptorCloud.from_bytes(b[:off])
        # and one byte into the field, where the field is longer than one byte
        cut = b[: off + 1]
        if len(cut) < len(b):
            with pytest.raises(CloudError, match="^truncated: field '"):
                DescriptorCloud.from_bytes(cut)


def test_bad_magic() -> None:
    b = bytearray(_cloud().to_bytes())
    b[0:7] = b"XXXXXXX"
    with pytest.raises(CloudError, match=r"^bad magic: expected b'WSRNCLD', got b'XXXXXXX'$"):
        DescriptorCloud.from_bytes(bytes(b))


def test_future_version() -> None:
    b = bytearray(_cloud().to_bytes())
    b[7] = 4
    with pytest.raises(CloudError, match=r"^unsupported version 4: this reader knows versions 1, 2 and 3$"):
        DescriptorCloud.from_bytes(bytes(b))


def test_flip_any_byte_is_an_error_and_payload_flips_are_checksum_errors() -> None:
    c = _cloud(4, name="ball")
    b = c.to_bytes()
    payload_start = dict(_field_offsets(4, 4, 3, True))["distances"]
    (stored,) = np.frombuffer(b[-4:], "<u4")
    for i in range(len(b)):
        bad = bytearray(b)
        bad[i] ^= 0x5A
        with pytest.raises(CloudError) as exc:
            DescriptorCloud.from_bytes(bytes(bad))
        if i >= payload_start:
            msg = str(exc.value)
            assert msg.startswith("checksum mismatch: stored CRC-32 0x"), (i, msg)
            exp = int(np.frombuffer(bytes(bad[-4:]), "<u4")[0])
            got = zlib.crc32(bytes(bad[:-4]))
            assert msg == f"checksum mismatch: stored CRC-32 0x{exp:08x}, computed 0x{got:08x}"
    assert int(stored) == zlib.crc32(b[:-4])


def test_trailing_bytes_are_inconsistent_counts() -> None:
    b = _cloud().to_bytes()
    with pytest.raises(CloudError, match=r"^inconsistent counts: header describes \d+ bytes, got \d+ \(3 extra\)$"):
        DescriptorCloud.from_bytes(b + b"abc")


def _recrc(b: bytearray) -> bytes:
    b[-4:] = zlib.crc32(bytes(b[:-4])).to_bytes(4, "little")
    return bytes(b)


def test_inconsistent_counts_with_valid_checksum() -> None:
    c = _cloud(3, name="x")
    b = bytearray(c.to_bytes())
    b[18:20] = (1).to_bytes(2, "little")  # n_views = 1 while view indices go up to 3
    with pytest.raises(CloudError, match=r"^inconsistent counts: view index \d+ but only 1 views$"):
        DescriptorCloud.from_bytes(_recrc(b))
    b = bytearray(c.to_bytes())
    b[16:18] = (64).to_bytes(2, "little")
    with pytest.raises(CloudError, match=r"^inconsistent counts: descriptor length 64, expected 128$"):
        DescriptorCloud.from_bytes(_recrc(b))
    with pytest.raises(CloudError, match=r"^inconsistent counts: 3 descriptors but 2 view indices$"):
        DescriptorCloud("x", (1, 1, 1), np.zeros((3, 128), np.uint8), np.zeros(2), np.zeros(3), n_views=1)


def test_load_names_the_file(tmp_path) -> None:
    p = tmp_path / "bad.cloud"
    p.write_bytes(CLOUD_MAGIC + b"\x09")
    with pytest.raises(CloudError, match=r"bad\.cloud: unsupported version 9"):
        DescriptorCloud.load(p)


# ----------------------------------------------------------------------------- builder (synthetic)


def _fake_extractor(n: int = 50, seed: int = 1, noise: float = 0.0):
    """A deterministic extractor: the same n random descriptors for every image (plus noise)."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 200, (n, 128)).astype(np.float64)
    calls = {"k": 0}

    def extract(img: np.ndarray):
        calls["k"] += 1
        h, w = img.shape[:2]
        r = np.random.default_rng(calls["k"])
        desc = np.clip(base + r.normal(0, noise, base.shape), 0, 255).astype(np.uint8)
        kp = np.column_stack(
            [r.uniform(0, w, n), r.uniform(0, h, n), r.uniform(2, 8, n), r.uniform(0, 360, n), r.uniform(0, 0.1, n)]
        ).astype(np.float32)
        return kp, desc

    return extract, calls


#: The paper's three distances and no virtual blur (the library's defaults are the 1–5 m
#: ladder and 6 px of blur): the counting tests below are written for these.
PAPER = dict(distances=PAPER_DISTANCES_M, virtual_blur_px=0.0)


def _views(k: int, side: int = 160) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, (side, side, 3), dtype=np.uint8) for _ in range(k)]


def test_dedup_removes_near_duplicates() -> None:
    extract, _ = _fake_extractor(n=30, noise=2.0)  # every image yields (nearly) the same descriptors
    c = build_cloud(_views(6), "dup", per_view=10, extract_fn=extract, similarity_threshold=80.0, **PAPER)
    # 6 views x 3 distances x 10 picks, but only the distinct ones survive
    assert len(c) <= 30
    d = c.descriptors.astype(np.float64)
    dist = np.sqrt(((d[:, None] - d[None]) ** 2).sum(-1))
    np.fill_diagonal(dist, np.inf)
    assert dist.min() >= 80.0
    no_dedup = build_cloud(
        _views(6), "dup", per_view=10, extract_fn=_fake_extractor(n=30, noise=2.0)[0], similarity_threshold=0.0,
        **PAPER,
    )
    assert len(no_dedup) == 6 * 3 * 10


def test_distances_and_skipping_small_scales() -> None:
    extract, calls = _fake_extractor()
    c = build_cloud(_views(2, side=100), "s", extract_fn=extract, similarity_threshold=0.0, **PAPER)
    # 100 px: 1 m -> 100 px, 3 m -> 33 px, 5 m -> 20 px (< 32, skipped)
    assert calls["k"] == 4
    info = cloud_info(c)
    assert info["per_distance"] == {1.0: 20, 3.0: 20, 5.0: 0}
    assert info["views"] == 2 and info["views_used"] == 2


@pytest.mark.parametrize("budget", [1_000, 5_000, 20_000, DEFAULT_BUDGET_BYTES])
def test_budget_respected(budget: int) -> None:
    extract, _ = _fake_extractor(n=200, seed=3, noise=40.0)
    c = build_cloud(_views(18), "big", per_view=10, budget_bytes=budget, extract_fn=extract, similarity_threshold=0.0,
                    **PAPER)
    size = len(c.to_bytes())
    assert size <= budget
    assert size + 139 > budget or len(c) == 18 * 3 * 10  # full: one more descriptor would not fit
    if budget == 5_000:
        # a binding budget keeps every view's best descriptors, not the first views' all
        assert np.unique(c.view_index).size == 18


def test_hard_flash_limit_and_bad_parameters() -> None:
    with pytest.raises(CloudError, match=r"exceeds the mote's 1048576-byte \(1 MB\) external flash"):
        build_cloud(_views(1), "x", budget_bytes=FLASH_LIMIT_BYTES + 1)
    with pytest.raises(CloudError, match="below the .* bytes of an empty cloud"):
        build_cloud(_views(1), "x", budget_bytes=10)
    with pytest.raises(CloudError, match="no views"):
        build_cloud([], "x")
    with pytest.raises(CloudError, match="unknown selection"):
        build_cloud(_views(1), "x", selection="best")
    # the hard limit itself is allowed
    extract, _ = _fake_extractor()
    assert len(build_cloud(_views(1), "x", budget_bytes=FLASH_LIMIT_BYTES, extract_fn=extract)) > 0


@pytest.mark.parametrize("selection", ["response", "spread", "distinctive"])
def test_selections_pick_per_view(selection: str) -> None:
    extract, _ = _fake_extractor(n=40, noise=30.0)
    c = build_cloud(_views(3), "s", per_view=5, selection=selection, extract_fn=extract, similarity_threshold=0.0,
                    **PAPER)
    assert len(c) == 3 * 3 * 5
    assert np.bincount(c.view_index).tolist() == [15, 15, 15]


def test_single_view_with_real_sift() -> None:
    rng = np.random.default_rng(5)
    img = np.zeros((128, 128), np.uint8)
    for _ in range(40):
        x, y, s = rng.integers(0, 120, 3)
        img[y : y + 8, x : x + 8] = rng.integers(60, 255)
    c = build_cloud([img], "photo", **PAPER)
    assert 0 < len(c) <= 20 and c.n_views == 1
    info = cloud_info(c)
    assert info["count"] == len(c) and info["bytes"] == len(c.to_bytes())
    assert info["checksum"] == f"0x{zlib.crc32(c.to_bytes()[:-4]):08x}"
    assert info["method"] == "sift" and info["name"] == "photo"


# ----------------------------------------------------------------------------- COIL-100


def _vote(clouds: list[DescriptorCloud], query: np.ndarray) -> int:
    """Nearest-neighbour vote with a ratio test against the nearest descriptor of another object."""
    db = np.concatenate([c.descriptors for c in clouds]).astype(np.float32)
    lab = np.concatenate([np.full(len(c), i) for i, c in enumerate(clouds)])
    q = query.astype(np.float32)
    d = np.sqrt(np.maximum((q**2).sum(1)[:, None] + (db**2).sum(1)[None] - 2 * q @ db.T, 0))
    votes = np.zeros(len(clouds))
    for row in d:
        j = int(np.argmin(row))
        if row[j] < RATIO * row[lab != lab[j]].min():
            votes[lab[j]] += 1
    return int(np.argmax(votes)) if votes.max() > 0 else -1


@pytest.mark.parametrize("selection", ["response", "spread", "distinctive"])
def test_coil_clouds_recognise_in_between_views(selection: str) -> None:
    cv2 = pytest.importorskip("cv2")
    from wsrn.vision._cloud import sift_extract

    root = shared_dataset("coil")

    def img(o: int, a: int) -> np.ndarray:
        return cv2.imread(str(root / f"obj{o}__{a}.png"))

    train = list(range(0, 360, 30))
    test = [a + 15 for a in train]
    clouds = [build_cloud([img(o, a) for a in train], f"coil{o}", selection=selection) for o in COIL_OBJECTS]
    for c in clouds:
        assert len(c.to_bytes()) <= DEFAULT_BUDGET_BYTES
        assert np.unique(c.view_index).size == len(train)
    hits = sum(_vote(clouds, sift_extract(img(o, a))[1]) == i for i, o in enumerate(COIL_OBJECTS) for a in test)
    acc = hits / (len(COIL_OBJECTS) * len(test))
    assert acc >= MIN_COIL_ACCURACY, f"{selection}: {hits}/{len(COIL_OBJECTS) * len(test)}"


def test_plain_background_drops_outline_keypoints():
    import cv2

    rng = np.random.default_rng(3)
    img = np.full((200, 200, 3), 20, np.uint8)
    tex = (rng.random((100, 100)) * 255).astype(np.uint8)
    tex = cv2.GaussianBlur(tex, (0, 0), 1.5)
    img[50:150, 50:150] = cv2.cvtColor(cv2.normalize(tex, None, 60, 255, cv2.NORM_MINMAX), cv2.COLOR_GRAY2BGR)
    from wsrn.vision._cloud import _on_object, sift_extract

    kp, _ = sift_extract(img)
    keep = _on_object(img, kp, 55, 1.0)
    assert 0 < keep.sum() < len(kp)
    kept = kp[keep]
    # Every kept keypoint's support disc lies inside the textured square.
    assert np.all(kept[:, 0] - kept[:, 2] >= 49) and np.all(kept[:, 0] + kept[:, 2] <= 151)
    assert np.all(kept[:, 1] - kept[:, 2] >= 49) and np.all(kept[:, 1] + kept[:, 2] <= 151)
    cloud = build_cloud([img], "sq", distances=(1.0,), per_view=50, background_level=55, selection="spread",
                        virtual_blur_px=0.0)
    assert 0 < len(cloud.descriptors) <= keep.sum()


# ----------------------------------------------------------------------------- silhouette, clutter survival


def _textured_object(seed: int = 3, side: int = 160, box: tuple[int, int] = (40, 120)) -> np.ndarray:
    """A blurred-noise square (values 60-255) on a plain dark background (20)."""
    import cv2

    rng = np.random.default_rng(seed)
    img = np.full((side, side, 3), 20, np.uint8)
    n = box[1] - box[0]
    tex = cv2.GaussianBlur((rng.random((n, n)) * 255).astype(np.uint8), (0, 0), 1.5)
    tex = cv2.normalize(tex, None, 60, 255, cv2.NORM_MINMAX)
    img[box[0] : box[1], box[0] : box[1]] = cv2.cvtColor(tex, cv2.COLOR_GRAY2BGR)
    return img


def test_object_mask_keeps_enclosed_dark_parts() -> None:
    from wsrn.vision._synthetic import object_mask

    img = np.full((100, 100, 3), 25, np.uint8)
    img[20:80, 20:80] = 200  # a bright object ...
    img[35:65, 35:65] = 30  # ... with a dark label inside (below the level)
    img[0:10, 0:10] = 25
    thr = (img > 55).any(axis=2)
    sil = object_mask(img, 55)
    assert not thr[50, 50] and sil[50, 50]  # the threshold punches a hole, the silhouette does not
    assert sil[20:80, 20:80].all()
    assert not sil[:15].any() and not sil[:, 85:].any()  # the background stays background
    # a dark notch open to the border is background, and so is the label it opens
    img2 = img.copy()
    img2[40:60, 20:50] = 25
    sil2 = object_mask(img2, 55, close_fraction=0.0)
    assert not sil2[50, 25] and not sil2[50, 50] and sil2[50, 70]


def test_clutter_survival_needs_the_right_place() -> None:
    from wsrn.vision._cloud import clutter_survival, sift_extract

    img = _textured_object()
    kp, desc = sift_extract(img)
    assert len(kp) > 20
    surv = clutter_survival(img, kp, desc, 55, scales=(1.0, 0.7), trials=1, rng=0)
    assert surv.shape == (len(kp),) and surv.min() >= 0.0 and surv.max() <= 1.0
    assert surv.mean() > 0.3
    # the same descriptors claimed at other positions are not "re-detected there"
    moved = kp.copy()
    moved[:, :2] = kp[np.roll(np.arange(len(kp)), len(kp) // 2), :2] + 25.0
    assert clutter_survival(img, moved, desc, 55, scales=(1.0, 0.7), trials=1, rng=0).mean() < 0.1 * surv.mean()
    # deterministic given the seed
    np.testing.assert_array_equal(surv, clutter_survival(img, kp, desc, 55, scales=(1.0, 0.7), trials=1, rng=0))
    with pytest.raises(CloudError, match="trials"):
        clutter_survival(img, kp, desc, 55, trials=0)
    with pytest.raises(CloudError, match="scales"):
        clutter_survival(img, kp, desc, 55, scales=(1.0, -0.5))


def test_clutter_selection() -> None:
    img = _textured_object()
    views = [img, np.ascontiguousarray(img[:, ::-1])]
    with pytest.raises(CloudError, match="needs background_level"):
        build_cloud(views, "x", selection="clutter", background_level=None)
    with pytest.raises(CloudError, match="clutter_trials"):
        build_cloud(views, "x", selection="clutter", background_level=55, clutter_trials=0)
    kw = dict(distances=(1.0,), per_view=6, selection="clutter", background_level=55, clutter_trials=1,
              virtual_blur_px=0.0)
    c = build_cloud(views, "x", **kw)
    assert np.bincount(c.view_index).tolist() == [6, 6]
    again = build_cloud(views, "x", **kw)
    np.testing.assert_array_equal(c.descriptors, again.descriptors)
    # the kept keypoints are among the best survivors of their view
    from wsrn.vision._cloud import _on_object, clutter_survival, sift_extract

    kp, desc = sift_extract(img)
    keep = _on_object(img, kp, 55, 1.0)
    kp, desc = kp[keep], desc[keep]
    surv = clutter_survival(img, kp, desc, 55, scales=(1.0, 0.7, 0.5), trials=1, rng=np.random.default_rng((0, 0, 0)))
    chosen = [int(np.argmin(np.abs(kp[:, :2] - p).sum(1))) for p in c.keypoints[c.view_index == 0, :2]]
    assert surv[chosen].mean() >= np.median(surv)


def test_virtual_blur_adds_blurred_copies() -> None:
    seen: list[np.ndarray] = []
    extract, calls = _fake_extractor()

    def recording(img: np.ndarray):
        seen.append(img)
        return extract(img)

    views = _views(2, side=100)
    c = build_cloud(views, "b", per_view=5, extract_fn=recording, similarity_threshold=0.0, virtual_blur_px=7.0,
                    distances=PAPER_DISTANCES_M)
    # per view: sharp 1 m, sharp 3 m, blurred 1 m, blurred 3 m (5 m is below 32 px)
    assert calls["k"] == 8
    assert cloud_info(c)["per_distance"] == {1.0: 20, 3.0: 20, 5.0: 0}
    sharp, blurred = seen[0], seen[2]
    assert sharp.shape == blurred.shape and not np.array_equal(sharp, blurred)
    grad = lambda im: float(np.abs(np.diff(im.astype(np.float64), axis=1)).mean())  # noqa: E731
    assert grad(blurred) < 0.8 * grad(sharp)
    assert np.unique(c.view_index).tolist() == [0, 1] and c.n_views == 2
    with pytest.raises(CloudError, match="virtual_blur_px"):
        build_cloud(views, "b", virtual_blur_px=-1.0)


def test_build_record_round_trip_and_version() -> None:
    c = _cloud(3, name="rec")
    assert c.build == {} and c.to_bytes()[7] == 1  # no record: version 1, as before
    c.build = {"selection": "clutter", "frame_features": {"contrast_threshold": 0.02}, "min_inliers": 4}
    b = c.to_bytes()
    assert b[7] == 2 and len(b) == c.nbytes
    back = DescriptorCloud.from_bytes(b)
    assert back.build == c.build and np.array_equal(back.descriptors, c.descriptors)
    with pytest.raises(CloudError, match="truncated"):
        DescriptorCloud.from_bytes(b[:60])


def test_plain_background_is_detected_and_recorded() -> None:
    from wsrn.vision._synthetic import cluttered_background, detect_plain_background

    img = _textured_object()
    assert detect_plain_background([img]) is not None
    assert detect_plain_background([cluttered_background((128, 128), s) for s in range(3)]) is None
    c = build_cloud([img], "auto", distances=(1.0,), per_view=5, train_frames=2)
    assert c.build["selection"] == "trained" and c.build["background_level"] == detect_plain_background([img])
    assert c.nbytes <= 70_000 and DescriptorCloud.from_bytes(c.to_bytes()).build == c.build
    plain = build_cloud([cluttered_background((128, 128), 4)], "p", distances=(1.0,), per_view=5)
    assert plain.build["selection"] == "spread" and plain.build["background_level"] is None


def test_trained_selection() -> None:
    img = _textured_object()
    views = [img, np.ascontiguousarray(img[:, ::-1])]
    with pytest.raises(CloudError, match="needs background_level"):
        build_cloud(views, "x", selection="trained", background_level=None)
    with pytest.raises(CloudError, match="train_frames"):
        build_cloud(views, "x", selection="trained", background_level=55, train_frames=0)
    kw = dict(distances=(1.0, 2.0), per_view=6, selection="trained", background_level=55, train_frames=2,
              budget_bytes=3_000)
    c = build_cloud(views, "x", **kw)
    assert c.nbytes <= 3_000 and len(c) > 0 and set(np.unique(c.view_index)) <= {0, 1}
    assert c.build["selection"] == "trained" and c.build["train_frames"] == 2
    again = build_cloud(views, "x", **kw)  # seeded: reproducible
    np.testing.assert_array_equal(c.descriptors, again.descriptors)
    np.testing.assert_array_equal(c.keypoints, again.keypoints)
    # the stored keypoints lie on the object in their (rescaled) photo
    from wsrn.vision._synthetic import object_mask

    fg = object_mask(img, 55)
    d = np.asarray(c.distances)[c.distance_tag]
    xy = np.rint(c.keypoints[:, :2] * (d[:, None] / d[0])).astype(int)
    xy = np.clip(xy, 0, img.shape[0] - 1)
    ok = np.where(c.view_index == 0, fg[xy[:, 1], xy[:, 0]], fg[xy[:, 1], img.shape[1] - 1 - xy[:, 0]])
    assert ok.mean() > 0.9


def test_library_defaults_are_the_cli_defaults() -> None:
    import inspect

    from wsrn.cli import build_parser
    from wsrn.vision import _cloud as cl

    args = build_parser().parse_args(["cloud", "build", "v.png", "--name", "n"])
    sig = inspect.signature(build_cloud).parameters
    assert tuple(sig["distances"].default) == tuple(args.distances) == cl.DEFAULT_DISTANCES_M
    assert cl.DEFAULT_DISTANCES_M == (1.0, 1.5, 2.2, 3.3, 5.0)
    assert tuple(np.atleast_1d(sig["virtual_blur_px"].default)) == tuple(args.virtual_blur) == (6.0,)
    assert sig["virtual_blur_directions"].default == args.blur_directions
    assert sig["per_view"].default == args.per_view and sig["budget_bytes"].default == args.budget
    assert sig["selection"].default == args.selection == "auto"
    assert sig["background_level"].default == args.plain_background == "auto"


# ----------------------------------------------------------------------------- exemplar section


def _with_templates(c: DescriptorCloud, t: int, bits: int, seed: int, n: int = 8, f: int = 31) -> DescriptorCloud:
    from wsrn.vision._cloud import ExemplarTemplates

    rng = np.random.default_rng(seed)
    c.build = c.build or {"selection": "spread"}
    c.exemplars = ExemplarTemplates(levels=rng.integers(0, 2**bits, (t, n, n, f), dtype=np.uint8),
                                    scale=rng.uniform(1e-4, 1.0, t).astype(np.float32),
                                    view=rng.integers(0, c.n_views, t).astype(np.uint16), cell=8, bits=bits)
    return c


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(0, 20),
    t=st.integers(1, 14),
    bits=st.sampled_from([4, 8]),
    cells=st.integers(1, 9),
    feats=st.integers(1, 33),
    keypoints=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_exemplar_section_round_trip(n, t, bits, cells, feats, keypoints, seed) -> None:
    c = _with_templates(_cloud(n, keypoints, "tmpl", seed), t, bits, seed, cells, feats)
    b = c.to_bytes()
    assert b[7] == 3 and len(b) == c.nbytes
    per = (cells * cells * feats * bits + 7) // 8
    rec = len(c._record())
    assert c.exemplars.nbytes == 6 + t * (6 + per)
    assert len(b) == cloud_nbytes(n, 4, 3, keypoints, rec, (6 + t * (6 + per),))
    back = DescriptorCloud.from_bytes(b)
    _assert_same(c, back)
    np.testing.assert_array_equal(back.exemplars.levels, c.exemplars.levels)
    np.testing.assert_array_equal(back.exemplars.scale, c.exemplars.scale)
    np.testing.assert_array_equal(back.exemplars.view, c.exemplars.view)
    assert back.exemplars.bits == bits and back.build == c.build and back.to_bytes() == b
    # every truncation is a CloudError naming a field and its offset
    for cut in sorted({len(b) - 1, len(b) - 5, len(b) - 6 - c.exemplars.nbytes // 2, len(b) - 10 - c.exemplars.nbytes}):
        with pytest.raises(CloudError, match=r"truncated: field '[\w. ]+' needs \d+ bytes at offset \d+"):
            DescriptorCloud.from_bytes(b[:cut])


def _recrc_bytes(b: bytes) -> bytes:
    return b[:-4] + zlib.crc32(b[:-4]).to_bytes(4, "little")


def test_exemplar_section_corruption_names_the_field_and_offset() -> None:
    c = _with_templates(_cloud(5, True, "tmpl", 1), 3, 4, 2)
    b = bytearray(c.to_bytes())
    sec = len(b) - 4 - c.exemplars.nbytes  # the payload's first byte
    t = 3
    # a bad section tag, a repeated section count, bad bits, a zero scale, a short length field
    bad_tag = bytearray(b)
    bad_tag[sec - 5] = 9
    with pytest.raises(CloudError, match=rf"unknown section tag 9 at offset {sec - 5}"):
        DescriptorCloud.from_bytes(_recrc_bytes(bytes(bad_tag)))
    bad_bits = bytearray(b)
    bad_bits[sec + 3] = 5
    with pytest.raises(CloudError, match=rf"bits must be one of \(4, 8\), got 5 at offset {sec + 3}"):
        DescriptorCloud.from_bytes(_recrc_bytes(bytes(bad_bits)))
    bad_scale = bytearray(b)
    off = sec + 6 + 2 * t + 4
    bad_scale[off : off + 4] = np.float32(0).tobytes()
    with pytest.raises(CloudError, match=rf"scale\[1\] = 0.0 at offset {off}"):
        DescriptorCloud.from_bytes(_recrc_bytes(bytes(bad_scale)))
    long_len = bytearray(b)
    long_len[sec - 4 : sec] = (c.exemplars.nbytes + 1).to_bytes(4, "little")
    with pytest.raises(CloudError, match=rf"truncated: field 'section 1' needs {c.exemplars.nbytes + 1} bytes at "
                                         rf"offset {sec}"):
        DescriptorCloud.from_bytes(_recrc_bytes(bytes(long_len)))
    short_len = bytearray(b)
    short_len[sec - 4 : sec] = (c.exemplars.nbytes - 1).to_bytes(4, "little")
    with pytest.raises(CloudError, match=rf"the exemplar section at offset {sec}|trailing|inconsistent counts"):
        DescriptorCloud.from_bytes(_recrc_bytes(bytes(short_len)))
    count = bytearray(b)
    count[sec + 4 : sec + 6] = (t + 1).to_bytes(2, "little")
    with pytest.raises(CloudError, match=r"truncated: field 'exemplars\.\w+' needs \d+ bytes at offset \d+"):
        DescriptorCloud.from_bytes(_recrc_bytes(bytes(count)))
    flipped = bytearray(b)
    flipped[sec + 20] ^= 0xFF
    with pytest.raises(CloudError, match="checksum mismatch"):
        DescriptorCloud.from_bytes(bytes(flipped))


def test_old_versions_still_read_and_write_byte_for_byte() -> None:
    v1 = _cloud(6, True, "old", 3)
    b1 = v1.to_bytes()
    assert b1[7] == 1 and DescriptorCloud.from_bytes(b1).to_bytes() == b1
    v1.build = {"selection": "spread"}
    b2 = v1.to_bytes()
    assert b2[7] == 2 and DescriptorCloud.from_bytes(b2).to_bytes() == b2
    assert DescriptorCloud.from_bytes(b2).exemplars is None and DescriptorCloud.from_bytes(b2).version == 2
    # the same cloud with templates: version 3, the v2 bytes plus the section (and a new CRC)
    v3 = _with_templates(DescriptorCloud.from_bytes(b2), 2, 4, 4)
    b3 = v3.to_bytes()
    assert b3[7] == 3 and b3[8:len(b2) - 4] == b2[8:-4] and len(b3) == len(b2) + 6 + v3.exemplars.nbytes
    with pytest.raises(CloudError, match="need a build record"):
        _with_templates(_cloud(2, True, "x", 1), 1, 4, 1).__class__(
            name="x", size_m=(0.1, 0.1, 0.1), descriptors=np.zeros((0, 128), np.uint8), view_index=[],
            distance_tag=[], n_views=1, exemplars=v3.exemplars)


def test_build_cloud_carries_templates_by_default_within_the_budget() -> None:
    img = _textured_object()
    views = [img, np.ascontiguousarray(img[:, ::-1])]
    kw = dict(distances=(1.0, 2.0), per_view=30, train_frames=2, budget_bytes=8_000)
    c = build_cloud(views, "x", **kw)
    assert c.exemplars is not None and c.exemplars.n_templates == 2 and c.exemplars.bits == 4
    assert c.version == 3 and c.nbytes <= 8_000 and len(c.to_bytes()) == c.nbytes
    assert c.build["exemplar"]["bits"] == 4 and c.build["exemplar"]["threshold"] > 0
    off = build_cloud(views, "x", exemplar=False, **kw)
    assert off.exemplars is None and "exemplar" not in off.build and off.version == 2
    assert len(off) > len(c)  # the templates take descriptors' room
    np.testing.assert_array_equal(c.exemplars.view, [0, 1])
    again = build_cloud(views, "x", **kw)
    np.testing.assert_array_equal(again.exemplars.levels, c.exemplars.levels)  # seeded
    # no plain background: no templates
    from wsrn.vision._synthetic import cluttered_background

    plain = build_cloud([cluttered_background((128, 128), 4)], "p", distances=(1.0,), per_view=5)
    assert plain.exemplars is None
    with pytest.raises(CloudError, match="exemplar must be True or False"):
        build_cloud(views, "x", exemplar="yes", **kw)
