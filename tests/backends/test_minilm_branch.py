"""A numpy MiniLM encoder with an overlay laid over another (the coordinator's embedder and the trained
addressee model): the same vectors as the overlay loaded alone, its unchanged layers held once, and a text
both embed at once passing through those layers once. On the real all-MiniLM-L6-v2 folder."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.backends import minilm_numpy
from m2hri_edge.backends.minilm_numpy import NumpyMiniLMEmbedder
from m2hri_edge.backends.minilm_trunk import Trunk

TEXTS = ["hello", "Which of you knows the way to the station?", "ok " * 80, "Ça va? Très bien, merci."]


def _overlay(path: Path, layers: tuple[int, ...]) -> dict[str, np.ndarray]:
    """The feed-forward output weights of ``layers`` scaled: a fine-tuned top, as far as sharing goes."""
    from safetensors.numpy import load_file

    tensors = load_file(str(path / "model.safetensors"))
    out = {}
    for i in layers:
        name = next(k for k in tensors if k.endswith(f"encoder.layer.{i}.output.dense.weight"))
        out[name.removeprefix("bert.")] = tensors[name] * np.float32(1.05)
    return out


@pytest.fixture(scope="module")
def pair(model_path: Path) -> tuple[NumpyMiniLMEmbedder, NumpyMiniLMEmbedder, NumpyMiniLMEmbedder]:
    """(base, its branch, the same overlay loaded on its own)."""
    overlay = _overlay(model_path, (4, 5))
    base = NumpyMiniLMEmbedder(model_path)
    return base, base.branch(overlay, max_tokens=64), NumpyMiniLMEmbedder(model_path, overrides=overlay,
                                                                         max_tokens=64)


def test_a_branch_embeds_as_the_overlay_loaded_alone_one_text_at_a_time_and_in_batches(pair) -> None:
    base, branch, alone = pair
    for text in TEXTS:
        # alone: through the shared layers' outputs; the base first, so the branch reuses its pass
        base.embed([text])
        np.testing.assert_allclose(branch.embed([text]), alone.embed([text]), atol=1e-6)
    np.testing.assert_allclose(branch.embed(TEXTS), alone.embed(TEXTS), atol=1e-6)
    # and the base is still the base: the overlay changed its branch only
    fresh = NumpyMiniLMEmbedder(base.path)
    np.testing.assert_allclose(base.embed(TEXTS), fresh.embed(TEXTS), atol=1e-6)
    assert not np.allclose(branch.embed(TEXTS[:1]), base.embed(TEXTS[:1]), atol=1e-3)


def test_the_branch_holds_the_unchanged_layers_once(pair) -> None:
    base, branch, _ = pair
    assert base._trunk is branch._trunk is not None and base._trunk.depth == 4
    assert branch._bert.word is base._bert.word
    assert all(branch._bert.layers[i] is base._bert.layers[i] for i in range(4))
    assert all(branch._bert.layers[i] is not base._bert.layers[i] for i in (4, 5))


def test_an_overlay_of_the_lowest_layer_shares_nothing_and_embeds_as_loaded_alone(model_path: Path) -> None:
    overlay = _overlay(model_path, (0,))
    base = NumpyMiniLMEmbedder(model_path)
    branch = base.branch(overlay)
    assert base._trunk is None and branch._trunk is None
    np.testing.assert_allclose(branch.embed(TEXTS),
                               NumpyMiniLMEmbedder(model_path, overrides=overlay).embed(TEXTS), atol=1e-6)


def test_a_text_both_embed_at_once_goes_through_the_shared_layers_once(model_path: Path, monkeypatch) -> None:
    base = NumpyMiniLMEmbedder(model_path)
    branch = base.branch(_overlay(model_path, (3, 4, 5)))
    calls = []
    layer = minilm_numpy._layer
    monkeypatch.setattr(minilm_numpy, "_layer", lambda *a: calls.append(1) or layer(*a))
    text = "Could one of you remind me what we said about the museum?"
    start = threading.Barrier(2)

    def embed(encoder: NumpyMiniLMEmbedder) -> None:
        start.wait()
        encoder.embed([text])

    threads = [threading.Thread(target=embed, args=(e,)) for e in (base, branch)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 3 + 3 + 3  # the shared three once, then each encoder's own three
    calls.clear()
    base.embed([text, "and a second text"])  # a batch is computed whole, as before
    assert len(calls) == 6


def test_a_text_being_computed_is_waited_for_and_a_failed_pass_is_not_kept() -> None:
    trunk = Trunk(depth=2)
    ids = np.array([[101, 7592, 102]])
    computed = []

    def slow() -> np.ndarray:
        computed.append(1)
        time.sleep(0.2)
        return np.ones((3, 4), np.float32)

    results: list[np.ndarray] = []
    threads = [threading.Thread(target=lambda: results.append(trunk.hidden(ids, slow))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(computed) == 1 and results[0] is results[1] and not results[0].flags.writeable

    other = np.array([[101, 2000, 102]])

    def broken() -> np.ndarray:
        raise RuntimeError("out of memory")

    with pytest.raises(RuntimeError, match="out of memory"):
        trunk.hidden(other, broken)
    assert trunk.hidden(other, slow).shape == (3, 4)  # computed again, not the failure remembered
    assert len(computed) == 2


def test_only_the_most_recent_texts_are_kept() -> None:
    trunk = Trunk(depth=1, size=2)
    for token in (1, 2, 3):
        trunk.hidden(np.array([[token]]), lambda: np.zeros((1, 2), np.float32))
    assert len(trunk._outputs) == 2


def test_a_pass_waited_for_that_fails_is_computed_by_the_waiter() -> None:
    trunk = Trunk(depth=1)
    ids = np.array([[5, 6]])

    def failing() -> np.ndarray:
        time.sleep(0.2)
        raise MemoryError("the other encoder ran out of memory")

    def owner() -> None:
        with pytest.raises(MemoryError):
            trunk.hidden(ids, failing)

    first = threading.Thread(target=owner)
    first.start()
    time.sleep(0.05)  # the first call owns the pass by now
    assert trunk.hidden(ids, lambda: np.full((2, 3), 7, np.float32))[0, 0] == 7
    first.join()
