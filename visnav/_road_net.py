"""The array code of the convolutional road network of :func:`visnav.segment.detect_path_cnn`.

numpy and OpenCV only (the detector never imports torch). The network is small and fully
convolutional, on a frame reduced to :data:`INPUT_SIZE` (rows, columns) with two
coordinate channels so it can learn where a road lies in a frame:

=========  ==========================================  ============  ==================
layer      operation                                   out channels  out size (120x160)
=========  ==========================================  ============  ==================
``e1``     3x3 conv, stride 2, ReLU                    ``w[0]``      60 x 80
``e2``     3x3 conv, stride 2, ReLU (the skip)         ``w[1]``      30 x 40
``e3``     3x3 conv, stride 2, ReLU                    ``w[2]``      15 x 20
``c1..c3`` 3x3 conv, dilation 2, 4, 8, ReLU, residual  ``w[2]``      15 x 20
``up``     nearest x2, concatenated with ``e2``        ``w[2]+w[1]`` 30 x 40
``d1``     3x3 conv, ReLU                              ``w[3]``      30 x 40
``head``   1x1 conv: the road logit                    1             30 x 40
=========  ==========================================  ============  ==================

The dilated stack gives the 1/8-resolution units a receptive field wider than the
frame, so a unit sees the curbs, lane lines and the road's shape around it. Weights are
stored in PyTorch's layout (``(out, in, kh, kw)``), the layout the training writes
(:mod:`visnav.experiments.path_detection`, ``train-cnn``).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = [
    "DILATIONS",
    "INPUT_SIZE",
    "LAYERS",
    "conv2d",
    "forward",
    "layer_shapes",
    "net_input",
]

#: Rows and columns of the network's input (the 240 x 320 working frame halved).
INPUT_SIZE: tuple[int, int] = (120, 160)
#: Input channels (:func:`net_input`): RGB, Lab, Lab minus the seed region's, row, column.
IN_CHANNELS = 11
#: Dilations of the context convolutions ``c1``, ``c2``, ``c3``.
DILATIONS: tuple[int, ...] = (2, 4, 8)
#: Layer names in order.
LAYERS: tuple[str, ...] = ("e1", "e2", "e3", "c1", "c2", "c3", "d1", "head")


def layer_shapes(widths: tuple[int, int, int, int]) -> dict[str, tuple[int, int, int, int]]:
    """Weight shape ``(out, in, kh, kw)`` of each layer for channel ``widths`` (4 ints)."""
    w0, w1, w2, w3 = (int(v) for v in widths)
    return {"e1": (w0, IN_CHANNELS, 3, 3), "e2": (w1, w0, 3, 3), "e3": (w2, w1, 3, 3),
            "c1": (w2, w2, 3, 3), "c2": (w2, w2, 3, 3), "c3": (w2, w2, 3, 3),
            "d1": (w3, w2 + w1, 3, 3), "head": (1, w3, 1, 1)}


def net_input(rgb_u8: np.ndarray, seed_box: tuple[int, int, int, int]) -> np.ndarray:
    """The network's input for a (colour-balanced) uint8 frame of any size.

    Parameters
    ----------
    rgb_u8 : (H, W, 3) uint8 ndarray
    seed_box : (r0, r1, c0, c1)
        The seed region's rows and columns (half-open) in the frame: the ground the robot
        stands on (:meth:`visnav.segment.SeedRegion.box`).

    Returns
    -------
    (120, 160, 11) float32 ndarray
        Of the frame resized (area) to :data:`INPUT_SIZE`: RGB / 255 - 0.5; CIE Lab
        (L / 100 - 0.5, a / 100, b / 100); that Lab minus its median over the seed region
        (how the pixel differs from the ground under the robot); the row and column
        fractions of each pixel centre minus 0.5.
    """
    h, w = INPUT_SIZE
    fh, fw = rgb_u8.shape[:2]
    r0, r1, c0, c1 = seed_box
    sr0, sc0 = min(h - 1, r0 * h // fh), min(w - 1, c0 * w // fw)
    sr1, sc1 = max(sr0 + 1, -(-r1 * h // fh)), max(sc0 + 1, -(-c1 * w // fw))
    small = cv2.resize(rgb_u8, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) * np.float32(1.0 / 255.0)
    lab = cv2.cvtColor(small, cv2.COLOR_RGB2Lab) * np.float32(0.01)
    out = np.empty((h, w, IN_CHANNELS), np.float32)
    out[..., :3] = small - np.float32(0.5)
    out[..., 3:6] = lab
    out[..., 3] -= np.float32(0.5)
    out[..., 6:9] = lab - np.median(lab[sr0:sr1, sc0:sc1].reshape(-1, 3), axis=0).astype(np.float32)
    out[..., 9] = ((np.arange(h, dtype=np.float32) + 0.5) / h - 0.5)[:, None]
    out[..., 10] = ((np.arange(w, dtype=np.float32) + 0.5) / w - 0.5)[None, :]
    return out


def conv2d(x: np.ndarray, weight: np.ndarray, bias: np.ndarray, stride: int = 1, dilation: int = 1) -> np.ndarray:
    """A 2-D convolution (cross-correlation, zero padding ``dilation * (k // 2)``), as
    ``torch.nn.functional.conv2d`` computes it.

    Parameters
    ----------
    x : (H, W, C) float32 ndarray
    weight : (O, C, k, k) float32 ndarray
    bias : (O,) float32 ndarray

    Returns
    -------
    (Ho, Wo, O) float32 ndarray, ``Ho = (H - 1) // stride + 1`` (same for W).
    """
    o, c, k, _ = weight.shape
    h, w = x.shape[:2]
    if k == 1 and stride == 1:
        return (x.reshape(h * w, c) @ weight.reshape(o, c).T + bias).reshape(h, w, o)
    p = dilation * (k // 2)
    xp = np.zeros((h + 2 * p, w + 2 * p, c), np.float32)
    xp[p:p + h, p:p + w] = x
    ho, wo = (h - 1) // stride + 1, (w - 1) // stride + 1
    # The taps are written straight into one buffer (no list of views concatenated).
    cols = np.empty((ho, wo, k * k, c), np.float32)
    for t in range(k * k):
        dy, dx = divmod(t, k)
        cols[:, :, t] = xp[dy * dilation: dy * dilation + stride * (ho - 1) + 1: stride,
                           dx * dilation: dx * dilation + stride * (wo - 1) + 1: stride]
    wm = np.ascontiguousarray(weight.transpose(2, 3, 1, 0).reshape(k * k * c, o), dtype=np.float32)
    out = cols.reshape(ho * wo, k * k * c) @ wm
    out += bias
    return out.reshape(ho, wo, o)


def _relu(a: np.ndarray) -> np.ndarray:
    return np.maximum(a, 0.0, out=a)


_BLAS: list = []


def _one_blas_thread():
    """A context with BLAS on one thread: these products are small, and a threaded BLAS
    on a busy machine makes them many times slower (its threads wait for cores)."""
    if not _BLAS:
        from threadpoolctl import ThreadpoolController

        _BLAS.append(ThreadpoolController())
    return _BLAS[0].limit(limits=1, user_api="blas")


def forward(params: dict[str, np.ndarray], x: np.ndarray) -> np.ndarray:
    """Road logits of one input.

    Parameters
    ----------
    params : dict
        ``"<layer>.weight"`` and ``"<layer>.bias"`` float32 arrays for every layer of
        :data:`LAYERS`, shaped as :func:`layer_shapes` says.
    x : (H, W, 11) float32 ndarray
        :func:`net_input` (H and W multiples of 8).

    Returns
    -------
    (H // 4, W // 4) float32 ndarray
        Logit that each cell is road (> 0: probability above one half).
    """
    def conv(name, a, stride=1, dilation=1):
        return conv2d(a, params[name + ".weight"], params[name + ".bias"], stride, dilation)

    with _one_blas_thread():
        a = _relu(conv("e1", x, 2))
        skip = _relu(conv("e2", a, 2))
        a = _relu(conv("e3", skip, 2))
        for name, d in zip(("c1", "c2", "c3"), DILATIONS):
            a = a + _relu(conv(name, a, 1, d))
        up = np.repeat(np.repeat(a, 2, axis=0), 2, axis=1)
        a = _relu(conv("d1", np.concatenate([up, skip], axis=2)))
        return conv("head", a)[..., 0]
