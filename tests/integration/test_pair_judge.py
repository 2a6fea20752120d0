"""scripts/pair_judge.py: the pairwise LLM judge, with a replayed model and with a real one."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from m2hri_edge.backends.base import BackendError
from m2hri_edge.backends.fakes import ReplayChat
from tests.conftest import load_script
from tests.integration.conftest import PLUMBING, _resolve
from tests.study.test_report import _personality_run

REPO = Path(__file__).resolve().parents[2]
DATA = REPO.parent / "shared" / "eval" / "personality"
OPEN = ["Imagine a city built on the backs of whales!", "What if music had colours?"]
PLAIN = ["I'd stick with what works.", "That sounds strange to me."]


@pytest.fixture(scope="module")
def script():
    return load_script("pair_judge")


def test_a_judge_that_only_prefers_a_position_says_one_half(script):
    always_first = ReplayChat(default="1", logprobs={"1": math.log(0.9), "2": math.log(0.1)})
    assert script.prefer(always_first, OPEN, PLAIN, "O") == pytest.approx(0.5)
    first, second = always_first.calls[0]["messages"][1].content, always_first.calls[1]["messages"][1].content
    assert first.index(OPEN[0]) < first.index(PLAIN[0]) and second.index(PLAIN[0]) < second.index(OPEN[0])
    assert "more original" in first and first.endswith("Answer with one digit: 1 or 2.")


class OpenFirst(ReplayChat):
    """A model that gives "1" 0.8 when the open lines come first, "2" 0.8 when they come second."""

    def chat(self, messages, **kwargs):
        result = super().chat(messages, **kwargs)
        text = messages[-1].content
        first = text.index(OPEN[0]) < text.index(PLAIN[0])
        return dataclasses.replace(result, first_token_logprobs={"1": math.log(0.8 if first else 0.2),
                                                                 "2": math.log(0.2 if first else 0.8)})


def test_the_judge_reads_which_speaker_the_model_picks(script):
    picks = OpenFirst(default="1")
    assert script.prefer(picks, OPEN, PLAIN, "O") == pytest.approx(0.8)
    assert script.prefer(picks, PLAIN, OPEN, "O") == pytest.approx(0.2)


def test_bad_input_is_named(script, capsys):
    with pytest.raises(ValueError, match="unknown trait 'X'"):
        script.prefer(ReplayChat(default="1", logprobs={"1": 0.0}), OPEN, PLAIN, "X")
    with pytest.raises(ValueError, match="at least one line"):
        script.prefer(ReplayChat(default="1"), [], PLAIN, "O")
    with pytest.raises(BackendError, match="neither 1 nor 2"):
        script.prefer(ReplayChat(default="yes", logprobs={"yes": 0.0}), OPEN, PLAIN, "O")
    assert script.main(["--trait", "O", "--runs", "/nonexistent/runs"]) == 2
    assert script.main(["--trait", "O", "--data", str(REPO / "docs"), "--model", "no-such-model"]) == 2
    assert "conversations_inquiry.json not found" in capsys.readouterr().err  # the data, before any model
    assert script.main(["--trait", "O", "--runs", str(REPO), "--config", "/nonexistent/config.toml"]) == 2
    assert script.main(["--trait", "O", "--runs", str(REPO), "--model", "no-such-model"]) == 2


def test_on_a_real_model_both_orders_sum_to_one_and_a_run_folder_is_measured(script, tmp_path):
    _resolve(PLUMBING)
    _personality_run(tmp_path, "openness", "v0", "Nova", [{"Nova": OPEN[:1], "Orion": PLAIN[:1]},
                                                            {"Nova": OPEN[1:], "Orion": PLAIN[1:]}], "openness")
    _personality_run(tmp_path, "openness", "v1", "Orion", [{"Nova": PLAIN, "Orion": OPEN}], "openness")
    pairs = script.run_pairs(tmp_path, "O", None)
    assert sorted((label, high, low) for label, high, low in pairs) == [
        ("default/v0", OPEN, PLAIN), ("default/v1", OPEN, PLAIN)]
    out = tmp_path / "pair.json"
    assert script.main(["--trait", "O", "--runs", str(tmp_path), "--model", PLUMBING,
                        "--config", str(REPO / "configs" / "twin-ci.toml"), "--json", str(out)]) == 0
    figures = json.loads(out.read_text())["runs"]
    assert figures["pairs"] == 2 and 0.0 < figures["mean_p_high"] < 1.0
    # the same real model, both ways round: the two readings are each other's complement
    from m2hri_edge.backends.factory import make_chat_backend
    from m2hri_edge.config import load_config

    cfg = load_config(REPO / "configs" / "twin-ci.toml")
    chat = make_chat_backend(dataclasses.replace(cfg.llm, model=PLUMBING))
    ab, ba = script.prefer(chat, OPEN, PLAIN, "O"), script.prefer(chat, PLAIN, OPEN, "O")
    assert 0.0 < ab < 1.0 and ab + ba == pytest.approx(1.0, abs=1e-6)


@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/eval/personality is absent")
def test_dev_pairs_are_every_high_and_low_bot_of_the_domain(script):
    pairs = script.dev_pairs(DATA, "O", None)
    assert len(pairs) == 100 and len({label for label, _, _ in pairs}) == 100
    assert all("OPE_high" in label.split(" vs ")[0] and "OPE_low" in label.split(" vs ")[1] for label, _, _ in pairs)
    assert script.dev_pairs(DATA, "O", 5) == pairs[:5]
