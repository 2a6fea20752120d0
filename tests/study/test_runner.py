"""``m2hri study run``: per-run configs, resume, and one real run per block kind with the 0.5B model."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from m2hri_edge.study.blocks import load_block
from m2hri_edge.study.measures import (
    coordination_counts,
    memory_score,
    personality_recognition,
    read_transcript,
)
from m2hri_edge.study.report import write_report
from m2hri_edge.study.runner import (
    RunOptions,
    StudyRunError,
    is_finished,
    load_runs,
    run_block,
    run_dir,
    variation_config,
)

CONFIG = Path("configs/twin-ci.toml")


class NoModels:
    """Components that fail the test if a run tries to use them (so nothing may run)."""

    def __getattr__(self, name: str) -> object:
        raise AssertionError(f"a finished run was redone (components.{name} used)")


def _finish(folder: Path) -> None:
    folder.mkdir(parents=True)
    (folder / "run.json").write_text(json.dumps({"status": "done"}), encoding="utf-8")


def test_variation_config_applies_condition_personalities_and_a_private_memory(tmp_path: Path) -> None:
    block = load_block("conscientiousness")
    v = block.variations(2, agents=("Nova", "Orion"))[1]
    cfg = variation_config(CONFIG, {"memory": {"long_term": True}}, v, tmp_path / "run", "recording")
    high = cfg.agent(v.expected["high"]).personality
    low = cfg.agent(v.expected["low"]).personality
    assert (high.conscientiousness, low.conscientiousness) == (5, 1)
    assert high.extraversion == low.extraversion == high.openness == 3
    assert cfg.memory.long_term and cfg.memory.data_dir == str(tmp_path / "run" / "memory")
    assert cfg.execution.executor == "recording"
    bigger = variation_config(CONFIG, {}, v, tmp_path / "run", None, "qwen2.5-coder-1.5b-instruct-q4_k_m")
    assert bigger.llm.model == "qwen2.5-coder-1.5b-instruct-q4_k_m" and cfg.llm.model != bigger.llm.model


def test_resume_skips_finished_variations(tmp_path: Path) -> None:
    block = load_block("coordination")
    opts = RunOptions(CONFIG, tmp_path, variations=2, resume=True)
    for cond in block.conditions:
        for v in block.variations(2):
            _finish(run_dir(tmp_path, "coordination", cond, v))
    folders = run_block(block, opts, components=NoModels())
    assert len(folders) == 4 and all(is_finished(f) for f in folders)


def test_finished_or_unfinished_runs_are_kept_without_resume(tmp_path: Path) -> None:
    block = load_block("memory")
    v = block.variations(1)[0]
    _finish(run_dir(tmp_path, "memory", "memory_on", v))
    with pytest.raises(StudyRunError, match="already holds a finished run; pass --resume"):
        run_block(block, RunOptions(CONFIG, tmp_path, variations=1), components=NoModels())
    partial = run_dir(tmp_path, "memory", "memory_off", v)
    partial.mkdir(parents=True)
    (partial / "session-1.jsonl").write_text("{}\n")
    with pytest.raises(StudyRunError, match="unfinished run; pass --resume"):
        run_block(
            block,
            RunOptions(CONFIG, tmp_path, variations=1, conditions=("memory_off",)),
            components=NoModels(),
        )
    assert (partial / "session-1.jsonl").exists()  # nothing was deleted


def test_unknown_condition_lists_the_blocks_conditions(tmp_path: Path) -> None:
    with pytest.raises(StudyRunError, match="no condition 'on'; conditions: memory_on, memory_off"):
        run_block(
            load_block("memory"), RunOptions(CONFIG, tmp_path, 1, conditions=("on",)), components=NoModels()
        )


@pytest.mark.model
@pytest.mark.slow
def test_real_study_run_of_each_block_kind_then_resume(tmp_path: Path) -> None:
    """One short variation per kind through the real loop (0.5B model, twin validation), then measured."""
    from m2hri_edge.config import load_config
    from m2hri_edge.session import load_components

    components = load_components(load_config(CONFIG))
    out = tmp_path / "study"
    for name in ("extraversion", "memory", "coordination"):
        opts = RunOptions(CONFIG, out, variations=1, executor="recording", max_turns=1)
        run_block(load_block(name), opts, components=components)
    runs = load_runs(out)
    assert sorted((r["block"], r["condition"]) for r in runs) == [
        ("coordination", "coordinated"), ("coordination", "uncoordinated"), ("extraversion", "guided"),
        ("extraversion", "unguided"),
        ("memory", "memory_off"), ("memory", "memory_on")]
    for r in runs:
        assert r["model"] == "qwen2.5-coder-0.5b-instruct-q4_k_m" and r["config"].startswith(str(CONFIG))
        for n, s in enumerate(r["sessions"]):
            turns = read_transcript(Path(r["folder"]) / s["transcript"])
            assert [t.text for t in turns] == [t["say"] for t in r["variation"]["sessions"][n]]
    memory = {r["condition"]: r for r in runs if r["block"] == "memory"}
    assert memory["memory_on"]["long_term_memory"] and not memory["memory_off"]["long_term_memory"]
    # session 2 ran in a fresh session that reopened what session 1 stored
    assert any((Path(memory["memory_on"]["folder"]) / "memory").iterdir())
    assert not (Path(memory["memory_off"]["folder"]) / "memory").exists()
    assert memory_score(memory["memory_off"]).asked == 1
    extraversion = {r["condition"]: r for r in runs if r["block"] == "extraversion"}
    assert extraversion["guided"]["overrides"] == {"planner": {"persona_guidance": 1.0}}
    coord = {r["condition"]: r for r in runs if r["block"] == "coordination"}
    assert coord["uncoordinated"]["coordination"] == "none"
    assert coordination_counts(coord["coordinated"])["system"].named == 1
    judges = {"style": _Len(), "vader": _Len(), "nrc": _Len()}
    for condition in ("guided", "unguided"):
        both = [r for r in runs if r["kind"] == "personality" and r["condition"] == condition]
        assert personality_recognition(both, judges)["extraversion"].n == 1
    assert write_report(out, tmp_path / "report", judges=judges).read_text().count("qwen2.5-coder-0.5b") == 1

    before = {f: (f / "run.json").stat().st_mtime_ns for f in (Path(r["folder"]) for r in runs)}
    opts = RunOptions(CONFIG, out, variations=1, executor="recording", max_turns=1, resume=True)
    run_block(load_block("memory"), opts, components=NoModels())
    assert {f: (f / "run.json").stat().st_mtime_ns for f in before} == before


class _Len:
    """A stand-in judge (words per line) so this test does not depend on the lexicon packages."""

    name = "len"

    def features(self, lines: list[str]) -> dict[str, float]:
        n = sum(len(line.split()) for line in lines) / max(1, len(lines))
        return dict.fromkeys("OCEAN", float(n))

    def score(self, lines: list[str]) -> dict[str, float]:
        return self.features(lines)
