"""The study blocks: the traits as the paper specifies, deterministic variations, clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from m2hri_edge.config import TRAITS
from m2hri_edge.study.blocks import (
    BLOCK_NAMES,
    BLOCKS_DIR,
    PERSONALITY_BLOCKS,
    BlockError,
    load_block,
    load_blocks,
)
from m2hri_edge.study.cli import register  # noqa: F401  (the command module imports without the model stack)

AGENTS = ("Nova", "Orion")


@pytest.mark.parametrize("name", PERSONALITY_BLOCKS)
def test_personality_block_sets_one_robot_high_and_one_low_on_its_trait(name: str) -> None:
    block = load_block(name)
    assert block.kind == "personality" and block.trait == name
    highs = []
    for v in block.variations(6, seed=3, agents=AGENTS):
        high, low = v.expected["high"], v.expected["low"]
        assert {high, low} == set(AGENTS)
        assert v.personalities[high][name] == 5 and v.personalities[low][name] == 1
        for trait in TRAITS:
            if trait != name:
                assert v.personalities[high][trait] == v.personalities[low][trait] == 3
        # every turn names both robots, so both answer and the judges have lines from each
        assert all(t.addressed == AGENTS and "Nova" in t.say and "Orion" in t.say for t in v.sessions[0])
        highs.append(high)
    assert highs.count("Nova") == highs.count("Orion") == 3  # counterbalanced


def test_control_block_has_equal_robots_and_a_balanced_nominal_label() -> None:
    variations = load_block("control").variations(4, agents=AGENTS)
    for v in variations:
        assert v.expected["control"] and v.expected["trait"] is None
        assert all(level == 3 for p in v.personalities.values() for level in p.values())
    assert [v.expected["high"] for v in variations] == ["Nova", "Orion", "Nova", "Orion"]


def test_memory_block_states_then_asks_each_preference_in_a_second_session() -> None:
    variations = load_block("memory").variations(20, seed=0)
    assert len({v.user_id for v in variations}) > 10 and len({v.sessions for v in variations}) == 20
    for v in variations:
        first, second = v.sessions
        prefs = v.expected["preferences"]
        assert [p["category"] for p in prefs][:3] == ["colour", "food", "activity"] and len(prefs) == 4
        assert first[0].say.startswith(f"Hi, I'm {v.user_id.capitalize()}.")
        for p, said in zip(prefs, first, strict=True):
            assert p["value"].lower() in said.say.lower()
        assert sorted(t.recall for t in second) == sorted(tuple(p["forms"]) for p in prefs)
        # the questions never give the answer away
        assert not any(f.lower() in t.say.lower() for t in second for f in t.recall)
        assert v.personalities == {}  # identical personalities (the config's) in both conditions


def test_trait_blocks_run_with_and_without_persona_guidance_and_the_control_block_once() -> None:
    both = {
        "guided": {"planner": {"persona_guidance": 1.0}},
        "unguided": {"planner": {"persona_guidance": 0.0}},
    }
    for name in ("conscientiousness", "extraversion", "agreeableness", "neuroticism"):
        assert dict(load_block(name).conditions) == both, name
    # openness also runs at twice the guide, where its voices part (docs/BENCHMARKS.md, Study)
    assert dict(load_block("openness").conditions) == {
        **both,
        "guided2": {"planner": {"persona_guidance": 2.0}},
    }
    # equal robots have no opposite to be guided away from: one condition
    assert list(load_block("control").conditions) == ["default"]


def test_memory_block_conditions_switch_long_term_memory_only() -> None:
    block = load_block("memory")
    assert dict(block.conditions) == {
        "memory_on": {"memory": {"long_term": True}},
        "memory_off": {"memory": {"long_term": False}},
    }


def test_coordination_block_names_single_robots_and_has_implicit_turns() -> None:
    block = load_block("coordination")
    assert set(block.conditions) == {"coordinated", "uncoordinated"}
    assert block.conditions["uncoordinated"] == {"session": {"coordination": "none"}}
    named = {"Nova": 0, "Orion": 0}
    for v in block.variations(10, agents=AGENTS):
        turns = v.sessions[0]
        implicit = [t for t in turns if t.addressed is None]
        assert implicit and not any(a in t.say for t in implicit for a in AGENTS)
        for t in turns:
            if t.addressed:
                (robot,) = t.addressed
                assert robot in t.say
                named[robot] += 1
    assert min(named.values()) >= 0.3 * sum(named.values())


@pytest.mark.parametrize("name", BLOCK_NAMES)
def test_variations_are_deterministic_from_the_seed(name: str) -> None:
    block = load_block(name)
    assert block.variations(5, seed=7) == load_block(name).variations(5, seed=7)
    assert block.variations(5, seed=7) != block.variations(5, seed=8)
    assert (
        block.variations(3, seed=7) == block.variations(5, seed=7)[:3]
    )  # more variations extend, never reshuffle


def test_unknown_block_lists_the_valid_ones() -> None:
    with pytest.raises(BlockError) as err:
        load_block("opennes")
    for name in BLOCK_NAMES:
        assert name in str(err.value)


def test_study_command_rejects_an_unknown_block(capsys: pytest.CaptureFixture[str]) -> None:
    from m2hri_edge.cli import main

    assert main(["study", "run", "--block", "memroy", "--out", "/nonexistent/never-written"]) == 2
    err = capsys.readouterr().err
    assert "unknown block 'memroy'" in err and "coordination" in err and "memory" in err
    assert (
        main(["study", "run", "--block", "/nonexistent/mine.yaml", "--out", "/nonexistent/never-written"])
        == 2
    )
    assert "no block file /nonexistent/mine.yaml" in capsys.readouterr().err


def test_bad_block_files_name_the_file_and_key(tmp_path: Path) -> None:
    (tmp_path / "x.yaml").write_text(
        "name: x\nkind: personality\ntrait: opennness\npools: {name: [A]}\nturns: [[hi]]\n"
    )
    with pytest.raises(BlockError, match=r"x\.yaml: trait: 'opennness' is not a Big Five trait"):
        load_block("x", tmp_path)
    (tmp_path / "y.yaml").write_text(
        "name: y\nkind: personality\ntrait: null\npools: {name: [A]}\nturns: [['{a} {missing}']]\n"
    )
    with pytest.raises(BlockError, match=r"y\.yaml: template .* uses \{missing\}"):
        load_block("y", tmp_path).variations(1)
    (tmp_path / "z.yaml").write_text("name: z\nkind: dance\n")
    with pytest.raises(BlockError, match="kind: 'dance' is not allowed"):
        load_block("z", tmp_path)


def test_a_block_file_path_loads_that_file_and_a_missing_one_is_named(tmp_path: Path) -> None:
    ours = BLOCKS_DIR / "openness.yaml"
    mine = tmp_path / "openness-g3.yaml"
    mine.write_text(
        ours.read_text().replace("  unguided:", "  guided3: {planner: {persona_guidance: 3.0}}\n  unguided:")
    )
    block = load_block(str(mine))
    assert block.path == mine and block.name == "openness"  # the file's own name: run folders stay comparable
    assert block.conditions["guided3"] == {"planner": {"persona_guidance": 3.0}}
    assert block.variations(3, seed=1) == load_block("openness").variations(3, seed=1)
    with pytest.raises(BlockError, match=r"no block file .*nothere\.yaml"):
        load_block(str(tmp_path / "nothere.yaml"))


def test_turn_limit_keeps_only_questions_about_stated_preferences() -> None:
    v = load_block("memory").variations(3)[2].truncated(1)
    assert len(v.sessions[0]) == 1 and len(v.sessions[1]) == 1
    assert v.sessions[1][0].recall == tuple(v.expected["preferences"][0]["forms"])
    assert len(v.expected["preferences"]) == 1


def test_every_block_file_loads() -> None:
    assert set(load_blocks()) == set(BLOCK_NAMES)
