"""Runs ``m2hri eval ...`` in process and reads back its JSON figures; writes small input files."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from m2hri_edge.cli import main

REPO = Path(__file__).resolve().parents[2]


def write(path: Path, text: str) -> Path:
    """``text`` written to ``path`` (UTF-8); the path, to pass on as a command's file option."""
    path.write_text(text, encoding="utf-8")
    return path


def run_eval(tmp_path: Path, *argv: str) -> tuple[int, dict[str, Any] | None]:
    """``m2hri eval ARGV --json FILE``: the exit code, and the figures (None when none were written)."""
    out = tmp_path / "figures.json"
    out.unlink(missing_ok=True)
    rc = main(["eval", *argv, "--json", str(out)])
    return rc, json.loads(out.read_text()) if out.is_file() else None


def hash_config(folder: Path) -> Path:
    """The CI config with the hash embedder and no trained addressee model: no model file is loaded."""
    text = (REPO / "configs" / "twin-ci.toml").read_text(encoding="utf-8")
    text = text.replace('backend = "numpy"', 'backend = "hash"').replace(
        'addressee_model = "addressee-minilm"', 'addressee_model = ""')
    assert 'backend = "hash"' in text and 'addressee_model = ""' in text
    return write(folder / "hash.toml", text)


# a LoCoMo conversation's first session: two speakers, one fact worth asking about
ANN_AND_BEN = (
    {"speaker": "Ann", "dia_id": "D1:1", "text": "I adopted a cat called Miso."},
    {"speaker": "Ben", "dia_id": "D1:2", "text": "Lovely! I started pottery classes."},
    {"speaker": "Ann", "dia_id": "D1:3", "text": "Miso sleeps on my keyboard."},
)


def locomo_conversation(sample_id: str, qa: list[dict[str, Any]], turns: int = 3) -> dict[str, Any]:
    """One conversation in LoCoMo's format: the first ``turns`` of ANN_AND_BEN and the questions ``qa``."""
    return {
        "sample_id": sample_id,
        "conversation": {
            "speaker_a": "Ann",
            "speaker_b": "Ben",
            "session_1": list(ANN_AND_BEN[:turns]),
            "session_1_date_time": "1:56 pm on 8 May, 2023",
        },
        "qa": qa,
    }
