"""`m2hri eval personality` on the user's own files (any name), and one clear error for a wrong file."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from m2hri_edge.study.bfi_judge import BFI_XS

from .eval_runs import run_eval, write


def _conversations(path: Path, n: int = 4) -> Path:
    convs = {}
    for i in range(n):
        level = "high" if i % 2 else "low"
        convs[f"c{i}"] = [
            {"role": "system", "text": "be someone", "purposeId": f"EXT_{level}_{i}"},
            {"role": "user", "text": "how are you?"},
            {"role": "assistant", "text": "Great, let's party!!" if level == "high" else "I am fine."},
        ]
    path.write_text(json.dumps(convs), encoding="utf-8")
    return path


def _ratings(path: Path, n: int = 4) -> Path:
    with path.open("w", encoding="utf-8", newline="") as f:
        out = csv.writer(f)
        out.writerow(["Participant id", "Tag", "Domain", "Level", *(item.text for item in BFI_XS)])
        for i in range(n):
            level = "high" if i % 2 else "low"
            out.writerow(
                [i, f"EXT_{level}_{i}", "EXT", level, *([4 if level == "high" else 2] * len(BFI_XS))]
            )
    return path


def _run(tmp_path: Path, *args: str) -> tuple[int, dict | None]:
    return run_eval(tmp_path, "personality", "--judges", "style", "--quiet", *args)


def test_files_of_any_name_are_judged(tmp_path: Path) -> None:
    convs, ratings = _conversations(tmp_path / "bots.data"), _ratings(tmp_path / "people.txt")
    rc, figures = _run(tmp_path, "--conversations", str(convs), "--ratings", str(ratings))
    assert rc == 0 and figures is not None
    assert figures["bots"] == 4 and figures["inputs"] == {
        "conversations": str(convs),
        "ratings": str(ratings),
    }
    assert figures["judges"]["style"]["E"]["n_rated"] == 4 and "E" in figures["human_auc"]


def test_without_ratings_the_human_figures_are_skipped(tmp_path: Path, capsys) -> None:
    rc, figures = _run(tmp_path, "--conversations", str(_conversations(tmp_path / "bots.json")))
    assert rc == 0 and figures is not None
    assert figures["judges"]["style"]["E"]["n_rated"] == 0 and figures["human_auc"] == {}
    assert "skipped ratings: not given (--ratings FILE gives it)" in capsys.readouterr().err


def test_an_explicit_file_overrides_the_folders(tmp_path: Path) -> None:
    _conversations(tmp_path / "conversations_inquiry.json", 2)
    six = _conversations(tmp_path / "six.json", 6)
    assert _run(tmp_path, "--data", str(tmp_path))[1]["bots"] == 2
    assert _run(tmp_path, "--data", str(tmp_path), "--conversations", str(six))[1]["bots"] == 6


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: ["--conversations", str(d / "none.json")], "--conversations {d}/none.json: no such file"),
        (
            lambda d: ["--conversations", str(write(d / "x.json", "[1]"))],
            "{d}/x.json: expected a conversations (an object of id -> turns) file (a JSON object at the "
            "top), got a JSON list",
        ),
        (
            lambda d: ["--conversations", str(write(d / "x.json", '{"c1": "hi"}'))],
            "{d}/x.json: conversation c1: expected a list of turns with role and text",
        ),
        (
            lambda d: [
                "--conversations",
                str(_conversations(d / "c.json")),
                "--ratings",
                str(_conversations(d / "r.json")),
            ],
            "{d}/r.json: expected a header with Tag and Level columns",
        ),
        (
            lambda d: [
                "--conversations",
                str(_conversations(d / "c.json")),
                "--ratings",
                str((_ratings(d / "r.csv"), (d / "r.csv").open("a").write("9,EXT_high_9\n"))[0]),
            ],
            "{d}/r.csv: line 6: 2 columns, the header has 19",
        ),
        (
            lambda d: ["--ratings", str(_ratings(d / "r.csv"))],
            "needs the conversations: conversations_inquiry.json",
        ),
    ],
)
def test_a_wrong_file_is_one_clear_line_and_exit_2(tmp_path: Path, capsys, make, message) -> None:
    rc, figures = _run(tmp_path, *make(tmp_path))
    err = capsys.readouterr().err
    assert rc == 2 and figures is None
    assert f"error: {message.format(d=tmp_path)}" in err and "Traceback" not in err
