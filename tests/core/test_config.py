"""Config presets load; bad values name the file, the key and what is allowed."""

from __future__ import annotations

import pytest

from m2hri_edge.config import ConfigError, config_from_dict, load_config
from m2hri_edge.personality import validate_personality
from tests.helpers import REPO, two_agents

PRESETS = sorted((REPO / "configs").glob("*.toml"))
PRESETS = [p for p in PRESETS if p.name != "coordinator_weights.toml"]


def test_presets_exist():
    assert {p.name for p in PRESETS} >= {"twin-ci.toml", "workstation.toml", "nao-lab.toml"}


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.name)
def test_every_preset_loads_with_two_distinct_agents(path):
    cfg = load_config(path)
    assert len(cfg.agents) == 2
    assert cfg.agents[0].personality != cfg.agents[1].personality


@pytest.mark.parametrize(
    ("section", "values", "needle"),
    [
        ("llm", {"n_threads": 0}, "llm.n_threads: 0 is out of range"),
        ("llm", {"n_threads": True}, "llm.n_threads: expected an integer"),
        ("llm", {"backend": "gpt5"}, "llm.backend: 'gpt5' is not allowed; use one of 'llama_cpp'"),
        ("coordinator", {"tau": 1.5}, "coordinator.tau: 1.5 is out of range; allowed 0.0..1.0"),
        ("coordinator", {"tau": float("nan")}, "coordinator.tau: expected a finite number"),
        ("session", {"coordination": "vote"}, "session.coordination"),
        ("memory", {"colour": 3}, "memory: unknown key 'colour'; allowed keys are"),
    ],
)
def test_bad_value_names_file_key_and_rule(section, values, needle):
    with pytest.raises(ConfigError) as err:
        config_from_dict(two_agents(**{section: values}), "configs/x.toml")
    assert str(err.value).startswith("configs/x.toml: ")
    assert needle in str(err.value)


def test_unreadable_and_non_toml_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"[llm\nmodel = 1")
    with pytest.raises(ConfigError, match="bad.toml: not valid TOML"):
        load_config(bad)
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'name = "caf\xe9"')
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(latin)


def test_duplicate_agent_names_and_robots_rejected():
    data = two_agents()
    data["agents"][1]["name"] = "nova"
    with pytest.raises(ConfigError, match="names must be unique"):
        config_from_dict(data, "x")
    data = two_agents()
    data["agents"][1]["robot_id"] = "nao_a"
    with pytest.raises(ConfigError, match="robot_id values must be unique"):
        config_from_dict(data, "x")


BASE = {"openness": 3, "conscientiousness": 3, "extraversion": 3, "agreeableness": 3, "neuroticism": 3}


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"extraversion": 0}, "extraversion: 0 is out of range"),
        ({"extraversion": 6}, "extraversion: 6 is out of range"),
        ({"extraversion": 3.0}, "extraversion: expected an integer, got float"),
        ({"extraversion": 0.8}, "extraversion: expected an integer, got float"),
        ({"extraversion": True}, "extraversion: expected an integer, got bool"),
        ({"extraversion": "5"}, "extraversion: expected an integer, got str"),
        ({"humour": 4}, "unknown key 'humour'"),
    ],
)
def test_personality_rejects_bad_levels(change, needle):
    with pytest.raises(ConfigError, match=needle):
        validate_personality({**BASE, **change})
    data = two_agents()
    data["agents"][0]["personality"] = {**BASE, **change}
    with pytest.raises(ConfigError, match=r"agents\[0\]\.personality"):
        config_from_dict(data, "x")


def test_personality_missing_trait_and_no_rescaling():
    missing = dict(BASE)
    del missing["neuroticism"]
    with pytest.raises(ConfigError, match="neuroticism: missing"):
        validate_personality(missing)
    all_one = validate_personality(dict.fromkeys(BASE, 1))
    assert all_one.as_dict() == dict.fromkeys(BASE, 1)


def test_overrides_are_validated_too(tmp_path):
    path = REPO / "configs" / "twin-ci.toml"
    cfg = load_config(path, {"memory": {"long_term": True}})
    assert cfg.memory.long_term is True
    with pytest.raises(ConfigError, match="memory.long_term: expected true or false"):
        load_config(path, {"memory": {"long_term": "yes"}})
