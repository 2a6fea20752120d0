"""The robot side of a config: nao_client reads what it serves and refuses what the controller refuses."""

from __future__ import annotations

import argparse
import copy
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from m2hri_edge.config import config_from_dict, load_config
from m2hri_wire.settings import ConfigError, load_robot_side, robot_side_from_dict

REPO = Path(__file__).resolve().parents[2]
PERSONALITY = {
    t: 3 for t in ("openness", "conscientiousness", "extraversion", "agreeableness", "neuroticism")
}


def document() -> dict[str, Any]:
    return {
        "agents": [
            {"name": "Nova", "robot_id": "nao_a", "pose": [0.0, 0.5, 0.0], "personality": PERSONALITY},
            {
                "name": "Orion",
                "robot_id": "nao_b",
                "pose": [0.0, -0.5, 0.0],
                "personality": PERSONALITY,
                "voice": "low",
                "aliases": ["Ori"],
            },
        ],
        "bridge": {"endpoint": "tcp://127.0.0.1:5757"},
        "session": {"user_id": "alex"},
    }


def changed(path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    doc = copy.deepcopy(document())
    target = doc
    for key in path[:-1]:
        target = target.setdefault(key, {}) if isinstance(key, str) else target[key]
    target[path[-1]] = value
    return doc


def test_every_shipped_preset_reads_the_same_on_both_ends() -> None:
    for preset in sorted((REPO / "configs").glob("*.toml")):
        if preset.name == "coordinator_weights.toml":
            continue
        full, robot = load_config(preset), load_robot_side(preset)
        assert robot.twin == full.twin and robot.bridge == full.bridge, preset
        assert [(a.name, a.robot_id, a.address, a.pose) for a in robot.agents] == [
            (a.name, a.robot_id, a.address, a.pose) for a in full.agents
        ], preset


def test_the_controllers_sections_and_agent_keys_are_not_read() -> None:
    doc = changed(("llm", "backend"), "no-such-backend")
    cfg = robot_side_from_dict(doc, "lab.toml")
    assert [a.robot_id for a in cfg.agents] == ["nao_a", "nao_b"]
    with pytest.raises(ConfigError, match="llm.backend"):
        config_from_dict(doc, "lab.toml")


@pytest.mark.parametrize(
    ("path", "value", "expected"),
    [
        (("agents", 1, "robot_id"), "nao_a", "robot_id values must be unique"),
        (("agents", 0, "pose"), [9.0, 0.0, 0.0], "agents[0].pose: (9, 0) is outside the 6 x 6 m room"),
        (
            ("bridge", "endpoint"),
            "192.168.1.20:5757",
            "bridge.endpoint: '192.168.1.20:5757' is not a ZMQ endpoint",
        ),
        (("bridge", "insecure"), "yes", "bridge.insecure: expected true or false"),
        (("bridge", "watchdog_ms"), 5, "bridge.watchdog_ms: 5 is out of range"),
        (("twin", "room_m"), [0.0, 4.0], "twin.room_m: [0.0, 4.0] must be two sizes above 0"),
        (("agents", 0, "robot_id"), "", "agents[0].robot_id: must not be empty"),
        (("agents",), [], "agents: needs at least 1 entries"),
    ],
)
def test_a_bad_value_gets_the_same_error_on_both_ends(
    path: tuple[Any, ...], value: Any, expected: str
) -> None:
    doc = changed(path, value)
    with pytest.raises(ConfigError) as robot:
        robot_side_from_dict(doc, "lab.toml")
    with pytest.raises(ConfigError) as full:
        config_from_dict(doc, "lab.toml")
    assert str(robot.value) == str(full.value)
    assert str(robot.value).startswith("lab.toml: ") and expected in str(robot.value)


def test_insecure_on_a_network_address_is_refused_on_the_robot_side() -> None:
    doc = changed(("bridge", "insecure"), True)
    doc["bridge"]["endpoint"] = "tcp://192.168.1.20:5757"
    with pytest.raises(ConfigError, match="bridge.insecure = true is only allowed on loopback"):
        robot_side_from_dict(doc, "lab.toml")


def test_nao_client_refuses_an_unknown_posture_with_exit_2(tmp_path: Path) -> None:
    from nao_client.app import _load

    config = tmp_path / "lab.toml"
    config.write_text(
        "[[agents]]\nname = 'A'\nrobot_id = 'nao_a'\n[twin]\ninitial_posture = 'Handstand'\n",
        encoding="utf-8",
    )
    with pytest.raises(ConfigError, match=r"lab.toml: twin.initial_posture: 'Handstand' is not a posture"):
        _load(argparse.Namespace(config=str(config), config_json=None))
    proc = subprocess.run(
        [sys.executable, "-m", "nao_client", "--config", str(config)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "'Handstand' is not a posture" in proc.stderr
    assert "Traceback" not in proc.stderr
