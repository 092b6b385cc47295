"""Motion benchmarks: milliseconds per 240x320 frame for each frame-to-frame estimator.

The pair is the first two frames of a synthetic drive (``visnav.synth.render_sequence``,
seed 0, 0.1 m between frames, the project's default camera). One "frame" is what a
trajectory pays per new frame: converting it to the image space, preparing it (the
top-down warp, or keypoints) and comparing it with the previous, already prepared frame.

Baselines, each timed in the same run:

- block matching (target: at most 5 ms per frame) against the same blocks matched
  directly with OpenCV (:class:`DirectBlockMatcher`: one ``matchTemplate`` pass per block
  over the whole search range, ``estimateAffinePartial2D``), tested to agree within 1 cm
  and 0.3 degrees on this pair; its row also reports both methods' median errors over a
  20-pair rendered drive (:func:`block_accuracy`), with the target that ours is at
  least as fast and at least as accurate;
- phase correlation against one whole-view ``cv2.phaseCorrelate`` (:func:`direct_phase`,
  translation only), tested to agree within 1 cm on a straight pair;
- DIS dense flow against OpenCV's Farneback flow feeding the same ground fit;
- SIFT on the ground region against SIFT on the whole frame (then the same fit).

The epipolar-ground method is timed on a car camera's frame size, 1241x376 (KITTI's
largest): the bundled KITTI 06 frames (1226x370) padded by edge replication, one core
(``cv2.setNumThreads(1)`` inside the call). Its main row runs the first
:data:`RUN_FRAMES` + 1 frames as a drive (target: at most :data:`EPIPOLAR_TARGET_MS` ms
per frame, and no slower than the baseline) beside, in the same run on the same frames,
the textbook monocular odometry a user would write (:class:`KltEssentialOdometry`:
Shi-Tomasi corners kept from frame to frame by KLT, ``findEssentialMat``,
``recoverPose``; no scale). A second row times one frame pair beside OpenCV SIFT on both
frames + ``findEssentialMat`` + ``recoverPose``; a third the thesis's block matcher (with
the camera at 1 degree of pitch, as the top-down methods need one given).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from visnav import geometry, motion
from visnav.bench import Case

__all__ = [
    "naive_sad_blocks",
    "DirectBlockMatcher",
    "direct_phase",
    "CAR_FRAME",
    "car_pair",
    "opencv_essential_step",
    "KltEssentialOdometry",
    "car_frames",
    "RUN_FRAMES",
    "EPIPOLAR_TARGET_MS",
    "cases",
    "block_accuracy",
]


def _pair() -> tuple[np.ndarray, np.ndarray, object]:
    from visnav import synth

    seq = synth.render_sequence(n_frames=2, seed=0)
    return seq.frames[0].rgb, seq.frames[1].rgb, seq.camera


def _per_frame(est, prev_state, frame):
    """One new frame of a trajectory: prepare it and compare it with the previous one."""
    return est.between(prev_state, est.prepare(frame, None, "frame"))


def naive_sad_blocks(prev_top: np.ndarray, cur_top: np.ndarray, blocks: np.ndarray, bs: int,
                     reach: tuple[int, int, int]) -> np.ndarray:
    """Exhaustive SAD search of each block, one numpy difference per displacement.

    A reference for the tests (it is too slow to be a fair timing baseline): for every
    block and every candidate displacement in the window, sum the absolute differences.
    Returns the best integer displacement ``(drow, dcol)`` of each block.
    """
    ahead, behind, side = reach
    pad = max(ahead, behind, side)
    P = np.pad(prev_top, pad, constant_values=-1.0)
    out = np.zeros((len(blocks), 2), int)
    for k, (r, c) in enumerate(blocks):
        tpl = cur_top[r:r + bs, c:c + bs]
        best = np.inf
        for dr in range(-ahead, behind + 1):
            for dc in range(-side, side + 1):
                win = P[pad + r + dr:pad + r + dr + bs, pad + c + dc:pad + c + dc + bs]
                sad = float(np.abs(win - tpl).sum())
                if sad < best:
                    best, out[k] = sad, (dr, dc)
    return out


def _vertex(f: np.ndarray) -> float:
    """Sub-cell offset of a parabola's minimum through three samples (0 at an edge)."""
    if f.size != 3:
        return 0.0
    den = float(f[0] - 2 * f[1] + f[2])
    return float(np.clip(0.5 * (f[0] - f[2]) / den, -0.5, 0.5)) if den > 0 else 0.0


class DirectBlockMatcher:
    """Block odometry written directly with OpenCV: the fair same-run baseline.

    Per frame: grayscale and top-down warp (``cv2.cvtColor``, ``cv2.warpPerspective``),
    the textured blocks tiling the valid view, one ``cv2.matchTemplate`` (SSD) pass per
    block over its whole search window at full resolution, ``cv2.minMaxLoc`` for the
    peak (refined by a parabola through its neighbours, and dropped when the surface has
    no distinct minimum), and ``cv2.estimateAffinePartial2D`` (RANSAC) on the block centres in
    ground coordinates for the motion. Same blocks, range and ground view as
    :func:`visnav.motion.block_motion` with its defaults.
    """

    def __init__(self, camera, block_cells: int = 16, max_blocks: int = 14, max_turn_deg: float = 5.0,
                 lateral: float = 0.4) -> None:
        from visnav.geometry import GroundGrid  # noqa: F401  (the grid type returned below)

        self.camera = camera
        self.grid = geometry.ground_grid(camera, lateral=lateral)
        g = self.grid
        self.valid = motion.to_topdown(np.ones((camera.height, camera.width), bool), camera, g,
                                       interpolation=cv2.INTER_NEAREST)
        self.bs = block_cells
        self.max_blocks = max_blocks
        m = g.m_per_cell
        max_step = 0.125 * (g.extent_m[1] - g.extent_m[0])
        self.ahead = int(math.ceil(max_step / m)) + 1
        self.behind = max(2, self.ahead // 4)
        self.side = int(math.ceil((0.5 * max_step + g.extent_m[1] * math.radians(max_turn_deg)) / m)) + 1

    def prepare(self, rgb: np.ndarray) -> np.ndarray:
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) * np.float32(1 / 255)
        return motion.to_topdown(gray, self.camera, self.grid)

    def between(self, prev_top: np.ndarray, cur_top: np.ndarray):
        """(increment (3,), inlier mask) of the motion from ``prev_top`` to ``cur_top``, or None."""
        bs, g = self.bs, self.grid
        rows, cols = g.shape
        pad = max(self.ahead, self.behind, self.side)
        prev = cv2.copyMakeBorder(np.where(self.valid, prev_top, -1.0).astype(np.float32), pad, pad, pad, pad,
                                  cv2.BORDER_CONSTANT, value=-1.0)
        blocks = [(r, c) for r in range(0, rows - bs + 1, bs) for c in range(0, cols - bs + 1, bs)
                  if self.valid[r:r + bs, c:c + bs].all() and cur_top[r:r + bs, c:c + bs].std() >= 2 / 255]
        if len(blocks) > self.max_blocks:
            blocks = [blocks[i] for i in np.linspace(0, len(blocks) - 1, self.max_blocks).round().astype(int)]
        found, kept = [], []
        for r, c in blocks:
            win = prev[pad + r - self.ahead:pad + r + bs + self.behind, pad + c - self.side:pad + c + bs + self.side]
            ssd = cv2.matchTemplate(win, cur_top[r:r + bs, c:c + bs], cv2.TM_SQDIFF)
            lo, _, (mc, mr), _ = cv2.minMaxLoc(ssd)
            if not lo < 0.5 * cv2.mean(ssd)[0]:
                continue  # a flat or ambiguous surface
            found.append((r - self.ahead + mr + _vertex(ssd[mr - 1:mr + 2, mc]),
                          c - self.side + mc + _vertex(ssd[mr, mc - 1:mc + 2])))
            kept.append((r, c))
        if len(found) < 3:
            return None
        half = (bs - 1) / 2
        q = g.to_ground(np.array(kept, float) + half).astype(np.float32)
        p = g.to_ground(np.array(found, float) + half).astype(np.float32)
        M, inl = cv2.estimateAffinePartial2D(q, p, method=cv2.RANSAC, ransacReprojThreshold=1.5 * g.m_per_cell)
        if M is None:
            return None
        return np.array([M[0, 2], M[1, 2], math.atan2(M[1, 0], M[0, 0])]), inl.ravel().astype(bool)


def direct_phase(camera, prev_rgb: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """Translation-only motion by one whole-view ``cv2.phaseCorrelate``: (dx, dy, 0) in metres.

    The direct OpenCV version of :func:`visnav.motion.phase_motion` (which adds a rotation
    from depth tiles and a second correlation after undoing it): both frames to gray,
    top-down views of the same ground rectangle, zero mean, Hanning window.
    """
    g = geometry.ground_grid(camera)
    win = None
    views = []
    for f in (prev_rgb, rgb):
        gray = cv2.cvtColor(f, cv2.COLOR_RGB2GRAY).astype(np.float32) * np.float32(1 / 255)
        top = motion.to_topdown(gray, camera, g)
        views.append(top - np.float32(top.mean()))
    win = cv2.createHanningWindow((views[0].shape[1], views[0].shape[0]), cv2.CV_32F)
    (dcol, drow), _ = cv2.phaseCorrelate(views[0], views[1], win)
    m = g.m_per_cell
    return np.array([drow * m, dcol * m, 0.0])


def _farneback_frame(est, prev_img, frame):
    img = motion.prepare_image(frame, "gray")
    ua, ub = (np.clip(x * 255 + 0.5, 0, 255).astype(np.uint8) for x in (prev_img, img))
    flow = cv2.calcOpticalFlowFarneback(ua, ub, None, 0.5, 3, 15, 3, 5, 1.2, 0)
    vv, uu = np.nonzero(est.ctx.pixel_roi[4::8, 4::8])
    vv, uu = vv * 8 + 4, uu * 8 + 4
    uv0 = np.c_[uu, vv].astype(float)
    uv1 = uv0 + flow[vv, uu]
    p = geometry.apply_homography(est.ctx.H, uv0)[0]
    q = geometry.apply_homography(est.ctx.H, uv1)[0]
    return motion.fit_se2_ransac(p, q, threshold_m=2 * est.ctx.grid.m_per_cell)


def _full_frame_sift(prev_kp, frame, est):
    from visnav import features

    img = motion.prepare_image(frame, "gray")
    kp = features.detect_and_describe(np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8))
    mt = features.match(prev_kp, kp, ratio=0.8)
    p = geometry.apply_homography(est.ctx.H, np.asarray(mt.xy1, float))[0]
    q = geometry.apply_homography(est.ctx.H, np.asarray(mt.xy2, float))[0]
    ok = np.all(np.isfinite(p), 1) & np.all(np.isfinite(q), 1)
    if ok.sum() < 2:
        return None
    return motion.fit_se2_ransac(p[ok], q[ok], threshold_m=2 * est.ctx.grid.m_per_cell)


#: Frame size of the epipolar-ground benchmark (width, height).
CAR_FRAME = (1241, 376)
#: Frames after the first in the timed drive of the epipolar-ground benchmark, and the
#: budget per frame: a 10 Hz camera three times faster than real time.
RUN_FRAMES = 10
EPIPOLAR_TARGET_MS = 30.0


def car_pair() -> tuple[np.ndarray, np.ndarray, object]:
    """KITTI 06 frames 0 and 1 padded to :data:`CAR_FRAME`, and their camera (1.65 m, 1 deg)."""
    import dataclasses

    from visnav import datasets

    ds = datasets.load("kitti_odometry")
    w, h = CAR_FRAME
    frames = []
    for s in (ds[0], ds[1]):
        img = np.asarray(s.image)
        frames.append(cv2.copyMakeBorder(img, 0, h - img.shape[0], 0, w - img.shape[1], cv2.BORDER_REPLICATE))
    cam = dataclasses.replace(ds.camera.to_camera(1.65, 1.0), width=w, height=h)
    return frames[0], frames[1], cam


def opencv_essential_step(prev_gray: np.ndarray, frame: np.ndarray, K: np.ndarray):
    """The textbook pipeline: SIFT, Lowe's ratio test, findEssentialMat, recoverPose.

    Returns ``(R, t)`` with ``t`` of unit length (the method gives no scale).
    """
    sift = cv2.SIFT_create()
    k1, d1 = sift.detectAndCompute(prev_gray, None)
    k2, d2 = sift.detectAndCompute(frame, None)
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(d1, d2, k=2)
    good = [m for m, n in (p for p in pairs if len(p) == 2) if m.distance < 0.8 * n.distance]
    p1 = np.float64([k1[m.queryIdx].pt for m in good])
    p2 = np.float64([k2[m.trainIdx].pt for m in good])
    E, mask = cv2.findEssentialMat(p1, p2, K, cv2.RANSAC, 0.999, 1.0)
    _, R, t, _ = cv2.recoverPose(E, p1, p2, K, mask=mask)
    return R, t.ravel()


class KltEssentialOdometry:
    """Textbook monocular visual odometry: KLT tracks kept from frame to frame and the
    essential matrix (the same-run baseline of the epipolar-ground method).

    Shi-Tomasi corners (``cv2.goodFeaturesToTrack``, the epipolar method's corner
    settings) are tracked into each new frame by ``cv2.calcOpticalFlowPyrLK`` with
    OpenCV's default parameters (21x21 window, 3 pyramid levels, 30 iterations or 0.01 px);
    the tracked pairs give ``cv2.findEssentialMat`` (RANSAC, 0.999, 1 px) and
    ``cv2.recoverPose``. The tracked corners are the next frame's features; they are found
    afresh when fewer than ``min_tracked`` remain. No scale: ``t`` is a unit vector.

    Parameters
    ----------
    K : (3, 3) float
        Camera matrix.
    max_corners, quality, min_distance_px : corner settings.
    min_tracked : int
        Re-detect below this many tracked corners.
    """

    def __init__(self, K: np.ndarray, max_corners: int = 800, quality: float = 0.01,
                 min_distance_px: float = 10.0, min_tracked: int = 480) -> None:
        self.K = np.asarray(K, float)
        self.max_corners, self.quality, self.min_distance_px = max_corners, quality, min_distance_px
        self.min_tracked = min_tracked
        self.prev: np.ndarray | None = None
        self.pts = np.zeros((0, 1, 2), np.float32)

    def detect(self, gray: np.ndarray) -> np.ndarray:
        p = cv2.goodFeaturesToTrack(gray, self.max_corners, self.quality, self.min_distance_px, blockSize=5)
        return np.zeros((0, 1, 2), np.float32) if p is None else p

    def start(self, gray: np.ndarray) -> None:
        """Hold ``gray`` (H, W) uint8 as the previous frame, with fresh corners."""
        self.prev, self.pts = gray, self.detect(gray)

    def step(self, gray: np.ndarray):
        """``(R, t)`` (t unit length) from the previous frame to ``gray``; None if it fails."""
        p1, st, _ = cv2.calcOpticalFlowPyrLK(self.prev, gray, self.pts, None)
        ok = st.ravel() == 1
        a, b = self.pts[ok].reshape(-1, 2), p1[ok].reshape(-1, 2)
        out = None
        if len(a) >= 8:
            E, mask = cv2.findEssentialMat(a, b, self.K, cv2.RANSAC, 0.999, 1.0)
            if E is not None and E.shape == (3, 3):
                _, R, t, _ = cv2.recoverPose(E, a, b, self.K, mask=mask)
                out = (R, t.ravel())
        self.prev = gray
        self.pts = b.reshape(-1, 1, 2) if len(b) >= self.min_tracked else self.detect(gray)
        return out


def car_frames(n: int = 11) -> tuple[list[np.ndarray], object]:
    """The first ``n`` frames of KITTI 06 padded to :data:`CAR_FRAME` by edge replication,
    and their camera (1.65 m, 1 deg)."""
    import dataclasses

    from visnav import datasets

    ds = datasets.load("kitti_odometry")
    w, h = CAR_FRAME
    frames = []
    for s in list(ds)[:n]:
        img = np.asarray(s.image)
        frames.append(cv2.copyMakeBorder(img, 0, h - img.shape[0], 0, w - img.shape[1], cv2.BORDER_REPLICATE))
    return frames, dataclasses.replace(ds.camera.to_camera(1.65, 1.0), width=w, height=h)


def _klt_run(frames: list[np.ndarray], K: np.ndarray):
    """The textbook KLT + essential-matrix odometry over ``frames``: the last (R, t)."""
    vo = KltEssentialOdometry(K)
    vo.start(frames[0])
    out = None
    for f in frames[1:]:
        out = vo.step(f)
    return out


def _epipolar_run(frames: list[np.ndarray], cam):
    """The epipolar-ground odometry over ``frames``: the last increment."""
    vo = motion.EpipolarGroundOdometry(cam)
    out = None
    for f in frames:
        out = vo.step(f)
    return out


def _one_core(func):
    def run():
        n = cv2.getNumThreads()
        cv2.setNumThreads(1)
        try:
            return func()
        finally:
            cv2.setNumThreads(n)
    return run


def _epipolar_frame(a: np.ndarray, b: np.ndarray, cam) -> motion.MotionEstimate:
    """One new frame: the odometry holds frame ``a`` as its keyframe and takes ``b``."""
    vo = motion.EpipolarGroundOdometry(cam)
    # A previous step of 0.73 camera heights (1.2 m, what a running sequence has), and b is
    # the frame right after the keyframe, every time.
    vo.start(a, previous_step_m=0.73 * float(cam.height_m))
    state = vo.checkpoint()

    def step():
        vo.restore(state)
        return vo.step(b)
    return step


def block_accuracy(n_frames: int = 21, seed: int = 0) -> dict[str, float]:
    """Median per-pair errors of :func:`visnav.motion.block_motion` and of
    :class:`DirectBlockMatcher` over a rendered drive (0.1 m steps), against the truth.

    Returns translation errors in mm and heading errors in degrees for both, and the ratio
    of our translation error to the direct version's (<= 1: at least as accurate).
    """
    from visnav import se2, synth

    seq = synth.render_sequence(n_frames=n_frames, seed=seed)
    truth = se2.relative(seq.poses[:-1], seq.poses[1:])
    direct = DirectBlockMatcher(seq.camera)
    tops = [direct.prepare(f.rgb) for f in seq.frames]
    ours, theirs = [], []
    for k in range(n_frames - 1):
        est = motion.block_motion(seq.frames[k].rgb, seq.frames[k + 1].rgb, seq.camera)
        got = direct.between(tops[k], tops[k + 1])
        ours.append(est.increment if est.ok else np.full(3, np.nan))
        theirs.append(got[0] if got is not None else np.full(3, np.nan))
    ours, theirs = np.array(ours), np.array(theirs)

    def err(inc):
        t = np.hypot(*(inc[:, :2] - truth[:, :2]).T) * 1e3
        h = np.degrees(np.abs(se2.wrap_angle(inc[:, 2] - truth[:, 2])))
        # a failed pair counts as the worst error of the method's successful ones
        return float(np.nanmedian(np.where(np.isnan(t), np.nanmax(t), t))), float(np.nanmedian(h))

    (ot, oh), (dt, dh) = err(ours), err(theirs)
    return {"block_err_mm": ot, "opencv_err_mm": dt, "block_heading_deg": oh, "opencv_heading_deg": dh,
            "err_ratio": ot / dt}


def cases(quick: bool = False) -> list[Case]:
    a, b, cam = _pair()
    out: list[Case] = []
    spaces = ("gray",) if quick else ("gray", "invariant")
    for space in spaces:
        for method in motion.TOPDOWN_METHODS:
            est = motion.estimator(method, space, cam, None, {})
            prev = est.prepare(a, None, "prev")
            func = (lambda e=est, p=prev: _per_frame(e, p, b))
            baseline, bname, target = None, "", None
            if space == "gray":
                if method == "block":
                    direct = DirectBlockMatcher(cam)
                    top_a = direct.prepare(a)
                    baseline = lambda d=direct, t=top_a: d.between(t, d.prepare(b))
                    bname, target = "OpenCV: matchTemplate per block + estimateAffinePartial2D", 5.0
                elif method == "phase":
                    baseline = lambda: direct_phase(cam, a, b)
                    bname = "one whole-view cv2.phaseCorrelate (no rotation)"
                elif method == "flow":
                    gimg = motion.prepare_image(a, "gray")
                    baseline = lambda e=est, g=gimg: _farneback_frame(e, g, b)
                    bname = "OpenCV Farneback flow, same ground fit"
                else:
                    from visnav import features

                    kp = features.detect_and_describe(
                        np.clip(motion.prepare_image(a, "gray") * 255 + 0.5, 0, 255).astype(np.uint8))
                    baseline = lambda k=kp, e=est: _full_frame_sift(k, b, e)
                    bname = "SIFT on the whole frame, same fit"
            accuracy = {}
            if space == "gray" and method == "block":
                accuracy = dict(measure=lambda: block_accuracy(6 if quick else 21),
                                limits=None if quick else {"err_ratio": 1.0}, target_speedup=None if quick else 1.0)
            out.append(Case("motion", f"{method} ({space}), ms per 240x320 frame", func,
                            baseline, bname, target_ms=target, **accuracy))
    ca, cb, ccam = car_pair()
    w, h = CAR_FRAME
    blk = motion.estimator("block", "gray", ccam, None, {"max_step_m": 2.0})
    prev = blk.prepare(ca, None, "prev")
    out.append(Case("motion", f"block (gray), ms per {w}x{h} frame, one core",
                    _one_core(lambda: _per_frame(blk, prev, cb))))
    # A run of frames, so that both sides pay for their corner detection as a drive does
    # (the first frame's, and again wherever too few tracks are left); the time is per frame.
    run, rcam = car_frames(RUN_FRAMES + 1)
    out.append(Case("motion", f"epipolar (gray), ms per {RUN_FRAMES} frames of {w}x{h} (KITTI 06), one core",
                    _one_core(lambda: _epipolar_run(run, rcam)),
                    _one_core(lambda: _klt_run(run, rcam.K)),
                    "Shi-Tomasi + KLT kept from frame to frame + findEssentialMat + recoverPose (no scale)",
                    target_ms=EPIPOLAR_TARGET_MS * RUN_FRAMES, target_speedup=None if quick else 1.0))
    out.append(Case("motion", f"epipolar (gray), ms per {w}x{h} frame pair, one core",
                    _one_core(_epipolar_frame(ca, cb, ccam)),
                    _one_core(lambda: opencv_essential_step(ca, cb, ccam.K)),
                    "OpenCV SIFT on both frames + findEssentialMat + recoverPose (no scale)"))
    return out
