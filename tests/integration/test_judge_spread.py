"""scripts/judge_spread.py: the spreads style+embed divides by, and that SPREAD is what it prints."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

import pytest

from m2hri_edge.study.evaluation import DataError, RatedBot
from m2hri_edge.study.judges import SPREAD, TRAITS, make_judge
from tests.conftest import load_script

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "eval" / "personality"


@pytest.fixture(scope="module")
def script():
    return load_script("judge_spread")


def _bot(trait: str, n: int, lines: list[str]) -> RatedBot:
    return RatedBot(f"c{trait}{n}", f"{trait}_{n}", trait, "high" if n % 2 else "low", tuple(lines), None)


def test_spread_is_the_population_sd_of_each_domain_s_bots(script):
    said = [["Okay."], ["Wow, hello everyone!!"], ["I love parties, see you all there!"]]
    bots = [_bot(t, n, lines) for t in TRAITS for n, lines in enumerate(said)]
    style = make_judge("style")
    got = script.spread(bots, style)
    for trait in TRAITS:
        expected = statistics.pstdev(style.score(lines)[trait] for lines in said)
        assert got[trait] == pytest.approx(expected, abs=1e-4), trait


def test_a_domain_with_one_bot_is_named(script):
    bots = [_bot(t, 0, ["Hi."]) for t in TRAITS] + [_bot(t, 1, ["Hello!"]) for t in "OCEA"]
    with pytest.raises(DataError, match="on N: need at least 2 bots of the domain, got 1"):
        script.spread(bots, make_judge("style"))


def test_a_missing_data_folder_is_an_error_message(script, tmp_path, capsys):
    assert script.main(["--data", str(tmp_path)]) == 2
    assert "conversations_inquiry.json not found" in capsys.readouterr().err


@pytest.mark.skipif(not (DATA / "conversations_inquiry.json").is_file(), reason=f"eval/personality not found at {DATA}")
def test_the_frozen_spread_is_what_the_dev_bots_give(script, capsys):
    assert script.main(["--data", str(DATA)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed.keys() == SPREAD.keys()
    for name, per_trait in SPREAD.items():
        for trait, value in per_trait.items():
            assert printed[name][trait] == pytest.approx(value, rel=2e-3), (name, trait)
