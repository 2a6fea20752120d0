"""The shared data-file readers: each bad file is one error naming the file, the line and the problem."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest

from m2hri_edge.datafiles import DataFileError, choose_inputs, numbered_jsonl, read_json, read_jsonl


def test_jsonl_rows_keep_their_line_numbers_across_blank_lines(tmp_path: Path) -> None:
    path = tmp_path / "items.jsonl"
    path.write_text('{"a": 1}\n\n{"a": 2}\n', encoding="utf-8")
    assert numbered_jsonl(path, "item") == [(1, {"a": 1}), (3, {"a": 2})]
    gz = tmp_path / "items.jsonl.gz"
    with gzip.open(gz, "wt", encoding="utf-8") as fh:
        fh.write('{"a": 1}\n')
    assert read_jsonl(gz, "item") == [{"a": 1}]


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "items.jsonl: no such file"),
        ('{"a": 1, "b": 2}\n{oops\n', "items.jsonl: line 2: not JSON"),
        (
            '{"a": 1, "b": 2}\n[1, 2]\n',
            r"items.jsonl: line 2: expected a JSON object \(one item a line\), got a JSON list",
        ),
        ('{"a": 1, "b": 2}\n\n{"a": 1}\n', "items.jsonl: line 3: the item lacks 'b'"),
        # a JSON document (a LoCoMo file, say) where JSON Lines belong
        ('[{"qa": []},\n {"qa": []}]\n', "items.jsonl: line 1: not JSON .*one JSON document, not JSON Lines"),
        (b"\xff\xfe\x00", "items.jsonl: unreadable as UTF-8"),
    ],
)
def test_bad_jsonl_names_file_line_and_problem(
    tmp_path: Path, content: str | bytes | None, message: str
) -> None:
    path = tmp_path / "items.jsonl"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content, encoding="utf-8")
    with pytest.raises(DataFileError, match=message):
        read_jsonl(path, "item", required=("a", "b"))


def test_a_json_document_of_the_wrong_shape_is_named(tmp_path: Path) -> None:
    path = tmp_path / "conv.json"
    path.write_text(json.dumps([1, 2]), encoding="utf-8")
    with pytest.raises(
        DataFileError,
        match=r"conv.json: expected a LoCoMo file \(a JSON object at the top\), got a JSON list",
    ):
        read_json(path, "LoCoMo", expect=dict)
    path.write_text('{"a": 1}\n{"a": 2}\n', encoding="utf-8")
    with pytest.raises(DataFileError, match="conv.json: line 2: JSON Lines, one object a line"):
        read_json(path, "LoCoMo", expect=list)


def test_explicit_files_override_the_folder_and_missing_ones_are_skipped(tmp_path: Path) -> None:
    (tmp_path / "a_dev.jsonl").write_text("{}\n")
    mine = tmp_path / "mine.txt"
    mine.write_text("{}\n")
    standard = {"a": "a_dev.jsonl", "b": "b_dev.jsonl", "c": "c_dev.jsonl"}
    options = {"a": "--a", "b": "--b", "c": "--c"}
    chosen, skipped = choose_inputs(tmp_path, {"a": None, "b": mine, "c": None}, standard, options)
    assert chosen == {"a": tmp_path / "a_dev.jsonl", "b": mine}
    assert skipped == [f"c: no c_dev.jsonl in {tmp_path} (--c FILE gives it)"]
    chosen, skipped = choose_inputs(None, {"b": mine}, standard, options)
    assert chosen == {"b": mine} and len(skipped) == 2
    with pytest.raises(DataFileError, match="--b .*nowhere.txt: no such file"):
        choose_inputs(tmp_path, {"b": tmp_path / "nowhere.txt"}, standard, options)
    with pytest.raises(DataFileError, match="--data .*: not a folder"):
        choose_inputs(mine, {}, standard, options)
    with pytest.raises(DataFileError, match="no input given; give --data DIR or a file with --a, --b, --c"):
        choose_inputs(None, {}, standard, options)
