"""The road network of :mod:`visnav._road_net` as an ONNX graph, run by onnxruntime.

Optional (the ``onnx`` extra: ``onnx`` and ``onnxruntime``): :func:`session` builds the
graph from a network's weights with ``onnx.helper`` (no file, no torch) and opens a
one-thread onnxruntime session on it; :func:`forward` runs it on a
:func:`visnav._road_net.net_input`. The layers are exactly those of
:func:`visnav._road_net.forward` (3x3 convolutions with the same strides, dilations and
zero padding, ReLU, the residual context stack, nearest x2 upsampling, the skip
concatenation and the 1x1 head), so the logits agree with the numpy pass to float32
rounding; ``tests/test_road_net.py`` checks that the masks agree.
"""

from __future__ import annotations

import numpy as np

from visnav._road_net import DILATIONS, INPUT_SIZE, IN_CHANNELS

__all__ = ["available", "forward", "graph", "session"]


def available() -> bool:
    """Whether ``onnx`` and ``onnxruntime`` can be imported."""
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def graph(params: dict[str, np.ndarray], size: tuple[int, int] = INPUT_SIZE) -> bytes:
    """The serialised ONNX model of the network with these weights, for one (1, 11, H, W) input.

    Parameters
    ----------
    params : dict
        ``"<layer>.weight"`` (out, in, k, k) and ``"<layer>.bias"`` float32 arrays
        (:class:`visnav.segment.RoadNet` ``.params``).
    size : (rows, cols)
        The input's size (multiples of 8).

    Returns
    -------
    bytes
        The model (opset 17), input ``x`` and output ``logit`` (1, 1, H / 4, W / 4).
    """
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    h, w = (int(v) for v in size)
    inits = [numpy_helper.from_array(np.asarray(v, np.float32), k) for k, v in sorted(params.items())]
    inits.append(numpy_helper.from_array(np.array([1.0, 1.0, 2.0, 2.0], np.float32), "up_scales"))
    nodes = []

    def conv(name, src, out, stride=1, dilation=1, relu=True):
        k = int(np.shape(params[name + ".weight"])[2])
        p = dilation * (k // 2)
        nodes.append(helper.make_node("Conv", [src, name + ".weight", name + ".bias"], [out + ("_pre" if relu else "")],
                                      strides=[stride, stride], dilations=[dilation, dilation], pads=[p, p, p, p],
                                      kernel_shape=[k, k]))
        if relu:
            nodes.append(helper.make_node("Relu", [out + "_pre"], [out]))
        return out

    a = conv("e1", "x", "e1_out", 2)
    skip = conv("e2", a, "e2_out", 2)
    a = conv("e3", skip, "e3_out", 2)
    for name, d in zip(("c1", "c2", "c3"), DILATIONS):
        r = conv(name, a, name + "_out", 1, d)
        nodes.append(helper.make_node("Add", [a, r], [name + "_sum"]))
        a = name + "_sum"
    nodes.append(helper.make_node("Resize", [a, "", "up_scales"], ["up"], mode="nearest",
                                  coordinate_transformation_mode="asymmetric", nearest_mode="floor"))
    nodes.append(helper.make_node("Concat", ["up", skip], ["cat"], axis=1))
    a = conv("d1", "cat", "d1_out")
    conv("head", a, "logit", relu=False)
    g = helper.make_graph(nodes, "road_net",
                          [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, IN_CHANNELS, h, w])],
                          [helper.make_tensor_value_info("logit", TensorProto.FLOAT, [1, 1, h // 4, w // 4])],
                          initializer=inits)
    model = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)], producer_name="visnav")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model.SerializeToString()


def session(params: dict[str, np.ndarray], size: tuple[int, int] = INPUT_SIZE):
    """A one-thread onnxruntime ``InferenceSession`` of :func:`graph` (CPU, all graph optimisations)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(graph(params, size), sess_options=opts, providers=["CPUExecutionProvider"])


def forward(sess, x: np.ndarray) -> np.ndarray:
    """Road logits, (H / 4, W / 4) float32, of a (H, W, 11) :func:`visnav._road_net.net_input`."""
    inp = np.ascontiguousarray(x.transpose(2, 0, 1)[None], dtype=np.float32)
    return sess.run(None, {"x": inp})[0][0, 0]
