"""Fixtures for the twin tests: one real PyBullet World per module (two robots, the user), real NAO model."""

from __future__ import annotations

import importlib.util
import math
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

pytest.importorskip("pybullet", reason="the twin needs pybullet: pip install 'm2hri-edge[twin]'")
if importlib.util.find_spec("qibullet") is None:
    pytest.skip(
        "the NAO model needs qibullet's URDF: pip install 'm2hri-edge[twin]'", allow_module_level=True
    )

from twin.library import Behaviours, load_behaviours  # noqa: E402
from twin.limits import Limits, default_limits  # noqa: E402
from twin.state import RobotState  # noqa: E402
from twin.world import UserSpec, World  # noqa: E402

# the lab layout used across the tests: robots side by side facing +x, the user 1.2 m in front
POSE_A = (0.0, 0.4, 0.0)
POSE_B = (0.0, -0.4, 0.0)
USER = UserSpec((1.2, 0.0, math.pi), 1.2)


@pytest.fixture(scope="module")
def world() -> Iterator[World]:
    w = World(room_m=(6.0, 6.0), robots={"nao-a": POSE_A, "nao-b": POSE_B}, user=USER)
    yield w
    w.close()


@pytest.fixture(scope="session")
def lib() -> Behaviours:
    return load_behaviours()


@pytest.fixture(scope="session")
def limits() -> Limits:
    return default_limits()


@pytest.fixture
def standing(lib: Behaviours) -> RobotState:
    return RobotState.in_posture("nao-a", lib, "StandInit", POSE_A)
