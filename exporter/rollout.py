"""``pose_rollout.onnx``: the pose decoder's autoregressive loop as one ONNX ``Scan`` (DESIGN §5).

The runtime feeds the decoder its own outputs frame by frame. From Python that is one ``session.run`` per
frame, whose call overhead is larger than the decoder's few small matmuls. The Scan runs the same nodes
over a block of frames in one call, carrying the previous poses as its state:

    speech (n, 256), previous (1, k*45)  ->  poses (n, 45), last (1, k*45)

Built from ``pose_decoder.onnx`` itself (its nodes become the Scan body), so both graphs hold the same
weights and give the same poses to the last bit; the runtime uses the rollout when a bundle lists it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

POSE_ROLLOUT_INPUTS = ("speech", "previous")
POSE_ROLLOUT_OUTPUTS = ("poses", "last")


def pose_rollout(decoder: onnx.ModelProto) -> onnx.ModelProto:
    """The Scan model around a pose decoder graph with inputs speech (B, S), previous (B, K) and output pose."""
    graph = decoder.graph
    dims = {v.name: [d.dim_value for d in v.type.tensor_type.shape.dim] for v in graph.input}
    speech_dim, previous_dim = dims["speech"][1], dims["previous"][1]
    pose_dim = graph.output[0].type.tensor_type.shape.dim[1].dim_value
    if graph.output[0].name != "pose" or not (speech_dim and previous_dim and pose_dim):
        raise ValueError("the pose decoder must map speech (B, S) and previous (B, K) to pose (B, D), fixed S, K, D")
    constants = [
        numpy_helper.from_array(np.array([0], np.int64), "rollout.axis0"),
        numpy_helper.from_array(np.array([1], np.int64), "rollout.axis1"),
        numpy_helper.from_array(np.array([pose_dim], np.int64), "rollout.kept_from"),
        numpy_helper.from_array(np.array([previous_dim], np.int64), "rollout.kept_to"),
    ]
    # The body's own names for the decoder's inputs: a subgraph must not reuse the outer graph's names.
    inner = {"speech": "step.speech", "previous": "step.previous"}
    decoder_nodes = []
    for node in graph.node:
        node = onnx.NodeProto.FromString(node.SerializeToString())
        node.input[:] = [inner.get(name, name) for name in node.input]
        decoder_nodes.append(node)
    nodes = [
        helper.make_node("Unsqueeze", ["speech_row", "rollout.axis0"], ["step.speech"]),  # (S,) -> (1, S)
        *decoder_nodes,  # step.speech, step.previous -> pose (1, D)
        # The next state: the oldest pose dropped, the new one appended (as the runtime's loop does).
        helper.make_node("Slice", ["step.previous", "rollout.kept_from", "rollout.kept_to", "rollout.axis1"], ["kept"]),
        helper.make_node("Concat", ["kept", "pose"], ["previous_next"], axis=1),
        helper.make_node("Squeeze", ["pose", "rollout.axis0"], ["pose_row"]),
    ]
    body = helper.make_graph(
        nodes, "pose_step",
        [helper.make_tensor_value_info("step.previous", TensorProto.FLOAT, [1, previous_dim]),
         helper.make_tensor_value_info("speech_row", TensorProto.FLOAT, [speech_dim])],
        [helper.make_tensor_value_info("previous_next", TensorProto.FLOAT, [1, previous_dim]),
         helper.make_tensor_value_info("pose_row", TensorProto.FLOAT, [pose_dim])],
        initializer=[*graph.initializer, *constants],
    )
    scan = helper.make_node("Scan", ["previous", "speech"], ["last", "poses"], num_scan_inputs=1, body=body)
    outer = helper.make_graph(
        [scan], "pose_rollout",
        [helper.make_tensor_value_info("speech", TensorProto.FLOAT, ["frames", speech_dim]),
         helper.make_tensor_value_info("previous", TensorProto.FLOAT, [1, previous_dim])],
        [helper.make_tensor_value_info("poses", TensorProto.FLOAT, ["frames", pose_dim]),
         helper.make_tensor_value_info("last", TensorProto.FLOAT, [1, previous_dim])],
    )
    model = helper.make_model(outer, opset_imports=list(decoder.opset_import), ir_version=decoder.ir_version)
    onnx.checker.check_model(model)
    return model


def write_pose_rollout(decoder: Path, out: Path) -> None:
    """Write the rollout of the pose decoder graph at ``decoder`` to ``out``."""
    onnx.save(pose_rollout(onnx.load(str(decoder))), str(out))
