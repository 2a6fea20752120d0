"""``m2hri memory ...`` through the real argument parser, on stores written by AgentMemory."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from m2hri_edge.backends.fakes import HashEmbedder
from m2hri_edge.cli import main
from m2hri_edge.config import MemoryConfig
from m2hri_edge.memory import AgentMemory, MemoryRecord

CONFIG = """
[[agents]]
name = "Nova"
robot_id = "nao1"
personality = {{ openness = 3, conscientiousness = 3, extraversion = 3, agreeableness = 3, neuroticism = 3 }}

[embed]
backend = "hash"

[memory]
long_term = true
data_dir = "{data}"
"""


@pytest.fixture
def setup(tmp_path: Path) -> tuple[Path, Path]:
    data = tmp_path / "memory"
    cfg_file = tmp_path / "cfg.toml"
    cfg_file.write_text(CONFIG.format(data=data), encoding="utf-8")
    cfg = MemoryConfig(long_term=True, data_dir=str(data))
    with AgentMemory("Nova", cfg, embedder=HashEmbedder(), chat=None, session_id="s1") as mem:
        mem.ingest(
            [
                MemoryRecord(
                    id="f1", kind="semantic", user_id="alice", text="The user's favourite colour is teal"
                ),
                MemoryRecord(id="e1", kind="episodic", user_id="alice", text='alice said: "I love sushi"'),
                MemoryRecord(id="f2", kind="semantic", user_id="bob", text="The user plays the cello"),
            ]
        )
    return cfg_file, data


def test_show_lists_memories_of_one_user(
    setup: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    cfg, _ = setup
    assert main(["memory", "show", "--config", str(cfg), "--agent", "Nova", "--user", "alice"]) == 0
    out = capsys.readouterr().out
    assert "teal" in out and "sushi" in out and "cello" not in out


def test_search_shows_ranked_hits_with_their_ranks(
    setup: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    cfg, _ = setup
    assert (
        main(
            [
                "memory",
                "search",
                "--config",
                str(cfg),
                "--agent",
                "Nova",
                "--user",
                "alice",
                "favourite colour",
            ]
        )
        == 0
    )
    first = capsys.readouterr().out.splitlines()[0]
    assert "teal" in first and "f1" in first and "bm25#1" in first


@pytest.mark.parametrize(
    ("query", "ranked_by_kind"), [("What colour do I like?", True), ("Tell Orion a joke.", False)]
)
def test_search_as_recall_ranks_a_question_about_the_user_by_kind(
    setup: tuple[Path, Path], query: str, ranked_by_kind: bool, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg, _ = setup
    assert (
        main(
            [
                "memory",
                "search",
                "--config",
                str(cfg),
                "--agent",
                "Nova",
                "--user",
                "alice",
                "--as-recall",
                query,
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    assert ("ranked by kind" in captured.err) is ranked_by_kind and captured.err.count(" ms") == 2
    hits = captured.out.splitlines()
    assert hits and all(("kind" in line.split("#")[2][:12]) is ranked_by_kind for line in hits), hits
    assert "cello" not in captured.out
    with pytest.raises(SystemExit, match="--as-recall"):
        main(["memory", "search", "--config", str(cfg), "--agent", "Nova", "--user", "alice", "--as-recall",
              "--mode", "dense", query])


def test_export_writes_json_lines(setup: tuple[Path, Path], tmp_path: Path) -> None:
    cfg, _ = setup
    out = tmp_path / "alice.jsonl"
    assert (
        main(
            [
                "memory",
                "export",
                "--config",
                str(cfg),
                "--agent",
                "Nova",
                "--user",
                "alice",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert {r["id"] for r in rows} == {"f1", "e1"} and all(r["user_id"] == "alice" for r in rows)


def test_forget_removes_the_user(setup: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    cfg, data = setup
    runs = data.parent / "runs"  # never the checkout's own runs/
    assert main(["memory", "forget", "--config", str(cfg), "--user", "alice", "--runs-dir", str(runs)]) == 0
    assert "Nova: removed 2 memories" in capsys.readouterr().out
    main(["memory", "show", "--config", str(cfg), "--agent", "Nova"])
    out = capsys.readouterr().out
    assert "teal" not in out and "cello" in out


def test_reembed_rebuilds_with_the_configured_model(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = tmp_path / "memory"
    cfg_file = tmp_path / "cfg.toml"
    cfg_file.write_text(CONFIG.format(data=data), encoding="utf-8")
    cfg = MemoryConfig(long_term=True, data_dir=str(data))
    with AgentMemory("Nova", cfg, embedder=HashEmbedder(dim=64), chat=None, session_id="s1") as mem:
        mem.ingest([MemoryRecord(id="f1", kind="semantic", user_id="alice", text="The user likes teal")])
    assert main(["memory", "reembed", "--config", str(cfg_file), "--agent", "Nova"]) == 0
    assert "re-embedded 1 memories of Nova with hash-256" in capsys.readouterr().out
    with AgentMemory("Nova", cfg, embedder=HashEmbedder(dim=256), chat=None, session_id="s2") as mem:
        assert mem.search("likes teal", "alice")[0].id == "f1"


def test_unknown_agent_is_a_clear_error(setup: tuple[Path, Path]) -> None:
    cfg, data = setup
    with pytest.raises(SystemExit, match="no memory for agent 'Orion' .*agents: Nova"):
        main(["memory", "show", "--config", str(cfg), "--agent", "Orion"])


def test_importing_memory_loads_neither_faiss_nor_torch() -> None:
    code = (
        "import sys, m2hri_edge.memory, m2hri_edge.memory.cli; "
        "print('faiss' in sys.modules, 'torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.stdout.split() == ["False", "False"]
