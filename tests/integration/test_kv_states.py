"""Evaluated system prompts kept on disk: a new process starts warm, and a bad file is never loaded."""

from __future__ import annotations

import pytest

from m2hri_edge.backends.base import Message

from .conftest import PLUMBING, _resolve

pytestmark = pytest.mark.model

SYSTEM = [Message("system", "You are Nova, a small humanoid robot. " * 30)]
ASK = [*SYSTEM, Message("user", "Say hello to Maya.")]


def _chat(tmp_path, **kw):
    from m2hri_edge.backends.llama_cpp import LlamaCppChat

    return LlamaCppChat(
        _resolve(PLUMBING), n_ctx=1024, n_threads=2, prompt_cache_mb=64, state_dir=tmp_path, **kw
    )


def _evaluated(chat, call) -> int:
    """How many prompt tokens llama.cpp evaluated during ``call`` (it reports at least 1)."""
    import llama_cpp

    ctx = chat._llm._ctx.ctx
    llama_cpp.llama_perf_context_reset(ctx)
    call()
    return int(llama_cpp.llama_perf_context(ctx).n_p_eval)


def test_a_new_process_reads_the_system_prompt_from_disk_and_answers_the_same(tmp_path):
    first = _chat(tmp_path)
    cold = _evaluated(first, lambda: first.warm(SYSTEM))
    files = list(tmp_path.glob("*.kv.npz"))
    assert cold > 150 and len(files) == 1
    expected = first.chat(ASK, max_tokens=12).text

    second = _chat(tmp_path)  # a new process, as far as llama.cpp is concerned
    assert _evaluated(second, lambda: second.warm(SYSTEM)) <= 1  # nothing evaluated
    answer = []
    evaluated = _evaluated(second, lambda: answer.append(second.chat(ASK, max_tokens=12).text))
    assert answer == [expected]  # the restored state is the state: greedy output is identical
    assert evaluated < cold / 4  # only the user's turn was evaluated


def test_a_corrupt_or_foreign_state_file_is_removed_and_recomputed(tmp_path):
    first = _chat(tmp_path)
    first.warm(SYSTEM)
    expected = first.chat(ASK, max_tokens=12).text
    (path,) = tmp_path.glob("*.kv.npz")
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte inside the state
    path.write_bytes(bytes(data))

    second = _chat(tmp_path)
    assert _evaluated(second, lambda: second.warm(SYSTEM)) > 150  # not loaded: evaluated again
    assert second.chat(ASK, max_tokens=12).text == expected
    assert len(list(tmp_path.glob("*.kv.npz"))) == 1  # and written anew

    # another context size is another key: nothing is shared across it
    other = _chat(tmp_path, n_batch=128)
    assert _evaluated(other, lambda: other.warm(SYSTEM)) > 150
    assert len(list(tmp_path.glob("*.kv.npz"))) == 2
