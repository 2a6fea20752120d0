"""Controller-side helpers for tests and the bridge benchmark: a loopback lab config and twin approvals.

:func:`lab_config` makes a two-robot app config whose keys (unless insecure) and nao_client state lie
under one folder, on a free loopback port; :func:`approve` signs an action with its approval key, as
the twin gate does. nao_client's own helpers (stand-in NAOqi, ``run_nao_client``) are in
:mod:`nao_client.testing`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from m2hri_edge.bridge.local import ensure_local_keys
from m2hri_edge.config import AppConfig, config_from_dict
from m2hri_wire import keys
from twin.approval import approve as twin_approve


def lab_config(
    root: Any, *, insecure: bool = False, robots: tuple[str, ...] = ("nao_a", "nao_b"), **bridge: Any
) -> AppConfig:
    """A two-robot app config for tests: keys (unless insecure) and state under ``root``, port 0."""
    root = Path(root)
    poses = [(0.0, 0.5, 0.0), (0.0, -0.5, 0.0)]
    agents = [
        {
            "name": f"Agent{i}",
            "robot_id": rid,
            "pose": list(poses[i % 2]),
            "personality": {
                t: 3
                for t in ("openness", "conscientiousness", "extraversion", "agreeableness", "neuroticism")
            },
        }
        for i, rid in enumerate(robots)
    ]
    section = {
        "endpoint": "tcp://127.0.0.1:0",
        "keys_dir": str(root / "keys"),
        "state_dir": str(root / "state"),
        "insecure": insecure,
        "timeout_ms": 300,
        "retries": 3,
        "heartbeat_ms": 100,
        "watchdog_ms": 1000,
        "adapter": "recording",
    }
    section.update(bridge)
    cfg = config_from_dict({"agents": agents, "bridge": section}, "<test>")
    # the approval key is needed in insecure mode too: insecure only drops CURVE, never the approval check
    if insecure:
        _approval_key_only(cfg)
    else:
        ensure_local_keys(cfg)
    return cfg


def _approval_key_only(cfg: Any) -> None:
    if not keys.approval_key_path(cfg.bridge.keys_dir).exists():
        keys.write_approval_key(cfg.bridge.keys_dir)


def approve(cfg: Any, robot_id: str, action: dict[str, Any], ttl_s: float = 10.0) -> dict[str, Any]:
    """The twin's approval of ``action``, signed with the config's approval key."""
    return twin_approve(robot_id, action, key=keys.load_approval_key(cfg.bridge.keys_dir), ttl_s=ttl_s)
