"""The trained addressee model at run time: which candidate's recent lines does the reply answer?

The model (``m2hri train addressee``) is all-MiniLM-L6-v2 with its top layers fine-tuned; only those layers
are shipped (``models/trained/addressee-minilm.safetensors``, fp16, in the manifest as ``addressee-minilm``)
and laid over the installed base model. It runs in the numpy encoder, so the coordinator needs no torch.
Each line is embedded once and cached; a turn costs one forward pass for the user's words.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from m2hri_edge.backends.base import BackendError, Embedder
from m2hri_edge.coordination.addressee_data import LINES_PER_CANDIDATE, strip_names
from m2hri_edge.coordination.scoring import SimilarityCache

MANIFEST_NAME = "addressee-minilm"
BASE_NAME = "all-minilm-l6-v2"


def read_adapter(path: Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The overlay tensors (as float32) and the metadata the training command wrote.

    Raises:
        BackendError: the file is missing or is not an addressee adapter.
    """
    try:
        from safetensors import safe_open
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise BackendError("the addressee model needs the safetensors package") from exc
    if not path.is_file():
        raise BackendError(f"addressee model file not found: {path}")
    try:
        with safe_open(str(path), framework="numpy") as fh:
            meta = dict(fh.metadata() or {})
            tensors = {k: np.asarray(fh.get_tensor(k), dtype=np.float32) for k in fh.keys()}  # noqa: SIM118
    except Exception as exc:  # noqa: BLE001 - safetensors raises its own error types for bad files
        raise BackendError(f"{path}: not a readable safetensors file ({exc})") from exc
    if "max_tokens" not in meta or not tensors:
        raise BackendError(f"{path}: not an addressee model (no max_tokens metadata or no tensors)")
    return tensors, meta


class AddresseeModel:
    """Per-candidate scores: cosine of the user's words to the mean of the candidate's last lines.

    Loads on first use (the encoder takes a second to load; a session that never has an unnamed turn
    never pays it). Thread-safe loading; scoring itself goes through the encoder's own lock.

    ``trunk_of``: the coordinator's embedder. When it is the numpy encoder of the same base model, the
    model is laid over it as a branch (:meth:`NumpyMiniLMEmbedder.branch`): the layers the adapter does
    not change are held once and a user's words pass through them once for both encoders.
    """

    def __init__(self, base: str | Path, adapter: str | Path, *, capacity: int = 4096,
                 trunk_of: Embedder | None = None) -> None:
        self.base = Path(base)
        self.adapter = Path(adapter)
        self.capacity = capacity
        self.trunk_of = trunk_of
        self._cache: SimilarityCache | None = None
        self._lock = threading.Lock()
        self.metadata: dict[str, str] = {}

    def _vectors(self) -> SimilarityCache:
        with self._lock:
            if self._cache is None:
                from m2hri_edge.backends.minilm_numpy import NumpyMiniLMEmbedder

                tensors, self.metadata = read_adapter(self.adapter)
                max_tokens, model_id = int(self.metadata["max_tokens"]), self.adapter.stem
                trunk = self.trunk_of
                if isinstance(trunk, NumpyMiniLMEmbedder) and _same_folder(trunk.path, self.base):
                    encoder = trunk.branch(tensors, max_tokens=max_tokens, model_id=model_id)
                else:
                    encoder = NumpyMiniLMEmbedder(self.base, overrides=tensors, max_tokens=max_tokens,
                                                  model_id=model_id)
                self._cache = SimilarityCache(encoder, capacity=self.capacity)
            return self._cache

    def warm(self, texts: Sequence[str], batch: int = 256) -> None:
        """Embeds ``texts`` ahead, in batches (an evaluation over many items)."""
        cache = self._vectors()
        texts = list(dict.fromkeys(t.strip() for t in texts if t.strip()))
        for start in range(0, len(texts), batch):
            cache.vectors(texts[start:start + batch])

    def scores(self, text: str, lines: Mapping[str, Sequence[str]]) -> dict[str, float]:
        """Candidate -> cosine in -1..1 (0 for a candidate with no lines); names are removed from ``text``."""
        reply = strip_names(text, lines.keys()) or text
        cache = self._vectors()
        recent = {
            name: [t.strip() for t in ls if t.strip()][-LINES_PER_CANDIDATE:] for name, ls in lines.items()
        }
        vecs = cache.vectors([reply, *(t for ls in recent.values() for t in ls)])
        r, rest = vecs[0], vecs[1:]
        out: dict[str, float] = {}
        start = 0
        for name, ls in recent.items():
            if not ls:
                out[name] = 0.0
                continue
            mean = rest[start:start + len(ls)].mean(axis=0)
            start += len(ls)
            out[name] = float(r @ mean / max(float(np.linalg.norm(mean)), 1e-12))
        return out


def _same_folder(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve()
    except OSError:
        return False


def load_addressee_model(setting: str, *, trunk_of: Embedder | None = None) -> AddresseeModel | None:
    """The model a config's ``coordinator.addressee_model`` names: "" = none, a path to an adapter
    file, or a manifest name (installed by ``m2hri models install``). The base model must be installed.
    ``trunk_of``: the coordinator's embedder, whose lower layers the model may share
    (:class:`AddresseeModel`).

    Raises:
        BackendError: the named model or the base model is not installed or fails its checksum.
    """
    if not setting:
        return None
    from m2hri_edge.models import ModelNotInstalledError, default_store, resolve

    try:
        if Path(setting).is_file():
            adapter = Path(setting)
        else:
            try:
                adapter = resolve(setting)
            except ModelNotInstalledError:
                # the shipped model is committed in the repository: installing it is a verified local copy
                [adapter] = default_store().install([setting], progress=False)
        base = resolve(BASE_NAME)
    except Exception as exc:  # noqa: BLE001
        # the model manager's errors say which model and how to install it
        raise BackendError(f"coordinator.addressee_model = {setting!r}: {exc}") from exc
    return AddresseeModel(base, adapter, trunk_of=trunk_of)
