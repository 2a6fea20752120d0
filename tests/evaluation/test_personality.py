"""``m2hri eval personality`` on a slice of the real eval/personality data (skips without it)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from m2hri_edge.cli import main
from m2hri_edge.evaluation.personality import (
    DEFAULT_JUDGES,
    HUMAN_AUC_README,
    load_human_ratings,
    load_rated_bots,
)
from m2hri_edge.study.judge_base import TRAITS
from m2hri_edge.study.judges import PREREGISTERED, make_judge

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "eval" / "personality"
needs_data = pytest.mark.skipif(not (DATA / "conversations_inquiry.json").is_file(),
                                reason=f"eval/personality data not found at {DATA}")


@needs_data
def test_limit_slice_covers_every_trait_and_level():
    bots = load_rated_bots(DATA, limit=10)
    assert sorted((b.trait, b.level) for b in bots) == sorted(
        (t, lv) for t in TRAITS for lv in ("high", "low")
    )
    assert all(b.lines and b.human is not None for b in bots)


@needs_data
def test_human_keying_reproduces_the_readme_auc():
    # reverse-keying wrong gives A .78 and O .46 on these raters; the README's figures come from a
    # larger split of the same data, so agreement is close, not exact
    from m2hri_edge.evaluation.personality import human_auc

    ours = human_auc(load_human_ratings(DATA / "human_ratings_inquiry.csv"))
    for trait, theirs in HUMAN_AUC_README.items():
        assert ours[trait] == pytest.approx(theirs, abs=0.07), trait


@needs_data
def test_eval_command_on_a_slice(tmp_path, capsys):
    out, cache = tmp_path / "figures.json", tmp_path / "cache.jsonl"
    argv = ["eval", "personality", "--data", str(DATA), "--limit", "10", "--quiet", "--json", str(out),
            "--cache", str(cache)]
    assert main(argv) == 0
    figures = json.loads(out.read_text())
    assert figures["bots"] == 10
    assert set(figures["judges"]) == set(DEFAULT_JUDGES)
    for name in DEFAULT_JUDGES:
        for trait in TRAITS:
            entry = figures["judges"][name][trait]
            assert (entry["n_high"], entry["n_low"], entry["n_rated"]) == (1, 1, 10)
            assert 0.0 <= entry["auc"] <= 1.0
        assert len(figures["scores"][name]) == 10
    assert set(figures["suggested_preregistration"]) == set(TRAITS)
    assert "human" in capsys.readouterr().out
    assert len(cache.read_text().splitlines()) == 10 * len(DEFAULT_JUDGES)

    # a second run reuses every cached bot and gives the same figures
    assert main(argv) == 0
    again = json.loads(out.read_text())
    assert all(t["bots_judged"] == 0 for t in again["timing"].values())
    assert again["judges"] == figures["judges"]


@needs_data
def test_preregistered_openness_reader_reproduces_its_dev_auc():
    # the figure O's amended preregistration rests on (judges.PREREGISTERED's comment): style+embed
    # .93 against style .90 on the 20 prompted-openness bots
    from m2hri_edge.study.stats import auc

    bots = [bot for bot in load_rated_bots(DATA) if bot.trait == "O"]
    judge_name, feature = PREREGISTERED["O"]
    found = {}
    for name in (judge_name, "style"):
        judge = make_judge(name)
        scores = {
            lv: [judge.features(b.lines)[feature] for b in bots if b.level == lv] for lv in ("high", "low")
        }
        found[name] = auc(scores["high"], scores["low"])
    assert found == {judge_name: pytest.approx(0.93, abs=0.005), "style": pytest.approx(0.90, abs=0.005)}


@needs_data
def test_eval_command_names_bad_judges(capsys):
    assert main(["eval", "personality", "--data", str(DATA), "--judges", "vader,liwc"]) == 2
    err = capsys.readouterr().err
    assert "liwc" in err and "llm-bfi" in err and "empath" in err


def test_eval_command_names_a_missing_data_file(tmp_path, capsys):
    assert main(["eval", "personality", "--data", str(tmp_path)]) == 2
    assert "holds none of conversations_inquiry.json" in capsys.readouterr().err


def test_bad_ratings_header_is_named(tmp_path):
    from m2hri_edge.evaluation.personality import DataError

    path = tmp_path / "human_ratings_inquiry.csv"
    path.write_text("Tag,Domain,Level,Is quiet.\nAGR_high_0,AGR,high,3\n")
    with pytest.raises(DataError, match="should be the BFI-XS item 'Tends to be quiet.'"):
        load_human_ratings(path)


def test_cache_survives_a_torn_last_line(tmp_path, capsys):
    from m2hri_edge.evaluation.personality import FeatureCache

    path = tmp_path / "cache.jsonl"
    FeatureCache(path).put("style", "c1", {"E": 1.5})
    with path.open("a") as f:
        f.write('{"judge": "style", "conversation_id": "c2", "feat')  # killed mid-write
    cache = FeatureCache(path)
    assert cache.get("style", "c1") == {"E": 1.5}
    assert cache.get("style", "c2") is None
    assert "cache.jsonl:2: unreadable cache line" in capsys.readouterr().err
    cache.put("style", "c2", {"E": 2.0})
    assert FeatureCache(path).get("style", "c2") == {"E": 2.0}
