"""Precision and recall of the identity tracker on a labelled set of sentences.

Each line of the set (JSONL) is ``{"text": ..., "name": "Alex" | null, "enrolled": [...]}``: the name the
speaker gives for themselves, or null when the sentence is not a self-introduction. A line counts as a
switch when a fresh tracker's user changes on that single line; a switch is correct when it is to the
labelled name. Precision: correct switches / switches; recall: correct switches / introductions.
Lines the tracker only holds as pending (to be confirmed by a later turn) are counted apart.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from m2hri_edge.perception.identity import IdentityTracker, user_slug

ROBOTS = ("Nova", "Orion")


@dataclass
class IdentityFigures:
    """Counts over a labelled set; ``wrong`` lists the lines that switched to a wrong user."""

    lines: int = 0
    introductions: int = 0
    switches: int = 0
    correct: int = 0
    pending_introductions: int = 0
    pending_others: int = 0
    wrong: list[str] = field(default_factory=list)
    missed: list[str] = field(default_factory=list)

    @property
    def precision(self) -> float:
        return self.correct / self.switches if self.switches else 1.0

    @property
    def recall(self) -> float:
        return self.correct / self.introductions if self.introductions else 1.0

    def summary(self) -> str:
        return (
            f"{self.lines} sentences, {self.introductions} self-introductions: precision "
            f"{self.precision:.3f} ({self.correct}/{self.switches} switches), recall {self.recall:.3f} "
            f"({self.correct}/{self.introductions}); held as pending: {self.pending_introductions} "
            f"introductions, {self.pending_others} look-alikes"
        )


def load_set(path: str | Path) -> list[dict[str, Any]]:
    """The labelled lines of a JSONL file."""
    rows = []
    for n, raw in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), 1):
        if raw.strip():
            row = json.loads(raw)
            if not isinstance(row.get("text"), str) or not (
                row.get("name") is None or isinstance(row["name"], str)
            ):
                raise ValueError(f"{path}:{n}: needs text and name (a string or null)")
            rows.append(row)
    return rows


def evaluate(rows: list[dict[str, Any]], robots: tuple[str, ...] = ROBOTS) -> IdentityFigures:
    """Runs every line through a fresh tracker (default user ``participant``)."""
    figures = IdentityFigures()
    for row in rows:
        tracker = IdentityTracker("participant", row.get("enrolled", ()), robots)
        user, _ = tracker.update(row["text"])
        want = user_slug(row["name"]) if row.get("name") else None
        figures.lines += 1
        figures.introductions += want is not None
        if user != "participant":
            figures.switches += 1
            if user == want:
                figures.correct += 1
            else:
                figures.wrong.append(f"{row['text']!r} -> {user}")
        elif want is not None:
            figures.missed.append(row["text"])
        if tracker.pending is not None:
            if want is not None:
                figures.pending_introductions += 1
            else:
                figures.pending_others += 1
    return figures
