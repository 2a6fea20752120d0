"""Runs ``m2hri run`` as a subprocess on small generated configs and scenarios (fakes, no models)."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
TRAITS = dict.fromkeys(("openness", "conscientiousness", "extraversion", "agreeableness", "neuroticism"), 3)


def base_config(tmp: Path) -> dict[str, Any]:
    """A valid config that runs in about a second: replay chat, hash embeddings, no twin, no bridge."""
    return {
        "session": {"runs_dir": str(tmp / "runs")},
        "llm": {"backend": "replay"},
        "embed": {"backend": "hash"},
        "coordinator": {"weights_file": str(REPO / "configs" / "coordinator_weights.toml"), "use_llm": False},
        "memory": {"long_term": False, "data_dir": str(tmp / "memory"), "fsync": False},
        "twin": {"enabled": False},
        "execution": {"executor": "recording"},
        "bridge": {
            "endpoint": "tcp://127.0.0.1:0",
            "keys_dir": str(tmp / "keys"),
            "state_dir": str(tmp / "state"),
        },
        "agents": [
            {"name": "Nova", "robot_id": "nao_a", "pose": [0.0, 0.5, 0.0], "personality": dict(TRAITS)},
            {"name": "Orion", "robot_id": "nao_b", "pose": [0.0, -0.5, 0.0], "personality": dict(TRAITS)},
        ],
    }


def base_scenario() -> dict[str, Any]:
    return {
        "name": "base",
        "sessions": [{"user_id": "bob", "turns": [{"say": "Nova, hello!", "expect": ["Nova"]}]}],
    }


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def to_toml(data: dict[str, Any]) -> str:
    """Enough TOML for these configs: top-level tables of values, and [[agents]]."""
    out = []
    for section, table in data.items():
        if section == "agents":
            for agent in table:
                out.append("[[agents]]")
                out += [f"{k} = {_value(v)}" for k, v in agent.items()]
        elif isinstance(table, dict):
            out.append(f"[{section}]")
            out += [f"{k} = {_value(v)}" for k, v in table.items()]
        else:
            out.insert(0, f"{section} = {_value(table)}")
    return "\n".join(out) + "\n"


def mutated(base: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
    """A copy with dotted keys set ("agents.0.pose"); the value ``DROP`` removes the key."""
    data = copy.deepcopy(base)
    for dotted, value in changes.items():
        *path, last = dotted.split(".")
        node: Any = data
        for part in path:
            node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
        if isinstance(node, list):
            node[int(last)] = value
        elif value is DROP:
            node.pop(last, None)
        else:
            node[last] = value
    return data


DROP = object()


def run_cli(
    *args: str, env: dict[str, str] | None = None, timeout_s: float = 60
) -> subprocess.CompletedProcess:
    full_env = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "m2hri_edge.cli", "run", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env=full_env,
        cwd=REPO,
        stdin=subprocess.DEVNULL,
    )


def run_many(arg_lists: list[list[str]], workers: int = 2) -> list[subprocess.CompletedProcess]:
    """Each argument list through its own CLI process, two at a time (the errors come before any model)."""
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(lambda a: run_cli(*a), arg_lists))
