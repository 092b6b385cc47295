"""Tests for visnav.datasets: every bundled set loads with truth aligned to its images."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest

from visnav import datasets as D

ALL = ["camvid_shadows", "camvid_train", "kitti_road", "diplodoc", "shadow_ground", "oxford_leuven", "ef_scenes",
       "kitti_odometry"]


@pytest.fixture(scope="module")
def sets() -> dict[str, D.Dataset]:
    return {name: D.load(name) for name in ALL}


# --------------------------------------------------------------------------- names and folder


def test_names_lists_every_set():
    assert D.names() == ALL


def test_load_unknown_name_lists_valid_ones():
    with pytest.raises(ValueError, match="unknown data set 'kitti'.*camvid_shadows, camvid_train, kitti_road"):
        D.load("kitti")


def test_info_unknown_name():
    with pytest.raises(ValueError, match="valid names are"):
        D.info("nope")


def test_data_dir_default_is_repository_data():
    assert D.data_dir() == Path(D.__file__).resolve().parents[1] / "data"


def test_data_dir_missing_env_folder(monkeypatch, tmp_path):
    monkeypatch.setenv("VISNAV_DATA", str(tmp_path / "absent"))
    with pytest.raises(FileNotFoundError, match="absent.*VISNAV_DATA"):
        D.data_dir()


def test_missing_set_folder(monkeypatch, tmp_path):
    monkeypatch.setenv("VISNAV_DATA", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="data set 'diplodoc' is missing"):
        D.load("diplodoc")


# --------------------------------------------------------------------------- every set


@pytest.mark.parametrize("name", ALL)
def test_every_set_aligned(sets, name):
    ds = sets[name]
    assert ds.name == name and len(ds) > 0 and ds.licence and ds.description
    for s in ds:
        assert s.image.dtype == np.uint8
        assert s.image.ndim == (2 if name == "kitti_odometry" else 3)
        assert not s.image.flags.writeable
        for m in (s.truth_mask, s.shadow_mask):
            if m is not None:
                assert m.dtype == bool and m.shape == s.shape
        assert s.path.is_file()
        assert ds[s.name] is s


def test_truth_kinds(sets):
    assert all(s.truth_mask is not None for s in sets["camvid_shadows"])
    assert all(s.truth_mask is not None for s in sets["kitti_road"])
    assert [s.truth_mask is not None for s in sets["diplodoc"]] == [False, True]
    assert sum(s.shadow_mask is not None for s in sets["shadow_ground"]) == 2
    assert all(s.homography is not None for s in sets["oxford_leuven"])
    assert all(s.pose is not None for s in sets["kitti_odometry"])


def test_dataset_getitem_unknown_name(sets):
    with pytest.raises(KeyError, match="no sample 'nope'"):
        sets["diplodoc"]["nope"]


def test_sample_rgb_and_gray_accessors(sets):
    gray = sets["kitti_odometry"][0]
    color = sets["diplodoc"][0]
    assert gray.gray.shape == (370, 1226) and color.rgb.shape == (240, 320, 3)
    with pytest.raises(ValueError, match="gray image"):
        gray.rgb
    with pytest.raises(ValueError, match="RGB image"):
        color.gray


# --------------------------------------------------------------------------- CamVid


def test_camvid_classes_decode(sets):
    ds = sets["camvid_shadows"]
    assert len(ds) == 20 and ds[0].shape == (360, 480)
    for s in ds:
        labels = s.meta["labels"]
        assert labels.max() <= 11
        np.testing.assert_array_equal(s.truth_mask, labels == D.CAMVID_ROAD)
        np.testing.assert_array_equal(s.meta["pavement_mask"], labels == D.CAMVID_PAVEMENT)
        # The camera looks down the road: the bottom centre is mostly road.
        assert s.truth_mask[-40:, 200:280].mean() > 0.6
    assert D.CAMVID_CLASSES[3] == "Road" and D.CAMVID_CLASSES[4] == "Pavement"
    assert {s.meta["lighting"] for s in ds} == {"daylight", "dusk"}


def test_camvid_classes_option():
    ds = D.load("camvid_shadows", classes=(3, 4))
    s = ds[0]
    np.testing.assert_array_equal(s.truth_mask, np.isin(s.meta["labels"], (3, 4)))
    assert s.meta["classes"] == (3, 4)


def test_camvid_classes_bad():
    with pytest.raises(ValueError, match="classes must be a non-empty tuple"):
        D.load("camvid_shadows", classes=(12,))


def test_classes_for_other_set():
    with pytest.raises(ValueError, match="classes applies to the CamVid sets"):
        D.load("kitti_road", classes=(3,))


def test_camvid_mask_function():
    labels = np.array([[0, 3, 4], [3, 11, 4]], dtype=np.uint8)
    np.testing.assert_array_equal(D.camvid_mask(labels), [[False, True, False], [True, False, False]])
    np.testing.assert_array_equal(D.camvid_mask(labels, (3, 4)), [[False, True, True], [True, False, True]])
    with pytest.raises(ValueError, match="labels must be a 2-D integer array"):
        D.camvid_mask(labels.astype(float))


# --------------------------------------------------------------------------- KITTI road


def test_kitti_road_truth_covers_road(sets):
    ds = sets["kitti_road"]
    assert ds.sample_names == ["um_000000", "um_000001"]
    for s in ds:
        m = s.truth_mask
        assert s.shape == (375, 1242)
        assert 0.10 < m.mean() < 0.20  # 61316 and 69165 magenta pixels
        assert not m[: int(0.45 * 375)].any()  # no road above the horizon
        assert m[-20:, 571:671].mean() > 0.5  # road in front of the car
        # Asphalt is grayer than the rest of the evaluated scene.
        sat = s.rgb.max(axis=-1).astype(int) - s.rgb.min(axis=-1)
        assert sat[m].mean() < sat[~m & s.meta["valid_mask"]].mean()
        lane = s.meta["lane_mask"]
        assert 0 < lane.sum() < m.sum() and (lane & ~m).sum() < 0.05 * lane.sum()
    assert int(ds[1].truth_mask.sum()) == 69165


# --------------------------------------------------------------------------- DIPLODOC


def test_diplodoc_polygon_agrees_with_raster(sets):
    s = sets["diplodoc"]["diplo000001-L"]
    m, r = s.truth_mask, s.meta["raster_mask"]
    iou = (m & r).sum() / (m | r).sum()
    assert iou > 0.95
    assert int(r.sum()) == 25801
    # The upstream raster keeps the occluder as road; the polygon truth removes it.
    road_only = D.diplodoc_polygon_mask(s.meta["polygon_path"].read_text().splitlines()[0], s.shape)
    occluded = road_only & ~m
    assert 0 < occluded.sum() < 100 and r[occluded].all()


def test_diplodoc_polygon_occlusion_is_removed():
    text = "road 4 0 0 1 0 1 1 0 1\noccl 4 0.25 0.25 0.75 0.25 0.75 0.75 0.25 0.75\n"
    m = D.diplodoc_polygon_mask(text, (40, 80))
    assert m[2, 2] and m[37, 77] and not m[20, 40]
    assert abs(m.mean() - 0.75) < 0.05


def test_diplodoc_polygon_bad_line():
    with pytest.raises(ValueError, match="line 1"):
        D.diplodoc_polygon_mask("road 3 0 0 1 0\n", (10, 10))
    with pytest.raises(ValueError, match="line 1"):
        D.diplodoc_polygon_mask("lane 3 0 0 1 0 1 1\n", (10, 10))


# --------------------------------------------------------------------------- shadow ground


def test_shadow_ground_masks(sets):
    ds = sets["shadow_ground"]
    assert len(ds) == 11
    for name, frac in (("122", 0.167), ("114-5_shadow", 0.379)):
        s = ds[name]
        assert abs(s.shadow_mask.mean() - frac) < 0.005
        brightness = s.rgb.mean(axis=-1)
        assert brightness[s.shadow_mask].mean() < brightness[~s.shadow_mask].mean()
    free = ds[ds["114-5_shadow"].meta["shadow_free"]]
    assert free.shape == ds["114-5_shadow"].shape and free.meta["shadow_free_of"] == "114-5_shadow"
    assert ds["1"].path.suffix == ".jpg"


# --------------------------------------------------------------------------- Oxford leuven


def test_leuven_homographies_map_corners_inside(sets):
    ds = sets["oxford_leuven"]
    assert ds.sample_names == [f"img{i}" for i in range(1, 7)]
    np.testing.assert_array_equal(ds[0].homography, np.eye(3))
    h, w = ds[0].shape
    corners = np.array([[0, 0, 1], [w - 1, 0, 1], [w - 1, h - 1, 1], [0, h - 1, 1]], float).T
    for s in ds.samples[1:]:
        H = s.homography
        assert H.shape == (3, 3) and H[2, 2] == 1.0
        p = H @ corners
        p = p[:2] / p[2]
        hn, wn = s.shape
        # The sequence is a near-static camera: img1's corners land inside imgN up to 3 %
        # of its size (the largest excursion is 16.4 px above the top edge of img6).
        assert np.all(p[0] > -0.03 * wn) and np.all(p[0] < 1.03 * (wn - 1))
        assert np.all(p[1] > -0.03 * hn) and np.all(p[1] < 1.03 * (hn - 1))
        assert not np.allclose(H, np.eye(3))
    # Known first row of H1to2p normalised by its H[2,2] = 0.57865196.
    np.testing.assert_allclose(ds[1].homography[0], np.array([5.7783232e-01, -1.8122966e-04, 2.8225664]) / 0.57865196)


def test_read_homography_bad(tmp_path):
    p = tmp_path / "H"
    p.write_text("1 0 0\n0 1 0\n")
    with pytest.raises(ValueError, match="9 finite numbers"):
        D.read_homography(p)


# --------------------------------------------------------------------------- KITTI odometry


def test_kitti_odometry_poses(sets):
    ds = sets["kitti_odometry"]
    P = ds.poses
    assert P.shape == (51, 3) and len(ds) == 51
    np.testing.assert_array_equal(P[0], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(ds[7].pose, P[7])
    steps = np.hypot(*np.diff(P[:, :2], axis=0).T)
    assert abs(steps.sum() - 59.9) < 0.1
    assert P[-1, 0] > 59.0 and abs(P[-1, 1]) < 2.0  # mostly forward x
    assert np.all(np.diff(P[:, 0]) > 1.0)
    assert np.all(np.abs(P[:, 2]) < 0.1)


def test_kitti_odometry_camera(sets):
    cam = sets["kitti_odometry"].camera
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (707.0912, 707.0912, 601.8873, 183.1104)
    assert (cam.width, cam.height) == (1226, 370)
    assert abs(cam.baseline - 379.8145 / 707.0912) < 1e-12
    np.testing.assert_array_equal(cam.K[:, 2], [601.8873, 183.1104, 1.0])


def test_kitti_poses_to_se2_axes():
    a = np.pi / 6
    # Camera turned left (counter-clockwise from above) by a, 2 m along its own -x (left).
    R = np.array([[np.cos(a), 0, -np.sin(a)], [0, 1, 0], [np.sin(a), 0, np.cos(a)]])
    # Check: forward (z) of the turned camera points to world (-sin a, 0, cos a), i.e. left.
    np.testing.assert_allclose(R[:, 2], [-np.sin(a), 0, np.cos(a)])
    t = np.array([-2.0, 0.5, 3.0])  # 3 m forward, 2 m left, 0.5 m down
    poses = np.stack([np.hstack([np.eye(3), np.zeros((3, 1))]), np.hstack([R, t[:, None]])])
    se2 = D.kitti_poses_to_se2(poses)
    np.testing.assert_allclose(se2, [[0, 0, 0], [3.0, 2.0, a]], atol=1e-12)


def test_kitti_poses_to_se2_relative_to_first():
    a = 0.3
    R = np.array([[np.cos(a), 0, -np.sin(a)], [0, 1, 0], [np.sin(a), 0, np.cos(a)]])
    T0 = np.hstack([R, [[5.0], [0.0], [7.0]]])
    # One metre along the first camera's forward axis.
    T1 = np.hstack([R, (np.array([5.0, 0.0, 7.0]) + R[:, 2])[:, None]])
    np.testing.assert_allclose(D.kitti_poses_to_se2(np.stack([T0, T1])), [[0, 0, 0], [1, 0, 0]], atol=1e-12)


def test_kitti_poses_to_se2_bad_shape():
    with pytest.raises(ValueError, match=r"poses must have shape \(T, 3, 4\)"):
        D.kitti_poses_to_se2(np.zeros((3, 12)))


def test_read_kitti_poses_bad(tmp_path):
    p = tmp_path / "poses.txt"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(ValueError, match="line 1 must hold 12 finite numbers"):
        D.read_kitti_poses(p)


def test_read_kitti_calib_prefixed(tmp_path):
    p = tmp_path / "calib.txt"
    p.write_text("P0: 7 0 6 0 0 7 1 0 0 0 1 0\nP1: 7 0 6 -3 0 7 1 0 0 0 1 0\n")
    c = D.read_kitti_calib(p)
    assert set(c) == {"P0", "P1"} and c["P1"][0, 3] == -3


# --------------------------------------------------------------------------- checksums


@pytest.fixture()
def diplodoc_copy(tmp_path, monkeypatch) -> Path:
    dst = tmp_path / "diplodoc"
    shutil.copytree(D.data_dir() / "diplodoc", dst)
    monkeypatch.setenv("VISNAV_DATA", str(tmp_path))
    return dst


def test_copy_loads(diplodoc_copy):
    ds = D.load("diplodoc")
    assert ds.root == diplodoc_copy and len(ds) == 2


def test_corrupted_file_named(diplodoc_copy):
    p = diplodoc_copy / "diplo000001-L.txt"
    p.write_text(p.read_text().replace("road 17 0 ", "road 17 0.01 "))
    with pytest.raises(ValueError, match=r"diplo000001-L\.txt is corrupted"):
        D.load("diplodoc")


def test_corrupted_image_named(diplodoc_copy):
    p = diplodoc_copy / "diplo000000-L.png"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"diplo000000-L\.png is corrupted"):
        D.load("diplodoc")


def test_missing_file_named(diplodoc_copy):
    (diplodoc_copy / "diplo000001-L-gt.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"diplo000001-L-gt\.png is missing"):
        D.load("diplodoc")


def test_missing_checksum_file(diplodoc_copy):
    (diplodoc_copy / "CHECKSUMS.sha256").unlink()
    with pytest.raises(FileNotFoundError, match="has no CHECKSUMS.sha256"):
        D.load("diplodoc")


def test_unchecked_load_skips_verification(diplodoc_copy):
    p = diplodoc_copy / "upstream_LICENSE"
    p.write_text("changed\n")
    assert len(D.load("diplodoc", check=False)) == 2


def test_verification_is_cached(diplodoc_copy, monkeypatch):
    calls = []
    real = D.sha256_file
    monkeypatch.setattr(D, "sha256_file", lambda p, *a: calls.append(p) or real(p, *a))
    D.clear_cache()
    D.verify(diplodoc_copy)
    n = len(calls)
    assert n == 7
    D.verify(diplodoc_copy)
    D.load("diplodoc")
    assert len(calls) == n
    # A file rewritten after verification is checked again.
    p = diplodoc_copy / "upstream_LICENSE"
    p.write_text(p.read_text() + " ")
    with pytest.raises(ValueError, match="upstream_LICENSE is corrupted"):
        D.verify(diplodoc_copy)


def test_read_checksums_bad_line(tmp_path):
    p = tmp_path / "CHECKSUMS.sha256"
    p.write_text("abc  file.png\n")
    with pytest.raises(ValueError, match="line 1 is not"):
        D.read_checksums(p)


def test_bundled_checksum_files_cover_images():
    for name in ALL:
        folder = D.data_dir() / D.info(name)["folder"]
        listed = set(D.read_checksums(folder / "CHECKSUMS.sha256"))
        images = {str(p.relative_to(folder)) for p in folder.rglob("*") if p.suffix in (".png", ".jpg", ".txt")}
        images |= {str(p.relative_to(folder)) for p in folder.glob("H1to*p")}
        assert images <= listed, name


# --------------------------------------------------------------------------- fetch (no network)


def test_verify_file(tmp_path):
    p = tmp_path / "a.bin"
    p.write_bytes(b"visnav")
    good = hashlib.sha256(b"visnav").hexdigest()
    assert D.verify_file(p, good.upper()) == p
    with pytest.raises(ValueError, match="is corrupted"):
        D.verify_file(p, "0" * 64)
    with pytest.raises(ValueError, match="sha256 must be 64 hex digits"):
        D.verify_file(p, "xyz")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        D.verify_file(tmp_path / "b.bin", good)


def test_fetch_from_local_url(tmp_path, monkeypatch):
    src = tmp_path / "src" / "set.zip"
    src.parent.mkdir()
    src.write_bytes(b"zip bytes")
    good = hashlib.sha256(b"zip bytes").hexdigest()
    remote = D.Remote("local", src.as_uri(), good, "a local file", "none")
    monkeypatch.setitem(D.REMOTES, "local", remote)
    out = D.fetch("local", tmp_path / "dest")
    assert out.read_bytes() == b"zip bytes" and out.name == "set.zip"
    assert D.fetch("local", tmp_path / "dest") == out  # already there and verified


def test_fetch_wrong_checksum_leaves_nothing(tmp_path, monkeypatch):
    src = tmp_path / "set.zip"
    src.write_bytes(b"zip bytes")
    monkeypatch.setitem(D.REMOTES, "local", D.Remote("local", src.as_uri(), "1" * 64, "a local file", "none"))
    with pytest.raises(ValueError, match="is corrupted"):
        D.fetch("local", tmp_path / "dest")
    assert list((tmp_path / "dest").iterdir()) == []


def test_fetch_needs_a_checksum(tmp_path):
    with pytest.raises(ValueError, match="no sha256 is recorded for 'kitti_road_full'"):
        D.fetch("kitti_road_full", tmp_path)


def test_fetch_unknown_name(tmp_path):
    with pytest.raises(ValueError, match="unknown remote data set 'x'"):
        D.fetch("x", tmp_path)


# --------------------------------------------------------------------------- notebook 00's checks


def test_experiment_key_figures(sets):
    from visnav.experiments import datasets as exp

    table = exp.summary_table(sets)
    assert list(table.index) == ALL
    assert table.loc["kitti_odometry", "samples"] == 51 and table.loc["diplodoc", "files"] == 7
    assert 50 < table["size_mb"].sum() < 80  # the sets load() names, ef_scenes (20 MB) among them
    figs = exp.key_figures(sets, table)
    assert figs["diplodoc_polygon_vs_raster_iou"]["value"] > 0.95
    assert abs(figs["kitti_odometry_path_length"]["value"] - 59.85) < 0.05
    assert 15.0 < figs["leuven_corner_excursion"]["value"] < 17.0  # img6's top-left corner, 16.4 px


def test_synth_overlay_draws_truth():
    from types import SimpleNamespace

    from visnav.experiments import datasets as exp

    rgb = np.full((20, 30, 3), 100, np.uint8)
    ground = np.zeros((20, 30), bool)
    ground[8:] = True
    path = np.zeros_like(ground)
    path[8:, 10:20] = True
    shadow = np.zeros_like(ground)
    shadow[12:18, 2:8] = True
    out = exp.synth_overlay(SimpleNamespace(rgb=rgb, path_mask=path, ground_mask=ground, shadow_mask=shadow))
    np.testing.assert_array_equal(out[2, 15], rgb[2, 15])  # sky untinted
    assert out[15, 15, 2] > out[15, 15, 0]  # path blue
    assert out[10, 25, 0] > out[10, 25, 2]  # off path red
    np.testing.assert_array_equal(out[12, 4], exp.SHADOW_TINT)  # shadow outline


def test_kitti_intrinsics_to_ground_camera():
    from visnav.geometry import Camera, ground_homography

    ds = D.load("kitti_odometry")
    cam = ds.camera.to_camera(height_m=1.65, pitch_deg=1.0)
    assert isinstance(cam, Camera)
    assert (cam.fx, cam.cy, cam.width, cam.height) == (ds.camera.fx, ds.camera.cy, ds.camera.width,
                                                       ds.camera.height)
    assert cam.height_m == 1.65 and cam.pitch_deg == 1.0
    assert np.all(np.isfinite(ground_homography(cam)))


def test_camvid_train_is_disjoint_from_camvid_shadows(sets):
    train = sets["camvid_train"]
    assert len(train) == 57
    assert {s.meta["sequence"] for s in train} == {"0016E5", "0001TP"}
    assert not {s.name for s in train} & {s.name for s in sets["camvid_shadows"]}
    for s in train:
        assert s.truth_mask.shape == s.rgb.shape[:2] and s.truth_mask.any()
