"""Plans the robot turns of stored transcripts again, with the current code and model.

Each turn is planned from what the robot had before it in the recorded session: the user's line,
the conversation so far as the session's working memory held it (what the robots actually said),
and the robot's own personality from the transcript. Nothing is executed. It answers "what would the
planner say now at these turns?", for example after a change to the prompts or the retries:

    .venv/bin/python scripts/replan_turns.py runs/study-1.5b/neuroticism/default/*/session-1.jsonl \
        --model qwen2.5-coder-1.5b-instruct-q4_k_m --only echo

``--only echo`` keeps the turns whose recorded policy had an echo among its errors; ``--only silent``
those where the robot said nothing. The last line counts the turns that echoed and those that spoke.
Memories are not replayed (a run's memory folder has changed since), so use it on turns without recall.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from m2hri_edge.config import Personality, load_config  # noqa: E402
from m2hri_edge.session import USER  # noqa: E402


def turns_of(path: Path, window: int) -> list[dict[str, Any]]:
    """Every planned robot turn of a transcript, with the working memory it was planned from."""
    events = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    start = next((e for e in events if e.get("type") == "session_start"), None)
    if start is None:
        raise SystemExit(f"{path}: no session_start record; is this a session transcript?")
    personalities = {a["name"]: a["personality"] for a in start["agents"]}
    names = tuple(personalities)
    said: list[tuple[int, str, str]] = []  # (turn, speaker, text), what the working memory held
    users: dict[int, tuple[str, str]] = {}
    out = []
    for e in events:
        if e.get("type") == "user":
            users[e["turn"]] = (e.get("user_id", "user"), e["text"])
            said.append((e["turn"], USER, e["text"]))
        elif e.get("type") == "policy":
            t, name, policy = e["turn"], e["agent"], e["policy"]
            kept = sorted({s[0] for s in said})[-window:]
            speech = " ".join(a["params"]["text"] for a in policy["actions"] if a["name"] == "speak")
            out.append({"where": f"{path.parent.name} t{t}", "turn": t, "agent": name,
                        "personality": personalities[name], "user": users[t],
                        "context": [f"{s}: {x}" for tt, s, x in said if tt in kept],
                        "others": tuple(n for n in names if n != name),
                        "echoed": any("echo" in err for err in policy["errors"]), "was": speech})
            if speech:
                said.append((t, name, speech))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
    parser.add_argument("transcripts", nargs="+", type=Path)
    parser.add_argument("--config", default="configs/twin-ci.toml")
    parser.add_argument("--model", help="override llm.model: a manifest name or a .gguf path")
    parser.add_argument("--only", choices=("echo", "silent"), help="only turns that echoed / said nothing")
    args = parser.parse_args()

    from m2hri_edge.backends.factory import make_chat_backend
    from m2hri_edge.planning import ActionLibrary, Planner, PlanRequest
    from m2hri_edge.types import Observation

    cfg = load_config(args.config, {"llm": {"model": args.model}} if args.model else None)
    turns = [t for p in args.transcripts for t in turns_of(p, cfg.session.working_memory_turns)]
    if args.only == "echo":
        turns = [t for t in turns if t["echoed"]]
    elif args.only == "silent":
        turns = [t for t in turns if not t["was"]]
    chat = make_chat_backend(cfg.llm)
    planner = Planner(chat, ActionLibrary.from_twin(), cfg.planner, n_ctx=cfg.llm.n_ctx, max_tokens=cfg.llm.max_tokens)
    echoed = spoke = 0
    for t in turns:
        user_id, text = t["user"]
        request = PlanRequest(Observation(t["agent"], t["turn"], user_id, text), tuple(t["context"]), "", t["others"])
        policy = planner.plan(t["agent"], Personality(**t["personality"]), request, dispatch=lambda action: None)
        echo = any("echo" in err for err in policy.errors)
        echoed += echo
        spoke += bool(policy.speech)
        print(f"{'echo' if echo else '    '} {'silent' if not policy.speech else '      '} {t['where']} {t['agent']}: "
              f"{policy.speech!r}  (recorded: {t['was']!r})", flush=True)
    print(f"{len(turns)} turns: {echoed} echoed at least once, {spoke} spoke")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
