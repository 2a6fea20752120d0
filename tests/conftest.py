"""Settings for the whole suite, and the controller unit tests' shared fixtures."""

import importlib.util
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from hypothesis import HealthCheck, settings

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"

# the suite runs on shared 2-core machines: a busy core must not fail a property test for being slow
settings.register_profile("shared-cpu", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("shared-cpu")


def load_script(name: str) -> ModuleType:
    """A script of ``scripts/`` imported as a module, to call its functions and ``main`` in tests."""
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def real_embedder() -> Any:
    """all-MiniLM-L6-v2 through the session's own factory; skips when the model is not installed."""
    from m2hri_edge.backends.factory import make_embedder
    from m2hri_edge.config import EmbedConfig

    try:
        return make_embedder(EmbedConfig())
    except Exception as exc:  # noqa: BLE001 - any failure to load means "not installed here"
        pytest.skip(f"all-MiniLM-L6-v2 not available ({exc}); run `m2hri models install all-minilm-l6-v2`")


# the controller unit tests' fixtures (tests/core, tests/planning, tests/coordination); imports are lazy so
# the robot-side folders never load m2hri_edge
@pytest.fixture
def cfg() -> Any:
    from m2hri_edge.config import config_from_dict
    from tests.helpers import two_agents

    return config_from_dict(two_agents(), "test")


@pytest.fixture
def library() -> Any:
    from m2hri_edge.planning.actions import ActionLibrary
    from tests.helpers import BOUNDS

    return ActionLibrary(gestures=("nod", "wave", "shrug"), postures=("Stand", "Sit"), bounds=BOUNDS)


@pytest.fixture
def embedder() -> Any:
    from m2hri_edge.backends.fakes import HashEmbedder

    return HashEmbedder()


@pytest.fixture
def replay() -> Any:
    from m2hri_edge.backends.fakes import ReplayChat

    return ReplayChat
