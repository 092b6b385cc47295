"""Motion benchmarks: milliseconds per 240x320 frame for each frame-to-frame estimator.

The pair is the first two frames of a synthetic drive (``visnav.synth.render_sequence``,
seed 0, 0.1 m between frames, the project's default camera). One "frame" is what a
trajectory pays per new frame: converting it to the image space, preparing it (the
top-down warp, or keypoints) and comparing it with the previous, already prepared frame.

Baselines, each timed in the same run:

- block matching (target: at most 5 ms per frame, the real-time budget of the thesis's
  RoboRealm module) against a naive numpy SAD search over the same blocks and range;
- phase correlation against the same correlations done with ``numpy.fft``;
- DIS dense flow against OpenCV's Farneback flow feeding the same ground fit;
- SIFT on the ground region against SIFT on the whole frame (then the same fit).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from visnav import motion
from visnav.bench import Case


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

    The straightforward way to write the block matcher: for every block and every
    candidate displacement in the window, sum the absolute differences. Returns the
    best integer displacement ``(drow, dcol)`` of each block.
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


def _naive_block_frame(est, prev_state, frame):
    st = est.prepare(frame, None, "frame")
    o = est.options
    g = est.ctx.grid
    m = g.m_per_cell
    bs = o["block_cells"]
    rows, cols = g.shape
    blocks = np.array([(r, c) for r in range(0, rows - bs + 1, bs)
                       for c in range(0, cols - bs + 1, bs)
                       if est.ctx.valid[r:r + bs, c:c + bs].all()])[: o["max_blocks"]]
    ahead = int(math.ceil(o["max_step_m"] / m)) + 1
    side = int(math.ceil((0.5 * o["max_step_m"] + g.extent_m[1] * math.radians(o["max_turn_deg"])) / m)) + 1
    d = naive_sad_blocks(prev_state.top, st.top, blocks, bs, (ahead, max(2, ahead // 4), side))
    q = g.to_ground(blocks + (bs - 1) / 2)
    p = g.to_ground(blocks + d + (bs - 1) / 2)
    return motion.fit_se2_ransac(p, q, threshold_m=1.5 * m, iterations=64)


def _numpy_phase(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Phase correlation with numpy.fft (Hanning window, integer peak)."""
    win = np.outer(np.hanning(a.shape[0]), np.hanning(a.shape[1]))
    A, B = np.fft.fft2(a * win), np.fft.fft2(b * win)
    R = A.conj() * B
    R /= np.maximum(np.abs(R), 1e-12)
    r = np.fft.ifft2(R).real
    i, j = np.unravel_index(np.argmax(r), r.shape)
    return float(i), float(j)


def _numpy_phase_frame(est, prev_img, frame):
    img = motion.prepare_image(frame, "gray")
    ctx = est.ctx
    pa = motion._warp(prev_img, ctx)
    rows = pa.shape[0]
    edges = np.linspace(0, rows, est.options["tiles"] + 1).round().astype(int)
    cb = motion._warp(img, ctx)
    for r0, r1 in zip(edges[:-1], edges[1:]):
        _numpy_phase(pa[r0:r1], cb[r0:r1])
    both = np.dstack([img, np.ones_like(img)])
    w = motion._warp(both, ctx, 0.01)
    return _numpy_phase(pa, w[..., 0])


def _farneback_frame(est, prev_img, frame):
    img = motion.prepare_image(frame, "gray")
    ua, ub = (np.clip(x * 255 + 0.5, 0, 255).astype(np.uint8) for x in (prev_img, img))
    flow = cv2.calcOpticalFlowFarneback(ua, ub, None, 0.5, 3, 15, 3, 5, 1.2, 0)
    vv, uu = np.nonzero(est.ctx.pixel_roi[4::8, 4::8])
    vv, uu = vv * 8 + 4, uu * 8 + 4
    uv0 = np.c_[uu, vv].astype(float)
    uv1 = uv0 + flow[vv, uu]
    p = motion._pixels_to_ground(est.ctx.H, uv0)
    q = motion._pixels_to_ground(est.ctx.H, uv1)
    return motion.fit_se2_ransac(p, q, threshold_m=2 * est.ctx.grid.m_per_cell)


def _full_frame_sift(prev_kp, frame, est):
    from visnav import features

    img = motion.prepare_image(frame, "gray")
    kp = features.detect_and_describe(np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8))
    mt = features.match(prev_kp, kp, ratio=0.8)
    p = motion._pixels_to_ground(est.ctx.H, np.asarray(mt.xy1, float))
    q = motion._pixels_to_ground(est.ctx.H, np.asarray(mt.xy2, float))
    ok = np.all(np.isfinite(p), 1) & np.all(np.isfinite(q), 1)
    if ok.sum() < 2:
        return None
    return motion.fit_se2_ransac(p[ok], q[ok], threshold_m=2 * est.ctx.grid.m_per_cell)


def cases(quick: bool = False) -> list[Case]:
    a, b, cam = _pair()
    out: list[Case] = []
    spaces = ("gray",) if quick else ("gray", "invariant")
    for space in spaces:
        for method in motion.METHODS:
            est = motion._estimator(method, space, cam, None, {})
            prev = est.prepare(a, None, "prev")
            func = (lambda e=est, p=prev: _per_frame(e, p, b))
            baseline, bname, target = None, "", None
            if space == "gray":
                if method == "block":
                    baseline = lambda e=est, p=prev: _naive_block_frame(e, p, b)
                    bname, target = "naive numpy SAD search, same blocks and range", 5.0
                elif method == "phase":
                    gimg = motion.prepare_image(a, "gray")
                    baseline = lambda e=est, g=gimg: _numpy_phase_frame(e, g, b)
                    bname = "same correlations with numpy.fft"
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
            out.append(Case("motion", f"{method} ({space}), ms per 240x320 frame", func,
                            baseline, bname, target_ms=target))
    return out
