"""Every gesture must be possible from the state a session starts in (heads turned up to the user)."""

from __future__ import annotations

from pathlib import Path

import pytest

from m2hri_edge.config import load_config
from m2hri_edge.execution.twin import TwinGate
from m2hri_edge.types import Action
from twin.library import load_behaviours

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def gate():
    g = TwinGate(load_config(REPO / "configs" / "twin-ci.toml"))
    yield g
    g.close()


@pytest.mark.parametrize("name", sorted(load_behaviours().gestures))
@pytest.mark.parametrize("robot", ["nao_a", "nao_b"])
def test_gesture_accepted_from_the_session_start_state(gate, robot, name):
    verdict, approval = gate.review(robot, [Action("gesture", {"name": name})])[0]
    assert verdict.accepted, (verdict.reasons, verdict.detail)
    assert approval is not None
