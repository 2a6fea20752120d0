"""The numpy MiniLM encoder's layers run by onnxruntime (``embed.runtime = "onnxruntime"``).

The graph is built here from the weights :mod:`m2hri_edge.backends.minilm_numpy` has loaded (no export, no
torch, no file): a range of post-norm BERT layers, ``x`` (rows, length, hidden) and the attention bias of
padding keys in, the hidden states out. Tokenizing, the embeddings and pooling stay in numpy, so the vectors
are the numpy runtime's to float32 rounding. onnxruntime multiplies the few rows of a live query faster than
OpenBLAS (docs/BENCHMARKS.md, Embeddings) and picks its kernels for the CPU it runs on; each session runs on
one thread, as the numpy runtime does.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from m2hri_edge.backends.base import BackendError

if TYPE_CHECKING:
    from m2hri_edge.backends.minilm_numpy import _Layer

Run = Callable[[np.ndarray, np.ndarray], np.ndarray]


def missing_packages() -> list[str]:
    """The packages of the ``[onnx]`` extra that are not installed."""
    import importlib.util

    return [m for m in ("onnxruntime", "onnx") if importlib.util.find_spec(m) is None]


def check_installed() -> None:
    """Raises BackendError naming the missing package and the extra that installs it."""
    missing = missing_packages()
    if missing:
        raise BackendError(f"embed.runtime = 'onnxruntime' needs {' and '.join(missing)}, not installed: "
                           f"pip install 'm2hri-edge[onnx]'")


def layers_runner(layers: Sequence[_Layer], n_heads: int, eps: float) -> Run:
    """``run(x, bias)``: ``layers`` applied to ``x`` (rows * length, hidden) with ``bias`` (rows, length).

    Raises:
        BackendError: onnxruntime or onnx is not installed.
    """
    check_installed()
    import onnxruntime as ort
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.enable_cpu_mem_arena = False
    graph, weights = _graph(layers, n_heads, eps)
    # the weights are the loaded numpy arrays themselves, handed over without copying them into the graph
    values = [ort.OrtValue.ortvalue_from_numpy(w) for w in weights.values()]
    options.add_external_initializers(list(weights), values)
    return _Session(ort.InferenceSession(graph, options, providers=["CPUExecutionProvider"]), values,
                    layers[0].qkv.weight_t.shape[0])


class _Session:
    """One onnxruntime session over a run of layers, called as ``run(x, bias)``."""

    def __init__(self, session: Any, values: list[Any], hidden: int) -> None:
        self.session = session
        self.values = values  # the weights' OrtValues: onnxruntime reads them for the session's life
        self.hidden = hidden

    def __call__(self, x: np.ndarray, bias: np.ndarray) -> np.ndarray:
        rows, length = bias.shape
        out = self.session.run(None, {"x": x.reshape(rows, length, self.hidden),
                                      "bias": bias.reshape(rows, 1, 1, length)})[0]
        return np.asarray(out).reshape(rows * length, self.hidden)


def _graph(layers: Sequence[_Layer], n_heads: int, eps: float) -> tuple[bytes, dict[str, np.ndarray]]:
    """The serialized graph, and the arrays of the initializers it declares as external (the weights)."""
    from onnx import TensorProto, helper, numpy_helper
    hidden = layers[0].qkv.weight_t.shape[0]
    head = hidden // n_heads
    nodes: list[Any] = []
    inline: list[Any] = []
    external: dict[str, np.ndarray] = {}

    def const(name: str, value: np.ndarray) -> str:
        if value.size <= 16:  # shapes and scalars stay in the graph
            inline.append(numpy_helper.from_array(np.ascontiguousarray(value), name))
            return name
        array = np.ascontiguousarray(value, dtype=np.float32)
        tensor = TensorProto(name=name, data_type=TensorProto.FLOAT, dims=list(array.shape),
                             data_location=TensorProto.EXTERNAL)
        for key, text in (("location", "in-memory"), ("offset", "0"), ("length", str(array.nbytes))):
            entry = tensor.external_data.add()
            entry.key, entry.value = key, text
        inline.append(tensor)
        external[name] = array
        return name

    def op(kind: str, inputs: list[str], output: str, **attrs: Any) -> str:
        nodes.append(helper.make_node(kind, inputs, [output], **attrs))
        return output

    def dense(x: str, w: np.ndarray, b: np.ndarray, name: str) -> str:
        product = op("MatMul", [x, const(f"{name}.w", w)], f"{name}.xw")
        return op("Add", [product, const(f"{name}.b", b)], name)

    def norm(x: str, weight: np.ndarray, bias: np.ndarray, name: str) -> str:
        return op("LayerNormalization", [x, const(f"{name}.g", weight), const(f"{name}.b", bias)], name,
                  axis=-1, epsilon=eps)

    qkv_shape = const("qkv_shape", np.array([0, 0, 3, n_heads, head], np.int64))
    ctx_shape = const("ctx_shape", np.array([0, 0, hidden], np.int64))
    first = const("first", np.array([0], np.int64))
    scale = const("scale", np.array(1.0 / math.sqrt(head), np.float32))
    sqrt2, one, half = (const(n, np.array(v, np.float32)) for n, v in
                        (("sqrt2", math.sqrt(2.0)), ("one", 1.0), ("half", 0.5)))
    x = "x"
    for i, layer in enumerate(layers):
        p = f"layer{i}"
        qkv = op("Transpose", [op("Reshape", [dense(x, layer.qkv.weight_t, layer.qkv.bias, f"{p}.qkv"),
                                              qkv_shape], f"{p}.qkv5")], f"{p}.heads", perm=[2, 0, 3, 1, 4])
        parts = [f"{p}.q3", f"{p}.k3", f"{p}.v3"]
        nodes.append(helper.make_node("Split", [qkv], parts, axis=0, num_outputs=3))
        q, k, v = (op("Squeeze", [f"{p}.{n}3", first], f"{p}.{n}") for n in "qkv")
        scores = op("Add", [op("Mul", [op("MatMul", [q, op("Transpose", [k], f"{p}.kT", perm=[0, 1, 3, 2])],
                                          f"{p}.qk"), scale], f"{p}.scaled"), "bias"], f"{p}.scores")
        context = op("MatMul", [op("Softmax", [scores], f"{p}.probs", axis=-1), v], f"{p}.ctx4")
        context = op("Reshape", [op("Transpose", [context], f"{p}.ctxT", perm=[0, 2, 1, 3]), ctx_shape],
                     f"{p}.ctx")
        attended = dense(context, layer.attn_out.weight_t, layer.attn_out.bias, f"{p}.attn")
        x = norm(op("Add", [x, attended], f"{p}.res1"), layer.attn_norm.weight, layer.attn_norm.bias,
                 f"{p}.n1")
        inner = dense(x, layer.ff_in.weight_t, layer.ff_in.bias, f"{p}.ff1")
        # exact GELU, 0.5 x (1 + erf(x / sqrt 2)), as the numpy runtime computes it
        erf = op("Erf", [op("Div", [inner, sqrt2], f"{p}.scaled_in")], f"{p}.erf")
        gx = op("Mul", [inner, op("Add", [erf, one], f"{p}.erf1")], f"{p}.gx")
        gelu = op("Mul", [gx, half], f"{p}.gelu")
        out = dense(gelu, layer.ff_out.weight_t, layer.ff_out.bias, f"{p}.ff2")
        x = norm(op("Add", [x, out], f"{p}.res2"), layer.ff_norm.weight, layer.ff_norm.bias, f"{p}.n2")
    nodes.append(helper.make_node("Identity", [x], ["y"]))
    graph = helper.make_graph(
        nodes, "minilm_layers",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["rows", "length", hidden]),
         helper.make_tensor_value_info("bias", TensorProto.FLOAT, ["rows", 1, 1, "length"])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, ["rows", "length", hidden])],
        inline,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 8
    return bytes(model.SerializeToString()), external
