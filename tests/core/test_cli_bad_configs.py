"""Malformed configs through the real ``m2hri run``: exit 2, the file and key named, no traceback.

Each case is a small mutation of a valid config (tests/core/cli_runs.py); issue 25 (D11) found 12 of 32
such configs ending in a traceback and one accepted silently.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from .cli_runs import DROP, REPO, base_config, base_scenario, mutated, run_cli, run_many, to_toml

BRIDGE = {"execution.executor": "bridge", "bridge.spawn_client": True}


def _cases(tmp: Path) -> list[tuple[str, dict | str | bytes, str]]:
    """(id, dotted changes or the file's whole text, what the message must name)."""
    a_file = tmp / "a-file"
    a_file.write_text("not a folder")
    garbage = tmp / "garbage.toml"
    garbage.write_text("[model]\ntau = 3\n")
    return [
        ("llm-model", {"llm.backend": "llama_cpp", "llm.model": "no-such-model"}, "llm.model"),
        ("llm-model-path", {"llm.backend": "llama_cpp", "llm.model": str(tmp / "none.gguf")}, "llm.model"),
        ("embed-model", {"embed.backend": "numpy", "embed.model": "nope"}, "embed.model"),
        ("room-zero", {"twin.room_m": [0.0, 6.0]}, "twin.room_m"),
        ("room-negative", {"twin.room_m": [6.0, -1.0]}, "twin.room_m"),
        ("room-one-size", {"twin.room_m": [6.0]}, "twin.room_m"),
        ("posture", {"twin.initial_posture": "Handstand"}, "twin.initial_posture"),
        ("pose-outside", {"agents.0.pose": [9.0, 0.0, 0.0]}, "agents[0].pose"),
        ("user-outside", {"twin.user_pose": [0.0, 10.0, 0.0]}, "twin.user_pose"),
        ("endpoint-bad", {**BRIDGE, "bridge.endpoint": "tcp://127.0.0.1:notaport"}, "bridge.endpoint"),
        ("endpoint-port", {**BRIDGE, "bridge.endpoint": "tcp://127.0.0.1:99999"}, "bridge.endpoint"),
        ("endpoint-remote", {**BRIDGE, "bridge.endpoint": "tcp://10.1.2.3:5757"}, "bridge.endpoint"),
        (
            "insecure-remote",
            {
                "execution.executor": "bridge",
                "bridge.spawn_client": False,
                "bridge.insecure": True,
                "bridge.endpoint": "tcp://10.1.2.3:5757",
            },
            "bridge.insecure",
        ),
        ("endpoints-entry", {"bridge.endpoints": {"nao_a": "udp://x"}}, "bridge.endpoints.nao_a"),
        ("data-dir-file", {"memory.long_term": True, "memory.data_dir": str(a_file)}, "memory.data_dir"),
        (
            "data-dir-under-file",
            {"memory.long_term": True, "memory.data_dir": str(a_file / "m")},
            "memory.data_dir",
        ),
        ("camera-twin", {"perception.camera": "twin"}, "perception.camera"),
        ("weights-missing", {"coordinator.weights_file": str(tmp / "none.toml")}, "coordinator.weights_file"),
        ("weights-garbage", {"coordinator.weights_file": str(garbage)}, "coordinator.weights_file"),
        ("replay-missing", {"llm.replay_file": str(tmp / "none.jsonl")}, "llm.replay_file"),
        ("keys-dir-file", {**BRIDGE, "bridge.keys_dir": str(a_file)}, "bridge.keys_dir"),
        ("state-dir-file", {**BRIDGE, "bridge.state_dir": str(a_file)}, "bridge.state_dir"),
        ("runs-dir-file", {"session.runs_dir": str(a_file)}, "session.runs_dir"),
        ("n-ctx", {"llm.n_ctx": 10}, "llm.n_ctx"),
        ("temperature-text", {"llm.temperature": "hot"}, "llm.temperature"),
        ("coordination", {"session.coordination": "random"}, "session.coordination"),
        ("executor", {"execution.executor": "robot"}, "execution.executor"),
        ("unknown-key", {"llm.modle": "x"}, "modle"),
        ("unknown-section", {"llmm.model": "x"}, "llmm"),
        ("trait-range", {"agents.0.personality.openness": 7}, "agents[0].personality.openness"),
        ("trait-missing", {"agents.1.personality.neuroticism": DROP}, "agents[1].personality.neuroticism"),
        ("robot-id-empty", {"agents.0.robot_id": ""}, "agents[0].robot_id"),
        ("names-twice", {"agents.1.name": "Nova"}, "agents"),
        ("openai-url", {"llm.backend": "openai_http"}, "llm.url"),
        ("top-k", {"memory.top_k": 0}, "memory.top_k"),
        ("bool-as-int", {"bridge.timeout_ms": True}, "bridge.timeout_ms"),
        ("long-term-text", {"memory.long_term": "yes"}, "memory.long_term"),
        ("users-text", {"perception.users": "Alice"}, "perception.users"),
        ("no-agents", {"agents": []}, "agents"),
        ("not-toml", "agents = [\n", "TOML"),
        ("not-utf8", b'[llm]\nmodel = "\xff\xfe"\n', "TOML"),
    ]


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bad-configs")
    scenario = tmp / "scenario.yaml"
    scenario.write_text(yaml.safe_dump(base_scenario()))
    cases, args = [], []
    for name, change, key in _cases(tmp):
        path = tmp / f"{name}.toml"
        if isinstance(change, bytes):
            path.write_bytes(change)
        else:
            path.write_text(change if isinstance(change, str) else to_toml(mutated(base_config(tmp), change)))
        cases.append((name, path, key))
        args.append(["--config", str(path), "--script", str(scenario), "--quiet"])
    return dict(zip([c[0] for c in cases], zip(cases, run_many(args), strict=True), strict=True))


def test_the_corpus_is_large_enough(corpus):
    assert len(corpus) >= 30


def test_the_base_config_runs(tmp_path):
    config = tmp_path / "base.toml"
    config.write_text(to_toml(base_config(tmp_path)))
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(base_scenario()))
    done = run_cli("--config", str(config), "--script", str(scenario), "--quiet")
    assert done.returncode == 0, done.stderr
    assert "expected responders matched in" in done.stderr and "transcript:" in done.stderr


def _ids():
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        return [c[0] for c in _cases(Path(tmp))]


@pytest.mark.parametrize("name", _ids())
def test_a_bad_config_is_one_clear_error(corpus, name):
    (_, path, key), done = corpus[name]
    assert done.returncode == 2, (done.returncode, done.stderr[-2000:])
    assert "Traceback" not in done.stderr, done.stderr[-2000:]
    assert str(path) in done.stderr and key in done.stderr, done.stderr
    assert not done.stdout.strip(), done.stdout  # nothing ran


def test_a_missing_config_file(tmp_path):
    done = run_cli("--config", str(tmp_path / "none.toml"))
    assert done.returncode == 2 and "none.toml" in done.stderr and "Traceback" not in done.stderr


def test_no_model_loads_before_the_error(tmp_path):
    """The model name is checked first: a bad one fails in well under the time a model takes to load."""
    config = tmp_path / "c.toml"
    config.write_text(to_toml(mutated(base_config(tmp_path), {"llm.backend": "llama_cpp", "llm.model": "x"})))
    done = run_cli("--config", str(config))
    assert done.returncode == 2 and "loading models" not in done.stderr, done.stderr


def test_repo_presets_still_load():
    from m2hri_edge.config import load_config

    for preset in sorted((REPO / "configs").glob("*.toml")):
        if preset.name != "coordinator_weights.toml":
            load_config(preset)


def test_a_non_loopback_endpoint_for_a_spawned_nao_client_blames_the_endpoint(tmp_path, corpus):
    """The error used to say ``bridge.insecure = true is only allowed on loopback`` with insecure false."""
    from m2hri_edge.bridge.local import spawn_local_client
    from m2hri_edge.config import config_from_dict
    from m2hri_wire.security import SecurityError

    assert "insecure" not in corpus["endpoint-remote"][1].stderr
    cfg = config_from_dict(mutated(base_config(tmp_path), {"bridge.endpoint": "tcp://10.1.2.3:5757"}), "t")
    with pytest.raises(SecurityError) as caught:
        spawn_local_client(cfg)
    assert "bridge.endpoint" in str(caught.value) and "spawn_client" in str(caught.value)
    assert "insecure" not in str(caught.value)


def test_a_missing_audio_file_and_an_uninstalled_recognizer(tmp_path):
    config = tmp_path / "c.toml"
    config.write_text(to_toml(mutated(base_config(tmp_path), {"perception.asr_model": "no-such-asr"})))
    done = run_cli("--config", str(config), "--audio-file", str(tmp_path / "none.wav"))
    assert done.returncode == 2 and "--audio-file" in done.stderr and "none.wav" in done.stderr, done.stderr
    wav = tmp_path / "a.wav"
    wav.write_bytes(b"RIFF")
    done = run_cli("--config", str(config), "--audio-file", str(wav))
    assert done.returncode == 2 and "perception.asr_model" in done.stderr and "Traceback" not in done.stderr


def test_bench_loop_reports_a_bad_config_without_a_traceback(tmp_path):
    import os
    import subprocess
    import sys

    config = tmp_path / "c.toml"
    config.write_text(to_toml(mutated(base_config(tmp_path), {"twin.room_m": [0.0, 1.0]})))
    done = subprocess.run([sys.executable, "-m", "m2hri_edge.cli", "bench", "loop", "--config", str(config)],
                          capture_output=True, text=True, timeout=60, cwd=REPO,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 2 and "twin.room_m" in done.stderr and "Traceback" not in done.stderr, (
        done.stderr
    )
