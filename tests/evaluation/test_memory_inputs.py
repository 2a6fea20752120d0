"""`m2hri eval memory` on the user's own LoCoMo files (any name), and one clear error for a wrong file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from .eval_runs import locomo_conversation, run_eval, write


def _conversation(sample_id: str) -> dict[str, Any]:
    qa = [{"question": "What is Ann's cat called?", "answer": "Miso", "evidence": ["D1:1"], "category": 4}]
    return locomo_conversation(sample_id, qa, turns=2)


def _run(config: Path, tmp_path: Path, *args: str) -> tuple[int, dict | None]:
    return run_eval(tmp_path, "memory", "--config", str(config), "--mode", "lexical", *args)


def test_a_locomo_file_of_any_name_is_scored(hash_config: Path, tmp_path: Path) -> None:
    mine = tmp_path / "my dialogues.data"
    mine.write_text(json.dumps([_conversation("conv-1"), _conversation("conv-2")]), encoding="utf-8")
    rc, figures = _run(hash_config, tmp_path, "--locomo", str(mine))
    assert rc == 0 and figures is not None
    assert figures["inputs"] == {"locomo": str(mine), "audit": None}
    assert figures["questions"] == 2


def test_the_explicit_file_overrides_the_folders(hash_config: Path, tmp_path: Path) -> None:
    (tmp_path / "locomo_dev.json").write_text(json.dumps([_conversation("conv-1")]), encoding="utf-8")
    three = tmp_path / "three.json"
    three.write_text(json.dumps([_conversation(f"conv-{i}") for i in range(3)]), encoding="utf-8")
    assert _run(hash_config, tmp_path, "--data", str(tmp_path))[1]["questions"] == 1
    assert _run(hash_config, tmp_path, "--data", str(tmp_path), "--locomo", str(three))[1]["questions"] == 3


def _jsonl(path: Path) -> Path:
    item = {"context": [], "speaker": "u", "text": "hi", "candidates": ["a", "b"], "addressee": "a"}
    path.write_text(json.dumps(item) + "\n" + json.dumps(item) + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize(
    "args, message",
    [
        (lambda d: ["--locomo", str(d / "none.json")], "--locomo {d}/none.json: no such file"),
        # an addressee JSONL file where LoCoMo belongs
        (
            lambda d: ["--locomo", str(_jsonl(d / "x.jsonl"))],
            "{d}/x.jsonl: line 2: JSON Lines, one object a line",
        ),
        (
            lambda d: ["--locomo", str(write(d / "x.json", "{}"))],
            "{d}/x.json: expected a LoCoMo file (a JSON list at the top), got a JSON object",
        ),
        (
            lambda d: ["--locomo", str(write(d / "x.json", json.dumps([{"qa": []}])))],
            "{d}/x.json: conversation 0: lacks 'sample_id', 'conversation'",
        ),
        (
            lambda d: [
                "--locomo",
                str(
                    write(
                        d / "x.json",
                        json.dumps(
                            [
                                {
                                    **_conversation("c"),
                                    "conversation": {
                                        "speaker_a": "A",
                                        "session_1": [{"text": "hi"}],
                                        "session_1_date_time": "1:56 pm on 8 May, 2023",
                                    },
                                }
                            ]
                        ),
                    )
                ),
            ],
            "{d}/x.json: conversation 0 (c): lacks 'speaker'",
        ),
        (
            lambda d: ["--data", str(d), "--audited"],
            "{d} holds none of locomo_dev.json, locomo_audit_dev.json",
        ),
        (
            lambda d: [
                "--locomo",
                str(write(d / "x.json", json.dumps([_conversation("c")]))),
                "--data",
                str(d),
                "--audited",
            ],
            "--audited needs locomo_audit_dev.json in --data, or --audit FILE",
        ),
    ],
)
def test_a_wrong_file_is_one_clear_line_and_exit_2(
    hash_config: Path, tmp_path: Path, capsys, args, message
) -> None:
    rc, figures = _run(hash_config, tmp_path, *args(tmp_path))
    err = capsys.readouterr().err
    assert rc == 2 and figures is None
    assert f"error: {message.format(d=tmp_path)}" in err and "Traceback" not in err
