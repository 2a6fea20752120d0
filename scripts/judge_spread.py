"""The spreads that ``style+embed`` divides by (``m2hri_edge.study.judges.SPREAD``), from the dev bots.

For each part judge and trait: the population standard deviation of the judge's trait score over
the bots of eval/personality prompted on that trait's domain (high and low together). The printed
mapping is what ``SPREAD`` freezes; rerun this after changing a part judge or the poles.

    .venv/bin/python scripts/judge_spread.py --data ../shared/eval/personality
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from m2hri_edge.study.evaluation import DataError, RatedBot, load_rated_bots  # noqa: E402
from m2hri_edge.study.judges import SPREAD, TRAITS, TraitJudge, make_judge  # noqa: E402

PARTS = tuple(SPREAD)  # the judges style+embed adds


def spread(bots: Sequence[RatedBot], judge: TraitJudge) -> dict[str, float]:
    """Per trait, the population sd of ``judge``'s trait score over that domain's bots."""
    out = {}
    for trait in TRAITS:
        scores = [judge.score(bot.lines)[trait] for bot in bots if bot.trait == trait]
        if len(scores) < 2:
            raise DataError(f"spread of {judge.name} on {trait}: need at least 2 bots of the domain, got {len(scores)}")
        out[trait] = round(statistics.pstdev(scores), 4)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="../shared/eval/personality")
    args = ap.parse_args(argv)
    try:
        bots = load_rated_bots(args.data)
        figures = {name: spread(bots, make_judge(name)) for name in PARTS}
    except DataError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
