"""Tests for the epipolar-ground odometry (visnav.motion), the KITTI relative error and the
``visnav odometry`` camera options.

The synthetic frames are a textured ground plane rendered at known poses (as in
test_motion), so the increments and the camera's pitch have an exact truth.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from test_motion import render
from visnav import motion
from visnav.cli import main
from visnav.geometry import default_camera
from visnav.se2 import integrate
from visnav.metrics import trajectory as tm

INCS = np.array([[0.08, 0.0, 0.015]] * 7)


@pytest.fixture(scope="module")
def texture():
    from test_motion import _noise

    chans = [_noise(1400, s) for s in (1, 2, 3)]
    base = _noise(1400, 4)
    rgb = np.stack([0.5 * base + 0.5 * c for c in chans], axis=2)
    return (rgb * 230 + 10).astype(np.uint8)


def _drive(texture, cam, incs=INCS):
    truth = integrate(incs)
    return [render(texture, p, cam) for p in truth], truth


@pytest.mark.parametrize("pitch", [20.0, 14.0])
def test_epipolar_estimates_pitch_and_path(texture, pitch):
    cam = default_camera(pitch_deg=pitch)
    frames, truth = _drive(texture, cam)
    start = dataclasses.replace(cam, pitch_deg=0.0)  # the estimate starts level
    traj = motion.estimate_trajectory(frames, start, "epipolar")
    assert all(e.ok for e in traj.estimates), [e.reason for e in traj.estimates]
    assert abs(traj.pitch_deg - pitch) < 0.2, traj.pitch_deg
    assert abs(traj.roll_deg) < 0.5
    err = tm.trajectory_errors(traj.poses, truth)
    assert err.drift_pct < 1.0, err
    assert abs(np.degrees(traj.poses[-1, 2] - truth[-1, 2])) < 0.3
    obs = traj.observations
    assert len(obs) == len(INCS) and all(abs(o.scale_m - 0.08) < 0.004 for o in obs)


def test_epipolar_given_pitch_is_held(texture):
    cam = default_camera(pitch_deg=20.0)
    frames, truth = _drive(texture, cam, INCS[:3])
    traj = motion.estimate_trajectory(frames, cam, "epipolar", estimate_pitch=False)
    assert traj.pitch_deg == pytest.approx(20.0) and traj.roll_deg == 0.0
    assert all(o.held_normal for o in traj.observations)
    assert tm.trajectory_errors(traj.poses, truth).end_error_m < 0.01


def test_epipolar_holds_pose_on_standing_car_and_blank_frame(texture):
    cam = default_camera()
    a = render(texture, (0.0, 0.0, 0.0), cam)
    b = render(texture, (0.1, 0.0, 0.0), cam)
    blank = np.full_like(a, 90)
    traj = motion.estimate_trajectory([a, a, blank, b], cam, "epipolar")
    reasons = [e.reason for e in traj.estimates]
    assert not traj.estimates[0].ok and reasons[0].startswith("standing still")
    assert not traj.estimates[1].ok and reasons[1].startswith("blank frame")
    # The last frame is measured from the held keyframe (frame 0): the whole 0.1 m.
    assert traj.estimates[2].ok and abs(traj.poses[-1, 0] - 0.1) < 0.005
    np.testing.assert_array_equal(traj.poses[1], traj.poses[0])


def test_epipolar_one_frame_and_wrong_size(texture):
    cam = default_camera()
    a = render(texture, (0.0, 0.0, 0.0), cam)
    one = motion.estimate_trajectory([a], cam, "epipolar")
    assert one.poses.shape == (1, 3) and one.estimates == ()
    with pytest.raises(ValueError, match="is 120x160 but the camera is 240x320"):
        motion.estimate_trajectory([a, a[::2, ::2]], cam, "epipolar")
    with pytest.raises(ValueError, match="takes no option 'pitch'"):
        motion.EpipolarGroundOdometry(cam, pitch=3)


def test_epipolar_frame_pair_steps_are_public(texture):
    """The steps a diagnostic swaps (tracking image, corners, tracks, pose, increment)
    compose to the step the odometry itself takes."""
    cam = default_camera(pitch_deg=0.0)
    vo = motion.EpipolarGroundOdometry(cam, estimate_pitch=False)
    a = render(texture, (0.0, 0.0, 0.0), cam)
    img = vo.tracking_image(a)
    assert img.shape == (240, 320) and img.dtype == np.uint8
    with pytest.raises(ValueError, match="is 120x160 but the camera is 240x320"):
        vo.tracking_image(a[::2, ::2], "frame 3")
    pts = vo.corners(img)
    assert pts.dtype == np.float32 and pts.shape[1] == 2 and 30 <= len(pts) <= vo.max_corners
    # A level camera moving 2 units along its optical axis (X1 = X0 - 2 z): 2 m forward.
    inc = vo.robot_increment(np.eye(3), np.array([0.0, 0.0, -1.0]), 2.0)
    np.testing.assert_allclose(inc, [2.0, 0.0, 0.0], atol=1e-12)
    # Turning left by 0.1 rad: a point ahead moves right in the camera (x right, y down, z ahead).
    c, s = np.cos(0.1), np.sin(0.1)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    assert (R @ [0.0, 0.0, 1.0])[0] > 0
    assert vo.robot_increment(R, np.zeros(3))[2] == pytest.approx(0.1)


def test_epipolar_gray_frames(texture):
    import cv2

    cam = default_camera()
    frames, truth = _drive(texture, cam, INCS[:3])
    gray = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in frames]
    traj = motion.estimate_trajectory(gray, cam, "epipolar")
    assert tm.trajectory_errors(traj.poses, truth).end_error_m < 0.01


def test_epipolar_on_kitti_frames():
    """Six real frames: the step length from the ground within 3 % of the truth's."""
    from visnav import datasets

    ds = datasets.load("kitti_odometry")
    cam = ds.camera.to_camera(1.65, 0.0)
    traj = motion.estimate_trajectory([s.image for s in ds][:6], cam, "epipolar")
    truth = np.asarray(ds.poses)[:6]
    assert all(e.ok for e in traj.estimates)
    assert abs(tm.path_length(traj.poses) / tm.path_length(truth) - 1) < 0.03
    assert -1.0 < traj.pitch_deg < 3.0


def test_refine_relative_pose_reduces_sampson_error():
    rng = np.random.default_rng(0)
    X = np.c_[rng.uniform(-5, 5, (80, 2)), rng.uniform(4, 30, 80)]
    import cv2

    R = cv2.Rodrigues(np.array([0.01, -0.03, 0.005]))[0]
    t = np.array([0.1, 0.02, -1.0])
    t /= np.linalg.norm(t)
    X2 = X @ R.T + t
    x0 = X[:, :2] / X[:, 2:]
    x1 = X2[:, :2] / X2[:, 2:] + rng.normal(0, 0.3 / 700, (80, 2))
    R0 = cv2.Rodrigues(np.array([0.012, -0.028, 0.004]))[0]
    t0 = t + np.array([0.02, -0.01, 0.0])
    Rr, tr = motion.refine_relative_pose(R0, t0, x0, x1, 700.0)
    assert np.linalg.norm(cv2.Rodrigues(Rr.T @ R)[0]) < np.linalg.norm(cv2.Rodrigues(R0.T @ R)[0]) / 3
    assert np.arccos(np.clip(tr @ t, -1, 1)) < 0.005


# --------------------------------------------------------------------------- KITTI relative error


def test_kitti_relative_error_scale_and_rotation():
    truth = integrate(np.array([[1.0, 0.0, 0.0]] * 40))
    assert tm.kitti_relative_error(truth, truth).translation_pct == 0.0
    long = integrate(np.array([[1.02, 0.0, 0.0]] * 40))  # 2 % long
    e = tm.kitti_relative_error(long, truth, lengths_m=[10, 20])
    assert e.translation_pct == pytest.approx(2.0, abs=1e-9) and e.rotation_deg_per_m == 0.0
    assert e.segments == 2 * 3 + 1  # starts 0, 10, 20 (+30 for 10 m)
    turning = integrate(np.array([[1.0, 0.0, np.radians(0.1)]] * 40))
    r = tm.kitti_relative_error(turning, truth, lengths_m=[10])
    assert r.rotation_deg_per_m == pytest.approx(0.1, rel=1e-6)


def test_kitti_relative_error_default_lengths():
    truth = integrate(np.array([[1.0, 0.0, 0.0]] * 250))
    assert tm.kitti_relative_error(truth, truth).lengths_m == (100.0, 200.0)
    short = truth[:51]
    assert tm.kitti_relative_error(short, short).lengths_m == (10.0, 20.0, 30.0, 40.0)
    errs = tm.trajectory_errors(short, short)
    assert errs.kitti_t_pct == 0.0 and errs.kitti_r_deg_per_m == 0.0
    with pytest.raises(ValueError, match="lengths_m must be positive"):
        tm.kitti_relative_error(short, short, lengths_m=[-1])


# --------------------------------------------------------------------------- command line


@pytest.fixture(scope="module")
def drive_dir(tmp_path_factory, texture):
    from visnav.image import save_png

    cam = default_camera(pitch_deg=20.0)
    root = tmp_path_factory.mktemp("epi")
    frames, truth = _drive(texture, cam, INCS[:5])
    for i, f in enumerate(frames):
        save_png(root / "frames" / f"{i:04d}.png", f)
    d = cam.to_dict()
    del d["pitch_deg"]
    (root / "camera.json").write_text(json.dumps(d))
    np.savetxt(root / "truth.csv", np.c_[np.arange(len(truth)), truth], delimiter=",",
               header="frame,x,y,theta", comments="", fmt="%.9f")
    P = np.zeros((3, 4))
    P[:, :3] = cam.K
    (root / "calib.txt").write_text("P0: " + " ".join(f"{v:.6e}" for v in P.ravel()) + "\n")
    return root


def test_cli_odometry_estimates_the_pitch(drive_dir, tmp_path, capsys):
    out, png = tmp_path / "poses.csv", tmp_path / "traj.png"
    assert main(["odometry", str(drive_dir), "--out", str(out), "--truth", str(drive_dir / "truth.csv"),
                 "--plot", str(png)]) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[-1].startswith("6 frames, 0.40 m, 0 steps held the pose, pitch 2")
    assert "(estimated)" in lines[-1]
    assert lines[-2].startswith("against ") and "end-point drift" in lines[-2] and "KITTI relative error" in lines[-2]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_odometry_kitti_calib(drive_dir, tmp_path, capsys):
    out = tmp_path / "poses.csv"
    args = ["odometry", str(drive_dir / "frames"), "--camera", str(drive_dir / "calib.txt"), "--out", str(out)]
    assert main(args) == 1
    assert "gives no height_m; give the camera's height with --height-m" in capsys.readouterr().err
    assert main(args + ["--height-m", "1.0"]) == 0
    last = np.array(out.read_text().splitlines()[-1].split(","), float)
    assert abs(np.hypot(last[1], last[2]) - 0.4) < 0.01


def test_cli_odometry_top_down_needs_a_pitch(drive_dir, capsys):
    assert main(["odometry", str(drive_dir), "--method", "block"]) == 1
    err = capsys.readouterr().err
    assert "needs the camera's pitch" in err and "Traceback" not in err
    assert main(["odometry", str(drive_dir), "--method", "block", "--pitch-deg", "20"]) == 0


def test_cli_odometry_help_lists_camera_keys(capsys):
    with pytest.raises(SystemExit):
        main(["odometry", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "fx, fy, cx, cy, height_m, pitch_deg, width, height" in text and "calib.txt" in text


def test_cli_odometry_bad_camera_file(drive_dir, tmp_path, capsys):
    bad = tmp_path / "cam.json"
    bad.write_text(json.dumps({"fx": 1, "fy": 1, "cx": 0, "cy": 0, "focal": 3}))
    assert main(["odometry", str(drive_dir), "--camera", str(bad)]) == 1
    assert "unknown key 'focal'" in capsys.readouterr().err


def test_cli_odometry_one_frame_and_odd_size(drive_dir, tmp_path, capsys):
    import shutil

    from visnav.image import save_png

    one = tmp_path / "one"
    one.mkdir()
    shutil.copy(drive_dir / "frames" / "0000.png", one / "0000.png")
    assert main(["odometry", str(one), "--camera", str(drive_dir / "camera.json")]) == 0
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("1 frames, 0.00 m, 0 steps held")
    save_png(one / "0001.png", np.zeros((100, 100), np.uint8))
    assert main(["odometry", str(one), "--camera", str(drive_dir / "camera.json")]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == ["visnav odometry: frame 1 is 100x100 but the camera is 240x320; "
                     "every frame must have the camera's size"]


def test_cli_odometry_reasons_for_held_steps(drive_dir, tmp_path, capsys):
    import shutil

    from visnav.image import save_png

    d = tmp_path / "held"
    d.mkdir()
    shutil.copy(drive_dir / "frames" / "0000.png", d / "0000.png")
    shutil.copy(drive_dir / "frames" / "0000.png", d / "0001.png")  # the car stands
    save_png(d / "0002.png", np.full((240, 320), 90, np.uint8))  # a blank frame
    assert main(["odometry", str(d), "--camera", str(drive_dir / "camera.json")]) == 0
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("3 frames, 0.00 m, 2 steps held the pose (1 standing still, 1 blank frame), "
                           "pitch not estimated")


def test_epipolar_bridges_a_blank_frame_from_the_keyframe(texture):
    cam = default_camera()
    frames, truth = _drive(texture, cam, INCS[:4])
    frames[3] = np.full_like(frames[3], 90)  # frame 3 is lost; frame 4 is measured from frame 2
    traj = motion.estimate_trajectory(frames, cam, "epipolar")
    assert [e.ok for e in traj.estimates] == [True, True, False, True]
    np.testing.assert_array_equal(traj.poses[3], traj.poses[2])
    assert np.hypot(*(traj.poses[4, :2] - truth[4, :2])) < 0.01


def test_epipolar_start_with_previous_step_and_restore(texture):
    cam = default_camera()
    frames, truth = _drive(texture, cam, INCS[:2])
    # start(a) is what the first step(a) does; a restored checkpoint repeats a step exactly.
    vo = motion.EpipolarGroundOdometry(cam)
    vo.start(frames[0])
    ref = motion.EpipolarGroundOdometry(cam)
    assert ref.step(frames[0]) is None
    state = vo.checkpoint()
    first = vo.step(frames[1])
    np.testing.assert_array_equal(first.increment, ref.step(frames[1]).increment)
    vo.restore(state)
    np.testing.assert_array_equal(vo.step(frames[1]).increment, first.increment)
    assert len(vo.observations) == 1
    # A previous step of the true length seeds the ground fit; the step is still the truth.
    seeded = motion.EpipolarGroundOdometry(cam)
    seeded.start(frames[0], previous_step_m=0.08)
    inc = seeded.step(frames[1]).increment
    assert abs(inc[0] - INCS[0, 0]) < 0.004 and abs(inc[2] - INCS[0, 2]) < 0.005
    with pytest.raises(ValueError, match="blank"):
        seeded.start(np.full_like(frames[0], 90))
    with pytest.raises(ValueError, match="previous_step_m"):
        seeded.start(frames[0], previous_step_m=-1.0)
    with pytest.raises(ValueError, match="checkpoint must come from"):
        seeded.restore("x")
