"""Evaluated system prompts kept on disk, so a new process starts with its robots' prompts warm.

Each agent's system prompt (about 600 tokens) is the same from one run to the next, and evaluating it
takes seconds per robot on a small CPU. :class:`StateFiles` stores the KV state llama.cpp
holds after evaluating it, one file per prompt, and hands it back to a later process.

A state only fits the exact model file, context size, batch size and llama.cpp build that made it,
so all of them are part of the file's key: a different model simply misses and evaluates afresh.
Files are written to a temporary name, fsynced and renamed (a crash leaves the old file or none);
each carries the SHA-256 of its state, and a file that fails the check is removed and recomputed,
never loaded.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

FORMAT = 1


class StateFileError(ValueError):
    """A state file that cannot be used (truncated, corrupt, or made for something else)."""


class StateFiles:
    """KV states of evaluated prompts under ``directory``, keyed by model, context and tokens.

    Args:
        directory: where the files go (created on first write).
        model_path: the GGUF file; its name, size and modification time are part of every key.
        n_ctx, n_batch: the context's sizes, also part of the key.
        build: the llama.cpp binding's version (a state's layout may change between builds).
    """

    def __init__(
        self, directory: str | Path, model_path: str | Path, *, n_ctx: int, n_batch: int, build: str
    ) -> None:
        self.directory = Path(directory)
        stat = Path(model_path).stat()
        self._identity = json.dumps(
            {
                "format": FORMAT,
                "model": Path(model_path).name,
                "size": stat.st_size,
                "mtime_ns": stat.st_mtime_ns,
                "n_ctx": n_ctx,
                "n_batch": n_batch,
                "build": build,
            },
            sort_keys=True,
        )

    def path(self, tokens: Sequence[int]) -> Path:
        """The file that holds (or would hold) the state after evaluating ``tokens``."""
        digest = hashlib.sha256(self._identity.encode())
        digest.update(np.asarray(tokens, dtype=np.int32).tobytes())
        return self.directory / f"{digest.hexdigest()[:40]}.kv.npz"

    def save(self, tokens: Sequence[int], state: Any) -> Path:
        """Writes ``state`` (a ``llama_cpp.LlamaState``) for ``tokens`` atomically; returns the file."""
        payload = bytes(state.llama_state)
        meta = {"identity": self._identity, "n_tokens": int(state.n_tokens), "seed": int(state.seed),
                "size": int(state.llama_state_size), "sha256": hashlib.sha256(payload).hexdigest()}
        target = self.path(tokens)
        self.directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=target.name, suffix=".tmp", dir=self.directory)
        try:
            with os.fdopen(fd, "wb") as f:
                # only the last row of logits: with logits_all=False nothing reads the others back
                np.savez(f, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
                         input_ids=np.asarray(state.input_ids, dtype=np.intc),
                         scores=np.asarray(state.scores[-1:], dtype=np.single),
                         llama_state=np.frombuffer(payload, dtype=np.uint8))
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return target

    def load(self, tokens: Sequence[int]) -> Any | None:
        """The state saved for ``tokens``, or None when there
        is none or it fails its checks (then removed)."""
        from llama_cpp import LlamaState

        path = self.path(tokens)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(bytes(data["meta"]).decode())
                payload = bytes(data["llama_state"])
                input_ids = data["input_ids"].copy()
                scores = data["scores"].copy()
            if meta.get("identity") != self._identity:
                raise StateFileError("made for another model, context or build")
            if hashlib.sha256(payload).hexdigest() != meta.get("sha256") or len(payload) != meta.get("size"):
                raise StateFileError("its state does not match its checksum")
            if list(input_ids[: len(tokens)]) != list(tokens):
                raise StateFileError("its tokens are not the prompt's")
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            log.warning("KV state file %s unusable (%s); removed, the prompt is evaluated again", path, exc)
            path.unlink(missing_ok=True)
            return None
        return LlamaState(input_ids=input_ids, scores=scores, n_tokens=int(meta["n_tokens"]),
                          llama_state=payload, llama_state_size=int(meta["size"]), seed=int(meta["seed"]))
