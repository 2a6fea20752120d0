"""Manifest: validation errors name the file, the entry and the key; every entry of the shipped manifest."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pytest

from m2hri_edge import models as mm

from .conftest import (
    TWO_PARTS,
    A,
    _norm,
    file_entry,
    write_manifest,
)

# ---------------------------------------------------------------------------------------------
# manifest validation


GOOD = file_entry("tiny-chat", A, TWO_PARTS[:1])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"sha256": "abc"}, r"sha256: 'abc' must be 64 lower-case hex digits"),
        ({"role": "speech"}, r"role: 'speech' is not allowed; use one of chat, embed, asr, vision"),
        ({"kind": "blob"}, r"kind: 'blob' is not allowed"),
        ({"size": "12"}, r"size: expected int"),
        ({"size": 0}, r"size: 0 must be a positive"),
        ({"path": "../x.gguf"}, r"path: '../x.gguf' must be a plain file or folder name"),
        ({"licence": ""}, r"licence: must not be empty"),
        ({"colour": "red"}, r"unknown key 'colour'"),
        ({"sources": []}, r"sources: needs at least one"),
        ({"sources": [{"type": "http", "url": "x"}]}, r"sources\[0\]\.type: 'http' is not allowed"),
        (
            {"sources": [{"type": "packages", "parts": [dict(TWO_PARTS[0], dest="x")]}]},
            r"sources\[0\]\.parts\[0\]\.dest: only folder models name a destination",
        ),
        (
            {
                "kind": "folder",
                "sources": [{"type": "packages", "parts": [dict(TWO_PARTS[0], dest="../../etc/x")]}],
            },
            r"sources\[0\]\.parts\[0\]\.dest: '\.\./\.\./etc/x' must be a relative path inside the folder",
        ),
        (
            {"kind": "folder", "sources": [{"type": "packages", "parts": [TWO_PARTS[0]]}]},
            r"sources\[0\]\.parts\[0\]\.dest: missing",
        ),
    ],
)
def test_bad_entry_names_file_and_entry(tmp_path: Path, change: dict[str, object], message: str) -> None:
    bad = dict(GOOD, **change)
    path = write_manifest(tmp_path / "manifest.toml", [GOOD, bad])
    with pytest.raises(
        mm.ManifestError, match=re.escape(str(path)) + r": models\[1\] \(tiny-chat\): " + message
    ):
        mm.load_manifest(path)


def test_duplicate_and_missing(tmp_path: Path) -> None:
    path = write_manifest(tmp_path / "m.toml", [GOOD, dict(GOOD, path="other.gguf")])
    with pytest.raises(
        mm.ManifestError, match=r"models\[1\] \(tiny-chat\): name 'tiny-chat' is already used by models\[0\]"
    ):
        mm.load_manifest(path)
    no_sha = {k: v for k, v in GOOD.items() if k != "sha256"}
    path = write_manifest(tmp_path / "m.toml", [no_sha])
    with pytest.raises(mm.ManifestError, match=r"models\[0\] \(tiny-chat\): sha256: missing"):
        mm.load_manifest(path)
    (tmp_path / "broken.toml").write_text("[[models]\n", encoding="utf-8")
    with pytest.raises(mm.ManifestError, match="broken.toml: not valid TOML"):
        mm.load_manifest(tmp_path / "broken.toml")
    with pytest.raises(mm.ManifestError, match="absent.toml: cannot read"):
        mm.load_manifest(tmp_path / "absent.toml")


REAL = mm.load_manifest()


@pytest.mark.parametrize("entry", REAL.entries, ids=REAL.names)
def test_every_manifest_entry(entry: mm.ModelEntry) -> None:
    assert entry.role in mm.ROLES and entry.licence and entry.upstream
    if entry.role == "addressee":
        # trained here: the file is committed under models/ and installed from there, checksum checked
        [source] = entry.sources
        [rel] = source.paths
        committed = Path(mm.__file__).resolve().parents[2] / "models" / rel
        assert source.type == "local" and committed.is_file()
        assert committed.stat().st_size == entry.size <= 25_000_000
        assert hashlib.sha256(committed.read_bytes()).hexdigest() == entry.sha256
        return
    assert [s.type for s in entry.sources] == ["local", "packages"]
    parts = entry.sources[1].parts
    for p in parts:
        assert re.fullmatch(r"[0-9]+(\.[0-9]+)*", p.version), "versions are exact pins"
        assert p.member.startswith(_norm(p.package) + "/"), "a member lives in its package's module"
    if entry.kind == "file":
        assert entry.role == "chat" and entry.path.endswith(".gguf")
        assert len({p.package for p in parts}) == len(parts), "each part from its own package"
    else:
        dests = {p.dest for p in parts}
        assert "config.json" in dests
        assert ("model.bin" if entry.role == "asr" else "model.safetensors") in dests
    # what every model is meant for, so that config defaults and the docs stay true
    expected_roles = {
        "smollm2-135m-instruct-q4_1": "chat",
        "qwen2.5-coder-0.5b-instruct-q4_k_m": "chat",
        "qwen2.5-coder-1.5b-instruct-q4_k_m": "chat",
        "all-minilm-l6-v2": "embed",
        "whisper-tiny-en": "asr",
        "whisper-base": "asr",
    }
    assert expected_roles[entry.name] == entry.role


def test_manifest_lists_the_offline_stack() -> None:
    assert set(REAL.names) == {
        "smollm2-135m-instruct-q4_1",
        "qwen2.5-coder-0.5b-instruct-q4_k_m",
        "qwen2.5-coder-1.5b-instruct-q4_k_m",
        "all-minilm-l6-v2",
        "whisper-tiny-en",
        "whisper-base",
        "addressee-minilm",
    }
    # the configs' defaults name models that exist in the manifest
    from m2hri_edge.config import CoordinatorConfig, EmbedConfig, LLMConfig, PerceptionConfig

    for default in (
        LLMConfig().model,
        EmbedConfig().model,
        PerceptionConfig().asr_model,
        CoordinatorConfig().addressee_model,
    ):
        assert REAL.get(default) is not None


def test_the_shipped_coordinator_weights_were_fitted_with_the_shipped_addressee_model() -> None:
    """Weights that weigh the trained model name the file they were fitted with: the one shipped."""
    from m2hri_edge.config import CoordinatorConfig
    from m2hri_edge.coordination.scoring import ScoreModel

    cfg = CoordinatorConfig()
    weights = ScoreModel.load(Path(__file__).resolve().parents[2] / cfg.weights_file)
    assert weights.uses_addressee  # the shipped address part has the model among its cues
    entry = REAL.get(cfg.addressee_model)
    assert entry is not None
    assert weights.provenance["addressee_model"] == cfg.addressee_model
    assert weights.provenance["addressee_model_sha256"] == entry.sha256
