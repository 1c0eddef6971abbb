"""The reverse DDPM loop unrolled in ONNX from a model directory's own ``denoiser.onnx``, without tracing.

T copies of the denoiser graph share one set of weights (its initializers are not copied), and between them
the runtime sampler's update (``canonnav.runtime.sampler.DiffusionSampler.step``) is written as ONNX nodes with
the manifest's coefficients rounded to float32, as numpy rounds them when it multiplies a float32 array:

    x0 = clip(a x_t - b eps, -r, r);  x_{t-1} = c x0 + d x_t (+ s z)

so the unrolled graph computes, op for op, what the per-step loop of the four-graph runtime computes.
``noise`` is (T, B, N, 2) in the runtime's layout (noise[0] = x_T, noise[j] the z of step j - 1). Building it
takes a second (a traced and optimized ten-step export took minutes) and keeps a quantized denoiser quantized.
"""

from __future__ import annotations

import math

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from canonnav.runtime.sampler import DiffusionSampler

__all__ = ["unroll_denoiser"]


def _copy_step(graph: onnx.GraphProto, j: int, feeds: dict[str, str], shared: set[str]
               ) -> tuple[list[onnx.NodeProto], list[onnx.ValueInfoProto], str]:
    """The denoiser's nodes for step j: every value renamed ``step{j}/...`` except the shared initializers;
    ``feeds`` maps its inputs (sample, step, f_cond) to the values feeding them. Returns nodes, value infos
    and the name of its epsilon."""
    prefix = f"step{j}/"

    def name(x: str) -> str:
        return x if x == "" or x in shared else feeds.get(x, prefix + x)

    nodes = []
    for node in graph.node:
        copy = onnx.NodeProto()
        copy.CopyFrom(node)
        copy.name = prefix + node.name
        del copy.metadata_props[:]  # the exporter's per-node source notes, ten times over otherwise
        copy.doc_string = ""
        copy.input[:] = [name(x) for x in node.input]
        copy.output[:] = [name(x) for x in node.output]
        nodes.append(copy)
    infos = []
    for info in graph.value_info:
        copy = onnx.ValueInfoProto()
        copy.CopyFrom(info)
        copy.name = name(info.name)
        infos.append(copy)
    return nodes, infos, name(graph.output[0].name)


def unroll_denoiser(denoiser: onnx.ModelProto, sampler: DiffusionSampler, num_candidates: int,
                    num_waypoints: int) -> onnx.ModelProto:
    """The sampler graph: f_cond (1, D), noise (T, B, N, 2) -> sample (B, N, 2) in diffusion space."""
    g = denoiser.graph
    names = [i.name for i in g.input]
    if names != ["sample", "step", "f_cond"] or [o.name for o in g.output] != ["epsilon"]:
        raise ValueError(f"denoiser graph: expected inputs (sample, step, f_cond) -> epsilon, got {names}")
    shared = {i.name for i in g.initializer}
    cond_dim = g.input[2].type.tensor_type.shape.dim[1].dim_value or "cond_dim"
    t, b, n = sampler.num_steps, num_candidates, num_waypoints
    inits = list(g.initializer)
    nodes: list[onnx.NodeProto] = []
    infos: list[onnx.ValueInfoProto] = []

    def const(value: object, key: str, dtype: type = np.float32) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value, dtype=dtype), f"unroll/{key}"))
        return f"unroll/{key}"

    def op(kind: str, inputs: list[str], out: str, **attrs: object) -> str:
        nodes.append(helper.make_node(kind, inputs, [out], name=out, **attrs))
        return out

    x = op("Gather", ["noise", const(0, "index0", np.int64)], "unroll/x_T", axis=0)  # (B, N, 2)
    bounds = None if math.isinf(sampler.clip) else [const(-sampler.clip, "lo"), const(sampler.clip, "hi")]
    for j, (a, b_eps, c_x0, c_xt, std) in enumerate(sampler.coefficients):
        step = const([int(sampler.timesteps[j])], f"step{j}", np.int64)  # (1,): broadcast over B, as the runtime
        body, info, eps = _copy_step(g, j, {"sample": x, "step": step, "f_cond": "f_cond"}, shared)
        nodes += body
        infos += info
        p = f"unroll/{j}/"
        diff = op("Sub", [op("Mul", [x, const(a, f"{j}/a")], p + "ax"),
                          op("Mul", [eps, const(b_eps, f"{j}/b")], p + "beps")], p + "diff")
        x0 = diff if bounds is None else op("Clip", [diff, *bounds], p + "x0")
        mean = op("Add", [op("Mul", [x0, const(c_x0, f"{j}/c")], p + "cx0"),
                          op("Mul", [x, const(c_xt, f"{j}/d")], p + "dxt")], p + "mean")
        if std != 0.0 and j + 1 < t:
            z = op("Gather", ["noise", const(j + 1, f"{j}/index", np.int64)], p + "z", axis=0)
            mean = op("Add", [mean, op("Mul", [z, const(std, f"{j}/s")], p + "sz")], p + "x")
        x = mean
    nodes.append(helper.make_node("Identity", [x], ["sample"], name="unroll/sample"))
    f = TensorProto.FLOAT
    graph = helper.make_graph(
        nodes, "unrolled-sampler",
        [helper.make_tensor_value_info("f_cond", f, [1, cond_dim]),
         helper.make_tensor_value_info("noise", f, [t, b, n, 2])],
        [helper.make_tensor_value_info("sample", f, [b, n, 2])], initializer=inits, value_info=infos)
    model = helper.make_model(graph, opset_imports=list(denoiser.opset_import), producer_name="canonnav-edge unroll")
    model.ir_version = denoiser.ir_version
    onnx.checker.check_model(model)
    return model
