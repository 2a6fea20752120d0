"""Checks a run would otherwise trip on half way: model names, files and folders named in the config.

:func:`check_runtime` runs before any model loads or nao_client starts, so a typo in a model name
or an unusable folder costs no start-up time and leaves nothing running. Each problem is a
:class:`~m2hri_edge.config.ConfigError` naming the config file and the key.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

from m2hri_edge.config import AppConfig, ConfigError, resolve_path


def check_runtime(cfg: AppConfig, *, runs_dir: str | Path | None = None, audio: bool = False) -> None:
    """Raises :class:`ConfigError` for the first problem found (``audio``: the run will transcribe)."""
    for problem in _problems(cfg, runs_dir, audio):
        raise ConfigError(f"{cfg.source}: {problem}")


def _problems(cfg: AppConfig, runs_dir: str | Path | None, audio: bool) -> Iterator[str]:
    if cfg.llm.backend == "llama_cpp":
        yield from _model("llm.model", cfg.llm.model)
    if cfg.embed.backend in ("numpy", "sentence_transformers"):
        yield from _model("embed.model", cfg.embed.model)
    if cfg.embed.backend == "numpy" and cfg.embed.runtime == "onnxruntime":
        from m2hri_edge.backends.minilm_onnx import missing_packages

        if missing := missing_packages():
            yield (f"embed.runtime = 'onnxruntime' needs {', '.join(missing)}, not installed; "
                   f"run: pip install 'm2hri-edge[onnx]'")
    if audio:
        yield from _model("perception.asr_model", cfg.perception.asr_model)
    if cfg.llm.backend == "replay" and cfg.llm.replay_file:
        yield from _file("llm.replay_file", Path(cfg.llm.replay_file))
    if cfg.session.coordination == "calibrated":
        yield from _weights(resolve_path(cfg, cfg.coordinator.weights_file))
    folders = [("session.runs_dir" if runs_dir is None else "--runs-dir", runs_dir or cfg.session.runs_dir)]
    if cfg.memory.long_term:
        folders.append(("memory.data_dir", cfg.memory.data_dir))
    if cfg.llm.backend == "llama_cpp" and cfg.llm.kv_state_dir:
        folders.append(("llm.kv_state_dir", cfg.llm.kv_state_dir))
    if cfg.execution.executor == "bridge":
        folders.append(("bridge.keys_dir", cfg.bridge.keys_dir))
        if cfg.bridge.spawn_client:
            folders.append(("bridge.state_dir", cfg.bridge.state_dir))
    for key, folder in folders:
        problem = usable_dir(folder)
        if problem:
            yield f"{key}: {str(folder)!r} {problem}"


def _model(key: str, value: str) -> Iterator[str]:
    from m2hri_edge.models import ModelStore, install_command

    manager = ModelStore()
    if manager.manifest.get(value) is None:
        if not value.strip() or not Path(value).expanduser().exists():
            yield (f"{key}: {value!r} is neither a model in {manager.manifest.source} "
                   f"({', '.join(manager.manifest.names)}) nor an existing file or folder")
    elif not manager.path_of(value).exists():
        yield f"{key}: model {value!r} is not installed; run: {install_command(value)}"


def _weights(path: Path) -> Iterator[str]:
    problems = list(_file("coordinator.weights_file", path))
    if not problems:
        from m2hri_edge.coordination.scoring import ScoreModel

        try:
            ScoreModel.load(path)
        except ValueError as exc:
            problems.append(f"coordinator.weights_file: {exc}")
    yield from problems


def _file(key: str, path: Path) -> Iterator[str]:
    if not path.is_file():
        yield f"{key}: {str(path)!r} {'is a folder, not a file' if path.is_dir() else 'does not exist'}"


def usable_dir(folder: str | Path) -> str | None:
    """Why ``folder`` cannot be used (or created) to write files in, or None when it can."""
    path = Path(folder).expanduser()
    if path.exists():
        if not path.is_dir():
            return "is a file, not a folder"
        return None if os.access(path, os.W_OK | os.X_OK) else "is not writable"
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        return f"cannot be created: {str(parent)!r} is a file"
    return (
        None
        if os.access(parent, os.W_OK | os.X_OK)
        else f"cannot be created: {str(parent)!r} is not writable"
    )
