"""Sentence-transformers BERT embeddings (all-MiniLM-L6-v2) computed in numpy, without torch.

Through torch and sentence-transformers, a process that only embeds holds several times the resident memory
this module needs (docs/BENCHMARKS.md, Embeddings), and it counts toward the session's peak RSS. The model
is a 22M-parameter encoder whose forward pass is a handful of matrix products. This backend reads the same
model folder (``model.safetensors``, ``tokenizer.json`` and the sentence-transformers configs) and runs the
same pipeline: BERT encoder, mean over the real tokens, L2 normalization. Its vectors equal
:class:`~m2hri_edge.backends.embeddings.SentenceTransformerEmbedder`'s to float32 rounding, and it reports
the same ``model_id`` (the folder's name) and ``dim``, so a memory store built by either opens with the
other.

Only what such a folder can describe and this module computes is accepted: a BERT with absolute positions
and exact (erf) GELU, followed by mean pooling and optionally Normalize. Anything else (a Dense head, CLS
pooling, another architecture) is refused at load time rather than embedded differently.
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from m2hri_edge.backends.base import BackendError
from m2hri_edge.backends.minilm_trunk import Trunk, lowest_overridden

# every file the folder must have; modules.json names the pooling config's folder
_REQUIRED = (
    "config.json",
    "modules.json",
    "sentence_bert_config.json",
    "tokenizer.json",
    "model.safetensors",
)
_TRANSFORMER = "sentence_transformers.models.Transformer"
_POOLING = "sentence_transformers.models.Pooling"
_NORMALIZE = "sentence_transformers.models.Normalize"
# added to the attention scores of padding keys: exp() of it is exactly 0 in float32, and unlike -inf it
# cannot turn into NaN (no query row is ever fully masked: [CLS] is always a real token)
_MASKED = np.float32(-1e9)


@dataclass(frozen=True)
class _Linear:
    """A dense layer, its torch (out, in) weight kept transposed: ``weight_t`` is a contiguous (in, out).

    For the few tokens of a live query (16-60 rows) OpenBLAS multiplies by a contiguous (in, out) matrix
    about twice as fast as by the transposed view ``weight.T``; for long batches the two are equal.
    """

    weight_t: np.ndarray
    bias: np.ndarray

    @classmethod
    def from_torch(cls, weight: np.ndarray, bias: np.ndarray) -> _Linear:
        return cls(np.ascontiguousarray(weight.T), bias)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return x @ self.weight_t + self.bias


@dataclass(frozen=True)
class _Norm:
    weight: np.ndarray
    bias: np.ndarray


@dataclass(frozen=True)
class _Layer:
    """One encoder layer. Query, key and value are stacked
    into one (3h, h) product, one GEMM instead of three."""

    qkv: _Linear
    attn_out: _Linear
    attn_norm: _Norm
    ff_in: _Linear
    ff_out: _Linear
    ff_norm: _Norm


@dataclass(frozen=True)
class _Bert:
    word: np.ndarray
    position: np.ndarray
    token_type: np.ndarray
    emb_norm: _Norm
    layers: tuple[_Layer, ...]
    n_heads: int
    eps: float


class NumpyMiniLMEmbedder:
    """Embeds on the CPU with numpy, the ``tokenizers`` library and ``safetensors``; never imports torch.

    Texts are sorted by token count and cut into chunks of at most ``max_batch_tokens`` tokens (rows times
    the chunk's padded length), so padding stays small and activations stay bounded: about 25 MB for a
    chunk of 256-token texts.

    Example:
        >>> emb = NumpyMiniLMEmbedder("models/all-MiniLM-L6-v2")
        >>> emb.embed(["hello"]).shape
        (1, 384)
    """

    def __init__(
        self,
        model_path: str | Path,
        *,
        max_batch_tokens: int = 2048,
        overrides: Mapping[str, np.ndarray] | None = None,
        max_tokens: int | None = None,
        model_id: str | None = None,
        shares: NumpyMiniLMEmbedder | None = None,
        runtime: str = "numpy",
    ) -> None:
        """``overrides`` replaces tensors of the folder's model by name (a fine-tuned overlay such as the
        addressee model's top layers); ``max_tokens`` truncates texts shorter than the folder's limit;
        ``shares``: an encoder of the same folder whose layers below the overrides this one reuses
        (:meth:`branch`); ``runtime``: what runs the layers, ``"numpy"`` or ``"onnxruntime"``
        (:mod:`m2hri_edge.backends.minilm_onnx`; the same vectors, faster for short texts)."""
        if runtime not in RUNTIMES:
            raise BackendError(f"unknown embedding runtime {runtime!r}; use one of {', '.join(RUNTIMES)}")
        if runtime == "onnxruntime":
            from m2hri_edge.backends.minilm_onnx import check_installed

            check_installed()
        path = Path(model_path)
        if not path.is_dir():
            raise BackendError(f"embedding model folder not found: {path}")
        for name in _REQUIRED:
            if not (path / name).is_file():
                raise BackendError(
                    f"embedding model folder {path} has no {name}; "
                    f"the numpy embedder needs {', '.join(_REQUIRED)} "
                    f"and the pooling config that modules.json points to"
                )
        config = _read_json(path / "config.json")
        st_config = _read_json(path / "sentence_bert_config.json")
        pooling_dir = _check_modules(path, _read_json(path / "modules.json"))
        _check_pooling(path / pooling_dir / "config.json", int(config["hidden_size"]))
        _check_architecture(path / "config.json", config)

        self.path = path
        self._overlaid = bool(overrides)
        # the lower layers this encoder shares with another, and their outputs (branch())
        self._trunk: Trunk | None = None
        depth = 0
        if shares is not None and not shares._overlaid and shares.path.resolve() == path.resolve():
            depth = lowest_overridden(overrides or {}, int(config["num_hidden_layers"]))
        if depth and shares is not None:
            if shares._trunk is None:
                shares._trunk = Trunk(depth)
            if shares._trunk.depth == depth:  # one set of shared outputs per encoder; else computed alone
                self._trunk = shares._trunk
        reuse: _Bert | None = shares._bert if self._trunk is not None and shares is not None else None
        self._bert: _Bert = _load_bert(path / "model.safetensors", config, overrides or {}, reuse, depth)
        self.runtime = runtime
        # onnxruntime: one session per run of layers between the split points (0, the shared depth, all)
        self._sessions: dict[tuple[int, int], Callable[[np.ndarray, np.ndarray], np.ndarray]] = {}
        self._sessions_lock = threading.Lock()
        self._shared_from = shares if self._trunk is not None else None
        self.max_seq_length = min(int(st_config["max_seq_length"]), int(config["max_position_embeddings"]))
        if max_tokens is not None:
            self.max_seq_length = min(self.max_seq_length, int(max_tokens))
        self._lower = bool(st_config.get("do_lower_case", False))
        self._tokenizer = _load_tokenizer(path / "tokenizer.json", self.max_seq_length)
        self.dim = int(config["hidden_size"])
        # the folder's name, as SentenceTransformerEmbedder reports it: memory stores check it on open
        self.model_id = model_id or path.name
        self.max_batch_tokens = max(int(max_batch_tokens), self.max_seq_length)
        # the forward pass is thread-safe, but concurrent calls would each hold a chunk's activations and
        # compete for the same BLAS threads; one at a time keeps peak memory at one chunk
        self._lock = threading.Lock()
        self._prepare()

    def embed(self, texts: Sequence[str]) -> np.ndarray:
        if not texts:
            return np.zeros((0, self.dim), dtype=np.float32)
        batch = [t.lower() for t in texts] if self._lower else list(texts)
        out = np.empty((len(batch), self.dim), dtype=np.float32)
        with self._lock, self._single_thread_blas():
            encodings = self._tokenizer.encode_batch(batch)
            lengths = np.array([len(e.ids) for e in encodings])
            for rows in _chunks(lengths, self.max_batch_tokens):
                ids = np.zeros((len(rows), int(lengths[rows[0]])), dtype=np.int64)
                for i, row in enumerate(rows):
                    ids[i, : lengths[row]] = encodings[row].ids
                mask = np.arange(ids.shape[1]) < lengths[rows][:, None]
                out[rows] = _encode(self._bert, ids, mask, self._trunk, self._layers)
        return out

    def _layers(self, x: np.ndarray, bias: np.ndarray, start: int, stop: int) -> np.ndarray:
        """Layers ``start`` to ``stop`` applied to ``x``; shared ones run by the encoder they belong to."""
        bert = self._bert
        depth = self._trunk.depth if self._trunk is not None else 0
        if start < depth < stop:
            return self._layers(self._layers(x, bias, start, depth), bias, depth, stop)
        if self._shared_from is not None and stop <= depth:
            return self._shared_from._layers(x, bias, start, stop)
        if self.runtime == "numpy":
            for layer in bert.layers[start:stop]:
                x = _layer(x, layer, bias, bert.n_heads, bert.eps)
            return x
        return self._session(start, stop)(x, bias)

    def _session(self, start: int, stop: int) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """onnxruntime's session for layers ``start`` to ``stop``, made on first use."""
        with self._sessions_lock:
            run = self._sessions.get((start, stop))
            if run is None:
                from m2hri_edge.backends.minilm_onnx import layers_runner

                bert = self._bert
                run = layers_runner(bert.layers[start:stop], bert.n_heads, bert.eps)
                # a session over both sides of a split point made before the split is not used again
                self._sessions = {k: v for k, v in self._sessions.items() if k[0] >= stop or k[1] <= start}
                self._sessions[(start, stop)] = run
            return run

    def _prepare(self) -> None:
        """onnxruntime: the sessions made now, at load time (about a second), not in a user's first turn."""
        if self.runtime != "onnxruntime":
            return
        n = len(self._bert.layers)
        depth = self._trunk.depth if self._trunk is not None else 0
        if self._shared_from is not None:
            self._shared_from._prepare()
            self._session(depth, n)
        else:
            for start, stop in ((0, depth), (depth, n)) if depth else ((0, n),):
                self._session(start, stop)

    def branch(self, overrides: Mapping[str, np.ndarray], *, max_tokens: int | None = None,
               model_id: str | None = None) -> NumpyMiniLMEmbedder:
        """This model with ``overrides`` laid over it, sharing the layers below the lowest one they change.

        A text embedded alone by both (a user's words, by the coordinator's embedder and the addressee
        model beside it) passes through the shared layers once: whichever encoder gets there first
        computes them, the other waits for that result instead of computing it again, and each runs only
        its own upper layers. The shared weights are held once and not read from the file again. Nothing
        is shared when the overrides change the embeddings or the lowest layer, or when this encoder is
        itself an overlay.
        """
        return NumpyMiniLMEmbedder(self.path, max_batch_tokens=self.max_batch_tokens, overrides=overrides,
                                   max_tokens=max_tokens, model_id=model_id, shares=self,
                                   runtime=self.runtime)

    def _single_thread_blas(self) -> contextlib.AbstractContextManager[Any]:
        """OpenBLAS limited to one thread while embedding.

        On two cores shared with a busy process, numpy's default (one BLAS thread per core) made every
        small product wait for its second thread to be scheduled: a one-sentence query took ~320 ms
        instead of ~13 ms single-threaded, and a 256-sentence batch ran 2-8x slower. The session always
        shares its cores with the chat model. threadpoolctl is optional; without it numpy's setting stays.
        """
        return _ONE_BLAS_THREAD


# ----------------------------------------------------------------------------------------------------------
# loading


def _blas_controller() -> Any:
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        return None
    return ThreadpoolController()


class _OneBlasThread:
    """BLAS at one thread while any embedder of the process computes, restored when the last one is done.

    The BLAS thread count is one setting for the whole process: two embedders running at once (the
    coordinator's two encoders) that each set and restored it would leave it at whatever the later one
    found on entry, the other's limit.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._users = 0
        self._limiter: Any = None
        self._controller: Any = None  # listing the process's BLAS libraries is done once
        self._looked = False

    def __enter__(self) -> None:
        with self._lock:
            if self._users == 0:
                if not self._looked:
                    self._controller, self._looked = _blas_controller(), True
                controller = self._controller
                self._limiter = controller.limit(limits=1, user_api="blas") if controller else None
            self._users += 1

    def __exit__(self, *exc: object) -> None:
        with self._lock:
            self._users -= 1
            if self._users == 0 and self._limiter is not None:
                self._limiter.restore_original_limits()
                self._limiter = None


_ONE_BLAS_THREAD = _OneBlasThread()
RUNTIMES = ("numpy", "onnxruntime")


def _read_json(file: Path) -> Any:
    try:
        return json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise BackendError(f"{file}: unreadable ({exc})") from exc


def _check_modules(path: Path, modules: list[dict[str, Any]]) -> str:
    """The pooling config's folder; refuses pipelines this module would embed differently."""
    types = [m.get("type") for m in modules]
    if types not in ([_TRANSFORMER, _POOLING], [_TRANSFORMER, _POOLING, _NORMALIZE]):
        raise BackendError(
            f"{path / 'modules.json'}: the numpy embedder computes Transformer -> Pooling (-> Normalize), "
            f"this model is {types}"
        )
    # with or without a Normalize module the rows are L2-normalized, as the Embedder contract (and
    # SentenceTransformerEmbedder's normalize_embeddings=True) has it
    return str(modules[1].get("path") or "1_Pooling")


def _check_pooling(file: Path, hidden: int) -> None:
    if not file.is_file():
        raise BackendError(f"embedding model folder {file.parents[1]} has no {file.parent.name}/{file.name}")
    pooling = _read_json(file)
    modes = {k for k, v in pooling.items() if k.startswith("pooling_mode_") and v}
    if modes != {"pooling_mode_mean_tokens"}:
        raise BackendError(
            f"{file}: the numpy embedder computes mean pooling only, this model asks for {sorted(modes)}"
        )
    if int(pooling.get("word_embedding_dimension", hidden)) != hidden:
        raise BackendError(
            f"{file}: word_embedding_dimension differs from config.json's hidden_size {hidden}"
        )


def _check_architecture(file: Path, config: dict[str, Any]) -> None:
    expected = {"model_type": "bert", "hidden_act": "gelu", "position_embedding_type": "absolute"}
    for key, value in expected.items():
        if config.get(key, value) != value:
            raise BackendError(
                f"{file}: {key} is {config[key]!r}; the numpy embedder computes {value!r} only"
            )


def _load_bert(file: Path, config: dict[str, Any], overrides: Mapping[str, np.ndarray],
               reuse: _Bert | None = None, depth: int = 0) -> _Bert:
    """The model in ``file`` with ``overrides``; with ``reuse``, its embeddings and ``depth`` lowest layers
    are that model's (equal to the file's), and only the rest is read."""
    try:
        from safetensors import safe_open
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise BackendError(
            "the numpy embedder needs the safetensors package: pip install safetensors"
        ) from exc
    try:
        with safe_open(str(file), framework="numpy") as fh:
            return _read_bert(fh, file, config, overrides, reuse, depth)
    except BackendError:
        raise
    except Exception as exc:  # noqa: BLE001 - safetensors raises its own error types for bad files
        raise BackendError(f"{file}: not a readable safetensors file ({exc})") from exc


def _read_bert(fh: Any, file: Path, config: dict[str, Any], overrides: Mapping[str, np.ndarray],
               reuse: _Bert | None, depth: int) -> _Bert:
    names = set(fh.keys())
    for name, value in overrides.items():
        key = name if name in names else f"bert.{name}"
        if key not in names or tuple(fh.get_slice(key).get_shape()) != value.shape:
            raise BackendError(f"override {name!r} {value.shape} matches no tensor of {file}")
    own = {(k if k in names else f"bert.{k}"): v for k, v in overrides.items()}

    def get(name: str) -> np.ndarray:
        # some exports prefix every name with the architecture ("bert.embeddings...")
        for key in (name, f"bert.{name}"):
            if key in names:
                value = own[key] if key in own else fh.get_tensor(key)
                return np.ascontiguousarray(value, dtype=np.float32)
        raise BackendError(f"{file}: no tensor {name!r}; is this a BERT model?")

    def linear(prefix: str) -> _Linear:
        return _Linear.from_torch(get(f"{prefix}.weight"), get(f"{prefix}.bias"))

    def norm(prefix: str) -> _Norm:
        return _Norm(get(f"{prefix}.weight"), get(f"{prefix}.bias"))

    layers = list(reuse.layers[:depth]) if reuse is not None else []
    for i in range(len(layers), int(config["num_hidden_layers"])):
        p = f"encoder.layer.{i}"
        q, k, v = (linear(f"{p}.attention.self.{name}") for name in ("query", "key", "value"))
        layers.append(
            _Layer(
                qkv=_Linear(
                    np.concatenate([q.weight_t, k.weight_t, v.weight_t], axis=1),
                    np.concatenate([q.bias, k.bias, v.bias]),
                ),
                attn_out=linear(f"{p}.attention.output.dense"),
                attn_norm=norm(f"{p}.attention.output.LayerNorm"),
                ff_in=linear(f"{p}.intermediate.dense"),
                ff_out=linear(f"{p}.output.dense"),
                ff_norm=norm(f"{p}.output.LayerNorm"),
            )
        )
    if reuse is not None:
        return _Bert(reuse.word, reuse.position, reuse.token_type, reuse.emb_norm, tuple(layers),
                     reuse.n_heads, reuse.eps)
    return _Bert(
        word=get("embeddings.word_embeddings.weight"),
        position=get("embeddings.position_embeddings.weight"),
        token_type=get("embeddings.token_type_embeddings.weight"),
        emb_norm=norm("embeddings.LayerNorm"),
        layers=tuple(layers),
        n_heads=int(config["num_attention_heads"]),
        eps=float(config["layer_norm_eps"]),
    )


def _load_tokenizer(file: Path, max_length: int) -> Any:
    try:
        from tokenizers import Tokenizer
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise BackendError("the numpy embedder needs the tokenizers package: pip install tokenizers") from exc
    try:
        tokenizer = Tokenizer.from_file(str(file))
    except Exception as exc:  # noqa: BLE001 - tokenizers raises a bare Exception for bad files
        raise BackendError(f"{file}: not a readable tokenizer ({exc})") from exc
    # tokenizer.json of all-MiniLM-L6-v2 carries truncation *and fixed padding* at 128 tokens from its
    # training; sentence-transformers overrides both (max_seq_length, pad to the longest of the batch).
    # Padding is done per chunk in embed(), so the tokenizer must not pad at all.
    tokenizer.no_padding()
    tokenizer.enable_truncation(max_length=max_length)
    return tokenizer


def _chunks(lengths: np.ndarray, max_tokens: int) -> Iterator[np.ndarray]:
    """Row indices, longest first, in groups whose padded
    size (rows x longest) stays within ``max_tokens``."""
    order = np.argsort(-lengths, kind="stable")
    start = 0
    while start < len(order):
        rows = max(1, max_tokens // int(lengths[order[start]]))
        yield order[start : start + rows]
        start += rows


# ----------------------------------------------------------------------------------------------------------
# the forward pass: activations are kept as (tokens, hidden) 2-D arrays, so every dense layer is one GEMM


def _encode(bert: _Bert, ids: np.ndarray, mask: np.ndarray, trunk: Trunk | None,
            layers: Callable[[np.ndarray, np.ndarray, int, int], np.ndarray]) -> np.ndarray:
    """L2-normalized mean-pooled embeddings of a padded (rows, length) batch of token ids; ``layers(x, bias,
    start, stop)`` runs the encoder layers."""
    rows, length = ids.shape
    bias = np.where(mask, np.float32(0.0), _MASKED).astype(np.float32)
    n = len(bert.layers)
    if trunk is not None and rows == 1:
        x = trunk.hidden(ids, lambda: layers(_embeddings(bert, ids), bias, 0, trunk.depth))
        x = layers(x, bias, trunk.depth, n)
    else:
        x = layers(_embeddings(bert, ids), bias, 0, n)
    weights = mask.astype(np.float32)[:, :, None]
    summed = (x.reshape(rows, length, -1) * weights).sum(axis=1)
    pooled = summed / np.maximum(weights.sum(axis=1), 1e-9)
    # torch.nn.functional.normalize's eps, so an all-zero row stays zero instead of becoming NaN
    return pooled / np.maximum(np.linalg.norm(pooled, axis=1, keepdims=True), 1e-12)


def _embeddings(bert: _Bert, ids: np.ndarray) -> np.ndarray:
    """Word + position + token type (always 0: one sentence per input), layer-normalized: (rows*length, h)."""
    rows, length = ids.shape
    x = bert.word[ids] + bert.position[:length] + bert.token_type[0]
    return _layer_norm(x.reshape(rows * length, -1), bert.emb_norm, bert.eps)


def _attention(x: np.ndarray, layer: _Layer, bias: np.ndarray, n_heads: int) -> np.ndarray:
    """Multi-head self-attention; ``bias`` (rows, length) hides padding keys from every query."""
    rows, length = bias.shape
    hidden = x.shape[1]
    head = hidden // n_heads
    # (tokens, 3h) -> three contiguous (rows, heads, length, head) stacks: matmul of stacked arrays only
    # reaches BLAS for contiguous operands
    qkv = layer.qkv(x).reshape(rows, length, 3, n_heads, head).transpose(2, 0, 3, 1, 4)
    q, k, v = (np.ascontiguousarray(a) for a in qkv)
    scores = q @ k.transpose(0, 1, 3, 2)
    scores *= np.float32(1.0 / math.sqrt(head))
    scores += bias[:, None, None, :]
    scores -= scores.max(axis=-1, keepdims=True)
    np.exp(scores, out=scores)
    scores /= scores.sum(axis=-1, keepdims=True)
    context = (scores @ v).transpose(0, 2, 1, 3).reshape(rows * length, hidden)
    return layer.attn_out(context)


def _feed_forward(x: np.ndarray, layer: _Layer) -> np.ndarray:
    # ff_in's output is a fresh array, so GELU may overwrite it
    return layer.ff_out(_gelu(layer.ff_in(x)))


def _layer(x: np.ndarray, layer: _Layer, bias: np.ndarray, n_heads: int, eps: float) -> np.ndarray:
    """A post-norm BERT layer: norm(x + attention(x)), then norm(x + feed_forward(x))."""
    x = _layer_norm(x + _attention(x, layer, bias, n_heads), layer.attn_norm, eps)
    return _layer_norm(x + _feed_forward(x, layer), layer.ff_norm, eps)


def _layer_norm(x: np.ndarray, norm: _Norm, eps: float) -> np.ndarray:
    centered = x - x.mean(axis=-1, keepdims=True)
    var = np.mean(centered * centered, axis=-1, keepdims=True)
    return centered / np.sqrt(var + np.float32(eps)) * norm.weight + norm.bias


# GELU runs over blocks of this many rows: erf needs ~5 temporaries the size of its input, which over a whole
# (2048, 1536) chunk would add ~60 MB to the peak; blocks of 256 rows keep them at ~8 MB, in cache
_GELU_ROWS = 256


def _gelu(x: np.ndarray) -> np.ndarray:
    """BERT's exact GELU, x * Phi(x) = x/2 * (1 + erf(x / sqrt 2)), not the tanh approximation; in place."""
    for start in range(0, len(x), _GELU_ROWS):
        block = x[start : start + _GELU_ROWS]
        block *= np.float32(0.5) * (np.float32(1.0) + _erf(block * np.float32(1.0 / math.sqrt(2.0))))
    return x


# Abramowitz & Stegun 7.1.26, |error| <= 1.5e-7 (5e-7 evaluated in float32, as here, to keep the
# (tokens, 1536) temporaries small). Against torch's erf that moves the final embeddings by less than the
# float32 noise already between torch and numpy (both ~2e-7); scipy.special.erf measured no closer. scipy is
# no dependency of the embedding extras, and importing scipy.special alone adds ~26 MB of resident memory.
_ERF_P = np.float32(0.3275911)
_ERF_A = tuple(np.float32(a) for a in (1.061405429, -1.453152027, 1.421413741, -0.284496736, 0.254829592))


def _erf(x: np.ndarray) -> np.ndarray:
    ax = np.abs(x)
    t = np.float32(1.0) / (np.float32(1.0) + _ERF_P * ax)
    poly = _ERF_A[0]
    for a in _ERF_A[1:]:
        poly = poly * t + a
    y = np.float32(1.0) - poly * t * np.exp(-ax * ax)
    return np.copysign(y, x)
