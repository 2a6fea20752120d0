"""Malformed scenarios through the real ``m2hri run``: exit 2, the file and entry named, no traceback.

Each case is a small mutation of a valid scenario; issue 25 (D11) found three of them ending in a
traceback, two misread silently (``recall: teal`` as four letters, a ``checks:`` list ignored) and a
non-UTF-8 file whose error did not name it.
"""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from m2hri_edge.scenario import load_scenario

from .cli_runs import base_config, base_scenario, run_many, to_toml

T0 = "sessions[0].turns[0]"


def _turn(**changes):
    data = base_scenario()
    data["sessions"][0]["turns"][0].update(changes)
    return data


def _top(**changes):
    data = base_scenario()
    data.update(changes)
    return data


def _session(**changes):
    data = base_scenario()
    data["sessions"][0].update(changes)
    return data


def _cases() -> list[tuple[str, object, str]]:
    """(id, the scenario as data or raw text/bytes, what the message must name)."""
    study = {"name": "x", "kind": "trait", "conditions": {"a": {}}}
    return [
        ("audio-number", _turn(audio=123), f"{T0}.audio"),
        ("audio-empty", _turn(audio=""), f"{T0}.audio"),
        ("audio-missing", _turn(audio="none.wav"), f"{T0}.audio"),
        ("images-text", _turn(images="x"), f"{T0}.images"),
        ("images-list", _turn(images=["a.png"]), f"{T0}.images"),
        ("image-missing", _turn(images={"Nova": "none.png"}), f"{T0}.images.Nova"),
        ("image-number", _turn(images={"Nova": 5}), f"{T0}.images.Nova"),
        ("image-agent", _turn(images={"Echo": "none.png"}), "Echo"),
        ("recall-text", _turn(checks={"recall": "teal"}), f"{T0}.checks.recall"),
        ("checks-list", _turn(checks=["recall"]), f"{T0}.checks"),
        ("checks-key", _turn(checks={"recal": ["teal"]}), "recal"),
        ("say-number", _turn(say=5), f"{T0}.say"),
        ("say-empty", _turn(say=""), T0),
        ("addressed-text", _turn(addressed="Nova"), f"{T0}.addressed"),
        ("expect-unknown", _turn(expect=["Nvoa"]), f"{T0}.expect"),
        ("addressed-unknown", _turn(addressed=["Echo"]), f"{T0}.addressed"),
        ("turn-key", _turn(sya="hi"), "sya"),
        ("turn-number", {"sessions": [{"user_id": "bob", "turns": [42]}]}, T0),
        ("turns-empty", _session(turns=[]), "sessions[0].turns"),
        ("session-key", _session(turn=[]), "turn"),
        ("user-empty", _session(user_id=""), "sessions[0].user_id"),
        ("user-number", _session(user_id=5), "sessions[0].user_id"),
        ("sessions-text", _top(sessions="x"), "sessions"),
        ("both", _top(turns=["hi"]), "turns or sessions"),
        ("top-key", _top(sesions=[]), "sesions"),
        ("name-list", _top(name=[1]), "name"),
        ("description-map", _top(description={"a": 1}), "description"),
        ("overrides-list", _top(config_overrides=[1]), "config_overrides"),
        ("overrides-value", _top(config_overrides={"llm": 3}), "config_overrides"),
        ("override-bad-value", _top(config_overrides={"llm": {"n_ctx": 1}}), "llm.n_ctx"),
        ("override-unknown", _top(config_overrides={"llmm": {"a": 1}}), "llmm"),
        ("study-block", study, "study"),
        ("a-list", "- say: hi\n", "expected a mapping"),
        ("empty", "", "expected a mapping"),
        ("not-yaml", "sessions: [\n", "not valid YAML"),
        ("not-utf8", b"name: caf\xe9\nturns: [hi]\n", "UTF-8"),
    ]


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bad-scenarios")
    config = tmp / "config.toml"
    config.write_text(to_toml(base_config(tmp)))
    paths, args = {}, []
    for name, content, _ in _cases():
        path = tmp / f"{name}.yaml"
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content if isinstance(content, str) else yaml.safe_dump(content))
        paths[name] = path
        args.append(["--config", str(config), "--script", str(path), "--quiet"])
    return {name: (paths[name], done) for name, done in zip(paths, run_many(args), strict=True)}


def test_the_corpus_is_large_enough():
    assert len(_cases()) >= 30


@pytest.mark.parametrize("name, key", [(c[0], c[2]) for c in _cases()])
def test_a_bad_scenario_is_one_clear_error(corpus, name, key):
    path, done = corpus[name]
    assert done.returncode == 2, (done.returncode, done.stderr[-2000:])
    assert "Traceback" not in done.stderr, done.stderr[-2000:]
    assert str(path) in done.stderr and key in done.stderr, done.stderr
    assert not done.stdout.strip(), done.stdout


def test_recall_words_and_files_are_read_as_written(tmp_path):
    (tmp_path / "a.wav").write_bytes(b"RIFF")
    (tmp_path / "face.png").write_bytes(b"\x89PNG")
    data = copy.deepcopy(_turn(checks={"recall": ["teal", 42]}, audio="a.wav", images={"Nova": "face.png"}))
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    turn = load_scenario(path, {"Nova", "Orion"}).sessions[0].turns[0]
    assert turn.recall == ("teal", "42")
    assert turn.audio == tmp_path / "a.wav" and turn.images == {"Nova": tmp_path / "face.png"}


def test_the_repo_scenarios_still_load():
    repo = Path(__file__).resolve().parents[2]
    for path in [
        *(repo / "scenarios").glob("*.yaml"),
        *(repo / "tests" / "fixtures" / "scenarios").glob("*.yaml"),
    ]:
        load_scenario(path, {"Nova", "Orion"})
