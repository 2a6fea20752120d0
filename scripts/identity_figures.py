"""Precision and recall of "is a self-introduction, and which name" on a labelled set.

    python scripts/identity_figures.py [tests/fixtures/identity/sentences.jsonl] [--show]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from m2hri_edge.evaluation.identity import evaluate, load_set  # noqa: E402

DEFAULT = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "identity" / "sentences.jsonl"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("labelled", nargs="?", type=Path, default=DEFAULT)
    parser.add_argument("--show", action="store_true", help="list wrong switches and missed introductions")
    args = parser.parse_args(argv)
    try:
        figures = evaluate(load_set(args.labelled))
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(figures.summary())
    if args.show:
        for line in figures.wrong:
            print(f"  wrong switch: {line}")
        for line in figures.missed:
            print(f"  missed: {line!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
