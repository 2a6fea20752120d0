"""The numpy MiniLM embedder against sentence-transformers on the real all-MiniLM-L6-v2 folder.

What matters to a user: the vectors are the ones sentence-transformers gives (so memory stores built with
either backend open with the other), torch is never imported, and a broken model folder says which file is
missing. ``test_the_numpy_backend_needs_far_less_memory_and_reports_both_speeds`` checks the peak RSS and
prints latency and throughput of both (run with ``-s`` to see them); it asserts nothing about speed.
"""

from __future__ import annotations

import json
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from m2hri_edge.backends.base import BackendError, Embedder
from m2hri_edge.backends.minilm_numpy import NumpyMiniLMEmbedder
from m2hri_edge.config import ConfigError, EmbedConfig, build_section

REPO = Path(__file__).resolve().parents[2]
MODEL = "all-minilm-l6-v2"

_LONG_WORDS = (
    "The robots took turns answering the visitor, who asked about the museum, the weather, "
    "the history of the building and the best place to eat nearby. "
)
SENTENCES = [
    "hello",
    "",
    "   ",
    "Hi!",
    "What should we have for dinner tonight?",
    "My favourite colour is teal.",
    "I have two cats called Pixel and Byte.",
    "Sushi is my favourite food, I could eat it every day.",
    "The weather has been rainy all week.",
    "Nova, can you wave at Maya?",
    "WHY IS EVERYTHING IN CAPITALS",
    "mixed CaSe WoRdS and numbers 3.14159 and 42",
    "Café, naïve, façade, São Paulo, Zürich, Ærøskøbing",
    "Привет, как дела? Меня зовут Лео.",
    "日本語のテキストと中文文本混合在一起",
    "Emoji test 🤖👋🎉 with robots",
    "مرحبا، كيف حالك؟",
    "tabs\tand\nnewlines\r\nin the middle",
    "control\x00characters\x07removed?",
    "!!! ??? ... ---",
    "https://example.org/path?query=1&x=2 and an e-mail: maya@example.org",
    "def f(x): return x ** 2  # some code",
    "I went to the dentist on Monday and it was fine, but my brother is moving to Berlin next month.",
    "supercalifragilisticexpialidocious antidisestablishmentarianism pneumonoultramicroscopic",
    "a " * 120,
    "word " * 300,
    _LONG_WORDS * 12,
    "Zebra " + _LONG_WORDS * 9 + " the end",
    "Last summer we travelled to Portugal by train; it took two days, but the views were worth it.",
    "The quick brown fox jumps over the lazy dog.",
]


@pytest.fixture(scope="module")
def numpy_embedder(model_path: Path) -> NumpyMiniLMEmbedder:
    return NumpyMiniLMEmbedder(model_path)


@pytest.fixture(scope="module")
def st_embedder(model_path: Path) -> Any:
    pytest.importorskip("sentence_transformers")
    from m2hri_edge.backends.embeddings import SentenceTransformerEmbedder

    return SentenceTransformerEmbedder(model_path)


@pytest.mark.model
def test_vectors_match_sentence_transformers(numpy_embedder: NumpyMiniLMEmbedder, st_embedder: Any) -> None:
    ours = numpy_embedder.embed(SENTENCES)
    theirs = st_embedder.embed(SENTENCES)
    assert ours.dtype == np.float32 and ours.shape == theirs.shape == (len(SENTENCES), 384)
    cosine = (ours * theirs).sum(axis=1)
    worst = int(np.argmin(cosine))
    assert cosine.min() >= 0.9999, f"{SENTENCES[worst]!r}: cosine {cosine[worst]}"
    assert np.abs(ours - theirs).max() < 1e-5
    np.testing.assert_allclose(np.linalg.norm(ours, axis=1), 1.0, atol=1e-6)


@pytest.mark.model
def test_same_identity_as_sentence_transformers(
    numpy_embedder: NumpyMiniLMEmbedder, st_embedder: Any
) -> None:
    assert isinstance(numpy_embedder, Embedder)
    assert (numpy_embedder.model_id, numpy_embedder.dim) == (st_embedder.model_id, st_embedder.dim)


@pytest.mark.model
@pytest.mark.parametrize(
    ("writer", "reader"), [("st_embedder", "numpy_embedder"), ("numpy_embedder", "st_embedder")]
)
def test_a_store_built_with_one_backend_opens_and_searches_with_the_other(
    tmp_path: Path, request: pytest.FixtureRequest, writer: str, reader: str
) -> None:
    from m2hri_edge.config import MemoryConfig
    from m2hri_edge.memory import AgentMemory, MemoryRecord

    cfg = MemoryConfig(long_term=True, data_dir=str(tmp_path), fsync=False)
    texts = [*SENTENCES[5:12], *SENTENCES[22:24], SENTENCES[28]]
    recs = [MemoryRecord(id=f"e{i}", kind="episodic", user_id="maya", text=t) for i, t in enumerate(texts)]
    query = "What would I like to eat?"
    with AgentMemory(
        "Nova", cfg, embedder=request.getfixturevalue(writer), chat=None, session_id="s1"
    ) as mem:
        mem.ingest(recs)
        built = [h.id for h in mem.search(query, "maya", k=3, mode="dense")]
    with AgentMemory(
        "Nova", cfg, embedder=request.getfixturevalue(reader), chat=None, session_id="s2"
    ) as mem:
        assert len(mem.records("maya")) == len(texts)
        reopened = mem.search(query, "maya", k=3, mode="dense")
    assert reopened[0].text == "Sushi is my favourite food, I could eat it every day."
    assert [h.id for h in reopened] == built


@pytest.mark.model
def test_a_sentence_embeds_the_same_alone_and_padded_in_a_batch(numpy_embedder: NumpyMiniLMEmbedder) -> None:
    short = "Nova, can you wave at Maya?"
    alone = numpy_embedder.embed([short])[0]
    batch = numpy_embedder.embed([SENTENCES[-4], short, "word " * 300, SENTENCES[6]])
    np.testing.assert_allclose(batch[1], alone, atol=1e-6)
    np.testing.assert_allclose(batch[3], numpy_embedder.embed([SENTENCES[6]])[0], atol=1e-6)


@pytest.mark.model
def test_chunking_keeps_the_input_order(model_path: Path, numpy_embedder: NumpyMiniLMEmbedder) -> None:
    # 256 tokens per chunk: every long text gets its own chunk, short ones share one
    small_chunks = NumpyMiniLMEmbedder(model_path, max_batch_tokens=256)
    np.testing.assert_allclose(small_chunks.embed(SENTENCES), numpy_embedder.embed(SENTENCES), atol=1e-6)


@pytest.mark.model
def test_texts_are_cut_at_max_seq_length(numpy_embedder: NumpyMiniLMEmbedder) -> None:
    assert numpy_embedder.max_seq_length == 256
    head = "word " * 300
    a, b = numpy_embedder.embed([head + "apples and pears", head + "a completely different ending"])
    np.testing.assert_allclose(a, b, atol=1e-6)
    assert numpy_embedder.embed([]).shape == (0, 384)


@pytest.mark.model
def test_embedding_never_imports_torch(model_path: Path) -> None:
    code = (
        "import sys\n"
        "from m2hri_edge.backends.factory import make_embedder\n"
        "from m2hri_edge.config import EmbedConfig\n"
        f"emb = make_embedder(EmbedConfig(backend='numpy', model={str(model_path)!r}))\n"
        "assert emb.embed(['hello there', 'a longer sentence about robots']).shape == (2, 384)\n"
        "heavy = [m for m in ('torch', 'sentence_transformers', "
        "'transformers', 'scipy') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


# the files a model folder holds at its top level (1_Pooling/ aside)
_TOP_FILES = (
    "config.json",
    "modules.json",
    "sentence_bert_config.json",
    "tokenizer.json",
    "model.safetensors",
)


def _fake_folder(folder: Path, missing: str) -> Path:
    """A model folder with every file present (empty) except
    ``missing``: the check runs before any parsing."""
    for name in _TOP_FILES:
        if name != missing:
            (folder / name).write_text("")
    return folder


@pytest.mark.parametrize("missing", ["model.safetensors", "tokenizer.json", "config.json", "modules.json"])
def test_a_missing_file_is_named(tmp_path: Path, missing: str) -> None:
    with pytest.raises(BackendError, match=rf"{re.escape(str(tmp_path))} has no {re.escape(missing)}"):
        NumpyMiniLMEmbedder(_fake_folder(tmp_path, missing))


def test_a_missing_folder_is_named(tmp_path: Path) -> None:
    with pytest.raises(BackendError, match="embedding model folder not found: .*nowhere"):
        NumpyMiniLMEmbedder(tmp_path / "nowhere")


@pytest.mark.model
def test_a_missing_pooling_config_is_named(tmp_path: Path, model_path: Path) -> None:
    for name in _TOP_FILES:
        (tmp_path / name).symlink_to(model_path / name)
    with pytest.raises(BackendError, match=r"has no 1_Pooling/config\.json"):
        NumpyMiniLMEmbedder(tmp_path)


@pytest.mark.model
def test_a_dense_head_is_refused_rather_than_ignored(tmp_path: Path, model_path: Path) -> None:
    for name in (
        "config.json",
        "sentence_bert_config.json",
        "tokenizer.json",
        "model.safetensors",
        "1_Pooling",
    ):
        (tmp_path / name).symlink_to(model_path / name)
    modules = json.loads((model_path / "modules.json").read_text())
    modules.insert(
        2, {"idx": 2, "name": "2", "path": "2_Dense", "type": "sentence_transformers.models.Dense"}
    )
    (tmp_path / "modules.json").write_text(json.dumps(modules))
    with pytest.raises(BackendError, match="modules.json.*Dense"):
        NumpyMiniLMEmbedder(tmp_path)


def test_config_accepts_the_numpy_backend() -> None:
    assert build_section(EmbedConfig, {"backend": "numpy"}, "embed").backend == "numpy"
    with pytest.raises(ConfigError, match="embed.backend: 'onnx' is not allowed; use one of .*'numpy'"):
        build_section(EmbedConfig, {"backend": "onnx"}, "embed")


# ------------------------------------------------------------------------------------------------------
# measurements: printed, not asserted (timings on shared CI machines mean little)

_QUERY = "What should we have for dinner tonight?"
# Peak RSS of a fresh process. VmHWM, not getrusage's ru_maxrss: on Linux a child's ru_maxrss starts at
# the RSS of the parent it was forked from (here a pytest holding torch), so it reads ~1 GB for anything.
_RSS_CODE = (
    "import resource, sys\n"
    "def peak_kb():\n"
    "    try:\n"
    "        return next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM:'))\n"
    "    except OSError:\n"
    "        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
    "from m2hri_edge.backends.factory import make_embedder\n"
    "from m2hri_edge.config import EmbedConfig\n"
    "base = peak_kb()\n"
    "emb = make_embedder(EmbedConfig(backend=sys.argv[1], model=sys.argv[2]))\n"
    "emb.embed([sys.argv[3]] * 256)\n"
    "print(base, peak_kb())\n"
)


def _p50_ms(embedder: Any, repeats: int = 50) -> float:
    embedder.embed([_QUERY])
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        embedder.embed([_QUERY])
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1000.0


def _per_s(embedder: Any, batch: list[str]) -> float:
    embedder.embed(batch[:8])
    best = min(_timed(embedder, batch) for _ in range(3))
    return len(batch) / best


def _timed(embedder: Any, batch: list[str]) -> float:
    start = time.perf_counter()
    embedder.embed(batch)
    return time.perf_counter() - start


def _peak_rss_mb(backend: str, model_path: Path) -> tuple[float, float]:
    """(after imports, after loading and embedding 256 sentences) ru_maxrss of a fresh process, in MB."""
    args = [sys.executable, "-c", _RSS_CODE, backend, str(model_path), SENTENCES[22]]
    proc = subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=300, check=True)
    base_kb, peak_kb = proc.stdout.split()
    return int(base_kb) / 1024, int(peak_kb) / 1024


@pytest.mark.slow
@pytest.mark.model
def test_the_numpy_backend_needs_far_less_memory_and_reports_both_speeds(
    model_path: Path, numpy_embedder: NumpyMiniLMEmbedder, st_embedder: Any
) -> None:
    # the test sentences cycled (one in five runs past 256 tokens), and the ones of a conversational length
    mixed = [SENTENCES[i % len(SENTENCES)] for i in range(256)]
    chat = [s for s in SENTENCES if len(s) < 200]
    short = [chat[i % len(chat)] for i in range(256)]
    lines = [
        "",
        f"{'backend':<22} {'query p50 ms':>12} {'256 mixed /s':>13} "
        f"{'256 short /s':>13} {'RSS base MB':>12} {'RSS peak MB':>12}",
    ]
    peaks = {}
    for name, embedder in (("sentence_transformers", st_embedder), ("numpy", numpy_embedder)):
        base, peak = _peak_rss_mb(name, model_path)
        peaks[name] = peak
        lines.append(
            f"{name:<22} {_p50_ms(embedder):>12.2f} "
            f"{_per_s(embedder, mixed):>13.1f} {_per_s(embedder, short):>13.1f} "
            f"{base:>12.0f} {peak:>12.0f}"
        )
    print("\n".join(lines))
    # the point of the backend (issue 8's peak RSS): torch is not loaded; speed is printed, not asserted
    assert peaks["numpy"] < 0.6 * peaks["sentence_transformers"], peaks


@pytest.mark.parametrize(
    ("backend", "needed"), [("numpy", True), ("sentence_transformers", True), ("hash", False)]
)
def test_install_for_config_fetches_the_model_the_numpy_backend_reads(
    tmp_path: Path, backend: str, needed: bool
) -> None:
    from m2hri_edge.models import default_store, models_for_config

    personality = (
        "{ openness = 3, conscientiousness = 3, extraversion = 3, agreeableness = 3, neuroticism = 3 }"
    )
    config = tmp_path / "x.toml"
    config.write_text(
        f'[llm]\nbackend = "replay"\n[embed]\nbackend = "{backend}"\n'
        f'[[agents]]\nname = "Nao"\nrobot_id = "r1"\npersonality = {personality}\n',
        encoding="utf-8",
    )
    assert (MODEL in models_for_config(config, default_store().manifest)) is needed


def test_overlapping_embeds_keep_one_blas_thread_until_the_last_is_done_then_restore_it() -> None:
    threadpoolctl = pytest.importorskip("threadpoolctl")
    from m2hri_edge.backends import minilm_numpy

    controller = threadpoolctl.ThreadpoolController()
    if not controller.select(user_api="blas").lib_controllers:
        pytest.skip("numpy has no BLAS library threadpoolctl can set")

    def threads() -> set[int]:
        return {lib.num_threads for lib in threadpoolctl.ThreadpoolController().select(user_api="blas")
                .lib_controllers}

    with controller.limit(limits=2, user_api="blas"):
        shared = minilm_numpy._OneBlasThread()
        shared.__enter__()  # the embedder's encoder starts
        shared.__enter__()  # the addressee model's starts while it computes
        assert threads() == {1}
        shared.__exit__(None, None, None)
        assert threads() == {1}  # the first is done, the second still computes on one thread
        shared.__exit__(None, None, None)
        assert threads() == {2}  # the process's own setting is back
