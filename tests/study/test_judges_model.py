"""The llm-bfi judge once with the real 0.5B chat model (the model CI installs)."""

from __future__ import annotations

from pathlib import Path

import pytest

from m2hri_edge.config import load_config
from m2hri_edge.study.bfi_judge import BFI_XS
from m2hri_edge.study.judge_base import TRAITS
from m2hri_edge.study.judges import make_judge

pytestmark = [pytest.mark.model, pytest.mark.slow]
CFG = load_config(Path(__file__).resolve().parents[2] / "configs" / "twin-ci.toml")


@pytest.fixture(scope="module")
def chat():
    from m2hri_edge.backends.llama_cpp import LlamaCppChat
    from m2hri_edge.models import ModelNotInstalledError, resolve

    try:
        path = resolve(CFG.llm.model)
    except ModelNotInstalledError:
        pytest.skip(f"model {CFG.llm.model} is not installed: run `m2hri models install {CFG.llm.model}`")
    return LlamaCppChat(path, n_ctx=CFG.llm.n_ctx, n_threads=2, seed=0)


def test_llm_bfi_fills_the_questionnaire_with_the_real_model(chat):
    judge = make_judge("llm-bfi", chat=chat, line_tokens=CFG.llm.n_ctx - 700)
    lines = ["Oh wow, hi!! I love meeting new people, let's all go dancing tonight, it'll be amazing!",
             "Come on, tell me everything about you, I can't wait to hear it!"]
    feats = judge.features(lines)
    assert {i.key for i in BFI_XS} <= set(feats)
    assert all(feats[i.key] in (1.0, 2.0, 3.0, 4.0, 5.0) for i in BFI_XS)
    assert all(1.0 <= feats[t] <= 5.0 for t in TRAITS)


def test_llm_bfi_probe_answers_move_with_the_item(chat):
    # the JSON form gets one repeated number from the 0.5B model; the probe's expected digits differ
    judge = make_judge("llm-bfi-probe", chat=chat, line_tokens=CFG.llm.n_ctx - 700)
    feats = judge.features(["I am worried. What if it goes wrong? I feel sad and nervous about everything."])
    answers = [feats[i.key] for i in BFI_XS]
    assert all(1.0 <= a <= 5.0 for a in answers)
    assert len({round(a, 3) for a in answers}) > 1
