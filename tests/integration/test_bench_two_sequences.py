"""scripts/bench_two_sequences.py times one and two sequences on a real model."""

from __future__ import annotations

import pytest

from tests.conftest import load_script
from tests.integration.conftest import PLUMBING, _resolve


@pytest.fixture(scope="module")
def script():
    return load_script("bench_two_sequences")


def test_the_three_ways_are_timed(script, capsys):
    code = script.main(["--model", str(_resolve(PLUMBING)), "--prompt-tokens", "64", "--steps", "3", "--rounds", "1"])
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ") and "ms" not in line]
    assert code == 0
    assert [r.split(" | ")[0] for r in rows] == ["| one sequence", "| two sequences, two decodes",
                                                 "| two sequences, one decode"]
    assert rows[0].endswith("| 1.00x |")


def test_two_sequences_in_one_decode_give_each_its_own_logits(script):
    ctx = script.TwoSequences(_resolve(PLUMBING), n_ctx=256, n_threads=2)
    try:
        import numpy as np

        a = ctx.tokens("The capital of France is Paris, and the capital of Spain is", 12)
        b = ctx.tokens("My favourite colour is green, and my favourite food is sushi", 12)
        n_vocab = ctx.lib.llama_vocab_n_tokens(ctx.vocab)
        ctx.decode([(t, i, 0) for i, t in enumerate(a)])
        alone = np.ctypeslib.as_array(ctx.lib.llama_get_logits_ith(ctx.ctx, -1), shape=(n_vocab,)).copy()
        ctx.forget_after(0)
        ctx.decode([(t, i, 0) for i, t in enumerate(a[:-1])])
        ctx.decode([(t, i, 1) for i, t in enumerate(b[:-1])])
        ctx.decode([(a[-1], len(a) - 1, 0), (b[-1], len(b) - 1, 1)])
        first = np.ctypeslib.as_array(ctx.lib.llama_get_logits_ith(ctx.ctx, 0), shape=(n_vocab,))
        second = np.ctypeslib.as_array(ctx.lib.llama_get_logits_ith(ctx.ctx, 1), shape=(n_vocab,))
        assert np.argmax(first) == np.argmax(alone)
        assert np.allclose(first, alone, atol=0.05)
        assert not np.allclose(first, second, atol=0.05)
    finally:
        ctx.close()


def test_a_step_count_below_one_is_refused(script):
    with pytest.raises(SystemExit):
        script.main(["--steps", "0"])
