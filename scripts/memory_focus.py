"""How often the memory check's focus keeps the statement a question wants, on user scripts the study
does not run (the memory block's seeds 1-3 by default), for several `memory.kind_weight` values.

Each variation's session-1 lines become the statements the check would see (in reported form,
'Maya said: "..."', plus 'Maya is named Maya', as the stores hold them); each session-2 question is
measured against them with `AgentMemory.relevance` and the planner's focus rule (`memory_focus`,
`planner.memory_focus_margin` and `memory_focus_floor` of the config). Only the embedding model runs.

    .venv/bin/python scripts/memory_focus.py [--seeds 1 2 3] [--variations 20] [--kind-weights 0 0.1 0.2 0.3 0.5]
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from m2hri_edge.config import load_config  # noqa: E402
from m2hri_edge.memory import AgentMemory  # noqa: E402
from m2hri_edge.planning.planner import memory_focus  # noqa: E402
from m2hri_edge.study.blocks import load_block  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=Path("configs/twin-ci.toml"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--variations", type=int, default=20)
    ap.add_argument("--kind-weights", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3, 0.5])
    ap.add_argument("-v", "--verbose", action="store_true", help="print each question whose statement was left out")
    args = ap.parse_args()

    from m2hri_edge.backends.factory import make_embedder

    cfg = load_config(args.config)
    embedder = make_embedder(cfg.embed)
    block = load_block("memory")
    print("| kind_weight | wanted statement kept | statements kept (mean) | nearest below the floor |")
    print("|---|---|---|---|")
    for weight in args.kind_weights:
        mcfg = dataclasses.replace(cfg.memory, long_term=True, kind_weight=weight, fsync=False)
        kept = total = count = below = 0
        with tempfile.TemporaryDirectory() as tmp:
            memory = AgentMemory("probe", dataclasses.replace(mcfg, data_dir=tmp), embedder=embedder, chat=None,
                                 session_id="focus")
            try:
                for seed in args.seeds:
                    for v in block.variations(args.variations, seed, [a.name for a in cfg.agents]):
                        name = v.user_id.capitalize()
                        stated = [f'{name} said: "{t.say}"' for t in v.sessions[0]] + [f"{name} is named {name}"]
                        values = {tuple(p["forms"]): p["value"] for p in v.expected["preferences"]}
                        for turn in v.sessions[1]:
                            value = values[tuple(turn.recall)]
                            wanted = next(s for s in stated if re.search(re.escape(value), s, re.I))
                            rel = memory.relevance(turn.say, stated)
                            focus = memory_focus(stated, rel, cfg.planner.memory_focus_margin,
                                                 cfg.planner.memory_focus_floor)
                            below += not focus
                            focus = focus or stated  # below the floor any statement counts
                            total += 1
                            kept += wanted in focus
                            count += len(focus)
                            if args.verbose and wanted not in focus:
                                print(f"  {weight}: {turn.say!r} wanted {wanted!r}, kept {focus}")
            finally:
                memory.close()
        print(f"| {weight:g} | {kept}/{total} | {count / total:.2f} of {len(stated)} | {below} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
