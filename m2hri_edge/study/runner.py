"""Runs a study block's variations through the real loop and stores each run where the measures find it.

Layout: ``<out>/<block>/<condition>/<variation id>/`` holds ``session-<n>.jsonl`` (one transcript per
session; the memory block's second session runs in a fresh Session whose memory stores were closed and
reopened, as after a process restart), optionally ``session-<n>.mp4`` (the twin's video), and
``run.json``: the script, what the measures expect, the model and config used and the time taken. A run
folder without a finished ``run.json`` is incomplete; ``resume`` redoes exactly those.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from m2hri_edge.config import AppConfig, Personality, load_config
from m2hri_edge.study.blocks import Block, Variation

RUN_FILE = "run.json"


class StudyRunError(RuntimeError):
    """A study run cannot go on (for example an unfinished folder without ``resume``)."""


@dataclass(frozen=True)
class RunOptions:
    """What ``m2hri study run`` was asked to do."""

    config: Path
    out: Path
    variations: int
    seed: int = 0
    resume: bool = False
    video: bool = False
    executor: str | None = None  # overrides execution.executor (recording saves the bridge's start-up)
    max_turns: int | None = None  # cut every session to its first turns (smoke runs)
    conditions: tuple[str, ...] = ()  # empty: all of the block's conditions
    model: str | None = None  # overrides llm.model (a manifest name or a .gguf path)


def run_dir(out: Path, block: str, condition: str, variation: Variation) -> Path:
    return out / block / condition / variation.id


def is_finished(path: Path) -> bool:
    """True when ``path`` holds a completed run (its ``run.json`` says so)."""
    try:
        return json.loads((path / RUN_FILE).read_text(encoding="utf-8")).get("status") == "done"
    except (OSError, ValueError):
        return False


def variation_config(
    config: Path,
    overrides: Mapping[str, Mapping[str, Any]],
    variation: Variation,
    folder: Path,
    executor: str | None,
    model: str | None = None,
) -> AppConfig:
    """The config one run uses: the file, the condition's overrides,
    a private memory folder, the block's personalities."""
    merged: dict[str, dict[str, Any]] = {k: dict(v) for k, v in overrides.items()}
    # every run gets its own long-term memory, so no variation can recall another's user
    merged.setdefault("memory", {})["data_dir"] = str(folder / "memory")
    if executor:
        merged.setdefault("execution", {})["executor"] = executor
    if model:
        merged.setdefault("llm", {})["model"] = model
    cfg = load_config(config, merged)
    if not variation.personalities:
        return cfg
    agents = tuple(dataclasses.replace(a, personality=Personality(**variation.personalities[a.name]))
                   if a.name in variation.personalities else a for a in cfg.agents)
    return dataclasses.replace(cfg, agents=agents)


def run_block(block: Block, opts: RunOptions, *, components: Any = None,
              progress: Callable[[str], None] | None = None) -> list[Path]:
    """Runs every (condition, variation) of ``block`` not finished yet; returns the run folders in order.

    ``components`` (chat model, embedder, action library) are loaded once, on the first run that needs
    them, and shared by all runs: the conditions differ in config switches, never in the models.
    """
    from tqdm import tqdm

    base = load_config(opts.config)
    variations = block.variations(opts.variations, opts.seed, [a.name for a in base.agents])
    variations = [v.truncated(opts.max_turns) for v in variations]
    conditions = opts.conditions or tuple(block.conditions)
    unknown = [c for c in conditions if c not in block.conditions]
    if unknown:
        raise StudyRunError(f"block {block.name!r} has no condition {unknown[0]!r}; "
                            f"conditions: {', '.join(block.conditions)}")
    jobs = [(c, v) for c in conditions for v in variations]
    folders = []
    bar = tqdm(total=len(jobs), desc=f"study {block.name}", unit="run")
    for condition, variation in jobs:
        folder = run_dir(opts.out, block.name, condition, variation)
        folders.append(folder)
        if is_finished(folder):
            if not opts.resume:
                raise StudyRunError(f"{folder} already holds a finished run; pass --resume to keep it and "
                                    "run only the missing variations, or choose another --out")
            bar.update(1)
            continue
        if folder.exists():
            if not opts.resume:
                raise StudyRunError(f"{folder} holds an unfinished run; pass --resume to redo it")
            shutil.rmtree(folder)  # an interrupted run: its transcripts end mid-way and its memory is partial
        cfg = variation_config(opts.config, block.conditions[condition], variation, folder, opts.executor,
                               opts.model)
        if components is None:
            from m2hri_edge.session import load_components

            components = load_components(cfg)
        seconds = run_variation(cfg, block, condition, variation, folder, components, video=opts.video)
        bar.update(1)
        if progress:
            progress(f"{block.name}/{condition}/{variation.id}: {seconds:.1f} s")
    bar.close()
    return folders


def run_variation(cfg: AppConfig, block: Block, condition: str, variation: Variation, folder: Path,
                  components: Any, *, video: bool = False) -> float:
    """Plays one variation's sessions, each in a fresh runtime, and writes ``run.json`` last."""
    from m2hri_edge.session_cli import open_runtime

    folder.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    sessions = []
    for n, turns in enumerate(variation.sessions, 1):
        transcript = folder / f"session-{n}.jsonl"
        session, cleanup = open_runtime(cfg, transcript, echo=None, components=components)
        try:
            for turn in turns:
                session.turn(turn.say, user_id=variation.user_id)
        finally:
            cleanup()
        sessions.append({"transcript": transcript.name, "video": _render(transcript) if video else None})
    seconds = time.perf_counter() - start
    record = {
        "status": "done",
        "block": block.name,
        "kind": block.kind,
        "condition": condition,
        "overrides": block.conditions[condition],
        "variation": variation.to_dict(),
        "sessions": sessions,
        "config": cfg.source,
        "model": cfg.llm.model,
        "agents": [a.name for a in cfg.agents],
        "coordination": cfg.session.coordination,
        "long_term_memory": cfg.memory.long_term,
        "executor": cfg.execution.executor,
        "seconds": round(seconds, 2),
        "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    _write_atomic(folder / RUN_FILE, json.dumps(record, indent=2, ensure_ascii=False))
    return seconds


def _render(transcript: Path) -> str | None:
    """The twin's video of a transcript, or None with the reason logged when the twin cannot render."""
    import logging

    try:
        from twin.replay import render_transcript

        out = transcript.with_suffix(".mp4")
        render_transcript(str(transcript), str(out))
        return out.name
    except (ImportError, OSError, ValueError, RuntimeError) as exc:
        logging.getLogger(__name__).warning("no video for %s: %s", transcript, exc)
        return None


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def load_runs(root: Path, blocks: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """Every finished run under ``root`` (``run.json`` plus ``folder``), in a stable order."""
    runs = []
    for path in sorted(root.glob(f"*/*/*/{RUN_FILE}")):
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise StudyRunError(f"{path}: cannot read the run record: {exc}") from None
        if record.get("status") != "done" or (blocks and record.get("block") not in blocks):
            continue
        record["folder"] = str(path.parent)
        runs.append(record)
    return runs
