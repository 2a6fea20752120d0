"""``embed.runtime = "onnxruntime"``: the MiniLM encoder's layers run by onnxruntime on the real
all-MiniLM-L6-v2 folder give the numpy runtime's vectors (alone, in padded batches, as a branch with shared
lower layers), and a missing package or an unknown runtime is named before anything loads."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.backends.base import BackendError
from m2hri_edge.backends.minilm_numpy import NumpyMiniLMEmbedder

TEXTS = [
    "hello",
    "",
    "Which of you knows the way to the station, and is it far from here?",
    "Ça va? Très bien, merci. 日本語のテキスト 🤖",
    "word " * 300,  # cut at the model's limit
    "Nova, can you wave at Maya?",
]

needs_ort = pytest.mark.skipif(
    importlib.util.find_spec("onnxruntime") is None or importlib.util.find_spec("onnx") is None,
    reason="the [onnx] extra is not installed",
)


@pytest.fixture(scope="module")
def both(model_path: Path) -> tuple[NumpyMiniLMEmbedder, NumpyMiniLMEmbedder]:
    if importlib.util.find_spec("onnxruntime") is None or importlib.util.find_spec("onnx") is None:
        pytest.skip("the [onnx] extra is not installed")
    return NumpyMiniLMEmbedder(model_path), NumpyMiniLMEmbedder(model_path, runtime="onnxruntime")


@needs_ort
def test_onnxruntime_gives_the_numpy_vectors_alone_and_in_padded_batches(both) -> None:
    numpy_runtime, ort_runtime = both
    assert set(ort_runtime._sessions) == {(0, 6)}  # made at load time, not in the first turn
    want = numpy_runtime.embed(TEXTS)
    np.testing.assert_allclose(ort_runtime.embed(TEXTS), want, atol=1e-5)
    np.testing.assert_allclose(np.stack([ort_runtime.embed([t])[0] for t in TEXTS]), want, atol=1e-5)
    assert ort_runtime.model_id == numpy_runtime.model_id and ort_runtime.dim == numpy_runtime.dim


@needs_ort
def test_a_branch_on_onnxruntime_shares_the_lower_layers_and_gives_the_numpy_branchs_vectors(
        model_path: Path) -> None:
    from safetensors.numpy import load_file

    tensors = load_file(str(model_path / "model.safetensors"))
    overlay = {k.removeprefix("bert."): v * np.float32(1.05) for k, v in tensors.items()
               if ".layer.5.output.dense.weight" in k}
    ort_base = NumpyMiniLMEmbedder(model_path, runtime="onnxruntime")
    ort_base.embed(TEXTS)  # a session over all six layers, made before the branch splits them
    ort_branch = ort_base.branch(overlay, max_tokens=64)
    numpy_branch = NumpyMiniLMEmbedder(model_path).branch(overlay, max_tokens=64)
    assert ort_branch.runtime == "onnxruntime" and ort_branch._trunk is ort_base._trunk is not None
    assert set(ort_base._sessions) == {(0, 5), (5, 6)}  # split when the branch was made
    for text in TEXTS:
        ort_base.embed([text])
        np.testing.assert_allclose(ort_branch.embed([text]), numpy_branch.embed([text]), atol=1e-5)
    np.testing.assert_allclose(ort_branch.embed(TEXTS), numpy_branch.embed(TEXTS), atol=1e-5)
    np.testing.assert_allclose(ort_base.embed(TEXTS), NumpyMiniLMEmbedder(model_path).embed(TEXTS), atol=1e-5)
    assert set(ort_branch._sessions) == {(5, 6)}  # the branch runs only its own top layer


def test_an_unknown_runtime_is_named(model_path: Path) -> None:
    with pytest.raises(BackendError, match="unknown embedding runtime 'tensorrt'"):
        NumpyMiniLMEmbedder(model_path, runtime="tensorrt")


def test_a_missing_onnxruntime_names_the_extra_that_installs_it(model_path: Path, monkeypatch) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "onnxruntime"
                        else real(name, *a))
    with pytest.raises(BackendError, match=r"needs onnxruntime, not installed: pip install 'm2hri-edge.onnx"):
        NumpyMiniLMEmbedder(model_path, runtime="onnxruntime")


def test_the_config_takes_the_runtime_and_preflight_names_a_missing_package(tmp_path, monkeypatch) -> None:
    import dataclasses

    from m2hri_edge.config import ConfigError, EmbedConfig, build_section, load_config
    from m2hri_edge.preflight import check_runtime

    embed = build_section(EmbedConfig, {"backend": "numpy", "runtime": "onnxruntime"}, "embed")
    assert embed.runtime == "onnxruntime"
    with pytest.raises(ConfigError, match="embed.runtime: 'cuda' is not allowed"):
        build_section(EmbedConfig, {"runtime": "cuda"}, "embed")
    cfg = dataclasses.replace(load_config(Path(__file__).resolve().parents[2] / "configs" / "twin-ci.toml"),
                              embed=embed)
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "onnx" else real(name, *a))
    with pytest.raises(ConfigError, match=r"embed.runtime = 'onnxruntime' needs onnx, not installed; run: "):
        check_runtime(cfg, runs_dir=tmp_path)
